"""Synthetic changing rooms written in the 3RScan layout.

``shapes`` builds meshes, ``furniture`` and ``props`` the objects,
``layout`` and ``rooms`` place them in a room, ``changes`` moves, removes
and adds objects for each rescan, and ``generator`` turns it all into scans
and a root on disk (the same seed gives identical bytes).
"""

from __future__ import annotations

from cgb.scenes.synthetic.generator import (
    demo_root,
    generate_root,
    generate_scene,
    generate_scenes,
    summarize,
)

__all__ = ["demo_root", "generate_root", "generate_scene", "generate_scenes", "summarize"]
