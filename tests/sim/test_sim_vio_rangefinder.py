"""VIO drift statistics and the downward range finder."""

from __future__ import annotations

import numpy as np
import pytest

from covis.sim import Box, RangeFinder, VioModel, World, yaw_quaternion_wxyz


def _straight_run(model: VioModel, rng: np.random.Generator, length_m: float, step_m: float,
                  yaw: float = 0.3) -> tuple[np.ndarray, list[float]]:
    p0 = np.array([1.0, -2.0, 1.0])
    track = model.start(0.0, p0, yaw, rng)
    u = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    prev = np.zeros(3)
    step_errs = []
    n = round(length_m / step_m)
    for k in range(1, n + 1):
        reading = track.update(0.1 * k, p0 + k * step_m * u, yaw, rng)
        err = reading.position_xyz - np.array([k * step_m, 0.0, 0.0])  # odometry frame truth
        step_errs.append(float(np.linalg.norm(err - prev)))
        prev = err
    return prev, step_errs


def test_vio_drift_is_about_one_percent_of_distance() -> None:
    """The translation drift alone (no yaw drift: its share of the position error is the
    heading test's below)."""
    rng = np.random.default_rng(0)
    model = VioModel(yaw_drift_deg_per_min=0.0, yaw_noise_rad_per_sqrt_s=0.0)
    ratios, steps = [], []
    for _ in range(30):
        err, step_errs = _straight_run(model, rng, 60.0, 0.1)
        ratios.append(np.linalg.norm(err) / 60.0)
        steps += step_errs
    assert np.mean(ratios) == pytest.approx(0.01, rel=0.1)
    # per-step error (10 Hz at 1 m/s) far below sigma_UWB / 10 = 1 cm
    assert np.sqrt(np.mean(np.square(steps))) < 0.01 / 3


def test_vio_yaw_drift_rate_and_no_drift_when_still() -> None:
    rng = np.random.default_rng(1)
    model = VioModel()
    finals = []
    for _ in range(5):
        track = model.start(0.0, np.zeros(3), 0.0, rng)
        for k in range(1, 601):
            reading = track.update(float(k), np.zeros(3), 0.0, rng)
        finals.append(abs(track.yaw_error_rad))
        np.testing.assert_allclose(reading.position_xyz, 0.0, atol=1e-12)  # no motion, no drift
        assert reading.yaw_rad == pytest.approx(track.yaw_error_rad)
    # 10 minutes at 0.5 deg/min = 5 deg (random walk adds ~0.3 deg)
    np.testing.assert_allclose(np.degrees(finals), 5.0, atol=1.0)


def test_vio_frame_is_the_start_pose_without_noise() -> None:
    model = VioModel(drift_fraction=0.0, noise_m_per_sqrt_m=0.0, yaw_drift_deg_per_min=0.0,
                     yaw_noise_rad_per_sqrt_s=0.0)
    rng = np.random.default_rng(0)
    yaw0 = np.pi / 2
    track = model.start(0.0, np.array([2.0, 3.0, 0.0]), yaw0, rng)
    r = track.update(1.0, np.array([2.0, 5.0, 1.0]), yaw0 + 0.25, rng)
    np.testing.assert_allclose(r.position_xyz, [2.0, 0.0, 1.0], atol=1e-12)  # 2 m ahead, 1 up
    np.testing.assert_allclose(r.orientation_wxyz, yaw_quaternion_wxyz(0.25), atol=1e-12)
    T = track.T_world_odom
    np.testing.assert_allclose(T[:3, :3] @ r.position_xyz + T[:3, 3], [2.0, 5.0, 1.0], atol=1e-12)


def test_range_finder_heights_noise_and_dropouts() -> None:
    world = World(boxes=(Box(np.array([0.0, 0.0, 0.0]), np.array([2.0, 2.0, 0.8])),))
    rf = RangeFinder()
    rng = np.random.default_rng(0)
    n = 20000
    over_ground = np.column_stack([np.full(n, 5.0), np.full(n, 5.0), np.full(n, 1.5)])
    over_box = np.column_stack([np.full(n, 1.0), np.full(n, 1.0), np.full(n, 1.5)])
    z_g = rf.measure_many(world, over_ground, rng)
    z_b = rf.measure_many(world, over_box, rng)
    for z, truth in ((z_g, 1.5), (z_b, 0.7)):
        ok = z[~np.isnan(z)]
        assert ok.mean() == pytest.approx(truth, abs=4 * 0.02 / np.sqrt(ok.size))
        assert ok.std() == pytest.approx(0.02, rel=0.05)
    drop = np.isnan(np.concatenate([z_g, z_b])).mean()
    assert drop == pytest.approx(0.02, abs=4 * np.sqrt(0.02 * 0.98 / (2 * n)))
    # a single reading is a float or None; beyond max range always None
    single = rf.measure(world, np.array([5.0, 5.0, 1.0]), rng)
    assert single is None or abs(single - 1.0) < 0.15
    assert rf.measure(world, np.array([5.0, 5.0, 20.0]), rng) is None


def test_vio_integrates_positions_along_its_drifting_heading() -> None:
    """A real VIO integrates its velocity with its own (drifting) attitude: a robot driving
    straight ahead along its body x axis reads its odometry displacement along its VIO
    yaw, step by step, and the start-to-end chord is rotated by the mean yaw error."""
    model = VioModel(drift_fraction=0.0, noise_m_per_sqrt_m=0.0, yaw_drift_deg_per_min=3.0,
                     yaw_noise_rad_per_sqrt_s=0.0)
    rng = np.random.default_rng(4)
    yaw = 0.7
    track = model.start(0.0, np.zeros(3), yaw, rng)
    prev = np.zeros(3)
    heading = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    for k in range(1, 601):          # 60 s at 0.5 m/s, 10 Hz
        r = track.update(0.1 * k, heading * 0.05 * k, yaw, rng)
        step = r.position_xyz - prev
        prev = r.position_xyz
        # the step's direction is the VIO's yaw (its own heading), within a step of drift
        assert np.arctan2(step[1], step[0]) == pytest.approx(r.yaw_rad, abs=np.radians(3.0) / 600)
    drift = np.radians(3.0)           # 3 deg/min over 60 s
    assert abs(r.yaw_rad) == pytest.approx(drift, rel=1e-9)
    # a straight line in the odometry frame? no: an arc turning by the drift; chord at drift / 2
    chord = np.arctan2(r.position_xyz[1], r.position_xyz[0])
    assert abs(chord) == pytest.approx(drift / 2, rel=1e-3)
    assert np.linalg.norm(r.position_xyz[:2]) == pytest.approx(30.0, rel=1e-3)
