"""Orientation search: known rotation and mirror recovered from a synthetic lidar cloud."""

from __future__ import annotations

import numpy as np
import pytest

from covis.localization import apply_orientation, exhaustive_orientation, search_orientation


def _scene(rng: np.random.Generator, mav_xyz: np.ndarray, n: int = 20000) -> np.ndarray:
    """Cloud in the UGV body frame (UGV at the origin, yaw 0): ground, a wall, MAV spheres."""
    ground = np.c_[rng.uniform(0, 20, n), rng.uniform(-10, 10, n), rng.normal(0, 0.01, n)]
    wall = np.c_[np.full(n, 14.0) + rng.normal(0, 0.01, n), rng.uniform(-10, 10, n),
                 rng.uniform(0, 3, n)]
    parts = [ground, wall]
    for c in mav_xyz:   # sphere-shaped MAV, radius 0.15 m
        v = rng.normal(size=(150, 3))
        parts.append(c + 0.15 * v / np.linalg.norm(v, axis=1)[:, None])
    return np.vstack(parts)


def _to_gauge(common_xy: np.ndarray, theta: float, mirrored: bool) -> np.ndarray:
    c, s = np.cos(-theta), np.sin(-theta)
    g = common_xy @ np.array([[c, -s], [s, c]]).T
    return g * np.array([1.0, -1.0 if mirrored else 1.0])


@pytest.mark.parametrize("theta,mirrored", [(0.3, False), (2.5, True), (4.0, False),
                                            (5.9, True)])
def test_recovers_rotation_and_mirror(theta: float, mirrored: bool) -> None:
    rng = np.random.default_rng(int(theta * 10))
    mav = np.array([[6.0, 2.0, 1.5], [9.0, -3.0, 2.2]])
    cloud = _scene(rng, mav)
    gauge = _to_gauge(mav[:, :2], theta, mirrored)
    res = search_orientation(cloud, gauge, mav[:, 2])
    assert res.mirrored is mirrored
    assert abs(np.angle(np.exp(1j * (res.theta_rad - theta)))) < 0.01
    np.testing.assert_allclose(apply_orientation(gauge, res.theta_rad, res.mirrored), mav[:, :2],
                               atol=0.06)
    assert res.score > 1.8 and res.other_mirror_score < 1.1
    assert res.n_points_used < len(cloud) / 10      # the exact crop kept only the annulus
    # the exhaustive sweep agrees
    ex = exhaustive_orientation(cloud, gauge, mav[:, 2], resolution_rad=2e-3)
    assert ex.mirrored is mirrored and abs(np.angle(np.exp(1j * (ex.theta_rad - theta)))) < 0.03


def test_ugv_yaw_is_accounted_for() -> None:
    rng = np.random.default_rng(0)
    mav_common = np.array([[5.0, 5.0, 1.8]])
    yaw = 0.8     # the UGV looks towards the MAV: body = Rot(-yaw) common
    c, s = np.cos(-yaw), np.sin(-yaw)
    body = mav_common.copy()
    body[:, :2] = mav_common[:, :2] @ np.array([[c, -s], [s, c]]).T
    cloud = _scene(rng, body)
    gauge = _to_gauge(mav_common[:, :2], 1.2, False)
    res = search_orientation(cloud, gauge, mav_common[:, 2], ugv_yaw_rad=yaw)
    # one MAV fixes where it is but not the mirror: check the predicted position
    np.testing.assert_allclose(apply_orientation(gauge, res.theta_rad, res.mirrored),
                               mav_common[:, :2], atol=0.06)
    wrong = search_orientation(cloud, gauge, mav_common[:, 2], ugv_yaw_rad=0.0)
    assert np.linalg.norm(apply_orientation(gauge, wrong.theta_rad, wrong.mirrored)
                          - mav_common[:, :2]) > 1.0


def test_nothing_to_see() -> None:
    rng = np.random.default_rng(1)
    cloud = _scene(rng, np.zeros((0, 3)))
    res = search_orientation(cloud, np.array([[3.0, 4.0]]), np.array([2.5]))
    assert res.score == 0.0
    res = search_orientation(np.zeros((0, 3)), np.array([[3.0, 4.0]]), np.array([2.5]))
    assert res.score == 0.0
