"""Memory Retrieval and Grounding, and the Fallback (paper appendix).

Unverifiable queries (closest / farthest, between with its first anchor): find
the anchor in memory (detector pre-selection, stitched VLM choice), go to that
pose today and compare. Anchor still there -> SRAS from the anchor pose; moved
-> OSS at the room centre looking for the target directly.

Verifiable queries (support, vertical): find a memory image showing the target
in the queried relation and one showing the anchor; revisit both poses and
compare. Both stayed -> the target view is the answer; only the anchor stayed
-> SRAS from the anchor pose; the anchor moved -> OSS at the centre for the
anchor (stopping early once seen), then SRAS from where it was seen.

Fallback (no valid target image): the clearest memory image of the target
class, go to its pose and run OSS there, taking a view that fits the query, or
failing that one that shows the class.

Every function returns the current-scene ``Frame`` chosen as target image, or
None, and leaves the chooser's description of the target in ``ep.description``
for the box choice; the trace records each decision as a ``retrieval`` event.
"""

from __future__ import annotations

from cgb.frame import Frame
from cgb.geometry import Pose
from cgb.methods.base import frame_key
from cgb.methods.grounder import preselect_views
from cgb.methods.mcg.context import Episode, frame_by_id, ids_of
from cgb.methods.mcg.policies import oss_poses, sras_poses
from cgb.perception.questions import (
    Compare,
    FallbackChoice,
    OSSSelection,
    SRASTargetChoice,
    UnverifiableRetrieval,
    VerifiableRetrieval,
)


def _description(answer: object) -> str:
    """The answer's description of the target ('' when it gives none or is invalid)."""
    return (getattr(answer, "description", "") or "") if getattr(answer, "valid", False) else ""


def _memory_candidates(ep: Episode, classes: list[str]) -> list[Frame]:
    """Memory frames where the detector sees any of ``classes`` (all frames if none)."""
    classes = [c for c in dict.fromkeys(classes) if c]
    keep = preselect_views(ep.perception, ep.memory, classes, ep.cfg.grounder, ep.trace, "memory_preselection")
    return [ep.memory[i] for i in keep] or list(ep.memory)


def still_there(ep: Episode, object_class: str, remembered: Frame, purpose: str) -> tuple[bool, Frame]:
    """Go to a memory frame's pose today and ask whether ``object_class`` is where it was."""
    now = ep.look([remembered.pose], purpose)[0]
    ans = ep.ask(Compare(object_class=object_class, before=remembered, after=now), "compare")
    same = bool(ans.valid and ans.same_position)  # type: ignore[attr-defined]
    ep.trace.log("compare", object_class=object_class, memory=frame_key(remembered), now=frame_key(now), same=same)
    return same, now


def sras_search(ep: Episode, anchor_pose: Pose) -> Frame | None:
    """SRAS from the anchor pose; the VLM picks the view showing the target."""
    frames = ep.look(sras_poses(anchor_pose, ep.direction, ep.room_centre, ep.space), "sras")
    q = SRASTargetChoice(
        images=frames, image_ids=ids_of(frames), query=ep.query,
        target_class=ep.target_class, anchor_class=ep.anchor_class,
    )
    ans = ep.ask(q, "sras_choice")
    chosen = frame_by_id(q, ans.image_id if ans.valid else None)  # type: ignore[attr-defined]
    ep.description = _description(ans) if chosen is not None else ""
    ep.trace.log("sras", direction=ep.direction, views=len(frames), frame=None if chosen is None else frame_key(chosen))
    return chosen


def oss_search(ep: Episode, start: Pose, seek: str) -> Frame | None:
    """OSS at ``start`` for the target or the anchor (anchor: early stop once seen)."""
    poses = oss_poses(start, ep.space)
    step = ep.cfg.oss_early_stop_every if seek == "anchor" else len(poses)
    frames: list[Frame] = []
    chosen = None
    for k in range(0, len(poses), step):
        frames += ep.look(poses[k:k + step], f"oss_{seek}")
        q = OSSSelection(
            images=frames, image_ids=ids_of(frames), query=ep.query, target_class=ep.target_class,
            anchor_class=ep.anchor_class, seek=seek,  # type: ignore[arg-type]
        )
        ans = ep.ask(q, f"oss_{seek}_choice")
        chosen = frame_by_id(q, ans.image_id if ans.valid else None)  # type: ignore[attr-defined]
        if chosen is not None:
            break
    if seek == "target":
        ep.description = _description(ans) if chosen is not None else ""
    ep.trace.log("oss", seek=seek, views=len(frames), frame=None if chosen is None else frame_key(chosen))
    return chosen


