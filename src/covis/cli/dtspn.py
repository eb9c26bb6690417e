"""`covis dtspn` (being written)."""

from __future__ import annotations

from covis.cli._app import app
from covis.cli._common import fail


@app.command("dtspn")
def dtspn_command() -> None:
    """Not available yet."""
    raise fail("covis dtspn is not available in this build yet")
