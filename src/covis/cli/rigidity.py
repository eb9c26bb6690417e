"""`covis rigidity` (being written)."""

from __future__ import annotations

from covis.cli._app import app
from covis.cli._common import fail


@app.command("rigidity")
def rigidity_command() -> None:
    """Not available yet."""
    raise fail("covis rigidity is not available in this build yet")
