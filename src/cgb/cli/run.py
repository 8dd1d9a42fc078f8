"""``cgb run``: evaluate a method on a benchmark, in parallel, resumably."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

from cgb.cli._common import (
    at_least,
    check_out_dir,
    choice,
    error_text,
    fail,
    one_of_old_new,
    print_json,
)


def parse_option(text: str) -> tuple[str, Any]:
    """``key=value`` with the value read as JSON when it parses (numbers, booleans, lists), else text."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise ValueError(f"--method-option: expected key=value, got {text!r}")
    try:
        return key.strip(), json.loads(value)
    except json.JSONDecodeError:
        return key.strip(), value


def parse_size(text: str) -> tuple[int, int]:
    """``WxH`` -> (width, height)."""
    w, sep, h = text.lower().partition("x")
    try:
        size = (int(w), int(h))
    except ValueError:
        size = (0, 0)
    if not sep or min(size) < 8:
        raise ValueError(f"--size: expected WxH with sides >= 8 pixels, got {text!r}")
    return size


def ablation_options(no_memory: bool, no_fallback: bool, projection: str | None) -> dict[str, Any]:
    """MCG's ablation flags as method options (the method rejects options it does not know)."""
    out: dict[str, Any] = {}
    if no_memory:
        out["use_memory"] = False
    if no_fallback:
        out["use_fallback"] = False
    if projection is not None:
        if projection not in ("single", "ring", "ring+filter"):
            raise ValueError(f"--projection: expected single | ring | ring+filter, got {projection!r}")
        out["projection"] = projection
    return out


def check_memory_mode(bench: Path, mode: str) -> None:
    """The rendered-vs-real ablation is a property of the benchmark build: check it matches."""
    if mode not in ("rendered", "real"):
        raise ValueError(f"--memory: expected rendered | real, got {mode!r}")
    from cgb.benchmark.manifest import read_manifest

    path = Path(bench) / "manifest.json"
    try:
        manifest = read_manifest(bench)
    except FileNotFoundError as e:
        raise ValueError(str(e)) from None
    have = (manifest.get("memory") or {}).get("mode") or (manifest.get("config") or {}).get("memory")
    if have != mode:
        raise ValueError(
            f"{path}: field 'memory.mode' is {have!r}, not {mode!r}; build one with "
            f"`cgb build ROOT OUT --memory {mode}`"
        )


def _parse_ids(text: str | None) -> list[str] | None:
    return [s.strip() for s in text.split(",") if s.strip()] if text else None


