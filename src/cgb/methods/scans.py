"""The scans both agents run from a pose and the VLM's choice among their views (paper appendix).

``sras_search`` (the Spatial Relation Aware Scanner from an anchor's pose: the
VLM picks the view showing the target), ``oss_search`` (the Omnidirectional
Scene Scanner at a pose, for the target or the anchor; for the anchor it asks
after every ``ep.scan_batch`` views and stops once the anchor is seen) and
``fallback`` (OSS at the pose of the clearest remembered target-class image,
taking a view that fits the query, else one that shows the class). Each
returns the current-scene ``Frame`` chosen, or None, leaves the chooser's
description of the target in ``ep.description`` for the box choice, and logs
its decision in the trace.
"""

from __future__ import annotations

from typing import Literal

from cgb.frame import Frame
from cgb.geometry import Pose
from cgb.methods.base import frame_key
from cgb.methods.context import EpisodeContext, frame_by_id, ids_of
from cgb.methods.policies import oss_poses, sras_poses
from cgb.perception.questions import Answer, FallbackChoice, OSSSelection, SRASTargetChoice

Seek = Literal["target", "anchor"]


def description_of(answer: Answer) -> str:
    """The answer's description of the target ('' when it gives none or is invalid)."""
    return (getattr(answer, "description", "") or "") if getattr(answer, "valid", False) else ""


def sras_search(ep: EpisodeContext, anchor_pose: Pose) -> Frame | None:
    """SRAS from the anchor pose; the VLM picks the view showing the target."""
    frames = ep.look(sras_poses(anchor_pose, ep.direction, ep.room_centre, ep.space), "sras")
    q = SRASTargetChoice(
        images=frames, image_ids=ids_of(frames), query=ep.query,
        target_class=ep.target_class, anchor_class=ep.anchor_class,
    )
    ans = ep.ask(q, "sras_choice")
    chosen = frame_by_id(q, ans.image_id if ans.valid else None)
    ep.description = description_of(ans) if chosen is not None else ""
    ep.trace.log("sras", direction=ep.direction, views=len(frames), frame=None if chosen is None else frame_key(chosen))
    return chosen


def oss_search(ep: EpisodeContext, start: Pose, seek: Seek) -> Frame | None:
    """OSS at ``start`` for the target or the anchor (anchor: early stop once seen)."""
    poses = oss_poses(start, ep.space)
    step = ep.scan_batch if seek == "anchor" else len(poses)
    frames: list[Frame] = []
    chosen = None
    for k in range(0, len(poses), step):
        frames += ep.look(poses[k:k + step], f"oss_{seek}")
        q = OSSSelection(
            images=frames, image_ids=ids_of(frames), query=ep.query, target_class=ep.target_class,
            anchor_class=ep.anchor_class, seek=seek,
        )
        ans = ep.ask(q, f"oss_{seek}_choice")
        chosen = frame_by_id(q, ans.image_id if ans.valid else None)
        if chosen is not None:
            break
    if seek == "target":
        ep.description = description_of(ans) if chosen is not None else ""
    ep.trace.log("oss", seek=seek, views=len(frames), frame=None if chosen is None else frame_key(chosen))
    return chosen


def fallback(ep: EpisodeContext, clear_id: int | None) -> Frame | None:
    """Fallback: OSS at the pose of the clearest remembered target-class image."""
    mem = next((f for f in ep.memory if f.frame_id == clear_id), None) if clear_id is not None else None
    start = mem.pose if mem is not None else ep.centre_pose()
    frames = ep.look(oss_poses(start, ep.space), "fallback")
    q = FallbackChoice(images=frames, image_ids=ids_of(frames), query=ep.query, target_class=ep.target_class)
    ans = ep.ask(q, "fallback_choice")
    chosen = frame_by_id(q, ans.image_id if ans.valid else None)
    ep.description = ""  # the fallback question asks for no description
    ep.trace.log(
        "fallback", memory_frame=clear_id, match=getattr(ans, "match", "none"),
        frame=None if chosen is None else frame_key(chosen),
    )
    return chosen
