"""covis command line: thin commands over the library.

Each command lives in its own module and registers on ``covis.cli._app.app``.
Library imports happen inside the commands so that ``covis --help`` stays fast.
"""

from __future__ import annotations

from covis.cli import (  # noqa: F401  (registration)
    bus,
    demo,
    driver,
    dtspn,
    localize,
    node,
    plan,
    rigidity,
    schedule,
    team,
)
from covis.cli._app import app
from covis.cli._errors import run

__all__ = ["app", "main"]


def main() -> None:
    run(app)