def ground_unverifiable(ep: Episode) -> tuple[Frame | None, int | None]:
    """Unverifiable path. Returns (target frame today or None, memory id of the clearest target-class image)."""
    cands = _memory_candidates(ep, [ep.anchor_class])
    q = UnverifiableRetrieval(
        images=cands, image_ids=ids_of(cands), query=ep.query,
        target_class=ep.target_class, anchor_class=ep.anchor_class,
    )
    ans = ep.ask(q, "memory_retrieval")
    anchor_ids = list(ans.anchor_image_ids) if ans.valid else []  # type: ignore[attr-defined]
    clear_id = ans.target_class_image_id if ans.valid else None  # type: ignore[attr-defined]
    anchor_mem = frame_by_id(q, anchor_ids[0]) if anchor_ids else None
    ep.trace.log(
        "retrieval", path="unverifiable", candidates=q.image_ids, anchor_image_ids=anchor_ids,
        anchor_frame=None if anchor_mem is None else frame_key(anchor_mem), target_class_image_id=clear_id,
    )
    if anchor_mem is None:  # anchor never remembered: search the room for the target
        return oss_search(ep, ep.centre_pose(), "target"), clear_id
    same, _ = still_there(ep, ep.anchor_class, anchor_mem, "revisit_anchor")
    if same:
        return sras_search(ep, anchor_mem.pose), clear_id
    return oss_search(ep, ep.centre_pose(), "target"), clear_id


def ground_verifiable(ep: Episode) -> tuple[Frame | None, int | None]:
    """Verifiable path. Returns (target frame today or None, memory id of the clearest target-class image)."""
    cands = _memory_candidates(ep, [ep.anchor_class, ep.target_class])
    q = VerifiableRetrieval(
        images=cands, image_ids=ids_of(cands), query=ep.query,
        target_class=ep.target_class, anchor_class=ep.anchor_class,
    )
    ans = ep.ask(q, "memory_retrieval")
    ok = ans.valid
    target_mem = frame_by_id(q, ans.target_image_id) if ok and ans.found else None  # type: ignore[attr-defined]
    anchor_mem = frame_by_id(q, ans.anchor_image_id) if ok else None  # type: ignore[attr-defined]
    clear_id = ans.target_class_image_id if ok else None  # type: ignore[attr-defined]
    ep.trace.log(
        "retrieval", path="verifiable", candidates=q.image_ids, found=bool(ok and ans.found),  # type: ignore[attr-defined]
        target_frame=None if target_mem is None else frame_key(target_mem),
        anchor_frame=None if anchor_mem is None else frame_key(anchor_mem), target_class_image_id=clear_id,
    )
    target_same, target_now = False, None
    if target_mem is not None:
        target_same, target_now = still_there(ep, ep.target_class, target_mem, "revisit_target")
    anchor_same = False
    if anchor_mem is not None:
        anchor_same, _ = still_there(ep, ep.anchor_class, anchor_mem, "revisit_anchor")
    if target_same and anchor_same:
        ep.trace.log("retrieval_outcome", outcome="both_stayed")
        ep.description = _description(ans)  # of the memory image taken from the same pose
        return target_now, clear_id
    if anchor_same and anchor_mem is not None:
        ep.trace.log("retrieval_outcome", outcome="anchor_stayed")
        return sras_search(ep, anchor_mem.pose), clear_id
    ep.trace.log("retrieval_outcome", outcome="anchor_moved")
    anchor_now = oss_search(ep, ep.centre_pose(), "anchor")
    if anchor_now is None:
        return None, clear_id
    return sras_search(ep, anchor_now.pose), clear_id


def fallback(ep: Episode, clear_id: int | None) -> Frame | None:
    """Fallback: OSS at the pose of the clearest remembered target-class image."""
    mem = next((f for f in ep.memory if f.frame_id == clear_id), None) if clear_id is not None else None
    start = mem.pose if mem is not None else ep.centre_pose()
    frames = ep.look(oss_poses(start, ep.space), "fallback")
    q = FallbackChoice(images=frames, image_ids=ids_of(frames), query=ep.query, target_class=ep.target_class)
    ans = ep.ask(q, "fallback_choice")
    chosen = frame_by_id(q, ans.image_id if ans.valid else None)  # type: ignore[attr-defined]
    ep.description = ""  # the fallback question asks for no description
    ep.trace.log(
        "fallback", memory_frame=clear_id, match=getattr(ans, "match", "none"),
        frame=None if chosen is None else frame_key(chosen),
    )
    return chosen
