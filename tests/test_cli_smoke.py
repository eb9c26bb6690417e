"""The console script is installed and lists every command."""

from __future__ import annotations

from typer.testing import CliRunner

from covis.cli import app


def test_help_lists_all_commands() -> None:
    result = CliRunner().invoke(app, ["--help"])
    assert result.exit_code == 0
    for command in ("rigidity", "localize", "dtspn", "plan", "demo"):
        assert command in result.output
