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


@app.callback()
def _root() -> None:
    """ChangingGrounding benchmark tools."""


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


def main() -> None:
    app()
