"""``cgb verify BENCH``: re-hash every file of a benchmark against the digests written when it was built."""

from __future__ import annotations

from pathlib import Path

import typer

from cgb.cli._common import at_least, fail, print_json


def register(app: typer.Typer) -> None:
    @app.command("verify")
    def verify_cmd(
        bench: Path = typer.Argument(..., help="Benchmark root written by `cgb build`."),
        workers: int = typer.Option(None, "--workers", "-j", help="Threads hashing files (default: 2 per core, "
                                    "at most 16)."),
        json_out: bool = typer.Option(False, "--json", help="Print what was found as JSON."),
        quiet: bool = typer.Option(False, "--quiet", "-q", help="Only the damaged files, no summary line."),
    ) -> None:
        """Check every file of BENCH (memory frames, thumbnails, indexes, samples) against its build digests.

        Prints one line per changed, missing, extra or unreadable file. Exit
        codes: 0 intact, 1 damaged, 2 nothing to check against (no manifest,
        a benchmark built before digests) or files that cannot be read.
        """
        from cgb.benchmark.digests import BenchmarkDamaged, DigestsUnreadable, verify
        from cgb.benchmark.manifest import ManifestError

        at_least("--workers", workers, 1)
        try:
            v = verify(bench, workers=workers)
        except BenchmarkDamaged as e:
            typer.echo(f"damaged: {e}")
            raise typer.Exit(1) from None
        except (DigestsUnreadable, ManifestError, FileNotFoundError) as e:
            fail(str(e))
        if json_out:
            print_json({"bench": str(bench), "changed": v.changed, "missing": v.missing, "extra": v.extra,
                        "unreadable": v.unreadable, "files": v.files, "bytes": v.bytes,
                        "seconds": round(v.seconds, 3)})
        else:
            for line in v.lines:
                typer.echo(line)
            if not quiet:
                bad = len(v.changed) + len(v.missing) + len(v.extra) + len(v.unreadable)
                what = (f"{bad} damaged ({len(v.changed)} changed, {len(v.missing)} missing, {len(v.extra)} extra"
                        f"{f', {len(v.unreadable)} unreadable' if v.unreadable else ''})" if bad else "intact")
                typer.echo(f"{bench}: {what}; {v.files} files, {v.bytes / 1e6:.1f} MB hashed in {v.seconds:.1f} s",
                           err=bool(bad))
        if v.damaged:
            raise typer.Exit(1)
        if v.unreadable:
            raise typer.Exit(2)