def register(app: typer.Typer) -> None:
    from cgb.cli import _perception

    @app.command("run")
    @_perception.with_perception_options
    def run_cmd(
        bench: Path = typer.Argument(..., help="Benchmark root (manifest.json, samples.jsonl, memory/)."),
        method: str = typer.Option(..., "--method", "-m", help="Method: mcg | wg | crg | mog | crop3d | "
                                   "lookaround | noop, or module:Class / file.py:Class."),
        out: Path = typer.Option(..., "--out", "-o", help="Run folder (results.sqlite, config.json)."),
        workers: int = typer.Option(2, "--workers", "-j", help="Worker processes (0 = inline)."),
        concurrency: int = typer.Option(1, "--concurrency", "-c", help="Episodes in flight per worker "
                                        "process (raise it for a slow VLM server)."),
        sample_timeout: float = typer.Option(1800.0, "--sample-timeout", help="Seconds a sample may take; "
                                             "past it the sample is recorded failed (0 = no limit)."),
        request_timeout: float = typer.Option(None, "--request-timeout", help="Seconds per VLM request, in "
                                              "total (default: the backend's, 60)."),
        rpm: float = typer.Option(None, "--rpm", help="At most this many VLM requests per minute, all "
                                  "workers and threads of the run together (client-side; default none)."),
        tpm: float = typer.Option(None, "--tpm", help="At most this many VLM tokens (prompt + completion) per "
                                  "minute for the whole run (estimated before a call, corrected after)."),
        executor: str = typer.Option("local", "--executor", help="local | ray"),
        gpus_per_worker: float = typer.Option(0.0, "--gpus-per-worker", help="GPUs each Ray actor declares "
                                              "(--executor ray; for GroundingDINO/SAM on GPUs)."),
        ray_address: str = typer.Option(None, "--ray-address", help="Ray cluster address (ray executor)."),
        limit: int = typer.Option(None, "--limit", help="At most this many samples (file order)."),
        sample_ids: str = typer.Option(None, "--sample-ids", help="Comma-separated sample ids."),
        subset: int = typer.Option(None, "--subset", help="A random subset of N samples, stable for the "
                                   "benchmark and --subset-seed (the paper's 50-sample experiments); recorded "
                                   "in config.json and named in reports."),
        subset_seed: int = typer.Option(None, "--subset-seed", help="Seed of the --subset draw (default: --seed)."),
        samples_old: str = typer.Option(None, "--samples", hidden=True, help="Old spelling of --sample-ids."),
        method_option: list[str] = typer.Option(
            [], "--method-option", "-O", help="Method option key=value (repeatable)."),
        seed: int = typer.Option(0, "--seed", help="Run seed (per-sample perception seeds derive from it)."),
        budget: int = typer.Option(None, "--budget", help="Observation budget per episode (>= 0)."),
        size: str = typer.Option(None, "--size", help="Observation resolution WxH (default: the benchmark's)."),
        no_memory: bool = typer.Option(False, "--no-memory", help="MCG ablation: explore along Wandering's "
                                       "route instead of reading memory (= -O use_memory=false)."),
        no_fallback: bool = typer.Option(False, "--no-fallback", help="MCG ablation: no fallback module "
                                         "(= -O use_fallback=false)."),
        projection: str = typer.Option(None, "--projection", help="MCG ablation: single | ring | ring+filter "
                                       "(= -O projection=...)."),
        memory_mode: str = typer.Option(None, "--memory", help="rendered | real: require the benchmark's memory "
                                        "to be of this kind (built with `cgb build --memory`)."),
        fail_fast: bool = typer.Option(False, "--fail-fast", help="Stop at the first failed sample."),
        allow_mixed: bool = typer.Option(False, "--allow-mixed", help="Add to an OUT holding results of "
                                         "another benchmark, method source or code version instead of "
                                         "refusing (recorded in config.json and in every row)."),
        json_out: bool = typer.Option(False, "--json", help="Print the outcome as JSON."),
        quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
        no_progress: bool = typer.Option(False, "--no-progress", hidden=True, help="Old spelling of --quiet."),
        perception_factory: str = typer.Option(
            None, "--perception-factory",
            help="module:function (cfg, *, labels, seed) -> Perception, for custom perception backends."),
        **perception_params: Any,
    ) -> None:
        """Run METHOD on the samples of BENCH into OUT; re-running resumes (failed samples are retried).

        Exit codes: 0 all samples ok, 1 some samples failed (counted by error
        kind), 2 a setup error (one line naming the flag or file), 130 interrupted.
        """
        from cgb.methods.factory import MethodError
        from cgb.run.preflight import PreflightError, check_run
        from cgb.run.runner import RunAborted, RunConfig, read_samples, run, select

        quiet = bool(one_of_old_new("--no-progress", no_progress, "--quiet", quiet))
        ids = _parse_ids(one_of_old_new("--samples", samples_old, "--sample-ids", sample_ids))
        choice("--executor", executor, ("local", "ray"))
        at_least("--workers", workers, 0)
        at_least("--limit", limit, 1)
        at_least("--subset", subset, 1)
        at_least("--budget", budget, 0)
        at_least("--concurrency", concurrency, 1)
        if sample_timeout < 0:
            fail(f"--sample-timeout must be >= 0 seconds, got {sample_timeout:g}")
        if request_timeout is not None and request_timeout <= 0:
            fail(f"--request-timeout must be > 0 seconds, got {request_timeout:g}")
        for flag, value in (("--rpm", rpm), ("--tpm", tpm)):
            if value is not None and not value > 0:
                fail(f"{flag} must be > 0 per minute, got {value:g}")
        if gpus_per_worker < 0:
            fail(f"--gpus-per-worker must be >= 0, got {gpus_per_worker:g}")
        if gpus_per_worker and executor != "ray":
            fail("--gpus-per-worker: only with --executor ray (local workers see every GPU of the machine)")
        try:
            options = dict(parse_option(o) for o in method_option)
            options.update(ablation_options(no_memory, no_fallback, projection))
            if memory_mode is not None:
                check_memory_mode(bench, memory_mode)
            render_size = parse_size(size) if size else None
            perception = _perception.config_from_options(**perception_params)
        except (ValueError, MethodError) as e:
            fail(str(e))
        cfg = RunConfig(
            bench=bench, out=out, method=method, method_options=options, perception=perception,
            seed=seed, workers=workers, executor=executor, ray_address=ray_address, limit=limit,
            subset=subset, subset_seed=subset_seed,
            samples=ids, budget=budget, render_size=render_size, concurrency=concurrency,
            sample_timeout=sample_timeout or None, request_timeout=request_timeout,
            rpm=rpm, tpm=tpm, gpus_per_worker=gpus_per_worker, allow_mixed=allow_mixed,
        )
        if perception_factory:
            cfg.perception_factory = perception_factory
        try:
            all_samples = read_samples(Path(bench))
            try:
                selected = select(all_samples, cfg.samples, cfg.limit)
            except KeyError as e:
                fail(f"--sample-ids: {str(e).strip(chr(39))}")
            check_run(cfg, selected)
        except (PreflightError, FileNotFoundError, KeyError, ValueError) as e:
            fail(error_text(e))
        check_out_dir(out)
        watch = FailureWatch(fail_fast=fail_fast, quiet=quiet)
        try:
            outcome = run(cfg, progress=not quiet, on_row=watch)
        except (FileNotFoundError, KeyError, ValueError, ImportError, RunAborted) as e:
            fail(str(e))
        summary = {
            "out": str(out), "config_hash": cfg.hash, "selected": outcome.selected,
            "skipped": outcome.skipped, "done": outcome.done, "failed": outcome.failed,
            "interrupted": outcome.interrupted, "stopped": outcome.stopped,
            "errors": dict(watch.kinds), "seconds": round(outcome.seconds, 2),
        }
        if json_out:
            print_json(summary)
        else:
            typer.echo(
                f"{outcome.done} run ({outcome.failed} failed), {outcome.skipped} already done, "
                f"of {outcome.selected} selected -> {out}/results.sqlite"
                + (" [interrupted; re-run to resume]" if outcome.interrupted else "")
                + (" [stopped at the first failure (--fail-fast); re-run to resume]" if outcome.stopped else "")
            )
        if outcome.interrupted:
            raise typer.Exit(130)
        if outcome.failed:
            kinds = ", ".join(f"{n} {k}" for k, n in watch.kinds.most_common())
            typer.secho(f"{outcome.failed} of {outcome.done} samples failed: {kinds} "
                        f"(errors in the 'error' column of {out}/results.sqlite; `cgb export {out}` lists them)",
                        fg=typer.colors.RED, err=True)
            raise typer.Exit(1)


class FailureWatch:
    """``on_row`` of a CLI run: prints the first failure as it happens, counts kinds, stops on --fail-fast."""

    def __init__(self, *, fail_fast: bool = False, quiet: bool = False) -> None:
        from collections import Counter

        self.fail_fast = fail_fast
        self.quiet = quiet
        self.kinds: Counter[str] = Counter()

    def __call__(self, row: dict[str, Any]) -> bool:
        from cgb.run.preflight import failure_kind, failure_line

        if row.get("status") == "ok" or row.get("abort"):  # an aborting row is reported by the run's own error
            return True
        first = not self.kinds
        self.kinds[failure_kind(row)] += 1
        if first:
            line = "error: " + failure_line(row) + ("" if self.fail_fast else " (the run goes on)")
            _echo_over_bar(line, bar=not self.quiet)
        return not self.fail_fast


def _echo_over_bar(line: str, bar: bool) -> None:
    """Print one red line on stderr; through tqdm while its progress bar is on screen."""
    import sys

    if not bar:
        typer.secho(line, fg=typer.colors.RED, err=True)
        return
    from tqdm import tqdm

    tqdm.write(line, file=sys.stderr)
