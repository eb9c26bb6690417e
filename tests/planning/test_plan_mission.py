"""LoS/FoV-constrained planning: zero violations, the baseline's divergence, contract,
determinism, skips, assignment and timing against independent checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from covis.errors import PlanningError
from covis.evaluation.plan_audit import audit_plan
from covis.planning.assignment import assign_trackers, sector_assignment
from covis.planning.checker import check_plan
from covis.planning.dmtspn import plan_both, plan_mission
from covis.planning.results import mav_state_at, ugv_yaw_at
from covis.planning.scenario import parse_scenario, random_scenario
from covis.planning.timing import PathProfile, admissible_speed, advance_jointly

LIMITS = {"max_speed_m_s": 1.0, "max_accel_m_s2": 0.5, "turning_radius_m": 0.5,
          "min_altitude_m": 0.5, "max_altitude_m": 4.0}


def _diverging(**planner: object):  # type: ignore[no-untyped-def]
    """Two MAVs, neighbourhoods at +-65 deg: flown independently they split > pi/2."""
    regions = []
    for sign in (1.0, -1.0):
        for d in (4.0, 5.5, 7.0):
            a = sign * math.radians(65.0)
            regions.append({"x": d * math.cos(a), "y": d * math.sin(a), "radius": 0.4})
    return parse_scenario({
        "fov_h_rad": math.pi / 2, "fov_v_rad": 0.438,
        "ugvs": [{"id": "ugv1", "x": 0.0, "y": 0.0, "yaw": 0.0}],
        "mavs": [{"id": "mav1", "x": 2.5, "y": 0.65, "altitude_m": 0.8},
                 {"id": "mav2", "x": 2.5, "y": -0.65, "altitude_m": 0.8}],
        "limits": LIMITS, "neighborhoods": regions,
        "planner": {"dtspn_time_limit_s": 5.0, **planner},
    })


@pytest.fixture(scope="module")
def diverging_pair():  # type: ignore[no-untyped-def]
    sc = _diverging()
    return sc, plan_both(sc, rng=np.random.default_rng(7))


def test_baseline_leaves_the_fov_where_ours_never_does(diverging_pair) -> None:  # type: ignore[no-untyped-def]
    sc, pair = diverging_pair
    ours, base = check_plan(pair.ours, sc), check_plan(pair.baseline, sc)
    # the planner returned it, so its own check passed: audit it independently instead
    audit = audit_plan(pair.ours, sc)
    assert audit.ok, audit.problems
    assert ours.max_angular_separation_rad <= sc.fov_h_rad
    assert base.max_angular_separation_rad > sc.fov_h_rad
    assert base.fov_h_violation_fraction > 0.0
    # constraints cost time: ours cannot be faster than flying every tour independently
    assert pair.ours.makespan_s >= pair.baseline.makespan_s - 1e-9


def test_plan_contract_same_grid_and_visits_cover_regions_once(diverging_pair) -> None:  # type: ignore[no-untyped-def]
    sc, pair = diverging_pair
    doc = pair.to_contract(sc.fov_h_rad)
    assert set(doc) >= {"fov_h_rad", "ours", "baseline", "skipped"}
    skipped = {s["region"] for s in doc["skipped"]}
    t_ref = None
    for key in ("ours", "baseline"):
        plan = doc[key]
        assert set(plan) == {"makespan_s", "ugvs", "mavs"}
        for u in plan["ugvs"]:
            assert set(u) == {"id", "samples"} and len(u["samples"][0]) == 4
        visits = []
        for m in plan["mavs"]:
            assert set(m) == {"id", "tracker", "visits", "samples"} and len(m["samples"][0]) == 6
            visits += m["visits"]
        assert sorted(visits) == sorted(set(range(len(sc.neighborhoods))) - skipped)
        for robot in plan["ugvs"] + plan["mavs"]:
            t = np.array(robot["samples"])[:, 0]
            t_ref = t if t_ref is None else t_ref
            assert np.array_equal(t, t_ref)
        assert np.all(np.diff(t_ref) <= 0.05 + 1e-9) and np.all(np.diff(t_ref) > 0)
        assert plan["makespan_s"] <= t_ref[-1] + 1e-9


def test_state_queries_interpolate_the_samples(diverging_pair) -> None:  # type: ignore[no-untyped-def]
    _, pair = diverging_pair
    m = pair.ours.mavs[0]
    k = m.samples.shape[0] // 2
    x, y, z, _ = mav_state_at(pair.ours, m.id, float(m.samples[k, 0]))
    assert (x, y, z) == pytest.approx(tuple(m.samples[k, 1:4]))
    u = pair.ours.ugvs[0]
    assert ugv_yaw_at(pair.ours, u.id, float(u.samples[k, 0])) == pytest.approx(
        float(u.samples[k, 3]), abs=1e-9)
    with pytest.raises(PlanningError):
        mav_state_at(pair.ours, "nobody", 0.0)


def test_same_seed_same_plan() -> None:
    sc = _diverging()
    a = plan_mission(sc, rng=np.random.default_rng(3))
    b = plan_mission(sc, rng=np.random.default_rng(3))
    assert a.makespan_s == b.makespan_s
    for ma, mb in zip(a.mavs, b.mavs, strict=True):
        assert ma.visits == mb.visits
        assert np.array_equal(ma.samples, mb.samples)


@pytest.mark.parametrize(("seed", "n_ugvs", "n_mavs", "n_regions"),
                         [(11, 1, 2, 10), (12, 1, 3, 12), (13, 2, 3, 12)])
def test_random_scenarios_have_zero_violations(seed: int, n_ugvs: int, n_mavs: int,
                                               n_regions: int) -> None:
    rng = np.random.default_rng(seed)
    sc = random_scenario(rng, n_ugvs=n_ugvs, n_mavs=n_mavs, n_regions=n_regions, n_boxes=3)
    plan = plan_mission(sc, rng=rng)
    rep = check_plan(plan, sc)
    audit = audit_plan(plan, sc)  # independent of the planner's own check
    assert audit.ok, audit.problems
    assert audit.min_separation_m >= 1.0
    assert rep.n_samples == n_mavs * plan.t_s.size
    assert rep.max_speed_m_s <= sc.limits.max_speed_m_s
    assert rep.max_accel_m_s2 <= sc.limits.max_accel_m_s2
    visited = sorted(v for m in plan.mavs for v in m.visits)
    assert visited == sorted(set(range(n_regions)) - {s.index for s in plan.skipped})


def test_unobservable_neighbourhood_is_skipped_with_the_reason() -> None:
    sc = parse_scenario({
        "fov_h_rad": math.pi / 2, "fov_v_rad": 0.438,
        "ugvs": [{"id": "ugv1", "x": 0.0, "y": 0.0, "yaw": 0.0}],
        "mavs": [{"id": "mav1", "x": 2.5, "y": 0.4, "altitude_m": 0.8}],
        "limits": LIMITS,
        # 1.2 m box at 3 m: seeing over it needs an elevation above the vertical FoV
        "obstacles": [{"min": [3.0, -1.0, 0.0], "max": [4.0, 1.0, 1.2]}],
        "neighborhoods": [{"x": 6.0, "y": 0.5, "radius": 0.6}, {"x": 5.0, "y": 3.0, "radius": 0.5}],
    })
    pair = plan_both(sc, rng=np.random.default_rng(0))
    assert [s.index for s in pair.skipped] == [0]
    assert "line of sight" in pair.skipped[0].reason
    assert pair.ours.mavs[0].visits == (1,) and pair.baseline.mavs[0].visits == (1,)
    assert audit_plan(pair.ours, sc).ok


def test_assign_trackers_gives_every_ugv_a_mav_then_nearest() -> None:
    ugv = np.array([[0.0, 0.0], [10.0, 0.0]])
    mav = np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    admissible = np.ones((2, 3), dtype=bool)
    tr = assign_trackers(ugv, mav, admissible)
    assert sorted(set(tr.tolist())) == [0, 1]          # both UGVs track someone
    assert tr.tolist().count(1) == 1 and tr[2] == 1     # the nearest one to UGV 1 is taken
    admissible[1] = False
    assert assign_trackers(ugv, mav, admissible).tolist() == [0, 0, 0]


def test_sector_assignment_is_contiguous_and_balances_the_estimate() -> None:
    bearings = np.linspace(-1.0, 1.0, 9)
    # MAV 0 is slow: every region costs it 3, MAV 1 pays 1
    sectors = sector_assignment(bearings, np.array([-0.1, 0.1]),
                                lambda k, idx: (3.0 if k == 0 else 1.0) * len(idx),
                                max_iterations=20)
    order = [i for sec in sectors for i in sec]
    assert sorted(order) == list(range(9)) and order == sorted(order)  # contiguous in bearing
    assert len(sectors[0]) == 2 and len(sectors[1]) == 7                # max(3*2, 7) = 7 is optimal


def test_single_path_timing_against_the_trapezoid() -> None:
    # straight 20 m: no turn caps; accel 0.4, speed 1 -> rest-to-rest closed form below
    s = np.linspace(0.0, 20.0, 2001)
    xyz = np.column_stack([s, np.zeros_like(s), np.ones_like(s)])
    a, b = 0.4, 0.2
    v = admissible_speed(s, np.full(s.size, 1.0), decel_m_s2=b)
    prof = PathProfile(s, xyz, v, np.zeros_like(s), np.full(s.size, 1.0), b)
    mo = advance_jointly([prof], dt_s=0.05, accel_m_s2=a, window_rad=None, max_steps=10_000)
    assert mo.finished and mo.s_m[-1, 0] == pytest.approx(20.0)
    t_exact = 1.0 / a + 1.0 / b + (20.0 - 1.0 / (2 * a) - 1.0 / (2 * b))  # accel, decel, cruise
    t_end = (mo.s_m.shape[0] - 1) * 0.05
    assert t_exact - 0.05 <= t_end <= t_exact + 0.6
    assert np.max(mo.v_m_s) <= 1.0 + 1e-12
    acc = np.diff(mo.v_m_s[:, 0]) / 0.05
    assert np.all(acc <= a + 1e-9) and np.all(acc >= -a - 1e-9)


@pytest.mark.parametrize("corner_rad", [0.7, 1.5, 2.5])
@pytest.mark.parametrize("tail_m", [0.05, 0.2, 2.0])
def test_a_corner_is_crossed_within_the_acceleration_limit(corner_rad: float, tail_m: float) -> None:
    # 2 m straight, a kink of corner_rad, then tail_m to the end (corners near the end
    # must not be rushed by the exact-stop rule); finite differences of the samples
    from covis.planning.paths import resample_polyline
    from covis.planning.timing import turn_caps

    poly = np.array([[0.0, 0.0], [2.0, 0.0],
                     [2.0 + tail_m * math.cos(corner_rad), tail_m * math.sin(corner_rad)]])
    xy = resample_polyline(poly, 0.01)
    xyz = np.column_stack([xy, np.ones(len(xy))])
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(xyz, axis=0), axis=1))]
    a_lat, a_t, b = 0.285, 0.38, 0.19
    caps = turn_caps(xyz, s, dt_s=0.05, a_lat_m_s2=a_lat, v_max_m_s=0.98)
    prof = PathProfile(s, xyz, admissible_speed(s, caps, decel_m_s2=b), np.zeros_like(s),
                       admissible_speed(s, caps, decel_m_s2=b, stop_at_end=False), b)
    mo = advance_jointly([prof], dt_s=0.05, accel_m_s2=a_t, window_rad=None, max_steps=20_000)
    assert mo.finished
    p = np.column_stack([np.interp(mo.s_m[:, 0], s, xyz[:, k]) for k in range(3)])
    acc = np.linalg.norm(p[2:] - 2 * p[1:-1] + p[:-2], axis=1) / 0.05**2
    assert acc.max() <= math.hypot(a_t, a_lat) + 1e-9


def test_adapter_passes_the_scenarios_fov_margin_over_its_options(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    from covis.mission.planner import DmtspnPlanner
    from covis.planning.scenario import PlannerOptions

    sc = random_scenario(np.random.default_rng(3), n_ugvs=1, n_mavs=2, n_regions=4, n_boxes=1)
    data = sc.model_dump(by_alias=True, exclude={"planner", "notes"})
    data["planner"] = {"fov_margin_rad": 0.07}
    seen = []

    def fake(self, scn, rng, t_start_s):  # type: ignore[no-untyped-def]
        seen.append(scn)
        raise RuntimeError("stop")

    monkeypatch.setattr(DmtspnPlanner, "_plan_scenario", fake)
    planner = DmtspnPlanner(options=PlannerOptions(fov_margin_rad=0.01, max_iterations=3))
    with pytest.raises(RuntimeError):
        planner.plan(data, rng=np.random.default_rng(0), t_start_s=0.0)
    assert seen[0].planner.fov_margin_rad == 0.07   # the scenario's key wins
    assert seen[0].planner.max_iterations == 3      # the options fill the rest


def test_altitude_profile_climbs_into_a_tube_whose_floor_jumps_up() -> None:
    """A wide tube [0.5, 1.85] m whose floor jumps to 1.65 m (a box below, as on the
    ±1 rad benchmark's seed 9): shrunk by a quarter of its width for the smoothing, the
    wide part caps the profile at 1.51 m and no slope-2 climb reaches the narrow part
    (the previous single try raised); the profile must stay in the tube, start at z0 and
    climb no steeper than the slope (checked on the samples against the tube itself)."""
    from covis.planning.paths import altitude_profile

    h = np.round(np.arange(0.0, 10.0 + 1e-9, 0.01), 9)
    lo = np.where(h < 5.65, 0.5, 1.65)
    hi = np.full_like(h, 1.85)
    z = altitude_profile(h, lo, hi, 0.8, slope=2.0)
    assert z[0] == pytest.approx(0.8)
    assert np.all(z >= lo - 1e-9) and np.all(z <= hi + 1e-9)
    assert float(np.max(np.abs(np.diff(z)) / 0.01)) <= 2.0 + 1e-6
    with pytest.raises(PlanningError):  # a floor above the ceiling has no profile
        altitude_profile(h, np.where(h < 5.0, 0.5, 2.0), hi, 0.8, slope=2.0)
