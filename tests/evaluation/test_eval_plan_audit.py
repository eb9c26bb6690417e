"""The independent, continuous-time plan audit against brute force and closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from covis.evaluation.plan_audit import audit_plan, segment_min_distance, triangles_hit_boxes
from covis.planning.checker import check_plan
from covis.planning.results import MavTrajectory, MissionPlan, UgvTrajectory
from covis.planning.scenario import parse_scenario

DT = 0.05


def _scenario(**over: object):  # type: ignore[no-untyped-def]
    data: dict[str, object] = {
        "fov_h_rad": math.pi / 2, "fov_v_rad": 0.438,
        "ugvs": [{"id": "u", "x": 0.0, "y": 0.0, "yaw": 0.0, "lidar_height_m": 0.4,
                  "max_yaw_rate_rad_s": 0.6}],
        "mavs": [{"id": "a", "x": 3.0, "y": 0.6, "altitude_m": 0.8},
                 {"id": "b", "x": 3.0, "y": -0.6, "altitude_m": 0.8}],
        "limits": {"max_speed_m_s": 1.0, "max_accel_m_s2": 0.5, "turning_radius_m": 0.5,
                   "min_altitude_m": 0.5, "max_altitude_m": 4.0},
        "obstacles": [],
        "neighborhoods": [{"x": 6.0, "y": 0.0, "radius": 0.5}, {"x": 6.0, "y": 2.0, "radius": 0.5}],
    }
    data.update(over)
    return parse_scenario(data)


def _plan(t: np.ndarray, xyz_a: np.ndarray, xyz_b: np.ndarray,
          yaw: np.ndarray | float = 0.0) -> MissionPlan:
    n = t.size
    ugv = UgvTrajectory("u", np.column_stack([t, np.zeros(n), np.zeros(n),
                                              np.broadcast_to(yaw, (n,))]))
    mavs = tuple(MavTrajectory(i, "u", (), np.column_stack([t, p, np.zeros(n), np.zeros(n)]))
                 for i, p in (("a", xyz_a), ("b", xyz_b)))
    return MissionPlan(float(t[-1]), DT, True, (ugv,), mavs)


def test_triangle_box_test_against_dense_sampling() -> None:
    rng = np.random.default_rng(0)
    n = 400
    a, b, c = (rng.uniform(-2.0, 2.0, (n, 3)) for _ in range(3))
    lo = np.array([[-0.5, -0.4, -0.3]])
    hi = np.array([[0.6, 0.5, 0.4]])
    hit = triangles_hit_boxes(a, b, c, lo, hi)
    # barycentric grid over each triangle
    k = 60
    u, v = np.meshgrid(np.linspace(0, 1, k + 1), np.linspace(0, 1, k + 1))
    keep = u + v <= 1.0
    u, v = u[keep], v[keep]
    pts = a[:, None] + u[None, :, None] * (b - a)[:, None] + v[None, :, None] * (c - a)[:, None]
    inside = np.all((pts >= lo[0]) & (pts <= hi[0]), axis=2).any(axis=1)
    grown = np.all((pts >= lo[0] - 0.05) & (pts <= hi[0] + 0.05), axis=2).any(axis=1)
    assert np.all(hit[inside]), "a sampled point inside the box: the triangle meets it"
    assert np.all(grown[hit]), "a hit triangle comes within the sampling resolution"
    assert 20 < hit.sum() < n - 20  # both outcomes are exercised


def test_segment_distance_of_two_moving_points_against_sampling() -> None:
    rng = np.random.default_rng(1)
    a0, a1, b0, b1 = (rng.uniform(-1.0, 1.0, (500, 3)) for _ in range(4))
    got = segment_min_distance(a0, a1, b0, b1)
    s = np.linspace(0.0, 1.0, 20001)[None, :, None]
    d = np.linalg.norm((a0[:, None] + s * (a1 - a0)[:, None]) - (b0[:, None] + s * (b1 - b0)[:, None]),
                       axis=2).min(axis=1)
    assert np.all(got <= d + 1e-12)
    assert np.allclose(got, d, atol=1e-6)


def test_two_mavs_crossing_between_samples_violate_separation() -> None:
    """At the samples they are 1.2 m apart; half-way through a step they meet."""
    sc = _scenario()
    t = np.arange(3) * DT
    a = np.array([[3.0, 0.6, 0.8], [3.0, 0.6, 0.8], [3.0, 0.6, 0.8]])
    b = np.array([[2.98, 0.6, 0.8 - 1.2], [2.98, 0.6, 0.8 - 1.2], [2.98, 0.6, 0.8 + 1.2]])
    assert np.linalg.norm(a - b, axis=1).min() > 1.19  # fine at every sample
    rep = audit_plan(_plan(t, a, b), sc)
    assert rep.min_separation_m == pytest.approx(0.02, abs=1e-9)  # |dx| at the crossing
    assert any("separation" in p for p in rep.problems)


def test_line_of_sight_cut_between_samples_is_found() -> None:
    """A thin wall between the lidar and the MAV's step, missed by both end segments."""
    wall = {"min": [1.5, -0.01, 0.0], "max": [1.52, 0.01, 2.0]}
    sc = _scenario(obstacles=[wall])
    t = np.arange(2) * DT
    a = np.array([[3.0, 0.04, 0.8], [3.0, -0.04, 0.8]])  # sweeps y = 0 behind the wall
    b = np.array([[3.0, 2.0, 0.8], [3.0, 2.0, 0.8]])
    plan = _plan(t, a, b)
    rep = audit_plan(plan, sc)
    assert rep.los_blocked_steps == 1
    assert check_plan(plan, sc).los_violation_fraction == 0.0  # the sample check misses it


def test_yaw_rate_and_fov_edge_with_the_lipschitz_margin() -> None:
    sc = _scenario()
    t = np.arange(40) * DT
    a = np.tile([3.0, 0.6, 0.8], (40, 1))
    b = np.tile([3.0, -0.6, 0.8], (40, 1))
    rep = audit_plan(_plan(t, a, b, yaw=0.59 * t), sc)
    assert rep.max_yaw_rate_rad_s == pytest.approx(0.59, rel=1e-9)
    # MAV a's bearing is atan2(0.6, 3); b's -0.197: b leaves the FoV when yaw > pi/4 - 0.197
    b_edge = math.pi / 4 - math.atan2(0.6, 3.0)
    assert (0.59 * t[-1] > b_edge) == (rep.max_fov_h_excess_rad > 0)
    fast = audit_plan(_plan(t, a, b, yaw=0.61 * t), sc)
    assert any("yaw rate" in p for p in fast.problems)
