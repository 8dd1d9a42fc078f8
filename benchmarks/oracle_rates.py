"""Module success rates of methods under the oracle perception, per noise preset.

Usage: ``.venv/bin/python benchmarks/oracle_rates.py [--scenes 6] [--samples 100]
[--methods mcg,mog] [--noise none,paper] [--size 324x242]``

Synthetic changing rooms (``cgb.scenes.synthetic``) give descriptions and test
samples (``cgb.benchmark``); the memory of S_p is a ring of views around the
room centre (two radii, 16 yaws, pitch -20 and -40 degrees), rendered at
``--size``; observations render S_c. Each method runs on every sample with the
oracle VLM, detector and segmenter of each preset, and the evaluator's module
diagnostics (``cgb.eval.diagnostics``) score its trace. The ``paper`` preset is
meant to bring the pipeline's rates near the paper's (image choice 80%,
detection 89%, box choice 96%, the latter two given the stage before).
"""

from __future__ import annotations

import argparse
import math
import time
from collections import Counter

import numpy as np

from cgb.benchmark.descriptions import class_sets, scan_descriptions
from cgb.benchmark.samples import make_samples
from cgb.env.environment import GroundingEnv
from cgb.env.truth import with_truth
from cgb.eval.diagnostics import diagnose, module_table
from cgb.frame import Frame
from cgb.geometry import Intrinsics, iou_3d, pose_from_yaw_pitch
from cgb.methods.factory import make_method
from cgb.perception.base import Perception
from cgb.perception.oracle import OracleDetector, OracleSegmenter, OracleVLM
from cgb.render import Renderer
from cgb.scenes.synthetic.generator import generate_scene


class RingMemory(list):
    """Memory frames with the ``poses`` / ``intrinsics`` a ``GroundingEnv`` reads."""

    def __init__(self, frames: list[Frame], intrinsics: Intrinsics) -> None:
        super().__init__(frames)
        self.poses = [f.pose for f in frames]
        self.intrinsics = intrinsics


def ring_memory(renderer: Renderer, scan, intrinsics: Intrinsics) -> RingMemory:
    rb = scan.room_bounds() if callable(scan.room_bounds) else scan.room_bounds
    c = (np.asarray(rb.min)[:2] + np.asarray(rb.max)[:2]) / 2
    poses = []
    for r in (0.6, 1.3):
        for k in range(16):
            a = 2 * math.pi * k / 16
            p = np.array([c[0] + r * math.cos(a), c[1] + r * math.sin(a), 1.5])
            yaw = a if r > 1 else a + math.pi  # outer ring looks out, inner ring across the room
            for pitch in (-20, -40):
                poses.append(pose_from_yaw_pitch(p, yaw, math.radians(pitch)))
    return RingMemory([renderer.render(p, frame_id=i) for i, p in enumerate(poses)], intrinsics)


def _given(rows: list[dict], module: str, before: str) -> float:
    """Success rate (%) of ``module`` over the episodes where ``before`` succeeded."""
    vals = [bool(r[module]) for r in rows if r.get(before) and r.get(module) is not None]
    return 100.0 * float(np.mean(vals)) if vals else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=6)
    ap.add_argument("--samples", type=int, default=100)
    ap.add_argument("--methods", default="mcg,mog")
    ap.add_argument("--noise", default="none,paper")
    ap.add_argument("--size", default="324x242")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    w, h = (int(v) for v in args.size.lower().split("x"))
    intr = Intrinsics.scannet().scaled(w, h)

    scenes = [generate_scene(s) for s in range(args.scenes)]
    classes = class_sets(scenes, min(2, len(scenes)))
    descs = [d for sc in scenes for scan in sc.scans for d in scan_descriptions(sc, scan, classes)]
    samples = make_samples(scenes, descs, total=args.samples, seed=0)
    print(f"{len(descs)} descriptions, {len(samples)} samples:", dict(Counter(s.relation for s in samples)))
    by_scan = {scan.id: scan for sc in scenes for scan in sc.scans}
    renderers: dict[str, Renderer] = {}
    memories: dict[str, RingMemory] = {}

    def renderer(sid: str) -> Renderer:
        if sid not in renderers:
            renderers[sid] = Renderer(by_scan[sid], intr)
        return renderers[sid]

    def memory(sid: str) -> RingMemory:
        if sid not in memories:
            memories[sid] = ring_memory(renderer(sid), by_scan[sid], intr)
        return memories[sid]

    for method in args.methods.split(","):
        for noise in args.noise.split(","):
            t0 = time.perf_counter()
            rows, ious, actions = [], [], []
            for s in samples:
                labels = {
                    sid: {o: ob.category for o, ob in by_scan[sid].objects.items()}
                    for sid in (s.current_scan, s.previous_scan)
                }
                perception = Perception(
                    OracleVLM(labels, noise=noise, seed=args.seed),
                    OracleDetector(labels, noise=noise, seed=args.seed),
                    OracleSegmenter(noise=noise, seed=args.seed),
                )
                env = GroundingEnv(s, memory=memory(s.previous_scan), renderer=renderer(s.current_scan))
                pred = make_method(method, perception, {}).run(env)
                iou = iou_3d(pred.box, s.gt_box) if pred.box is not None else 0.0
                # Observations reach the method sealed; the evaluator reads their instance layer back.
                seen = [with_truth(f) for f in env.observations]
                frames = {f"{f.scan_id}/{f.frame_id}": f for f in [*memory(s.previous_scan), *seen]}
                rows.append(diagnose(s, {"events": pred.trace.events}, frames.get, iou))
                bc = [e for e in pred.trace.events if e["module"] == "box_choice"]
                rows[-1]["multi_box"] = bool(bc) and bc[-1].get("n_boxes", 0) > 1
                ious.append(iou)
                actions.append(len(env.observations))
            ious_a = np.asarray(ious)
            table = module_table(rows)
            print(
                f"{method:>5} noise={noise:<6} Acc@0.25 {np.mean(ious_a >= 0.25):.3f} Acc@0.5 "
                f"{np.mean(ious_a >= 0.5):.3f} C_a {np.mean(actions):.1f}  ({time.perf_counter() - t0:.0f} s)"
            )
            print("      modules %:", ", ".join(f"{m} {v['rate']:.0f}" for m, v in table.items() if v["runs"]))
            print(
                "      given the stage before %: detection | image choice right "
                f"{_given(rows, 'detection', 'image_choice'):.0f}, box choice | detection right "
                f"{_given(rows, 'box_choice', 'detection'):.0f} (several boxes in "
                f"{_given(rows, 'multi_box', 'detection'):.0f}% of those)"
            )
    for r in renderers.values():
        r.release()


if __name__ == "__main__":
    main()
