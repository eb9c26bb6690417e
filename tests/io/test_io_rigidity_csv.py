"""rigidity.csv's ``rigidity_eigenvalue``: empty where the localizer computed none (no
layout yet), the eigenvalue of the written layout otherwise (0 = flexible, not "unknown")."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from _range_bag import PATTERN, write_range_bag
from covis.cli import app
from covis.io.localize_outputs import RIGIDITY_HEADER, EpochWriters
from covis.localization import HealthRecord, LocalizationResult, LocalizerState

XY = {"1": (0.0, 0.0), "2": (4.0, 0.0), "3": (4.0, 3.0), "4": (0.0, 3.0)}


def _result(t: float, lam: float, positions: dict[str, np.ndarray], *, n: int = 4,
            edges: int = 6, state: LocalizerState = LocalizerState.WAIT_RIGID
            ) -> LocalizationResult:
    h = HealthRecord(t, n, edges, True, 1.0, lam, lam > 0, state, None)
    return LocalizationResult(t_s=t, state=state, health=h, positions_xy=positions, poses={},
                              orientation_rad=None, mirrored=None)


def _rows(out: Path) -> list[dict[str, str]]:
    with (out / "rigidity.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def test_not_computed_is_empty_a_computed_zero_is_zero(tmp_path: Path) -> None:
    square = {k: np.array(v) for k, v in XY.items()}
    line = {k: np.array([float(i), 0.0]) for i, k in enumerate(XY)}   # collinear: flexible
    w = EpochWriters(tmp_path)
    w.write(_result(0.1, 0.0, {}))                                    # no layout yet
    w.write(_result(0.2, 0.0, {}, n=2, edges=1))                      # too few nodes
    w.write(_result(0.3, math.nan, square))                           # NaN: none
    w.write(_result(0.4, 0.0, line))                                  # computed: flexible
    w.write(_result(0.5, 12.5, square, state=LocalizerState.LOCALIZED))
    w.close()
    rows = _rows(tmp_path)
    assert list(rows[0]) == RIGIDITY_HEADER
    assert [r["rigidity_eigenvalue"] for r in rows] == ["", "", "", "0", "12.5"]
    # every other field of a row without an eigenvalue is still written
    assert all(r["n_nodes"] and r["state"] for r in rows)


def test_localize_leaves_no_zero_for_a_missing_eigenvalue(tmp_path: Path) -> None:
    """End to end on a bag: the rows without positions have no eigenvalue; the others carry
    lambda_4 of the written layout (all six pairs ranged every epoch), recomputed here with
    a dense eigensolver from positions.csv."""
    bag = write_range_bag(tmp_path / "bag", XY, epochs=20)
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(yaml.safe_dump({"ranges": {"topic_pattern": PATTERN},
                                   "nodes": {k: {} for k in XY}, "origin": "1", "axis": "2",
                                   "localizer": {"tracker": {}}}))   # the range tracker
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["localize", str(bag), "-c", str(cfg), "-o", str(out), "-q"])
    assert res.exit_code == 0, res.output
    rows = _rows(out)
    with (out / "positions.csv").open(newline="") as f:
        pos: dict[str, dict[str, np.ndarray]] = {}
        for r in csv.DictReader(f):
            pos.setdefault(r["t"], {})[r["node"]] = np.array([float(r["x"]), float(r["y"])])
    empty = [r for r in rows if r["rigidity_eigenvalue"] == ""]
    assert empty, "the first epochs have no layout yet"
    assert all(r["t"] not in pos and r["state"].startswith("WAIT") for r in empty)
    scored = 0
    pairs = [(a, b) for a in XY for b in XY if a < b]
    for r in rows:
        layout = pos.get(r["t"])
        if layout is None or r["rigidity_eigenvalue"] == "" or int(r["n_edges"]) != 6:
            continue
        rig = np.zeros((len(pairs), 2 * len(XY)))
        idx = {k: i for i, k in enumerate(sorted(XY))}
        for row, (a, b) in enumerate(pairs):
            d = layout[a] - layout[b]
            rig[row, 2 * idx[a]:2 * idx[a] + 2] = d
            rig[row, 2 * idx[b]:2 * idx[b] + 2] = -d
        lam4 = np.linalg.eigvalsh(rig.T @ rig)[3]
        assert float(r["rigidity_eigenvalue"]) == pytest.approx(lam4, rel=1e-4)
        scored += 1
    assert scored == len(rows) - len(empty) > 0   # every other row is checked
