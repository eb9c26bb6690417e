"""`covis localize` (being written)."""

from __future__ import annotations

from covis.cli._app import app
from covis.cli._common import fail


@app.command("localize")
def localize_command() -> None:
    """Not available yet."""
    raise fail("covis localize is not available in this build yet")
