"""covis command line: thin commands over the library.

Each command lives in its own module and registers on ``covis.cli._app.app``.
Library imports happen inside the commands so that ``covis --help`` stays fast.

Start-up: :func:`main` imports only the module of the command named on the command line
(``covis rigidity FILE`` loads typer and :mod:`covis.cli.rigidity`, not the DDS or
simulator commands); ``covis --help``, an unknown name and ``covis.cli.app`` load every
command module, so the full application is always the same. The plain ``covis rigidity
FILE`` (one argument, not an option) skips typer altogether
(:func:`covis.cli._rigidity_core.run_file`: the same output, errors and exit status).
"""

from __future__ import annotations

import importlib
import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import typer

__all__ = ["COMMAND_MODULES", "app", "main"]

COMMAND_MODULES: dict[str, str] = {
    "demo": "demo",
    "driver": "driver",
    "dtspn": "dtspn",
    "echo": "bus",
    "localize": "localize",
    "node": "node",
    "plan": "plan",
    "record": "bus",
    "rigidity": "rigidity",
    "schedule": "schedule",
    "team": "team",
    "view": "bus",
}
"""Top-level command name -> the module under ``covis.cli`` that registers it."""


def _load(modules: list[str]) -> typer.Typer:
    for module in modules:
        importlib.import_module(f"covis.cli.{module}")
    from covis.cli._app import app as typer_app
    from covis.cli._app import full_short_help

    full_short_help(typer_app)
    return typer_app


def _full_app() -> typer.Typer:
    return _load(sorted(set(COMMAND_MODULES.values())))


def __getattr__(name: str) -> Any:
    if name == "app":
        return _full_app()
    raise AttributeError(f"module 'covis.cli' has no attribute {name!r}")


def main() -> None:
    args = sys.argv[1:]
    if len(args) == 2 and args[0] == "rigidity" and not args[1].startswith("-"):
        from covis.cli._rigidity_core import run_file

        sys.exit(run_file(args[1]))
    from covis.cli._errors import run

    module = COMMAND_MODULES.get(args[0]) if args else None
    run(_load([module]) if module is not None else _full_app())
