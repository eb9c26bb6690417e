"""The localizer as a state machine on a simulated UGV + MAV team."""

from __future__ import annotations

import math

import numpy as np
import pytest

from covis.graph import RangeMeasurement
from covis.localization import (
    AltitudeSource,
    CollaborativeLocalizer,
    LidarScan,
    LocalizationEpoch,
    LocalizerConfig,
    LocalizerState,
    VioSample,
)

S = LocalizerState
NODES = ("u1", "u2", "s1", "s2", "m1", "m2")
STATIC = {"u1": (0.0, 0.0, 0.0), "u2": (6.0, 1.0, 0.0), "s1": (2.0, 6.0, 0.0),
          "s2": (8.0, 7.0, 0.0)}
VIO_YAW = {"m1": 0.7, "m2": -1.1}     # odometry frames of the MAVs vs the world (unknown)


def _world(t: float, ugv_speed: float = 0.0) -> dict[str, np.ndarray]:
    p = {k: np.array(v) for k, v in STATIC.items()}
    p["u1"] = p["u1"] + np.array([ugv_speed * t, 0.0, 0.0])     # the origin UGV drives on
    p["u2"] = p["u2"] + np.array([0.0, ugv_speed * t, 0.0])
    p["m1"] = np.array([3 + 2 * math.cos(0.2 * t), 3 + 2 * math.sin(0.2 * t), 2.0])
    p["m2"] = np.array([5 + 1.5 * math.cos(-0.15 * t), 3 + 1.5 * math.sin(-0.15 * t), 1.5])
    return p


def _vio(name: str, t: float, p: np.ndarray, p0: np.ndarray) -> VioSample:
    """World motion seen in an odometry frame rotated by VIO_YAW (no drift here)."""
    a = -VIO_YAW.get(name, 0.0)
    d = p - p0
    c, s = math.cos(a), math.sin(a)
    q = np.array([math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)])   # body world yaw 0, in odom: a
    return VioSample(t, np.array([c * d[0] - s * d[1], s * d[0] + c * d[1], p[2]]), q)


def _cloud(rng: np.random.Generator, p: dict[str, np.ndarray]) -> np.ndarray:
    """u1's lidar (u1 at the origin, yaw 0 = world frame): ground + two MAV spheres."""
    ground = np.c_[rng.uniform(0, 12, 8000), rng.uniform(-6, 10, 8000), rng.normal(0, 0.01, 8000)]
    parts = [ground]
    for m in ("m1", "m2"):
        v = rng.normal(size=(150, 3))
        parts.append(p[m] + 0.15 * v / np.linalg.norm(v, axis=1)[:, None])
    return np.vstack(parts) - p["u1"] * np.array([1.0, 1.0, 0.0])   # u1 body frame, yaw 0


def _epoch(rng: np.random.Generator, t: float, *, pairs: list[tuple[str, str]] | None = None,
           sigma: float = 0.03, bias: float = 0.0, lidar: bool = False,
           p0: dict[str, np.ndarray] | None = None, ugv_speed: float = 0.0) -> LocalizationEpoch:
    p = _world(t, ugv_speed)
    if pairs is None:
        pairs = [(a, b) for i, a in enumerate(NODES) for b in NODES[i + 1:]]
    ranges = tuple(RangeMeasurement(a, b, float(np.linalg.norm(p[a] - p[b]) + bias
                                                + rng.normal(0, sigma)), t_s=t)
                   for a, b in pairs)
    p0 = p0 or _world(0.0)
    vio = {n: _vio(n, t, p[n], p0[n]) for n in ("u1", "m1", "m2")}
    rf = {m: float(p[m][2] + rng.normal(0, 0.02)) for m in ("m1", "m2")}
    scans = (LidarScan("u1", t, _cloud(rng, p), ("m1", "m2")),) if lidar else ()
    return LocalizationEpoch(t, ranges, vio, rf, scans)


def _localizer(**cfg: object) -> CollaborativeLocalizer:
    config = LocalizerConfig.model_validate({"bias": {"mode": "none"},
                                             "smoothing": {"range_sigma_m": 0.05}, **cfg})
    return CollaborativeLocalizer(NODES, "u1", "u2", ugvs=("u1", "u2"), mavs=("m1", "m2"),
                                  config=config)


