"""``stamp: header``: unusable header stamps are an error only when no range is usable;
a recording where some are unusable runs, those ranges counted as out of order."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest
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


def _localize_by_header_stamps(tmp_path: Path, bag: Path) -> dict[str, Any]:
    """``covis localize`` of ``bag`` with ``stamp: header``; its metrics.json."""
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(yaml.safe_dump({"ranges": {"topic_pattern": PATTERN, "stamp": "header"},
                                   "nodes": {k: {} for k in XY}, "origin": "1", "axis": "2",
                                   "localizer": {"bias": {"mode": "none"}}}))
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["localize", str(bag), "-c", str(cfg), "-o", str(out), "-q"])
    assert res.exit_code == 0, res.output
    metrics: dict[str, Any] = json.loads((out / "metrics.json").read_text())
    return metrics


def test_some_unusable_header_stamps_are_counted_not_fatal(tmp_path: Path) -> None:
    bag, bad = _bag(tmp_path)
    m = _localize_by_header_stamps(tmp_path, bag)
    assert m["rejected_ranges"]["out_of_order"] == bad == 20
    assert m["localized_epochs"] > 0


def test_ranges_that_arrive_late_are_kept(tmp_path: Path) -> None:
    """Header stamps 30 ms before the bag's receive time (a serial link's latency): every
    range arrives just after an epoch boundary, stamped in the epoch before. They are kept
    (at their own stamps) and the square is found; they were all dropped as out of order."""
    bag = write_range_bag(tmp_path / "bag", XY, epochs=20,
                          header_stamp_ns=lambda t, a, b: t - 30_000_000)
    m = _localize_by_header_stamps(tmp_path, bag)
    assert "out_of_order" not in m["rejected_ranges"], m["rejected_ranges"]
    assert m["localized_epochs"] >= 15
    last = [r.split(",") for r in (tmp_path / "out" / "positions.csv").read_text().splitlines()[-4:]]
    got = {r[1]: (float(r[2]), float(r[3])) for r in last}
    # gauge: node 1 at the origin, node 2 on +x; the square's side lengths are exact
    assert math.dist(got["1"], got["2"]) == pytest.approx(4.0, abs=1e-3)
    assert math.dist(got["1"], got["3"]) == pytest.approx(5.0, abs=1e-3)
    assert math.dist(got["2"], got["4"]) == pytest.approx(5.0, abs=1e-3)
