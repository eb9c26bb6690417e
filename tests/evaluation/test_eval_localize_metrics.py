"""metrics.json of covis localize on hand-made replays: pair-distance percentiles,
unaligned RMSE, availability, AMBIGUOUS nodes and anchor residuals (closed forms)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from covis.evaluation.localize import localize_metrics
from covis.io.uwb_replay import ReplayRun
from covis.localization import HealthRecord, LocalizationResult, LocalizerState

S = LocalizerState
TRUTH = {"a": np.array([0.0, 0.0]), "b": np.array([4.0, 0.0]), "c": np.array([0.0, 3.0])}


def _result(t: float, state: LocalizerState, shift_b: float, **kw: object) -> LocalizationResult:
    pos = {k: v.copy() for k, v in TRUTH.items()}
    pos["b"] = pos["b"] + np.array([shift_b, 0.0])
    h = HealthRecord(t, 3, 3, True, 1.0, 1.0, True, state, None)
    return LocalizationResult(t_s=t, state=state, health=h, positions_xy=pos, poses={},
                              orientation_rad=0.0, mirrored=False, **kw)  # type: ignore[arg-type]


def _run(results: list[LocalizationResult]) -> ReplayRun:
    truth = {k: [(j * 100_000_000, np.r_[v, 0.0, 1.0, 0.0]) for j in range(101)]
             for k, v in TRUTH.items()}   # 0..10 s every 0.1 s, integer ns
    return ReplayRun(out_dir=Path("."), results=tuple(results), truth=truth, states={},
                     rejected_ranges={}, missing_nodes=[], nodes=["a", "b", "c"], t0_s=0.0)


def test_pair_errors_unaligned_rmse_and_availability() -> None:
    res = []
    for k in range(40):      # 4 s at 10 Hz; b is off by 0.1 m along a-b from t = 1 s on
        t = 0.1 * k
        st = S.WAIT_RIGID if k < 5 else (S.AMBIGUOUS if 25 <= k < 30 else S.LOCALIZED)
        res.append(_result(t, st, 0.1 if k >= 10 else 0.0, anchored=True,
                           ambiguous_nodes=("c",) if st is S.AMBIGUOUS else (),
                           anchor_residual_sigma={"a": 0.5, "b": 6.0}, nlos_rejected=k))
    m = localize_metrics(_run(res))
    # epochs after 2 s: 20 of them, 5 AMBIGUOUS
    assert m["localized_fraction"] == pytest.approx(15 / 20)
    assert m["ambiguous_nodes"] == ["c"]
    # pair errors over the 35 evaluated epochs: a-c always 0; a-b 10 cm (30 epochs);
    # b-c: |hypot(4.1, 3) - 5| cm (30 epochs); 0 for all pairs in the first 5 epochs
    bc = 100 * (np.hypot(4.1, 3.0) - 5.0)
    errs = np.r_[np.zeros(35 + 5 + 5), np.full(30, 10.0), np.full(30, bc)]
    want = np.percentile(errs, [50, 75, 90])
    got = m["pair_error_cm"]
    assert [got["s50"], got["s75"], got["s90"]] == pytest.approx(want.tolist())
    assert got["pairs"] == 105
    # unaligned: b's 0.1 m error in 30 of the 35 epochs, three nodes each
    assert m["rmse_unaligned_m"] == pytest.approx(np.sqrt(30 * 0.01 / (35 * 3)))
    # ... and its breakdown: per node (b alone is off), median 0, p90 0.1 m (30 of 105 off)
    un = m["unaligned"]
    assert un["epochs"] == 35 and un["rmse_m"] == m["rmse_unaligned_m"]
    assert un["per_node_rmse_m"] == pytest.approx({"a": 0.0, "b": np.sqrt(30 * 0.01 / 35),
                                                   "c": 0.0})
    assert un["median_m"] == pytest.approx(0.0) and un["p90_m"] == pytest.approx(0.1)
    assert m["anchored"] is True
    assert m["nlos_rejected"] == 39
    assert m["anchor_residual_sigma"] == {"a": 0.5, "b": 6.0}
    assert m["anchors_disagreeing"] == ["b"]
