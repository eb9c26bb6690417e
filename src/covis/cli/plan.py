"""`covis plan` (being written)."""

from __future__ import annotations

from covis.cli._app import app
from covis.cli._common import fail


@app.command("plan")
def plan_command() -> None:
    """Not available yet."""
    raise fail("covis plan is not available in this build yet")
