"""How a synthetic scan reconstructs the room: the scan model and its presets.

Real 3RScan scans are independent reconstructions, captured with a handheld
Google Tango phone on different days and fused into a mesh each time. Two
scans of the same unchanged sofa therefore differ: in geometry noise, in
holes where the scanner did not look, in the texture's exposure and white
balance, in which parts were covered at all (so the annotated boxes differ),
and in the rescan-to-reference registration, which is itself an estimate.
People also nudge chairs and cups by a few centimetres without anyone
annotating it. ``ScanModel`` lists every one of these effects as a range; each
scan of a scene (the reference included) draws its own values from it, seeded.

Where the ranges come from (E = our estimate, checked against what 3RScan's
meshes look like; no public table gives these numbers for Tango meshes):

- geometry noise: the axial noise model of a structured-light/ToF depth
  camera, sigma(d) = a + b (d - 0.4 m)^2 (Nguyen, Izadi, Lovell, "Modeling
  Kinect sensor noise", 3DIMPVT 2012: a = 1.2 mm, b = 1.9 mm/m^2), with a
  raised to 2 mm for the phone's ToF sensor and the fusion's smoothing (E),
  capped at 3 cm; d is the distance from the capture trajectory;
- holes: tops above the scanner's reach, floor under furniture and
  undersides, surfaces behind objects close to walls, ceilings (3RScan's
  meshes mostly lack them), random missing patches: shares estimated (E);
- colour: exposure +-15% (about +-0.2 EV), white balance +-6% per channel,
  tone curve gamma 0.9-1.1, a slow exposure drift across the room +-5%, a
  light blur over ~4 cm and sensor noise of 3 grey levels (E, from the
  auto-exposure behaviour of phone cameras);
- registration: 3RScan aligns rescans to the reference by a global
  registration refined on the static parts; we take a residual of 1.5 cm per
  axis and 0.6 degree of yaw (0.2 degree of tilt), capped at three sigma (E);
- unannotated nudges: 10-30% of the movable static objects shifted by
  0.5-3.5 cm and turned by up to 3 degrees, below the 5 cm at which
  ``cgb.scenes.model.MOVE_TOLERANCE`` would call them moved (E).

``CLEAN`` turns everything off: every static object of a rescan is then a
bit-identical copy of the reference (the generator before this model), kept
for ablations. Methods never read any of this: they see only renders.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from pathlib import Path

from cgb.scenes.rscan.reader import SYNTHETIC_FILE

REALISM_LEVELS = ("clean", "scan")


@dataclass(frozen=True)
class ScanModel:
    """Per-scan reconstruction effects; a pair ``(lo, hi)`` is a range each scan draws from."""

    name: str = "scan"
    """Preset the model started from (``scan`` or ``clean``); options may change fields."""
    noise_base: float = 0.002
    """Geometry noise at the scanner, metres (sigma of the displacement)."""
    noise_quadratic: float = 0.0019
    """Growth of the noise sigma with the squared distance from the capture trajectory, m per m^2."""
    noise_max: float = 0.03
    """Largest noise sigma, metres."""
    noise_wavelength: tuple[float, float] = (0.08, 0.5)
    """Correlation lengths of the fine and coarse noise fields, metres (holes stay closed)."""
    top_height: tuple[float, float] = (1.75, 2.0)
    """Upward-facing surfaces above this height (m) are out of a handheld scanner's sight ..."""
    top_drop: tuple[float, float] = (0.5, 0.9)
    """... and this share of them is missing."""
    under_drop: tuple[float, float] = (0.6, 0.95)
    """Share missing of the floor under furniture and of downward-facing surfaces below 1 m."""
    behind_gap: float = 0.3
    """An object this close (m) to a wall hides the wall behind it and its own back ..."""
    behind_drop: tuple[float, float] = (0.5, 0.9)
    """... of which this share is missing."""
    ceiling_drop: tuple[float, float] = (0.3, 0.8)
    """Share of the ceiling that is missing."""
    patch_share: tuple[float, float] = (0.01, 0.05)
    """Share of all surfaces lost in random missing patches."""
    min_object_coverage: float = 0.35
    """Every object keeps at least this share of its faces (an object never vanishes)."""
    exposure: tuple[float, float] = (0.85, 1.15)
    """Overall brightness gain of the scan's texture."""
    white_balance: float = 0.06
    """Per-channel gain within 1 +- this."""
    gamma: tuple[float, float] = (0.9, 1.1)
    """Tone curve exponent."""
    exposure_drift: float = 0.05
    """Slow brightness change across the room (auto exposure), +- this share."""
    blur_radius: float = 0.04
    """Colours are averaged over cells of this size (m) ..."""
    blur_mix: tuple[float, float] = (0.2, 0.6)
    """... and mixed in by this share."""
    colour_noise: float = 3.0
    """Sensor noise of the texture, grey levels (sigma)."""
    registration_translation: float = 0.015
    """Rescan-to-reference registration error, metres (sigma per axis, capped at 3 sigma)."""
    registration_yaw_deg: float = 0.6
    """Registration error about the vertical, degrees (sigma, capped at 3 sigma)."""
    registration_tilt_deg: float = 0.2
    """Registration error about the horizontal axes, degrees (sigma, capped at 3 sigma)."""
    nudge_share: tuple[float, float] = (0.1, 0.3)
    """Share of a rescan's movable static objects nudged without an annotation ..."""
    nudge_shift: tuple[float, float] = (0.005, 0.035)
    """... by this horizontal shift, metres ..."""
    nudge_yaw_deg: float = 3.0
    """... and a turn of up to this many degrees."""

    @property
    def is_clean(self) -> bool:
        """True when the model changes nothing (every effect off)."""
        return self == CLEAN or self.effects() == CLEAN.effects()

    def effects(self) -> dict:
        """The fields without ``name``."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "name"}

    def to_dict(self) -> dict:
        return {"name": self.name, **{k: list(v) if isinstance(v, tuple) else v for k, v in self.effects().items()}}

    def check(self) -> ScanModel:
        """Raise ``ValueError`` naming the first field out of its domain; return self."""
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "name":
                continue
            pair = v if isinstance(v, tuple) else (v, v)
            if len(pair) != 2 or not all(isinstance(x, int | float) and math.isfinite(x) for x in pair):
                raise ValueError(f"realism option {f.name}: expected finite numbers, got {v!r}")
            if pair[0] < 0 or pair[1] < pair[0]:
                raise ValueError(f"realism option {f.name}: expected 0 <= lo <= hi, got {v!r}")
            share = f.name.endswith(("_drop", "_share", "coverage", "_mix"))
            if share and pair[1] > 1:
                raise ValueError(f"realism option {f.name}: a share must be <= 1, got {v!r}")
        if self.nudge_shift[1] >= 0.05:
            raise ValueError("realism option nudge_shift: must stay below the 5 cm move tolerance "
                             f"(cgb.scenes.model.MOVE_TOLERANCE), got {self.nudge_shift!r}")
        return self


SCAN = ScanModel()
CLEAN = ScanModel(
    name="clean", noise_base=0.0, noise_quadratic=0.0, noise_max=0.0, top_drop=(0.0, 0.0), under_drop=(0.0, 0.0),
    behind_drop=(0.0, 0.0), ceiling_drop=(0.0, 0.0), patch_share=(0.0, 0.0), exposure=(1.0, 1.0),
    white_balance=0.0, gamma=(1.0, 1.0), exposure_drift=0.0, blur_mix=(0.0, 0.0), colour_noise=0.0,
    registration_translation=0.0, registration_yaw_deg=0.0, registration_tilt_deg=0.0, nudge_share=(0.0, 0.0),
)


def scan_model(level: str | ScanModel = "scan", options: dict[str, object] | None = None) -> ScanModel:
    """The preset ``level`` (``clean`` or ``scan``) with ``options`` (field -> value) applied.

    Values may be strings (``"0.01"``, ``"0.1,0.3"`` for a range), as from the
    command line; raises ``ValueError`` naming the option.
    """
    if isinstance(level, ScanModel):
        base = level
    elif level in REALISM_LEVELS:
        base = CLEAN if level == "clean" else SCAN
    else:
        raise ValueError(f"unknown realism level {level!r}; expected one of {', '.join(REALISM_LEVELS)}")
    known = {f.name: f for f in fields(ScanModel) if f.name != "name"}
    changes: dict[str, object] = {}
    for key, value in (options or {}).items():
        if key not in known:
            raise ValueError(f"unknown realism option {key!r}; expected one of {', '.join(sorted(known))}")
        ranged = isinstance(getattr(base, key), tuple)
        changes[key] = _parse_value(key, value, ranged)
    return dataclasses.replace(base, **changes).check()  # type: ignore[arg-type]


def _parse_value(key: str, value: object, ranged: bool) -> float | tuple[float, float]:
    items: list[object]
    if isinstance(value, str):
        items = [s for s in value.replace(" ", "").split(",") if s]
    elif isinstance(value, list | tuple):
        items = list(value)
    else:
        items = [value]
    try:
        nums = [float(x) for x in items]  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"realism option {key}: expected a number{' or lo,hi' if ranged else ''}, "
                         f"got {value!r}") from None
    if ranged:
        if len(nums) == 1:
            return (nums[0], nums[0])
        if len(nums) == 2:
            return (nums[0], nums[1])
    elif len(nums) == 1:
        return nums[0]
    raise ValueError(f"realism option {key}: expected {'lo,hi' if ranged else 'one number'}, got {value!r}")


def option_docs() -> dict[str, str]:
    """Field name -> its docstring (the text under each attribute of ``ScanModel``), for help and docs."""
    import ast
    import inspect

    tree = ast.parse(inspect.getsource(ScanModel))
    body = tree.body[0].body  # type: ignore[attr-defined]
    out: dict[str, str] = {}
    for a, b in zip(body, body[1:], strict=False):
        if isinstance(a, ast.AnnAssign) and isinstance(a.target, ast.Name) and isinstance(b, ast.Expr) \
                and isinstance(b.value, ast.Constant) and isinstance(b.value.value, str):
            out[a.target.id] = " ".join(b.value.value.split())
    return out


def option_help() -> str:
    """One line per option: name, its ``scan`` value and what it does (for ``cgb synth --help``)."""
    docs = option_docs()
    lines = []
    for k, v in SCAN.effects().items():
        shown = ",".join(f"{x:g}" for x in v) if isinstance(v, tuple) else f"{v:g}"
        lines.append(f"{k}={shown}: {docs.get(k, '')}")
    return "\n".join(lines)


def root_notes(root: str | Path) -> dict | None:
    """The generator's ``SYNTHETIC_FILE`` of a root, or None (a real root, or an older synthetic one)."""
    import json

    p = Path(root) / SYNTHETIC_FILE
    if not p.is_file():
        return None
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) else None


def root_realism(root: str | Path) -> str:
    """``clean``, ``scan`` (``scan*`` when options changed it) or ``real``: no generator notes, so a
    3RScan root (or a synthetic root written before the scan model, whose scans were exact copies)."""
    doc = root_notes(root)
    if doc is None:
        return "real"
    r = doc.get("realism")
    if not isinstance(r, dict):
        return "mixed" if isinstance(r, list) else "unknown"
    name = str(r.get("name", "unknown"))
    try:
        base = (CLEAN if name == "clean" else SCAN).to_dict()
    except Exception:  # noqa: BLE001 - notes are informative only
        return name
    return name if r == base else f"{name}*"