def test_state_machine_full_cycle_with_degraded_and_recovery() -> None:
    rng = np.random.default_rng(0)
    loc = _localizer()
    r = loc.step(_epoch(rng, 0.0, pairs=[("u1", "u2"), ("s1", "s2")]))
    assert r.state is S.WAIT_CONNECTED and not r.health.connected and not r.positions_xy
    r = loc.step(_epoch(rng, 0.1, pairs=[("u2", "s1"), ("s2", "m1"), ("m1", "m2")]))
    assert r.state is S.WAIT_RIGID and r.health.connected
    # the five edges so far form the path u1-u2-s1-s2-m1-m2: lambda_2 = 2 - 2 cos(pi / 6)
    assert r.health.algebraic_connectivity == pytest.approx(2 - 2 * math.cos(math.pi / 6))
    r = loc.step(_epoch(rng, 0.2))
    assert r.state is S.LOCALIZED and r.health.infinitesimally_rigid
    assert r.health.crlb_rmse_m is not None
    # lambda_4 of the estimate vs that of the true planar geometry (R built here, rows
    # p_i - p_j, every pair ranged): equal within the 3 cm range noise
    p_true = np.array([_world(0.2)[n][:2] for n in NODES])
    rows = [np.concatenate([(p_true[i] - p_true[j]) * (k == i) - (p_true[i] - p_true[j]) * (k == j)
                            for k in range(len(NODES))])
            for i in range(len(NODES)) for j in range(i + 1, len(NODES))]
    lam4_true = np.linalg.eigvalsh(np.array(rows).T @ np.array(rows))[3]
    assert r.health.rigidity_eigenvalue == pytest.approx(lam4_true, rel=0.02)
    assert np.all(r.positions_xy["u1"] == 0) and r.positions_xy["u2"][1] == 0
    assert r.orientation_rad is None and not r.poses
    t = 0.3
    for _ in range(10):
        r = loc.step(_epoch(rng, t))
        t += 0.1
    assert r.state is S.LOCALIZED
    r = loc.step(_epoch(rng, t, lidar=True))
    assert r.state is S.ORIENTED
    r = loc.step(_epoch(rng, t + 0.1))
    assert r.state is S.TRACKING
    t += 0.2
    # after orientation the estimate is in the common frame = the world frame here
    truth = _world(r.t_s)
    for n in NODES:
        assert np.linalg.norm(r.positions_xy[n] - truth[n][:2]) < 0.15, n
    assert set(r.poses) == {"u1", "m1", "m2"}
    assert r.poses["m1"].position_xyz[2] == pytest.approx(2.0, abs=0.1)
    assert r.altitude["m1"].source is AltitudeSource.RANGEFINDER
    # m2 goes silent: its edges age out -> graph not connected -> DEGRADED, estimate held
    quiet = [(a, b) for i, a in enumerate(NODES) for b in NODES[i + 1:] if "m2" not in (a, b)]
    states, held = [], {}
    for _ in range(15):
        r = loc.step(_epoch(rng, t, pairs=quiet))
        if r.state is S.DEGRADED and not held:
            held = dict(r.positions_xy)
        states.append(r.state)
        t += 0.1
    assert states[0] is S.TRACKING and states[-1] is S.DEGRADED
    assert not r.health.connected and r.health.crlb_rmse_m is None
    assert np.isfinite(r.health.rigidity_eigenvalue)
    np.testing.assert_array_equal(r.positions_xy["m2"], held["m2"])
    # ranges come back: rigid again -> back to TRACKING (orientation kept)
    r = loc.step(_epoch(rng, t))
    assert r.state is S.TRACKING and r.health.infinitesimally_rigid
    assert r.orientation_rad is not None


def test_vio_frames_are_aligned_and_poses_come_out_in_the_common_frame() -> None:
    """The MAVs' odometry frames are rotated by unknown yaws; after orientation the
    localizer estimates them from VIO vs UWB displacements and the pose yaw (true 0 in
    the world) comes out right; tracking stays accurate with the VIO-predicted ranges."""
    rng = np.random.default_rng(4)
    loc = _localizer()
    t, errs = 0.0, []
    for k in range(220):
        r = loc.step(_epoch(rng, t, lidar=(k == 5)))
        if k > 10:
            truth = _world(t)
            errs.extend(np.linalg.norm(r.positions_xy[n] - truth[n][:2]) for n in NODES)
        t += 0.1
    assert r.state is S.TRACKING
    assert np.sqrt(np.mean(np.square(errs))) < 0.1
    for m in ("m1", "m2"):
        q = r.poses[m].orientation_wxyz
        yaw = math.atan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))
        assert abs(yaw) < 0.05, (m, yaw)
    assert r.poses["u1"].orientation_wxyz == pytest.approx([1, 0, 0, 0])


