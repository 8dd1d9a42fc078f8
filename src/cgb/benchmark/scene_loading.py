"""Reading a scene root for a build with bounded memory.

Description and sample generation need each scan's objects (labels and
vertices) but not its mesh faces, colours or texture, which dominate memory
on real 3RScan (a texture alone is ~12 MB per scan). ``load_scenes`` reads
scenes one at a time (optionally in a process pool, one scene per task) and
keeps *lean* scans: the objects in full, the mesh replaced by a token triangle
spanning the same bounds. ``full_scan`` reads a lean scan's mesh back from the
root when it must be rendered.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from cgb.scenes.errors import DatasetError
from cgb.scenes.model import Mesh, Scan, SceneHistory
from cgb.scenes.rscan.reader import iter_scenes, load_scene, read_scan, scene_index

LEAN_SOURCE = "cgb.benchmark:lean"
"""``Mesh.source`` of a lean scan's token mesh."""


def lean_scan(scan: Scan) -> Scan:
    """The scan with its mesh replaced by one triangle over the mesh's bounds (objects kept)."""
    lo, hi = scan.mesh.bounds.min, scan.mesh.bounds.max
    verts = np.array([lo, [hi[0], lo[1], lo[2]], hi], dtype=np.float32)
    mesh = Mesh(verts, np.array([[0, 1, 2]], np.int32), np.zeros((3, 3), np.uint8), np.zeros(3, np.int32),
                source=LEAN_SOURCE)
    return Scan(scan.id, scan.scene_id, mesh, scan.objects, scan.to_standard, scan.path)


def lean_scene(scene: SceneHistory) -> SceneHistory:
    return SceneHistory(lean_scan(scene.reference), [lean_scan(s) for s in scene.rescans], scene.annotated,
                        scene.motions, scene.truth, scene.split)


def is_lean(scan: Scan) -> bool:
    return scan.mesh.source == LEAN_SOURCE


def full_scan(root: str | Path, scan: Scan) -> Scan:
    """The scan with its mesh (re-read from ``root`` when it is lean)."""
    if not is_lean(scan):
        return scan

    return read_scan(root, scan.id, np.asarray(scan.to_standard, dtype=np.float64), scene_id=scan.scene_id)


def _load_task(root: str, reference_id: str) -> tuple[SceneHistory | None, list[str]]:
    """Pool task: one lean scene and the problems met while reading it."""
    import warnings

    report: list = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            scene = load_scene(root, reference_id, skip_bad=True, report=report)
        except (DatasetError, KeyError) as e:
            return None, [*map(str, report), str(e)]
    return lean_scene(scene), [str(e) for e in report]


def load_scenes(root: str | Path, *, workers: int = 1, progress: bool = True) -> tuple[list[SceneHistory], list[str]]:
    """Lean scenes of a root in ``3RScan.json`` order, and the scans/scenes that failed to read.

    A bad scan or ``3RScan.json`` entry is left out (a bad reference scan drops
    its scene) and listed; root-level files (``3RScan.json``, ``objects.json``)
    must parse.
    """
    import warnings

    from tqdm import tqdm


    root = Path(root)
    index_problems: list = []  # unusable 3RScan.json entries; iter_scenes lists them again itself
    refs = [e["reference"] for e in scene_index(root, skip_bad=True, report=index_problems)]
    bar = tqdm(total=len(refs), desc="scenes", unit="scene", disable=not progress, leave=False)
    problems: list[str] = []
    scenes: list[SceneHistory] = []
    with bar:
        if workers <= 1 or len(refs) <= 1:
            report: list = []
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                for scene in iter_scenes(root, skip_bad=True, report=report):
                    scenes.append(lean_scene(scene))
                    bar.update(1)
            problems += [str(e) for e in report]
            return scenes, problems
        got: dict[str, SceneHistory] = {}
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
            futs = {pool.submit(_load_task, str(root), r): r for r in refs}
            for f in as_completed(futs):
                scene, errs = f.result()
                if scene is not None:
                    got[futs[f]] = scene
                problems += errs
                bar.update(1)
    return [got[r] for r in refs if r in got], sorted(set(problems) | set(map(str, index_problems)))
