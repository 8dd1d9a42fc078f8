"""MCG's scans (SRAS from the anchor, OSS from a standpoint) with an early stop, a short route and a checked pick.

The poses are MCG's (``cgb.methods.policies``). Two changes:

* order: with ``route`` the views are visited in an order of least motion,
  starting from the one facing the way the generating pose faced (the anchor
  for SRAS), so that the likeliest views come first and neighbours follow;
* a checked pick: the target is located in the chosen view (box choice,
  segmenter) and its cloud checked in 3D (``cag.relation``) against today's
  anchors (remembered ones that stayed, else found in the scan's views) and
  the other target-class objects the scan saw; a pick that fails is re-asked
  without that view;
* early stop: with ``early_stop`` the VLM is asked after every ``scan_batch``
  views over all views so far, and the scan ends once it reports the target
  found *and* the find can be trusted on a partial scan: the relation can be
  checked in one view (support, vertical), or memory held a single object of
  the target class, or today's views so far show at least as many target-class
  objects as memory held (no look-alike is left unseen).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from cgb.frame import Frame
from cgb.geometry import Pose, pose_from_yaw_pitch
from cgb.methods.base import frame_key
from cgb.methods.cag.box import locate
from cgb.methods.cag.config import CAGConfig
from cgb.methods.cag.coverage import order_poses
from cgb.methods.cag.memory import cluster_detections
from cgb.methods.cag.relation import plausible
from cgb.methods.context import EpisodeContext, frame_by_id, ids_of
from cgb.methods.grounder import TargetView, detect_class, segment_target
from cgb.methods.policies import oss_poses, sras_poses
from cgb.perception.detections import Detections2D
from cgb.perception.questions import ImageQuestion, OSSSelection, SRASTargetChoice


class Scanner:
    """Runs scans for one episode; counts target-class objects seen today for the early stop."""

    def __init__(self, ep: EpisodeContext, cfg: CAGConfig, *, verifiable: bool, remembered_instances: int) -> None:
        self.ep, self.cfg = ep, cfg
        self.verifiable = verifiable
        self.remembered = remembered_instances
        self._frames: list[Frame] = []
        self._dets: list = []
        self.description = ""
        """The chooser's description of the target in the frame the last scan returned."""
        self.view: TargetView | None = None
        """The target located in the frame the last scan returned (box choice + mask + cloud)."""
        self.anchors: list[np.ndarray] = []
        """Today's anchor clouds, when known, for the 3D check of a scan's pick."""

    def instances_seen(self, frames: list[Frame]) -> int:
        """Distinct target-class objects detected in two or more of ``frames`` (each frame detected once)."""
        for f in frames:
            if any(f is g for g in self._frames):
                continue
            self._frames.append(f)
            d = detect_class(self.ep.perception, f, self.ep.target_class, self.ep.grounder)
            self._dets.append(Detections2D(d.xyxy, d.scores, [self.ep.target_class] * len(d)))
        clusters = cluster_detections(self._frames, self._dets, self.ep.target_class)
        return sum(c.support >= 2 for c in clusters)

    def anchors_in(self, frames: list[Frame]) -> list[np.ndarray]:
        """Today's anchor clouds from ``frames``: per anchor class, its best-supported detection
        cluster (two frames or more), segmented where it is detected largest."""
        ep, out = self.ep, []
        for name in ep.anchor_classes[: 2 if ep.direction == "between" else 1]:
            dets = []
            for f in frames:
                d = detect_class(ep.perception, f, name, ep.grounder)
                dets.append(Detections2D(d.xyxy, d.scores, [name] * len(d)))
            clusters = [c for c in cluster_detections(frames, dets, name) if c.support >= 2]
            if not clusters:
                return []
            i, j, _ = clusters[0].members[0]
            pts = segment_target(ep.perception, frames[i], dets[i].xyxy[j]).points
            if len(pts) == 0:
                return []
            out.append(pts)
        return out

    def rivals(self, frames: list[Frame], target: np.ndarray) -> list[np.ndarray]:
        """Centres of the other target-class objects seen today in ``frames`` (three detections or more)."""
        self.instances_seen(frames)
        clusters = cluster_detections(self._frames, self._dets, self.ep.target_class)
        return [c.centre for c in clusters if c.support >= 3 and len(target)
                and float(np.min(np.linalg.norm(target - c.centre, axis=1))) > max(0.3, c.extent / 2)]

    def trusted(self, frames: list[Frame]) -> bool:
        """May a 'found' on these views end the scan early?"""
        if self.verifiable or self.remembered <= 1:
            return True
        return self.instances_seen(frames) >= self.remembered

    def scan(self, poses: list[Pose], facing: Pose, module: str,
             question: Callable[[list[Frame]], ImageQuestion]) -> Frame | None:
        """Observe ``poses`` (ordered, in batches) and return the frame the VLM picks, or None."""
        ep, cfg = self.ep, self.cfg
        if cfg.route:
            poses = order_poses(facing, poses)
        step = cfg.scan_batch if cfg.early_stop else len(poses)
        frames: list[Frame] = []
        chosen, found, asked = None, False, 0
        for k in range(0, len(poses), max(1, step)):
            frames += ep.look(poses[k:k + step], module)
            q = question(frames)
            ans = ep.ask(q, f"{module}_choice")
            asked += 1
            chosen = frame_by_id(q, ans.image_id if ans.valid else None)
            found = bool(ans.valid and ans.found)
            self.description = (getattr(ans, "description", "") or "") if chosen is not None else ""
            if chosen is not None and found and k + step < len(poses) and self.trusted(frames):
                break
        chosen, rejected = self._checked(frames, chosen, question, module)
        ep.trace.log(module, direction=ep.direction, views=len(frames), of=len(poses), questions=asked + rejected,
                     found=found, rejected=rejected, frame=None if chosen is None else frame_key(chosen))
        return chosen

    def _checked(self, frames: list[Frame], chosen: Frame | None, question: Callable[[list[Frame]], ImageQuestion],
                 module: str) -> tuple[Frame | None, int]:
        """Locate the target in the chosen frame; while it fails the 3D check against today's anchors
        (``relation.plausible``), re-ask without the rejected frames (``relation_retries`` times)."""
        ep, rejected = self.ep, 0
        self.view = None if chosen is None else locate(ep, chosen, self.description)
        if self.cfg.relation_check and not self.anchors and ep.anchor_class:
            self.anchors = self.anchors_in(frames)
        pool = list(frames)
        while (chosen is not None and self.cfg.relation_check and rejected < self.cfg.relation_retries
               and (self.view is None or not plausible(ep.direction, self.view.points, self.anchors,
                                                       self.rivals(frames, self.view.points)))):
            pool = [f for f in pool if f is not chosen]
            if not pool:
                break
            rejected += 1
            q = question(pool)
            ans = ep.ask(q, f"{module}_choice")
            chosen = frame_by_id(q, ans.image_id if ans.valid else None)
            self.description = (getattr(ans, "description", "") or "") if chosen is not None else ""
            self.view = None if chosen is None else locate(ep, chosen, self.description)
        return chosen, rejected

    def sras(self, anchor_pose: Pose) -> Frame | None:
        """SRAS from the anchor's pose; the VLM picks the view showing the target."""
        ep = self.ep
        poses = sras_poses(anchor_pose, ep.direction, ep.room_centre, ep.space)

        def question(frames: list[Frame]) -> ImageQuestion:
            return SRASTargetChoice(images=frames, image_ids=ids_of(frames), query=ep.query,
                                    target_class=ep.target_class, anchor_class=ep.anchor_class)

        # Start facing the way the anchor image faced (toward the anchor), from the scan's standpoint.
        facing = pose_from_yaw_pitch(poses[0].position, anchor_pose.yaw, anchor_pose.pitch) if poses else anchor_pose
        return self.scan(poses, facing, "sras", question)

    def oss_target(self, start: Pose) -> Frame | None:
        """OSS at ``start`` for the target."""
        ep = self.ep

        def question(frames: list[Frame]) -> ImageQuestion:
            return OSSSelection(images=frames, image_ids=ids_of(frames), query=ep.query,
                                target_class=ep.target_class, anchor_class=ep.anchor_class, seek="target")

        poses = oss_poses(start, ep.space)
        return self.scan(poses, poses[0], "oss_target", question)
