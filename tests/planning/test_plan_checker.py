"""The per-sample constraint checker and the LoS/FoV geometry against closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from covis.errors import PlanningError
from covis.planning.checker import check_plan
from covis.planning.results import MavTrajectory, MissionPlan, UgvTrajectory
from covis.planning.scenario import parse_scenario
from covis.planning.visibility import altitude_table, largest_run, segments_blocked

DT = 0.05


def _scenario(**over: object):  # type: ignore[no-untyped-def]
    data: dict[str, object] = {
        "fov_h_rad": math.pi / 2, "fov_v_rad": 0.438,
        "ugvs": [{"id": "u", "x": 0.0, "y": 0.0, "yaw": 0.0, "lidar_height_m": 0.4,
                  "max_yaw_rate_rad_s": 0.6}],
        "mavs": [{"id": "m", "x": 3.0, "y": 0.0, "altitude_m": 0.8}],
        "limits": {"max_speed_m_s": 1.0, "max_accel_m_s2": 0.5, "turning_radius_m": 0.5,
                   "min_altitude_m": 0.5, "max_altitude_m": 4.0},
        "obstacles": [],
        "neighborhoods": [{"x": 6.0, "y": 0.0, "radius": 0.5}],
    }
    data.update(over)
    return parse_scenario(data)


def _plan(t: np.ndarray, xyz: np.ndarray, yaw_ugv: np.ndarray | float = 0.0,
          speed: np.ndarray | None = None) -> MissionPlan:
    n = t.size
    yaw = np.broadcast_to(np.asarray(yaw_ugv, dtype=float), (n,))
    ugv = UgvTrajectory("u", np.column_stack([t, np.zeros(n), np.zeros(n), yaw]))
    spd = np.zeros(n) if speed is None else speed
    mav = MavTrajectory("m", "u", (), np.column_stack([t, xyz, np.zeros(n), spd]))
    return MissionPlan(float(t[-1]), DT, True, (ugv,), (mav,))


def _hover(p: tuple[float, float, float], n: int = 20) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(n) * DT
    return t, np.tile(np.asarray(p, dtype=float), (n, 1))


def test_mav_exactly_on_the_fov_edge_is_inside_and_just_beyond_is_outside() -> None:
    sc = _scenario()
    half = sc.fov_h_rad / 2
    r = 4.0
    z = 0.4  # level with the lidar: elevation 0
    for ang, expect in ((half, 0.0), (half + 1e-6, 1.0), (-half, 0.0), (-half - 1e-6, 1.0)):
        t, xyz = _hover((r * math.cos(ang), r * math.sin(ang), z))
        rep = check_plan(_plan(t, xyz), sc)
        assert rep.fov_h_violation_fraction == expect
        assert rep.fov_v_violation_fraction == 0.0
    # vertical edge: elevation exactly fov_v/2 is inside, a hair above is not
    vhalf = sc.fov_v_rad / 2
    for dz, expect in ((0.0, 0.0), (1e-6, 1.0)):
        t, xyz = _hover((r, 0.0, 0.4 + r * math.tan(vhalf) + dz))
        assert check_plan(_plan(t, xyz), sc).fov_v_violation_fraction == expect


def test_a_box_blocks_exactly_the_samples_behind_it() -> None:
    # box x in [2, 3], y in [-0.5, 0.5], up to 2 m; the MAV flies along x = 5 from
    # y = -2 to y = 2 at z = 0.4 (level with the lidar): blocked iff the ray at x = 2..3
    # has |y| <= 0.5, i.e. |y_mav| * 2 / 5 <= 0.5 -> |y_mav| <= 1.25
    sc = _scenario(obstacles=[{"min": [2.0, -0.5, 0.0], "max": [3.0, 0.5, 2.0]}])
    n = 81
    t = np.arange(n) * DT
    y = np.linspace(-2.0, 2.0, n)
    xyz = np.column_stack([np.full(n, 5.0), y, np.full(n, 0.4)])
    rep = check_plan(_plan(t, xyz, yaw_ugv=0.0), sc)
    expected = np.sum(np.abs(y) <= 1.25 + 1e-12) / n
    assert rep.los_violation_fraction == pytest.approx(expected)
    assert rep.collision_fraction == 0.0


def test_segment_box_slab_test_closed_cases() -> None:
    lo, hi = np.array([[1.0, 1.0, 1.0]]), np.array([[2.0, 2.0, 2.0]])
    a = np.array([[0.0, 1.5, 1.5], [0.0, 1.5, 1.5], [0.0, 0.0, 0.0], [1.5, 1.5, 0.0],
                  [1.5, 3.0, 1.5], [0.0, 1.5, 1.5]])
    b = np.array([[3.0, 1.5, 1.5], [0.99, 1.5, 1.5], [3.0, 3.0, 3.0], [1.5, 1.5, 0.99],
                  [1.5, 2.01, 1.5], [1.0, 1.5, 1.5]])
    # through; stops short; diagonal through the centre; axis-parallel below; grazing
    # near side without touching; ending exactly on the face (closed box: blocked)
    assert segments_blocked(a, b, lo, hi).tolist() == [True, False, True, False, False, True]


def test_flying_through_a_box_is_a_collision_even_between_samples() -> None:
    sc = _scenario(obstacles=[{"min": [4.0, -0.5, 0.0], "max": [4.02, 0.5, 2.0]}])
    t = np.arange(3) * DT
    xyz = np.array([[3.99, 0.0, 1.0], [4.03, 0.0, 1.0], [4.07, 0.0, 1.0]])  # hops over 4.0..4.02
    rep = check_plan(_plan(t, xyz), sc)
    assert rep.collision_fraction == pytest.approx(1 / 3)


@pytest.mark.parametrize(("accel", "violates"), [(0.49, False), (0.51, True)])
def test_constant_acceleration_profile(accel: float, violates: bool) -> None:
    sc = _scenario()
    n = 30  # reaches accel * 1.45 s < 1 m/s: no speed violation
    t = np.arange(n) * DT
    x = 3.0 + 0.5 * accel * t**2
    xyz = np.column_stack([x, np.zeros(n), np.full(n, 0.8)])
    rep = check_plan(_plan(t, xyz, speed=accel * t), sc)
    assert rep.max_accel_m_s2 == pytest.approx(accel, rel=1e-6)
    assert rep.accel_violation_fraction == (pytest.approx((n - 2) / n) if violates else 0.0)
    assert rep.speed_violation_fraction == 0.0


def test_speed_over_the_limit_and_yaw_rate_over_the_limit() -> None:
    sc = _scenario()
    n = 20
    t = np.arange(n) * DT
    xyz = np.column_stack([3.0 + 1.02 * t, np.zeros(n), np.full(n, 0.8)])
    rep = check_plan(_plan(t, xyz, speed=np.full(n, 1.02)), sc)
    assert rep.speed_violation_fraction == 1.0 and rep.max_speed_m_s == pytest.approx(1.02)
    t, xyz = _hover((3.0, 0.0, 0.8), n)
    ok = check_plan(_plan(t, xyz, yaw_ugv=0.59 * t), sc)  # 0.59 rad/s, just under 0.6
    assert ok.yaw_rate_violation_fraction == 0.0
    assert ok.max_yaw_rate_rad_s == pytest.approx(0.59, rel=1e-9)
    fast = check_plan(_plan(t, xyz, yaw_ugv=0.61 * t), sc)  # 0.61 rad/s > 0.6
    assert fast.yaw_rate_violation_fraction == 1.0


def test_vertical_fov_altitude_band_matches_the_closed_form() -> None:
    h, d, half = 1.5, 5.0, 0.2
    z = np.round(np.arange(0.0, 4.0001, 0.01), 10)
    tab = altitude_table(np.array([0.0, 0.0, h]), np.array([[d, 0.0]]), z, np.zeros((0, 3)),
                         np.zeros((0, 3)), half_fov_v_rad=half, clearance_m=0.0, los_margin_m=0.0)
    expect = np.abs(np.arctan2(z - h, d)) <= half
    assert np.array_equal(tab[0], expect)
    first, last = largest_run(tab)
    assert z[first[0]] == pytest.approx(math.ceil((h - d * math.tan(half)) * 100) / 100)
    assert z[last[0]] == pytest.approx(math.floor((h + d * math.tan(half)) * 100) / 100)


def test_largest_run_against_brute_force() -> None:
    rng = np.random.default_rng(3)
    tab = rng.random((200, 17)) < 0.55
    first, last = largest_run(tab)
    for i, row in enumerate(tab):
        best = (-1, -1)
        for a in range(17):
            for b in range(a, 17):
                if row[a:b + 1].all() and (best == (-1, -1) or b - a > best[1] - best[0]):
                    best = (a, b)
        assert (first[i], last[i]) == best


def test_fov_margin_from_uncertainty_closed_form() -> None:
    from covis.planning import fov_margin_rad

    # 3 sigma of 0.1 m at 2 m: 3 atan(0.05); plus a 0.01 rad yaw sigma
    assert fov_margin_rad(0.1, 2.0) == pytest.approx(3.0 * math.atan(0.05), rel=1e-12)
    assert fov_margin_rad(0.1, 2.0, yaw_sigma_rad=0.01, k_sigma=2.0) == pytest.approx(
        2.0 * (math.atan(0.05) + 0.01), rel=1e-12)
    assert fov_margin_rad(0.0, 5.0) == 0.0
    with pytest.raises(PlanningError, match="min_range_m"):
        fov_margin_rad(0.1, 0.0)
