"""ReferIt3D / Sr3D CSV conventions: columns, list encodings and stimulus ids.

Sr3D's ``sr3d.csv`` (read by ReferIt3D's loaders with ``pandas.read_csv`` and
``ast.literal_eval``) has the columns ``SR3D_COLUMNS``. Lists are Python
literals (``[3, 7]``, ``['table', 'door']``), ``tokens`` is the list of the
utterance's words, ``mentions_target_class`` is ``True``/``False``.

A stimulus id is ``<scan_id>-<instance_type with _ for spaces>-<n>-<target_id>
[-<distractor_id>...]`` with n = 1 + number of distractors. ReferIt3D splits it
with ``s.split('-', maxsplit=4)``, which assumes a scan id without dashes
(ScanNet's ``scene0000_00``). 3RScan's scan ids are UUIDs with four dashes, so
decode from the right instead: the last n + 1 fields are the target and the
distractors, the field before them is n, the one before that the class, and
everything before it the scan id (``decode_stimulus_id``).
"""

from __future__ import annotations

import ast
import re
from collections.abc import Sequence

from cgb.benchmark.utterances import tokens

#: Sr3D's columns, in its order.
SR3D_COLUMNS = (
    "assignmentid", "scan_id", "stimulus_id", "instance_type", "target_id", "distractor_ids",
    "utterance", "tokens", "anchor_ids", "reference_type", "coarse_reference_type", "anchors_types",
    "dataset", "mentions_target_class",
)

#: Sr3D writes the support relation with a dash; ``cgb`` spells every relation
#: with an underscore in all its files and reads both.
RELATION_ALIASES = {"supported-by": "supported_by"}


def encode_list(values: Sequence[object]) -> str:
    """A Python-literal list, as Sr3D's CSV holds them (``[1, 2]``, ``['a b', 'c']``)."""
    return repr([v if isinstance(v, str) else int(v) for v in values])  # type: ignore[call-overload]


MAX_LIST_CHARS = 20_000
"""Longest list literal read (Sr3D's longest is a few hundred characters): a bigger cell is an error,
not a parse that may exhaust memory or recursion."""
_ITEM = re.compile(r"""\s*(?:([+-]?\d{1,18})|('(?:[^'\\\n]|\\.){0,2000}'|"(?:[^"\\\n]|\\.){0,2000}"))\s*""")


def decode_list(text: str) -> list:
    """A flat list of integers and strings written as a Python literal (or JSON); ``ValueError`` otherwise.

    Parsed by a flat scanner of its own, not ``ast.literal_eval``: a huge or deeply
    nested cell is a ``ValueError`` in time linear in its length, never a
    ``MemoryError`` or ``RecursionError``.
    """
    t = text.strip()
    if not t:
        return []
    if len(t) > MAX_LIST_CHARS:
        raise ValueError(f"list literal of {len(t)} characters (at most {MAX_LIST_CHARS}): {t[:40]!r}...")
    if t[0] + t[-1] not in ("[]", "()"):
        raise ValueError(f"not a list literal: {t[:60]!r}")
    body, out, i = t[1:-1], [], 0
    while body[i:].strip():
        m = _ITEM.match(body, i)
        if m is None:
            raise ValueError(f"not a flat list of numbers and strings: {t[:60]!r}")
        try:
            out.append(int(m.group(1)) if m.group(1) is not None else ast.literal_eval(m.group(2)))
        except (ValueError, SyntaxError):  # e.g. a NUL byte or a bad escape inside the string
            raise ValueError(f"not a flat list of numbers and strings: {t[:60]!r}") from None
        i = m.end()
        if i < len(body):
            if body[i] != ",":
                raise ValueError(f"not a flat list of numbers and strings: {t[:60]!r}")
            i += 1
    return out


def decode_int_list(text: str) -> list[int]:
    out = []
    for x in decode_list(text):
        if isinstance(x, bool) or not isinstance(x, int | str) or not str(x).strip().lstrip("-").isdigit():
            raise ValueError(f"not a list of integers: {text[:60]!r}")
        out.append(int(x))
    return out


def decode_bool(text: str) -> bool:
    t = text.strip().lower()
    if t in ("true", "1", "yes"):
        return True
    if t in ("false", "0", "no"):
        return False
    raise ValueError(f"not a boolean: {text!r}")


#: ``dataset`` column: the references follow Sr3D's generator.
DATASET = "sr3d"


def sr3d_row(i: int, *, scan_id: str, stimulus: str, instance_type: str, target_id: int,
             distractor_ids: Sequence[int], utterance: str, anchor_ids: Sequence[int], relation: str,
             coarse_type: str, anchors_types: Sequence[str]) -> dict[str, str]:
    """One row of Sr3D's columns, in Sr3D's encodings (``tokens`` from the utterance)."""
    return {
        "assignmentid": str(i), "scan_id": scan_id, "stimulus_id": stimulus, "instance_type": instance_type,
        "target_id": str(target_id), "distractor_ids": encode_list(distractor_ids), "utterance": utterance,
        "tokens": encode_list(tokens(utterance)), "anchor_ids": encode_list(anchor_ids),
        "reference_type": relation, "coarse_reference_type": coarse_type,
        "anchors_types": encode_list(anchors_types), "dataset": DATASET, "mentions_target_class": "True",
    }


def stimulus_id(scan_id: str, instance_type: str, target_id: int, distractor_ids: Sequence[int]) -> str:
    """ReferIt3D's stimulus id (see the module docstring)."""
    parts = [scan_id, instance_type.replace(" ", "_"), str(1 + len(distractor_ids)), str(target_id)]
    return "-".join(parts + [str(d) for d in distractor_ids])


def decode_stimulus_id(s: str) -> tuple[str, str, int, int, list[int]]:
    """(scan_id, instance_type, n, target_id, distractor_ids) of a stimulus id.

    Works for scan ids with dashes (3RScan's UUIDs): n is found as the field
    that announces exactly the fields after it. ``ValueError`` when no split fits.
    """
    parts = s.split("-")
    for k in range(len(parts) - 2, 1, -1):
        if not parts[k].isdigit():
            continue
        n = int(parts[k])
        tail = parts[k + 1:]
        label = parts[k - 1]
        if n >= 1 and len(tail) == n and all(p.isdigit() for p in tail) and label and not label.isdigit():
            scan = "-".join(parts[: k - 1])
            if scan:
                return scan, label.replace("_", " "), n, int(tail[0]), [int(p) for p in tail[1:]]
    raise ValueError(f"not a stimulus id: {s!r}")
