"""VIO-aided pose tracking against a known trajectory (independent truth)."""

from __future__ import annotations

import numpy as np

from covis.localization import HealthRecord, LocalizationResult, LocalizerState, Pose, VioSample
from covis.mission.fusion import VioPoseTracker

Q0 = np.array([1.0, 0.0, 0.0, 0.0])


def _result(t: float, p: np.ndarray, crlb: float) -> LocalizationResult:
    h = HealthRecord(t, 3, 3, True, 1.0, 1.0, True, LocalizerState.TRACKING, crlb)
    return LocalizationResult(t, LocalizerState.TRACKING, h, {"m": p[:2]}, {"m": Pose(p, Q0)},
                              0.0, False, crlb_m={"m": crlb})


def _track(true: np.ndarray, meas: np.ndarray, vio: np.ndarray) -> np.ndarray:
    tracker = VioPoseTracker(("m",))
    out = []
    for k in range(len(true)):
        poses = tracker.step(_result(0.1 * k, meas[k], 0.2),
                             {"m": VioSample(0.1 * k, vio[k], Q0)})
        out.append(poses["m"].position_xyz)
    return np.array(out)


def _path(n: int) -> np.ndarray:
    t = np.arange(n) * 0.1
    return np.column_stack([2 * np.cos(0.2 * t), 2 * np.sin(0.2 * t), 1.0 + 0 * t])


def test_tracking_beats_the_noisy_positions() -> None:
    rng = np.random.default_rng(0)
    true = _path(600)
    meas = true + np.column_stack([rng.normal(0, 0.2, (600, 2)), rng.normal(0, 0.02, 600)])
    vio = true + np.cumsum(rng.normal(0, 0.002, (600, 3)), axis=0)  # drifting odometry
    fused = _track(true, meas, vio)
    raw_rmse = np.sqrt(np.mean(np.sum((meas - true)[100:] ** 2, axis=1)))
    fused_rmse = np.sqrt(np.mean(np.sum((fused - true)[100:] ** 2, axis=1)))
    assert fused_rmse < 0.4 * raw_rmse


def test_height_glitch_while_hovering_is_rejected() -> None:
    # Hovering at 1 m; from epoch 100 on the height measurement reads 0.7 m too low
    # (a range finder over an unmapped box) for 30 s: the tracked height stays.
    n = 400
    true = np.tile([3.0, 1.0, 1.0], (n, 1))
    meas = true.copy()
    meas[100:, 2] -= 0.7
    fused = _track(true, meas, true.copy())
    assert np.max(np.abs(fused[:, 2] - 1.0)) < 0.05


def test_range_geometry_holds_the_weak_direction_on_vio() -> None:
    # A MAV hovering north of every other node: its ranges all point south, so its
    # realization is weak along x; the localizer's x carries a slow 0.5 m bias for 15 s.
    # With the epoch's ranges the filter's measurement noise is long along x and VIO
    # holds the track.
    from covis.graph import RangeMeasurement

    rng = np.random.default_rng(3)
    n = 400
    t = np.arange(n) * 0.1
    true = np.column_stack([0.0 * t, 6.0 + 0 * t, 1.0 + 0 * t])
    bias = 0.5 * np.sin(np.pi * np.clip((t - 10.0) / 15.0, 0.0, 1.0))
    meas = true + np.column_stack([bias + rng.normal(0, 0.05, n), rng.normal(0, 0.05, n),
                                   rng.normal(0, 0.02, n)])
    vio = true + np.cumsum(rng.normal(0, 0.001, (n, 3)), axis=0)
    others = {"a": np.array([-1.0, 0.0]), "b": np.array([1.0, 0.0]), "c": np.array([0.0, -1.0])}

    def run(with_ranges: bool) -> np.ndarray:
        tracker = VioPoseTracker(("m",))
        out = []
        for k in range(n):
            res = _result(0.1 * k, meas[k], 0.1)
            res = LocalizationResult(res.t_s, res.state, res.health,
                                     {"m": meas[k, :2], **others}, res.poses, 0.0, False,
                                     crlb_m=res.crlb_m)
            ranges = [RangeMeasurement(a="m", b=o, range_m=1.0, t_s=0.1 * k)
                      for o in others] if with_ranges else []
            out.append(tracker.step(res, {"m": VioSample(0.1 * k, vio[k], Q0)},
                                    ranges)["m"].position_xyz)
        return np.array(out)

    span = (t >= 12.0) & (t <= 28.0)
    err_iso = np.abs(run(False) - true)[span, 0].max()
    err_geo = np.abs(run(True) - true)[span, 0].max()
    assert err_iso > 0.3                      # without the geometry it follows the bias
    assert err_geo < 0.7 * err_iso           # 0.21 against 0.38 m (seed 3)
