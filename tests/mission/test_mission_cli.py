"""`covis demo` bad input: one line on stderr, exit 2, before any work is done."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from covis.cli import app


def _run(args: list[str]) -> tuple[int, str]:
    result = CliRunner().invoke(app, ["demo", *args])
    return result.exit_code, result.stderr


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--scenario", "nope"], "unknown scenario 'nope'"),
        (["--seed", "abc"], "seed must be a non-negative integer"),
        (["--seed", "-3"], "seed must be a non-negative integer"),
        (["--seed", "1.5"], "seed must be a non-negative integer"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(args: list[str], needle: str, tmp_path: Path) -> None:
    code, err = _run([*args, "--out", str(tmp_path / "o")])
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("covis: error:") and needle in lines[0]
    assert not (tmp_path / "o" / "metrics.json").exists()


def test_unwritable_out_dir_exit_2(tmp_path: Path) -> None:
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    for out in (blocker, blocker / "sub"):
        code, err = _run(["--out", str(out)])
        assert code == 2
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("covis: error:") and str(out) in lines[0]


def test_help_shows_the_options() -> None:
    result = CliRunner().invoke(app, ["demo", "--help"])
    assert result.exit_code == 0
    for opt in ("--scenario", "--seed", "--out"):
        assert opt in result.output
