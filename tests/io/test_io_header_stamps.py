"""``stamp: header``: unusable header stamps are an error only when no range is usable;
a recording where some are unusable runs, those ranges counted as out of order."""

from __future__ import annotations

import json
from pathlib import Path

import yaml
from typer.testing import CliRunner

from _range_bag import PATTERN, write_range_bag
from covis.cli import app

XY = {"1": (0.0, 0.0), "2": (4.0, 0.0), "3": (4.0, 3.0), "4": (0.0, 3.0)}


def _bag(tmp: Path) -> tuple[Path, int]:
    """2 s of ranges at 10 Hz on a square; pair 1-3's header stamps a day early."""
    path = write_range_bag(tmp / "bag", XY, epochs=20, header_stamp_ns=lambda t, a, b: (
        t - 86_400 * 10**9 if (a, b) == ("1", "3") else t))
    return path, 20                      # one range of pair 1-3 per epoch


def test_some_unusable_header_stamps_are_counted_not_fatal(tmp_path: Path) -> None:
    bag, bad = _bag(tmp_path)
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(yaml.safe_dump({"ranges": {"topic_pattern": PATTERN, "stamp": "header"},
                                   "nodes": {k: {} for k in XY}, "origin": "1", "axis": "2",
                                   "localizer": {"bias": {"mode": "none"}}}))
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["localize", str(bag), "-c", str(cfg), "-o", str(out), "-q"])
    assert res.exit_code == 0, res.output
    m = json.loads((out / "metrics.json").read_text())
    assert m["rejected_ranges"]["out_of_order"] == bad == 20
    assert m["localized_epochs"] > 0
