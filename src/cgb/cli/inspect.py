"""``cgb inspect ROOT [--json] [--skip-bad] [--surfaces]``: what a 3RScan-layout root contains.

JSON output (``--json``), one object:

- ``root``: the root folder as given.
- ``totals``: ``scenes``, ``scans``, ``objects`` (all scans, structure
  included), ``categories`` ({category: objects over all scans}),
  ``unknown_labels`` ({raw label: objects over all scans} for labels the
  category table does not know: category ``unknown``, left out of the
  benchmark).
- ``scenes``: list, one per scene in ``3RScan.json`` order, each with
  ``id`` (reference scan id), ``scans`` (ids, reference first),
  ``reference`` and ``rescans``. A scan entry has ``id``, ``objects``
  (count), ``categories`` ({category: count}), ``vertices``, ``faces``,
  ``textured`` (bool). A rescan entry adds ``changes`` (counts of
  ``static``/``moved``/``removed``/``added`` non-structure objects relative
  to the reference, from the dataset's annotation), ``changes_geometric``
  (the same counts from box geometry) and ``disagreements`` (``object``,
  ``annotated``, ``geometric`` where the two differ). With ``--surfaces``,
  ``surfaces``: ``depth_median`` (m), ``colour_median`` (grey levels),
  ``colour_gain`` (per channel), ``pixels``, ``transform_translation`` (m)
  and ``transform_rotation_deg`` (``cgb.benchmark.disagreement``), plus
  ``true_translation`` / ``true_rotation_deg`` on a synthetic root.
- ``realism``: ``scan`` / ``clean`` (a synthetic root's scan model, ``*``
  when options changed it) or ``real``.
- ``skipped``: with ``--skip-bad``, the scans left out: ``path``,
  ``field``, ``error``.
"""

from __future__ import annotations

import warnings
from collections import Counter
from pathlib import Path

import typer

from cgb.cli._common import fail, print_json

_STATUSES = ("static", "moved", "removed", "added")


def _counts(statuses) -> dict[str, int]:
    c = Counter(s.value for s in statuses)
    return {k: int(c.get(k, 0)) for k in _STATUSES}


def _unknown(scan) -> Counter:
    from cgb.scenes.categories import UNKNOWN, normalize_label

    return Counter(normalize_label(o.label) for o in scan.objects.values() if o.category == UNKNOWN)


def _scan_summary(scan) -> dict:
    cats = Counter(o.category for o in scan.objects.values())
    return {
        "id": scan.id,
        "objects": len(scan.objects),
        "categories": dict(sorted(cats.items())),
        "vertices": len(scan.mesh.vertices),
        "faces": len(scan.mesh.faces),
        "textured": scan.mesh.texture is not None,
    }


def _surfaces(scene, rescan_id: str, notes: dict | None) -> dict:
    """Measured static-surface disagreement of a rescan (renders), with the generator's truth when known."""
    import numpy as np

    from cgb.benchmark.disagreement import measure

    out = measure(scene, rescan_id).to_dict()
    true = ((notes or {}).get("scenes") or {}).get(scene.id, {}).get(rescan_id, {}).get("registration_error")
    if true is not None:
        m = np.asarray(true, np.float64)
        angle = float(np.degrees(np.arccos(np.clip((np.trace(m[:3, :3]) - 1) / 2, -1, 1))))
        out["true_translation"], out["true_rotation_deg"] = round(float(np.linalg.norm(m[:3, 3])), 5), round(angle, 4)
    return out


def summarize(root: Path, scenes, skipped, *, surfaces: bool = False) -> dict:
    """The ``--json`` document for ``scenes`` (any iterable; see the module docstring)."""
    from cgb.scenes.synthetic.realism import root_notes, root_realism

    notes = root_notes(root) if surfaces else None
    total_cats: Counter = Counter()
    unknown: Counter = Counter()
    out_scenes = []
    n_scans = n_objects = 0
    for scene in scenes:
        ref = _scan_summary(scene.reference)
        rescans = []
        for r in scene.rescans:
            entry = _scan_summary(r)
            entry["changes"] = _counts(scene.status(scene.reference.id, r.id).values())
            entry["changes_geometric"] = _counts(scene.status(scene.reference.id, r.id, "geometric").values())
            entry["disagreements"] = [{"object": oid, "annotated": a.value, "geometric": g.value}
                                      for oid, a, g in scene.status_disagreements(scene.reference.id, r.id)]
            if surfaces:
                entry["surfaces"] = _surfaces(scene, r.id, notes)
            rescans.append(entry)
        for scan in scene.scans:
            unknown.update(_unknown(scan))
        for s in [ref, *rescans]:
            total_cats.update(s["categories"])
            n_objects += s["objects"]
            n_scans += 1
        out_scenes.append({"id": scene.id, "scans": [s.id for s in scene.scans], "reference": ref,
                           "rescans": rescans})
    return {
        "root": str(root),
        "realism": root_realism(root),
        "totals": {"scenes": len(out_scenes), "scans": n_scans, "objects": n_objects,
                   "categories": dict(sorted(total_cats.items())),
                   "unknown_labels": dict(sorted(unknown.items()))},
        "scenes": out_scenes,
        "skipped": [{"path": e.path, "field": e.field, "error": e.problem} for e in skipped],
    }


