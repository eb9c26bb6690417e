"""covis command line: thin commands over the library.

Each command lives in its own module and registers on ``covis.cli._app.app``.
Library imports happen inside the commands so that ``covis --help`` stays fast.
"""

from __future__ import annotations

from covis.cli import bus, demo, dtspn, localize, node, plan, rigidity, team  # noqa: F401  (registration)
from covis.cli._app import app

__all__ = ["app", "main"]


def main() -> None:
    app()
