"""``cgb build ROOT --out BENCH``: descriptions, test samples, memory frames and a manifest."""

from __future__ import annotations

from pathlib import Path

import typer

from cgb.cli._common import at_least, check_out_dir, choice, fail, one_of_old_new, print_json


def register(app: typer.Typer) -> None:
    @app.command("build")
    def build_cmd(
        root: Path = typer.Argument(..., help="Scene root in 3RScan layout (real or synthetic)."),
        out_old: Path = typer.Argument(None, hidden=True, show_default=False,
                                       help="Old spelling of --out (a second positional argument)."),
        out: Path = typer.Option(None, "--out", "-o", help="Benchmark root to write (resumed when it exists)."),
        samples: int = typer.Option(250, "--samples", "-n", help="Test samples (>= 1), balanced over relations."),
        workers: int = typer.Option(1, "--workers", "-j", help="Processes rendering memory (>= 1, one scan each)."),
        seed: int = typer.Option(0, "--seed", help="Seed (>= 0) of S_p choice, sampling, utterances, trajectories."),
        per_relation: str = typer.Option(None, "--per-relation",
                                         help="Samples per relation: N for each, or e.g. closest=10,between=5."),
        memory: str = typer.Option("rendered", "--memory", help="rendered | real (3RScan's own frames)."),
        memory_size: str = typer.Option(None, "--memory-size",
                                        help="Memory resolution WxH (default ScanNet 1296x968), e.g. 648x484."),
        min_scenes: int = typer.Option(None, "--min-scenes",
                                       help="Scenes a target class must appear in (default min(4, #scenes))."),
        overwrite: bool = typer.Option(False, "--overwrite", help="OUT holds a benchmark of other settings: "
                                       "rebuild what they change instead of refusing."),
        categories: Path = typer.Option(None, "--categories",
                                        help="Label -> category table (TSV with Label and category columns) "
                                             "instead of the paper's 528 -> 225 merge."),
        templates: str = typer.Option(None, "--templates",
                                      help="Utterance templates: sr3d (all of Sr3D's phrasings, the default) or "
                                           "compat (the 'the/find the X that is ...' subset)."),
        queries: Path = typer.Option(None, "--queries",
                                     help="Build the samples from this query list (Sr3D-format rows, or the "
                                          "authors' 'today' file) instead of sampling."),
        previous_scans: Path = typer.Option(None, "--previous-scans",
                                            help="With --queries: the paired 'yesterday' file naming S_p per row."),
        change_status: str = typer.Option("annotated", "--change-status",
                                          help="What says an object changed: annotated (3RScan.json's rigid / "
                                               "nonrigid / removed lists, as the authors sample; the default) or "
                                               "geometric (its box moved or resized by more than 5 cm)."),
        protocol: str = typer.Option("cgb", "--protocol",
                                     help="How samples are drawn: cgb (every scene, one S_p per scene, an even "
                                          "quota over the 7 relations; the default) or paper (validation "
                                          "scenes, S_p per sample, a quota per relation type); "
                                          "docs/protocol.md."),
        split: str = typer.Option(None, "--split", help="Scenes of this 3RScan.json type: all | train | "
                                  "validation | test (default: the protocol's: all for cgb, validation for paper; "
                                  "the authors' released sampler used train)."),
        targets: str = typer.Option(None, "--targets", help="any (targets static or changed as they come; the "
                                    "default) | moved (only targets annotated as moved, as the authors' sampler)."),
        json_out: bool = typer.Option(False, "--json", help="Print the manifest as JSON."),
        quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bars."),
    ) -> None:
        """Build the benchmark from ROOT into --out (resumable)."""
        from cgb.benchmark.build import (
            MEMORY_MODES,
            build_benchmark,
            parse_per_relation,
            parse_size,
        )
        from cgb.benchmark.descriptions import DEFAULT_STYLE
        from cgb.benchmark.protocol import PROTOCOLS, SPLITS, TARGETS, preset
        from cgb.benchmark.utterances import STYLES
        from cgb.geometry import Intrinsics
        from cgb.scenes.errors import DatasetError
        from cgb.scenes.model import STATUS_SOURCES

        out = one_of_old_new("positional OUT", out_old, "--out OUT", out)
        if out is None:
            fail("--out is required: the benchmark folder to write (cgb build ROOT --out BENCH)")
        at_least("--samples", samples, 1)
        at_least("--workers", workers, 1)
        at_least("--seed", seed, 0)
        at_least("--min-scenes", min_scenes, 1)
        if memory not in MEMORY_MODES:
            fail(f"--memory must be one of {', '.join(MEMORY_MODES)}, not {memory!r}")
        templates = templates or DEFAULT_STYLE
        if previous_scans is not None and queries is None:
            fail("--previous-scans needs --queries")
        if templates not in STYLES:
            fail(f"--templates must be one of {', '.join(STYLES)}, not {templates!r}")
        choice("--change-status", change_status, STATUS_SOURCES)
        choice("--protocol", protocol, PROTOCOLS)
        choice("--split", split, SPLITS)
        choice("--targets", targets, TARGETS)
        sampling = preset(protocol, split=split, targets=targets)
        intr = Intrinsics.scannet()
        if memory_size:
            try:
                intr = intr.scaled(*parse_size(memory_size))
            except ValueError as e:
                fail(str(e))
        try:
            quota = parse_per_relation(per_relation, sampling.groups) if per_relation else None
        except ValueError as e:
            fail(f"--per-relation: {e}")
        for rel, n in ({"each": quota} if isinstance(quota, int) else quota or {}).items():
            if n < 1:
                fail(f"--per-relation: {rel}={n}: counts must be >= 1 (leave a relation out to skip it)")
        check_out_dir(out, "--out")
        try:
            m = build_benchmark(root, out, n_samples=samples, per_relation=quota, workers=workers, seed=seed,
                                memory=memory, min_scenes_per_class=min_scenes, intrinsics=intr,
                                progress=not quiet, overwrite=overwrite, categories=categories,
                                templates=templates, queries=queries, previous_scans=previous_scans,
                                change_status=change_status, protocol=sampling)
        except (DatasetError, ValueError) as e:
            fail(str(e))
        bad_rows = m.problems.get("bad_queries") or []
        for line in bad_rows:
            typer.secho(f"skipped query: {line}", fg=typer.colors.YELLOW, err=True)
        if json_out:
            print_json(m.to_dict())
            _exit_if_skipped(bad_rows)
            return
        c, p = m.counts, m.problems
        typer.echo(f"{out}: {c['descriptions']} descriptions over {c['scans']} scans of {c['scenes']} scenes; "
                   f"{c['samples']} samples; memory {c['memory_frames']} frames of {c['memory_scans']} scans "
                   f"at {m.memory['width']}x{m.memory['height']} ({m.seconds:.1f} s)")
        typer.echo("by relation: " + ", ".join(f"{k} {v}" for k, v in c["descriptions_by_relation"].items()))
        mix = c["sample_mix"]
        typer.echo(f"samples: {mix['instance']}, target {mix['target']}, anchor {mix['anchor']} "
                   f"(change status {m.config.get('change_status')}, root realism {m.config.get('realism')}, "
                   f"protocol {m.config.get('protocol')})")
        dis = (m.diagnostics or {}).get("status_disagreements") or {}
        if dis:
            n_sm = sum(len(v["static_but_geometry_moved"]) for v in dis.values())
            n_ms = sum(len(v["moved_but_geometry_static"]) for v in dis.values())
            typer.echo(f"geometry disagrees with the annotations in {len(dis)} rescans: {n_sm} static objects "
                       f"whose boxes moved > 5 cm, {n_ms} moved objects whose boxes did not "
                       "(manifest.json diagnostics.status_disagreements)")
        want = c["composition"]["want"]
        per = "relation type" if (m.config.get("sampling") or {}).get("quota") == "type" else "relation"
        typer.echo(f"per {per} (unique/multiple): "
                   + ", ".join(f"{r} {v['unique']}/{v['multiple']}" for r, v in want.items()))
        for where, miss in c["composition"]["short"].items():
            typer.secho(f"ran short ({where}): " + ", ".join(f"{k} {v} fewer than asked" for k, v in miss.items()),
                        fg=typer.colors.YELLOW, err=True)
        for err in p.get("bad_scans") or []:
            typer.secho(f"skipped: {err}", fg=typer.colors.YELLOW, err=True)
        if p.get("scans_without_descriptions"):
            key = "scans_without_descriptions"
            typer.secho(f"{len(p[key])} scans without descriptions: {', '.join(map(str, p[key][:10]))}",
                        fg=typer.colors.YELLOW, err=True)
        for sid, err in (p.get("memory_failed") or {}).items():
            typer.secho(f"no memory for scan {sid} (left out of the samples): {err}", fg=typer.colors.YELLOW, err=True)
        if p.get("unknown_labels"):
            typer.secho(f"unknown labels (category 'unknown'): {p['unknown_labels']}", fg=typer.colors.YELLOW, err=True)
        _exit_if_skipped(bad_rows)


def _exit_if_skipped(bad_rows: list[str]) -> None:
    if bad_rows:
        typer.secho(f"{len(bad_rows)} query rows skipped (listed above and in manifest.json, "
                    "problems.bad_queries)", fg=typer.colors.RED, err=True)
        raise typer.Exit(1)