def _print_text(doc: dict) -> None:
    t = doc["totals"]
    typer.echo(f"{doc['root']}: {t['scenes']} scenes, {t['scans']} scans, {t['objects']} objects, "
               f"{len(t['categories'])} categories; realism {doc.get('realism', '?')}")
    for sc in doc["scenes"]:
        ref = sc["reference"]
        typer.echo(f"scene {sc['id']}: {len(sc['scans'])} scans; reference {ref['objects']} objects, "
                   f"{ref['vertices']} vertices{' (textured)' if ref['textured'] else ''}")
        for r in sc["rescans"]:
            ch = r["changes"]
            typer.echo(f"  rescan {r['id']}: {r['objects']} objects; " + ", ".join(f"{k} {ch[k]}" for k in _STATUSES)
                       + " (annotated)")
            if r.get("disagreements"):
                d = r["disagreements"]
                typer.echo(f"    geometry disagrees on {len(d)}: " + ", ".join(
                    f"{x['object']} {x['annotated']}->{x['geometric']}" for x in d[:8]) + (" ..." if len(d) > 8 else ""))
            if r.get("surfaces"):
                f = r["surfaces"]
                true = (f" (true {f['true_translation'] * 100:.1f} cm, {f['true_rotation_deg']:.2f} deg)"
                        if "true_translation" in f else "")
                typer.echo(f"    static surfaces: depth {f['depth_median'] * 1000:.1f} mm, colour "
                           f"{f['colour_median']:.1f} levels (gain {'/'.join(f'{g:.2f}' for g in f['colour_gain'])}) "
                           f"over {f['pixels']} px; registration {f['transform_translation'] * 100:.1f} cm, "
                           f"{f['transform_rotation_deg']:.2f} deg{true}")
    typer.echo("objects per category (all scans):")
    for cat, n in sorted(t["categories"].items(), key=lambda kv: (-kv[1], kv[0])):
        typer.echo(f"  {cat:<24} {n}")
    if t["unknown_labels"]:
        n = sum(t["unknown_labels"].values())
        labels = ", ".join(f"{k} ({v})" for k, v in t["unknown_labels"].items())
        typer.secho(f"{n} objects with labels outside the category table (category 'unknown', "
                    f"left out of the benchmark): {labels}", fg=typer.colors.YELLOW, err=True)
    for s in doc["skipped"]:
        typer.echo(f"skipped: {s['path']}: {s['field']}: {s['error']}", err=True)


def inspect(
    root: Path = typer.Argument(..., help="Root folder in 3RScan layout (real or synthetic)."),
    as_json: bool = typer.Option(False, "--json", help="Print one machine-readable JSON document."),
    skip_bad: bool = typer.Option(False, "--skip-bad", help="Leave out scans that fail to read and list them."),
    surfaces: bool = typer.Option(False, "--surfaces", help="Also measure each rescan's disagreement with its "
                                  "reference where nothing changed: depth and colour on static objects rendered "
                                  "from the same poses, and the registration error by ICP on walls and floor."),
) -> None:
    """Scenes, scans, objects per category and changes per rescan of a root."""
    from cgb.scenes.rscan.reader import DatasetError, iter_scenes

    skipped: list = []
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # skipped scans are listed in the output instead
            # One scene in memory at a time: the summary keeps only counts.
            doc = summarize(root, iter_scenes(root, skip_bad=skip_bad, report=skipped), skipped, surfaces=surfaces)
    except DatasetError as e:
        fail(str(e))
        return
    if as_json:
        print_json(doc)
    else:
        _print_text(doc)


def register(app: typer.Typer) -> None:
    app.command("inspect")(inspect)
