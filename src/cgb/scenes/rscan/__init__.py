"""The 3RScan reader and writer: one layout for real scans and synthetic rooms.

``reader`` turns a root (``3RScan.json``, ``objects.json``, one folder per
scan) into ``SceneHistory`` objects in the standardized scene frame;
``writer`` writes scenes back in the same layout; ``index`` reads the JSON
indexes, ``plyio`` / ``objio`` / ``sequence`` the per-scan files and
``standardize`` computes the scene frame. Errors name the file and field.
"""

from __future__ import annotations

from cgb.scenes.rscan.reader import iter_scenes, load_root, load_scene, read_scan, scene_index

__all__ = ["iter_scenes", "load_root", "load_scene", "read_scan", "scene_index"]
