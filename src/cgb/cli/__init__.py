"""The ``cgb`` command.

Each command lives in its own module of this package and exposes
``register(app)``; modules are discovered here so that commands can be added
without editing a central list. Heavy imports happen inside the commands.
"""

from __future__ import annotations

import importlib
import pkgutil

import typer

app = typer.Typer(
    name="cgb",
    help="ChangingGrounding: 3D visual grounding in changing indoor scenes.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        from cgb.version import __version__

        typer.echo(f"cgb {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                 help="Print the version and exit."),
) -> None:
    """ChangingGrounding benchmark tools.

    Conventions of every command: inputs are positional, outputs are --out
    (--out - is stdout where the output is one text file, as in cgb export),
    counts are --samples N / --limit N, sample ids are --sample-ids, --quiet
    turns off progress bars and status lines. A user error prints one line on
    stderr and exits 2; a run with failed samples exits 1.
    """


def _register_all() -> None:
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        register = getattr(module, "register", None)
        if register is not None:
            register(app)
    from cgb.cli._common import one_line_os_errors

    for command in app.registered_commands:  # every command: a failing disk is one line, not a traceback
        command.callback = one_line_os_errors(command.callback)


_register_all()


def main(argv: list[str] | None = None) -> None:
    """The console script: usage errors (unknown option, bad number) as one line on stderr, exit 2."""
    import sys

    command = typer.main.get_command(app)
    try:
        code = command.main(args=argv, prog_name="cgb", standalone_mode=False)
    except typer.Abort:
        typer.echo("aborted", err=True)
        sys.exit(130)
    except typer.TyperException as e:  # Click's usage errors, as vendored by Typer
        if type(e).__name__ == "NoArgsIsHelpError":
            e.show()  # type: ignore[attr-defined]
            sys.exit(0)
        message = e.format_message() if hasattr(e, "format_message") else str(e)
        ctx = getattr(e, "ctx", None)
        where = f" (see: {ctx.command_path} --help)" if ctx is not None else ""
        typer.secho(f"error: {' '.join(message.split())}{where}", fg=typer.colors.RED, err=True)
        sys.exit(getattr(e, "exit_code", 2))
    sys.exit(code if isinstance(code, int) else 0)
