"""MCG's Memory Retrieval and Grounding (paper appendix).

Unverifiable queries (closest / farthest, between with its first anchor): find
the anchor in memory (detector pre-selection, stitched VLM choice), go to that
pose today and compare. Anchor still there -> SRAS from the anchor pose; moved
-> OSS at the room centre looking for the target directly.

Verifiable queries (support, vertical): find a memory image showing the target
in the queried relation and one showing the anchor; revisit both poses and
compare. Both stayed -> the target view is the answer; only the anchor stayed
-> SRAS from the anchor pose; the anchor moved -> OSS at the centre for the
anchor (stopping early once seen), then SRAS from where it was seen.

The scans (SRAS, OSS) and the fallback (no valid target image: OSS at the pose
of the clearest memory image of the target class) are ``cgb.methods.scans``,
which CAG runs too.

Every function returns the current-scene ``Frame`` chosen as target image, or
None, and leaves the chooser's description of the target in ``ep.description``
for the box choice; the trace records each decision as a ``retrieval`` event.
"""

from __future__ import annotations

from cgb.frame import Frame
from cgb.methods.base import frame_key
from cgb.methods.context import EpisodeContext, frame_by_id, ids_of
from cgb.methods.grounder import preselect_views
from cgb.methods.scans import description_of, oss_search, sras_search
from cgb.perception.questions import Compare, UnverifiableRetrieval, VerifiableRetrieval


def _memory_candidates(ep: EpisodeContext, classes: list[str]) -> list[Frame]:
    """Memory frames where the detector sees any of ``classes`` (all frames if none)."""
    classes = [c for c in dict.fromkeys(classes) if c]
    keep = preselect_views(ep.perception, ep.memory, classes, ep.grounder, ep.trace, "memory_preselection")
    return [ep.memory[i] for i in keep] or list(ep.memory)


def still_there(ep: EpisodeContext, object_class: str, remembered: Frame, purpose: str) -> tuple[bool, Frame]:
    """Go to a memory frame's pose today and ask whether ``object_class`` is where it was."""
    now = ep.look([remembered.pose], purpose)[0]
    ans = ep.ask(Compare(object_class=object_class, before=remembered, after=now), "compare")
    same = bool(ans.valid and ans.same_position)
    ep.trace.log("compare", object_class=object_class, memory=frame_key(remembered), now=frame_key(now), same=same)
    return same, now


def ground_unverifiable(ep: EpisodeContext) -> tuple[Frame | None, int | None]:
    """Unverifiable path. Returns (target frame today or None, memory id of the clearest target-class image)."""
    cands = _memory_candidates(ep, [ep.anchor_class])
    q = UnverifiableRetrieval(
        images=cands, image_ids=ids_of(cands), query=ep.query,
        target_class=ep.target_class, anchor_class=ep.anchor_class,
    )
    ans = ep.ask(q, "memory_retrieval")
    anchor_ids = list(ans.anchor_image_ids) if ans.valid else []
    clear_id = ans.target_class_image_id if ans.valid else None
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


def ground_verifiable(ep: EpisodeContext) -> tuple[Frame | None, int | None]:
    """Verifiable path. Returns (target frame today or None, memory id of the clearest target-class image)."""
    cands = _memory_candidates(ep, [ep.anchor_class, ep.target_class])
    q = VerifiableRetrieval(
        images=cands, image_ids=ids_of(cands), query=ep.query,
        target_class=ep.target_class, anchor_class=ep.anchor_class,
    )
    ans = ep.ask(q, "memory_retrieval")
    ok = ans.valid
    target_mem = frame_by_id(q, ans.target_image_id) if ok and ans.found else None
    anchor_mem = frame_by_id(q, ans.anchor_image_id) if ok else None
    clear_id = ans.target_class_image_id if ok else None
    ep.trace.log(
        "retrieval", path="verifiable", candidates=q.image_ids, found=bool(ok and ans.found),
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
        ep.description = description_of(ans)  # of the memory image taken from the same pose
        return target_now, clear_id
    if anchor_same and anchor_mem is not None:
        ep.trace.log("retrieval_outcome", outcome="anchor_stayed")
        return sras_search(ep, anchor_mem.pose), clear_id
    ep.trace.log("retrieval_outcome", outcome="anchor_moved")
    anchor_now = oss_search(ep, ep.centre_pose(), "anchor")
    if anchor_now is None:
        return None, clear_id
    return sras_search(ep, anchor_now.pose), clear_id


