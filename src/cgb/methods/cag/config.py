"""Settings of the change-aware grounder; every component can be switched off for ablations."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Literal, get_args

from cgb.methods.grounder import GrounderConfig

ChangeCheck = Literal["depth", "compare", "both", "off"]
ViewMode = Literal["coverage", "ring", "none"]
Tolerances = Literal["measured", "fixed"]
CHANGE_CHECKS: tuple[str, ...] = get_args(ChangeCheck)
VIEW_MODES: tuple[str, ...] = get_args(ViewMode)
TOLERANCES: tuple[str, ...] = get_args(Tolerances)


@dataclass
class CAGConfig:
    """Change-aware grounder (``cag``) settings; each is a ``--method-option``."""

    change_check: ChangeCheck = "depth"
    """How a revisited memory view is judged: 'depth' (today's depth against the memory
    frame's on the object's remembered surface), 'compare' (MCG's VLM Compare question),
    'both' (unchanged only when both agree) or 'off' (never trust memory: search as MCG does)."""
    memory_fusion: bool = True
    """Target verified unchanged: build its box from the remembered views (free) plus today's
    revisit. False: build it from today's views only, as for a moved target."""
    views: ViewMode = "coverage"
    """Extra views for the box: 'coverage' (few views chosen by the coverage they add to the
    faces not yet seen, per second of motion), 'ring' (MCG's 16-view ring in free space),
    'none' (no extra views)."""
    max_views: int = 3
    """Most extra views 'coverage' takes."""
    coverage_target: float = 0.8
    """'coverage' stops once this share of the object's visible faces is seen."""
    early_stop: bool = True
    """SRAS / OSS scans ask after every ``scan_batch`` views and stop once the target is confirmed
    (a unique target, a verifiable relation, or every remembered look-alike seen again)."""
    scan_batch: int = 5
    """Views per step of a scan with early stop."""
    route: bool = True
    """Visit revisits and extra views in an order of least motion (else as generated)."""
    memory_views: int = 24
    """Most memory images in the target's image choice: each remembered look-alike's two best
    views (0 = every frame where the target class was detected, as VLM-Grounder)."""
    relation_check: bool = True
    """Check memory's pick against the anchors in 3D (``cag.relation``) and re-ask the VLM without
    the rejected image (``relation_retries`` times); a pick that never passes is not trusted."""
    relation_retries: int = 1
    """Re-asks after a pick fails the relation check."""
    joint_check: bool = True
    """On an unchanged target, look in the verification view for target-class objects that
    memory did not have there (moved in or added); if one is seen, ask the VLM which fits."""
    scope_views: int = 2
    """Proximity / between queries: at most this many more memory poses revisited to see the
    relation's scope for newcomers (0 = the verification view only)."""
    use_fallback: bool = True
    """No target image found: MCG's fallback (OSS at the clearest remembered target-class view)."""
    tolerance: Tolerances = "measured"
    """Change-check tolerances: 'measured' at the first revisit on what cannot move (floor and walls
    above the furniture: depth residual and colour gain between memory and today, ``cag.tolerance``),
    never below ``depth_tol`` / ``colour_tol``; 'fixed': ``depth_tol`` / ``colour_tol`` as they are."""
    agree_share: float = 0.6
    """Depth check: share of the remembered surface that must agree today for 'unchanged'."""
    depth_tol: float = 0.03
    """Depth check: agreement tolerance, metres (or 2% of the depth, if larger); with 'measured'
    tolerances, the least one."""
    colour_tol: float = 60.0
    """Depth check: a point also needs its remembered colour (L1 over RGB, 0-765); 0 = depth only
    (for memories whose colours differ from today's camera, e.g. real vs rendered); with 'measured'
    tolerances, the least one, after the measured exposure gain."""
    grounder: GrounderConfig = field(default_factory=GrounderConfig)
    """Detection and VLM retry settings shared with VLM-Grounder."""

    def __post_init__(self) -> None:
        if self.change_check not in CHANGE_CHECKS:
            raise ValueError(f"CAGConfig.change_check: expected {'|'.join(CHANGE_CHECKS)}, got {self.change_check!r}")
        if self.tolerance not in TOLERANCES:
            raise ValueError(f"CAGConfig.tolerance: expected {'|'.join(TOLERANCES)}, got {self.tolerance!r}")
        if self.views not in VIEW_MODES:
            raise ValueError(f"CAGConfig.views: expected {'|'.join(VIEW_MODES)}, got {self.views!r}")
        if min(self.max_views, self.scope_views, self.relation_retries, self.memory_views) < 0 or self.scan_batch < 1:
            raise ValueError("CAGConfig: max_views, scope_views, relation_retries, memory_views must be >= 0, scan_batch >= 1")
        if not 0 < self.agree_share <= 1 or not 0 < self.coverage_target <= 1 or self.depth_tol <= 0 or self.colour_tol < 0:
            raise ValueError("CAGConfig: agree_share and coverage_target in (0, 1], depth_tol > 0, colour_tol >= 0")

    def ablation_tags(self) -> list[str]:
        """Short tags of the settings that differ from the defaults (for the method's name)."""
        default = CAGConfig()
        tags = []
        for f in fields(self):
            if f.name == "grounder":
                continue
            v, d = getattr(self, f.name), getattr(default, f.name)
            if v == d:
                continue
            name = f.name.replace("_", "-")
            tags.append(f"no-{name}" if v is False else f"{name}-{v}")
        return tags
