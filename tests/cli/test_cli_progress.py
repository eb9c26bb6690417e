"""Progress and log output when stderr is not a terminal (a log file, a pipe, CI): plain
lines only, no bar frame, no rich log columns."""

from __future__ import annotations

import json
import logging
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from _range_bag import PATTERN, write_range_bag
from covis.cli import app
from covis.localization import HealthRecord, LocalizerState

BAR = "━"   # rich's bar (and a finished spinner frame) character


def test_localize_to_a_file_logs_plain_lines(tmp_path: Path) -> None:
    """``covis localize ... 2> log.txt``: a warning is one plain ``WARNING:`` line."""
    xy = {"1": (0.0, 0.0), "2": (4.0, 0.0), "3": (4.0, 3.0), "4": (0.0, 3.0)}
    bag = write_range_bag(tmp_path / "bag", xy, epochs=10)
    cfg = tmp_path / "cfg.yaml"
    nodes: dict[str, Any] = {k: {} for k in xy} | {"9": {}}   # node 9 is not in the bag
    cfg.write_text(yaml.safe_dump({"ranges": {"topic_pattern": PATTERN}, "nodes": nodes,
                                   "origin": "1", "axis": "2",
                                   "localizer": {"bias": {"mode": "none"}}}))
    log = tmp_path / "log.txt"
    with log.open("w") as err:
        proc = subprocess.run([sys.executable, "-c", "from covis.cli import main; main()",
                               "localize", str(bag), "-c", str(cfg), "-o", str(tmp_path / "o")],
                              stdout=subprocess.PIPE, stderr=err, text=True, check=False)
    assert proc.returncode == 0, log.read_text()
    assert json.loads(proc.stdout)["missing_nodes"] == ["9"]
    lines = log.read_text().splitlines()
    assert lines == ["WARNING: node 9 is in the config but never appears in a range topic"]


def test_demo_to_a_file_prints_no_bar(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``covis demo 2> log.txt``: the phase lines, and no bar frame left in the log."""
    import covis.cli.demo as demo_cli
    import covis.runs.demo as runs_demo

    def fake_run_demo(*_: Any, progress: Any, on_file: Any, **__: Any) -> Any:
        h = HealthRecord(0.1, 4, 6, True, 1.0, 0.0, False, LocalizerState.WAIT_RIGID, None)
        loc = SimpleNamespace(health=h, state="WAIT_RIGID", positions_xy={})
        progress(SimpleNamespace(t_s=0.1, localization=loc,
                                 phase=SimpleNamespace(value="wait_rigid")))
        logging.getLogger("covis.mission.mission").info("t=0.1 s: phase wait_rigid -> localize")
        loc = SimpleNamespace(health=h, state="LOCALIZED", positions_xy={"1": np.zeros(2)})
        progress(SimpleNamespace(t_s=0.2, localization=loc,
                                 phase=SimpleNamespace(value="localize")))
        on_file("metrics.json")
        return SimpleNamespace(metrics=None, files={})

    monkeypatch.setattr(runs_demo, "run_demo", fake_run_demo)
    monkeypatch.setattr(demo_cli, "summary_lines", lambda *a: [])
    res = CliRunner().invoke(app, ["demo", "--quick", "--out", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    assert res.stderr.splitlines() == ["t=0.1 s: phase wait_rigid -> localize"]
    assert BAR not in res.stderr and "\x1b" not in res.stderr
