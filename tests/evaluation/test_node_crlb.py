"""Per-node error vs per-node CRLB: closed forms on synthetic results."""

from __future__ import annotations

import math

import numpy as np

from covis.evaluation.node_crlb import node_crlb_comparison, world_to_common_xy
from covis.localization import HealthRecord, LocalizationResult, LocalizerState


def _res(t: float, pos: dict[str, np.ndarray], crlb: dict[str, float],
         oriented: bool) -> LocalizationResult:
    h = HealthRecord(t, 3, 3, True, 1.0, 1.0, True, LocalizerState.TRACKING, 0.1)
    return LocalizationResult(t_s=t, state=LocalizerState.TRACKING, health=h,
                              positions_xy=pos, poses={},
                              orientation_rad=0.0 if oriented else None, mirrored=None,
                              crlb_m=crlb)


def test_world_to_common_is_the_inverse_of_the_origin_start_pose() -> None:
    yaw, p0 = 0.7, np.array([2.0, -1.0])
    local = np.array([[1.0, 0.0], [0.0, 2.0], [-3.0, 0.5]])
    c, s = math.cos(yaw), math.sin(yaw)
    world = local @ np.array([[c, s], [-s, c]]) + p0    # R(yaw) local + p0
    np.testing.assert_allclose(world_to_common_xy(world, p0, yaw), local, atol=1e-12)


def test_errors_bounds_and_ratio_on_the_same_samples() -> None:
    yaw, p0 = -0.4, np.array([1.0, 1.0])
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s], [s, c]])
    t = np.arange(4) * 0.1
    local = {"u": np.zeros((4, 2)), "m": np.column_stack([1 + t, 2 + 0 * t])}
    true_xyz = {k: np.column_stack([v @ R.T + p0, np.zeros(4)]) for k, v in local.items()}
    off = {0: 0.3, 1: 0.4, 2: 0.0, 3: 0.5}
    results = []
    for i in range(4):
        pos = {"u": local["u"][i], "m": local["m"][i] + np.array([0.0, off[i]])}
        crlb = {"u": 0.05, "m": 0.2} if i != 2 else {"u": 0.05}   # no bound for m at i=2
        results.append(_res(float(t[i]), pos, crlb, oriented=i > 0))   # i=0: gauge frame
    cmp = node_crlb_comparison(t, results, true_xyz, origin="u", origin_start_yaw_rad=yaw,
                               mavs=["m"])
    # m: samples i = 1 and 3 only (i = 0 not oriented, i = 2 no bound)
    assert cmp.samples["m"] == 2 and cmp.mav_samples == 2
    np.testing.assert_allclose(cmp.error_xy_m["m"][[1, 3]], [0.4, 0.5], atol=1e-12)
    assert np.isnan(cmp.error_xy_m["m"][0]) and np.isnan(cmp.error_xy_m["m"][2])
    assert math.isclose(cmp.rmse_xy_m["m"], math.sqrt((0.16 + 0.25) / 2))
    assert math.isclose(cmp.crlb_rms_m["m"], 0.2)
    assert math.isclose(cmp.mav_ratio or 0.0, math.sqrt(0.205) / 0.2)
    assert cmp.rmse_xy_m["u"] < 1e-12 and cmp.ratio("u") is not None