def test_common_frame_holds_while_origin_and_axis_ugvs_drive() -> None:
    """The gauge follows the origin/axis UGVs; the common frame (u1 at start) must not."""
    rng = np.random.default_rng(8)
    loc = _localizer()
    t, errs = 0.0, []
    for k in range(120):
        r = loc.step(_epoch(rng, t, lidar=(k == 20), ugv_speed=0.2))
        if k > 21:
            truth = _world(t, 0.2)
            errs.extend(np.linalg.norm(r.positions_xy[n] - truth[n][:2]) for n in NODES)
        t += 0.1
    assert r.state is S.TRACKING
    assert np.sqrt(np.mean(np.square(errs))) < 0.1
    assert r.positions_xy["u1"][0] == pytest.approx(0.2 * (t - 0.1), abs=0.1)


def test_altitude_source_switches_when_rangefinder_disagrees() -> None:
    rng = np.random.default_rng(1)
    loc = _localizer()
    for k in range(5):
        loc.step(_epoch(rng, 0.1 * k))
    ep = _epoch(rng, 0.5)
    rf = dict(ep.rangefinder_m)
    rf["m1"] = 0.3          # flying over a 1.7 m box: the range finder sees the box top
    rf["m2"] = None         # dropout
    r = loc.step(LocalizationEpoch(ep.t_s, ep.ranges, ep.vio, rf))
    assert r.altitude["m1"].source is AltitudeSource.UWB_VIO
    assert r.altitude["m1"].height_m == pytest.approx(2.0, abs=0.15)
    assert r.altitude["m2"].source is AltitudeSource.UWB_VIO
    assert r.altitude["u1"].source is AltitudeSource.STATIC


def test_self_calibrates_a_common_range_bias() -> None:
    rng = np.random.default_rng(2)
    cfg = {"bias": {"mode": "common", "calibration_s": 1.0, "snapshots": 3}}
    loc = _localizer(**cfg)
    t = 0.0
    for _ in range(40):
        r = loc.step(_epoch(rng, t, bias=0.3))
        t += 0.1
    assert r.bias_calibrated
    assert r.range_bias_common_m == pytest.approx(0.3, abs=0.05)
    raw = _localizer()
    for k in range(40):
        r_raw = raw.step(_epoch(np.random.default_rng(2), 0.1 * k, bias=0.3))
    truth = _world(r.t_s)
    from covis.evaluation import align_2d
    names = list(NODES)
    e_cal = align_2d(np.stack([r.positions_xy[n] for n in names]),
                     np.stack([truth[n][:2] for n in names])).errors_m
    e_raw = align_2d(np.stack([r_raw.positions_xy[n] for n in names]),
                     np.stack([truth[n][:2] for n in names])).errors_m
    assert np.sqrt(np.mean(e_cal**2)) < 0.5 * np.sqrt(np.mean(e_raw**2))


def test_bad_ranges_are_counted_not_fatal() -> None:
    rng = np.random.default_rng(3)
    loc = _localizer()
    ep = _epoch(rng, 0.0)
    bad = (RangeMeasurement("u1", "zz", 3.0), RangeMeasurement("u1", "u2", float("nan")),
           RangeMeasurement("u1", "u2", -1.0), RangeMeasurement("u1", "u2", 1e9))
    r = loc.step(LocalizationEpoch(0.0, ep.ranges + bad, ep.vio, ep.rangefinder_m))
    assert r.rejected_ranges == {"unknown_node": 1, "non_finite": 1, "non_positive": 1,
                                 "beyond_max": 1}
    assert r.state is S.LOCALIZED


def test_same_seed_same_result() -> None:
    def run(seed: int) -> np.ndarray:
        rng = np.random.default_rng(seed)
        loc = _localizer()
        out = []
        for k in range(20):
            r = loc.step(_epoch(rng, 0.1 * k, lidar=(k == 10)))
            out.append(np.concatenate([r.positions_xy[n] for n in NODES]))
        return np.array(out)

    a, b, c = run(5), run(5), run(6)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_constructor_validation() -> None:
    from covis.errors import LocalizationError
    with pytest.raises(LocalizationError):
        CollaborativeLocalizer(("a", "b"), "a", "a")
    with pytest.raises(LocalizationError):
        CollaborativeLocalizer(("a", "b"), "a", "c")
    with pytest.raises(LocalizationError):
        CollaborativeLocalizer(("a", "b"), "a", "b", mavs=("x",))
