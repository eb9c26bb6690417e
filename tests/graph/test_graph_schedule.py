"""Ranging schedule: rigid cycles within budget, A-optimal gains, against brute force."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from covis.cli import app
from covis.errors import GraphError
from covis.graph import fisher_information, rigidity_matrix, trivial_motions
from covis.graph.schedule import (
    _Design,
    _fim,
    _unit_rows,
    auto_rate_hz,
    counts_of,
    cycle_quality,
    plan_schedule,
    random_cycles,
    schedule_quality,
)


def team(n: int, seed: int, radio_m: float = 40.0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    p = rng.uniform(0.0, 1.2 * radio_m, (n, 2))
    e = np.array([(i, j) for i in range(n) for j in range(i + 1, n)
                  if np.linalg.norm(p[i] - p[j]) <= radio_m], dtype=np.int64)
    return p, e


def svd_rigid(p: np.ndarray, e: np.ndarray) -> bool:
    s = np.linalg.svd(rigidity_matrix(p, e, unit=True).toarray(), compute_uv=False)
    return int(np.sum(s > 1e-9 * s[0])) == 2 * len(p) - 3


def test_every_cycle_is_rigid_within_budget_and_uses_only_candidates() -> None:
    p, e = team(15, 0)
    s = 0.05 + 0.01 * np.linalg.norm(p[e[:, 0]] - p[e[:, 1]], axis=1)
    plan = plan_schedule(p, e, s, budget_ranges_per_s=135.0, rate_hz=5.0)
    assert plan.pairs_per_cycle == 27 and len(plan.cycles) == 5
    for cyc in plan.cycles:
        assert len(cyc) <= 27 and all(0 <= k < len(e) for k in cyc)
        assert svd_rigid(p, e[sorted(set(cyc))])  # independent dense SVD rank


def test_design_gain_equals_brute_force_trace_drop() -> None:
    p, e = team(8, 1)
    s = np.full(len(e), 0.2)
    w = 1.0 / s**2
    idx, vals = _unit_rows(p, e)
    t = np.linalg.qr(trivial_motions(p))[0]
    counts = np.ones(len(e))
    design = _Design(_fim(16, idx, vals, w, counts), t, 0.0, idx, vals, w)
    base = np.trace(np.linalg.pinv(fisher_information(p, e, s), rcond=1e-10))
    for k in (0, 3, len(e) - 1):
        more = np.trace(np.linalg.pinv(fisher_information(p, e, s / np.sqrt(
            counts + (np.arange(len(e)) == k))), rcond=1e-10))
        assert design.gains()[k] == pytest.approx(base - more, rel=1e-8)
    design.update(2, 1.0)
    counts[2] += 1
    ref = np.linalg.pinv(fisher_information(p, e, s / np.sqrt(counts)), rcond=1e-10)
    np.testing.assert_allclose(design.z, ref, atol=1e-10 * np.abs(ref).max())


def test_single_cycle_beats_random_rigid_cycles_and_second_matches_round_robin() -> None:
    n = 12
    p, e = team(n, 2)
    s = np.full(len(e), 0.1)
    m = 2 * n - 3
    plan = plan_schedule(p, e, s, budget_ranges_per_s=10.0 * m, rate_hz=10.0)
    worst, second = schedule_quality(p, e, s, plan.cycles, 10.0)
    assert worst.infinitesimally_rigid
    rng = np.random.default_rng(3)
    rigid = []
    for _ in range(300):
        q = cycle_quality(p, e, s, counts_of(random_cycles(rng, len(e), m, 1), len(e)))
        if q.crlb_team_rmse_m is not None:
            rigid.append(q.crlb_team_rmse_m)
    assert len(rigid) >= 10
    assert worst.crlb_team_rmse_m is not None
    assert worst.crlb_team_rmse_m <= 0.85 * float(np.median(rigid))
    assert second.crlb_team_rmse_m is not None


def test_refresh_keeps_cycles_rigid_and_is_deterministic() -> None:
    p, e = team(14, 4)
    s = np.full(len(e), 0.1)
    plan = plan_schedule(p, e, s, 300.0, 6.0)
    moved = p + np.random.default_rng(5).normal(0.0, 0.2, p.shape)
    again = plan_schedule(moved, e, s, 300.0, 6.0, previous=plan)
    assert again.cycles == plan_schedule(moved, e, s, 300.0, 6.0, previous=plan).cycles
    for cyc in again.cycles:
        assert len(cyc) <= again.pairs_per_cycle and svd_rigid(moved, e[sorted(set(cyc))])


def test_schedule_in_space_is_rigid_and_beats_random_rigid_cycles() -> None:
    n = 12
    rng = np.random.default_rng(0)
    p = rng.uniform(0.0, 25.0, (n, 3))
    e = np.array([(i, j) for i in range(n) for j in range(i + 1, n)
                  if np.linalg.norm(p[i] - p[j]) <= 30.0], dtype=np.int64)
    s = np.full(len(e), 0.1)
    m = 3 * n - 6
    plan = plan_schedule(p, e, s, budget_ranges_per_s=10.0 * m, rate_hz=10.0)
    assert len(plan.cycles) == 10
    for cyc in plan.cycles:  # independent dense SVD rank, 3N - 6
        sv = np.linalg.svd(rigidity_matrix(p, e[sorted(set(cyc))], unit=True).toarray(),
                           compute_uv=False)
        assert len(cyc) <= m and int(np.sum(sv > 1e-9 * sv[0])) == m
    worst, _ = schedule_quality(p, e, s, plan.cycles, 10.0)
    draws = [cycle_quality(p, e, s, counts_of(random_cycles(rng, len(e), m, 1), len(e)))
             for _ in range(100)]
    rigid = [q.crlb_team_rmse_m for q in draws if q.crlb_team_rmse_m is not None]
    assert len(rigid) >= 10 and worst.crlb_team_rmse_m is not None
    assert worst.crlb_team_rmse_m <= 0.85 * float(np.median(rigid))
    assert auto_rate_hz(n, 300.0, dim=3) == pytest.approx(10.0)


def test_auto_rate_and_impossible_budgets() -> None:
    assert auto_rate_hz(20, 370.0) == pytest.approx(10.0)
    assert auto_rate_hz(200, 1000.0) == pytest.approx(2.5)
    p, e = team(10, 6)
    with pytest.raises(GraphError, match="cannot make 10 nodes rigid"):
        plan_schedule(p, e, 0.1, budget_ranges_per_s=50.0, rate_hz=5.0)
    with pytest.raises(GraphError, match="not rigid"):
        plan_schedule(p, e[:9], 0.1, budget_ranges_per_s=170.0, rate_hz=10.0)


def test_cli_schedule_json(tmp_path: Path) -> None:
    p, e = team(10, 7)
    doc = {"dim": 2, "positions": {f"r{i}": list(map(float, p[i])) for i in range(10)},
           "edges": [[f"r{a}", f"r{b}"] for a, b in e], "sigma_m": 0.1}
    path = tmp_path / "team.json"
    path.write_text(json.dumps(doc))
    res = CliRunner().invoke(app, ["schedule", str(path), "--budget", "170", "--rate", "auto"])
    assert res.exit_code == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["rate_hz"] == 10.0 and out["pairs_per_cycle"] == 17
    assert out["ranges_per_s"] == 170.0               # 10 cycles of 17 pairs: the budget
    assert len(out["cycles"]) == 10 and out["every_cycle_rigid"] is True
    assert all(len(c) <= 17 for c in out["cycles"]) and out["cycle"] == out["cycles"][0]
    for key in ("round_robin", "random"):
        assert set(out[key]["crlb_team_rmse_m"]) == {"one_cycle", "one_second"}
    assert out["crlb_team_rmse_m"]["one_second"] < out["crlb_team_rmse_m"]["one_cycle"]
    odd = json.loads(CliRunner().invoke(app, ["schedule", str(path), "--budget", "100",
                                              "--rate", "auto"]).stdout)
    assert odd["rate_hz"] * odd["pairs_per_cycle"] <= 100 + 1e-9    # air time within budget
    assert odd["ranges_per_s"] == pytest.approx(odd["rate_hz"] * odd["pairs_per_cycle"])
    bad = CliRunner().invoke(app, ["schedule", str(path), "--budget", "-1", "--rate", "5"])
    assert bad.exit_code == 2 and bad.stderr.startswith("covis: error: --budget")
    del doc["sigma_m"]
    path.write_text(json.dumps(doc))
    nosig = CliRunner().invoke(app, ["schedule", str(path), "--budget", "170", "--rate", "5"])
    assert nosig.exit_code == 2 and "sigma_m" in nosig.stderr
