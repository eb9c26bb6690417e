"""`covis dtspn`: JSON contract on a shared instance and one-line errors for bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from covis.cli import app
from covis.planning.dubins import dubins_lengths


def _run(args: list[str]) -> tuple[int, str, str]:
    result = CliRunner().invoke(app, ["dtspn", *args])
    return result.exit_code, result.stdout, result.stderr


@pytest.mark.parametrize("clock", [[], ["--cpu-time"]])
def test_cli_prints_contract_json(shared_data: Path, clock: list[str]) -> None:
    path = shared_data / "dtspn-behdani" / "instances" / "dtspn-08-01-050-1.txt"
    code, out, _ = _run([str(path), "--rho", "0.5", "--time-limit", "0.3", "--seed", "3", *clock])
    assert code == 0
    doc = json.loads(out)
    assert set(doc) == {"rho", "length", "tour"}
    assert doc["rho"] == 0.5
    raw = np.loadtxt(path)
    tour = doc["tour"]
    assert sorted(v["region"] for v in tour) == list(range(raw.shape[0]))
    q = np.array([[v["x"], v["y"], v["theta"]] for v in tour])
    reg = np.array([v["region"] for v in tour])
    assert np.all(np.hypot(*(q[:, :2] - raw[reg, :2]).T) <= raw[reg, 2])
    legs, _ = dubins_lengths(q, np.roll(q, -1, axis=0), 0.5)
    assert doc["length"] == pytest.approx(float(legs.sum()), rel=1e-12)


@pytest.mark.parametrize(("content", "args", "fragment"), [
    (None, ["--rho", "1"], "file not found"),
    ("1 2 3\n1 2\n", ["--rho", "1"], "line 2"),
    ("1 2 3\n4 x 1\n", ["--rho", "1"], "line 2"),
    ("1 2 -1\n", ["--rho", "1"], "radius must be positive"),
    ("1 2 0\n", ["--rho", "1"], "radius must be positive"),
    ("1 2 nan\n", ["--rho", "1"], "non-finite"),
    ("", ["--rho", "1"], "no regions"),
    ("1 2 3\n", ["--rho", "0"], "--rho"),
    ("1 2 3\n", ["--rho", "-1"], "--rho"),
    ("1 2 3\n", ["--rho", "nan"], "--rho"),
    ("1 2 3\n", ["--rho", "1", "--time-limit", "0"], "--time-limit"),
])
def test_cli_bad_input_one_line_exit_2(tmp_path: Path, content: str | None, args: list[str],
                                       fragment: str) -> None:
    path = tmp_path / "inst.txt"
    if content is not None:
        path.write_text(content)
    code, out, err = _run([str(path), *args])
    assert code == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("covis: error:")
    assert fragment in lines[0]
    assert "Traceback" not in err
