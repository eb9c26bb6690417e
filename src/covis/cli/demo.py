"""`covis demo` (being written)."""

from __future__ import annotations

from covis.cli._app import app
from covis.cli._common import fail


@app.command("demo")
def demo_command() -> None:
    """Not available yet."""
    raise fail("covis demo is not available in this build yet")
