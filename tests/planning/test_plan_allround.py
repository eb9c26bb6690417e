"""Neighbourhoods all around the team: the bearing sweep plan, refused scenarios, the
adapter's typed drop. Plans are checked by the independent audit, not the planner."""

from __future__ import annotations

import math

import numpy as np
import pytest

from covis.errors import InputError
from covis.evaluation.plan_audit import audit_plan
from covis.planning.dmtspn import _park_config, plan_mission
from covis.planning.families import allround_scenario
from covis.planning.scenario import validate_scenario


@pytest.fixture(scope="module")
def allround():  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(1)
    sc = allround_scenario(rng, n_ugvs=1, n_mavs=2, n_regions=12)
    return sc, plan_mission(sc, rng=rng)


def test_family_draws_regions_all_around() -> None:
    rng = np.random.default_rng(4)
    sc = allround_scenario(rng, n_ugvs=2, n_mavs=3, n_regions=30)
    ugv = np.array([[u.x, u.y] for u in sc.ugvs])
    assert np.allclose(ugv, [[0.0, 0.0], [7.0, 0.0]])
    reg = sc.regions()
    d = np.hypot(reg[:, None, 0] - ugv[None, :, 0], reg[:, None, 1] - ugv[None, :, 1])
    assert np.all((d.min(axis=1) >= 5.0 - 1e-9) & (d.min(axis=1) <= 9.0 + 1e-9) | (d.max(axis=1) <= 9.0))
    b = np.arctan2(reg[:, 1], reg[:, 0])
    assert np.ptp(b) > math.pi  # not a sector in front
    starts = np.array([[m.x, m.y, m.altitude_m] for m in sc.mavs])
    gaps = np.linalg.norm(starts[:, None] - starts[None], axis=2) + np.eye(len(starts)) * 9
    assert gaps.min() >= 1.2


def test_plan_visits_regions_behind_the_ugv_and_passes_the_audit(allround) -> None:  # type: ignore[no-untyped-def]
    sc, plan = allround
    audit = audit_plan(plan, sc)
    assert audit.ok, audit.problems
    assert audit.min_separation_m >= 1.0
    assert audit.max_yaw_rate_rad_s <= 0.6 + 1e-9
    visited = sorted(v for m in plan.mavs for v in m.visits)
    assert visited == sorted(set(range(len(sc.neighborhoods))) - {s.index for s in plan.skipped})
    # the tracker really turned round: regions behind it were seen inside its FoV
    behind = [i for i, (x, _y, _r) in enumerate(sc.regions()) if x < 0]
    assert set(behind) & set(visited)
    yaw = np.unwrap(plan.ugvs[0].samples[:, 3])
    assert np.ptp(yaw) > math.pi / 2


def test_mavs_starting_too_close_are_refused_with_the_reason() -> None:
    rng = np.random.default_rng(2)
    sc = allround_scenario(rng, n_ugvs=1, n_mavs=2, n_regions=12)
    a = sc.mavs[0]
    close = sc.model_copy(update={"mavs": (a, a.model_copy(update={"id": "b", "x": a.x + 0.5}))})
    with pytest.raises(InputError, match="closer than the separation"):
        validate_scenario(close)
    behind = sc.model_copy(update={"mavs": (a.model_copy(update={"x": -a.x}),)})
    with pytest.raises(InputError, match="outside the horizontal FoV"):
        validate_scenario(behind)


def test_adapter_drops_the_region_named_by_the_typed_error(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    import covis.mission.planner as adapter
    from covis.planning.errors import UnreachableRegionError

    rng = np.random.default_rng(1)
    sc = allround_scenario(rng, n_ugvs=1, n_mavs=1, n_regions=4)
    data = sc.model_dump(mode="json", by_alias=True)
    seen: list[int] = []

    def fake_plan(scn, *, rng, constrained=True):  # type: ignore[no-untyped-def]
        seen.append(len(scn.neighborhoods))
        if len(scn.neighborhoods) == 4:
            raise UnreachableRegionError("no admissible path", region=2)
        assert [h.x for h in scn.neighborhoods] == [data["neighborhoods"][i]["x"] for i in (0, 1, 3)]
        raise RuntimeError("stop")  # the re-plan without region 2 was asked for

    monkeypatch.setattr(adapter, "plan_both", fake_plan)
    monkeypatch.setattr(adapter, "plan_mission", fake_plan)
    with pytest.raises(RuntimeError, match="stop"):
        adapter.DmtspnPlanner().plan(data, rng=np.random.default_rng(0), t_start_s=0.0)
    assert seen[-1] == 3 and set(seen[:-1]) == {4}


def test_adapter_reraises_with_the_region_index_of_the_missions_list(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    import covis.mission.planner as adapter
    from covis.planning.errors import UnreachableRegionError

    rng = np.random.default_rng(1)
    sc = allround_scenario(rng, n_ugvs=1, n_mavs=1, n_regions=5)
    data = sc.model_dump(mode="json", by_alias=True)
    xs = [h["x"] for h in data["neighborhoods"]]

    def fake_plan(scn, *, rng, constrained=True):  # type: ignore[no-untyped-def]
        # the first call names region 1 (of 5); the re-plan (regions 0, 2, 3, 4) names
        # its region 2, i.e. the mission's region 3
        if len(scn.neighborhoods) == 5:
            raise UnreachableRegionError("no admissible path", region=1)
        assert [h.x for h in scn.neighborhoods] == [xs[i] for i in (0, 2, 3, 4)]
        raise UnreachableRegionError("no admissible path", region=2)

    monkeypatch.setattr(adapter, "plan_both", fake_plan)
    monkeypatch.setattr(adapter, "plan_mission", fake_plan)
    with pytest.raises(UnreachableRegionError) as err:
        adapter.DmtspnPlanner(max_drops=1).plan(data, rng=np.random.default_rng(0), t_start_s=0.0)
    assert err.value.region == 3


def test_the_allround_demo_scene_is_planned_all_around_and_passes_the_audit() -> None:
    # examples/plan/allround.yaml: the simulator's 'allround' scene (one UGV, three MAVs,
    # blind spots behind boxes ahead, left, right and behind-left) as a planning scenario
    from pathlib import Path

    import yaml

    from covis.planning.scenario import parse_scenario

    path = Path(__file__).parents[2] / "examples" / "plan" / "allround.yaml"
    sc = parse_scenario(yaml.safe_load(path.read_text(encoding="utf-8")))
    b = np.arctan2(sc.regions()[:, 1], sc.regions()[:, 0])
    assert np.ptp(b) > 2 * sc.fov_h_rad  # far more bearing than the FoV
    plan = plan_mission(sc, rng=np.random.default_rng(0))
    audit = audit_plan(plan, sc)
    assert audit.ok, audit.problems
    assert audit.min_separation_m >= 1.0
    assert sorted(v for m in plan.mavs for v in m.visits) == list(range(len(sc.neighborhoods)))
    yaw = np.unwrap(plan.ugvs[0].samples[:, 3])
    assert np.ptp(yaw) > sc.fov_h_rad  # the UGV turned with its MAVs


def _straight_profile(a: np.ndarray, b: np.ndarray, step_m: float = 0.01):  # type: ignore[no-untyped-def]
    from covis.planning.timing import PathProfile, admissible_speed

    n = int(np.ceil(np.linalg.norm(b - a) / step_m)) + 1
    xyz = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(xyz, axis=0), axis=1))]
    caps = np.full(n, 0.98)
    decel = 0.2
    return PathProfile(s, xyz, admissible_speed(s, caps, decel_m_s2=decel),
                       np.arctan2(xyz[:, 1], xyz[:, 0]),
                       admissible_speed(s, caps, decel_m_s2=decel, stop_at_end=False), decel)


def test_priority_timing_lets_the_first_ranked_mav_through_a_crossing_and_keeps_them_apart() -> None:
    from covis.planning.timing import advance_jointly

    # two straight paths crossing at right angles at (5, 0), both MAVs 3 m before it
    p0 = _straight_profile(np.array([2.0, 0.0, 1.0]), np.array([9.0, 0.0, 1.0]))
    p1 = _straight_profile(np.array([5.0, -3.0, 1.0]), np.array([5.0, 4.0, 1.0]))
    dt = 0.05
    motion = advance_jointly([p0, p1], dt_s=dt, accel_m_s2=0.38, window_rad=None,
                             max_steps=4000, separation_m=1.0, priority=[1, 0])
    assert motion.finished
    pos = [np.column_stack([np.interp(motion.s_m[:, k], p.s_m, p.xyz[:, j]) for j in range(3)])
           for k, p in enumerate((p0, p1))]
    dist = np.linalg.norm(pos[0] - pos[1], axis=1)
    assert dist.min() >= 1.0  # separation at every sample (the motion is straight between them)
    # the first-ranked MAV (1) crosses first: it is past the crossing before MAV 0 gets there
    t_cross = [int(np.argmax(pos[0][:, 0] >= 5.0)), int(np.argmax(pos[1][:, 1] >= 0.0))]
    assert t_cross[1] < t_cross[0]
    # ... unhindered: it arrives no later than flying alone (trapezoid, 7 m at 0.98 m/s)
    arrive_1 = int(np.argmax(motion.s_m[:, 1] >= p1.length_m)) * dt
    assert arrive_1 <= 7.0 / 0.98 + 0.98 / 0.2 + 1.0


def test_a_start_a_hair_above_the_sampled_tube_is_admitted_by_the_exact_bound() -> None:
    from covis.planning.prepare import _start_admissible, _tube

    rng = np.random.default_rng(3)
    sc = allround_scenario(rng, n_ugvs=1, n_mavs=2, n_regions=12)
    sc = sc.model_copy(update={"obstacles": ()})
    tube = _tube(sc, 0)
    x, y = 2.6, 0.0
    half = sc.fov_v_rad / 2.0 - sc.planner.fov_margin_rad
    z_top = 0.4 + x * math.tan(half)  # closed form: the highest altitude in view at 2.6 m
    _lo, hi = tube.bounds(np.array([[x, y]]))
    assert hi[0] < z_top  # the 5 cm grid stops below the exact bound
    assert _start_admissible(sc, tube, x, y, 0.5 * (hi[0] + z_top))
    assert not _start_admissible(sc, tube, x, y, z_top + 0.01)


def test_a_tracker_whose_mavs_blocked_each_other_is_planned_and_passes_the_audit() -> None:
    # family seed 10 (2 UGVs, 4 MAVs, 17 regions): every sweep of ugv2's two MAVs came
    # to a standstill before the priority re-timing and the follow-the-leader fallback
    from covis.planning.families import draw_allround

    rng = np.random.default_rng(10)
    counts, sc = draw_allround(rng)
    assert counts == (2, 4, 17)
    plan = plan_mission(sc, rng=rng)
    audit = audit_plan(plan, sc)
    assert audit.ok, audit.problems
    assert audit.min_separation_m >= 1.0


def _assert_planned_and_audited(sc, rng) -> None:  # type: ignore[no-untyped-def]
    """A plan of ``sc`` passes the independent audit, MAVs >= 1 m apart, and visits every
    region it does not skip."""
    plan = plan_mission(sc, rng=rng)
    audit = audit_plan(plan, sc)
    assert audit.ok, audit.problems
    assert audit.min_separation_m >= 1.0
    visited = sorted(v for m in plan.mavs for v in m.visits)
    assert visited == sorted(set(range(len(sc.neighborhoods))) - {s.index for s in plan.skipped})


def test_regions_beyond_the_fov_on_both_sides_are_planned_with_a_gather_phase() -> None:
    # the +-1 rad benchmark's seed 1: three MAVs within 0.94 rad of each other, regions
    # from -1.0 to 0.93 rad (more than the 1.51 rad window): no MAV can start its sweep
    # within the window of the others; the formation first turns to the start of the
    # sweep (a gather phase), then sweeps the regions
    from covis.planning.scenario import random_scenario

    rng = np.random.default_rng(1)
    n_u = int(rng.integers(1, 3))
    n_m = int(rng.integers(max(2, n_u), 5))
    n_r = int(rng.integers(10, 41))
    n_b = int(rng.integers(2, 6))
    sc = random_scenario(rng, n_ugvs=n_u, n_mavs=n_m, n_regions=n_r, n_boxes=n_b)
    b = np.arctan2(sc.regions()[:, 1], sc.regions()[:, 0])
    assert np.ptp(b) > sc.fov_h_rad  # the case: regions span more than the FoV
    _assert_planned_and_audited(sc, rng)


def test_regions_are_balanced_over_trackers_with_unequal_mav_counts(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    # two UGVs, three MAVs (two on ugv1, one on ugv2): the nearest tracker gives ugv2's
    # single MAV 9 of the 12 regions; balanced per MAV, some move to ugv1's two MAVs
    import covis.planning.prepare as prepare

    seen: list[tuple[dict[int, int], dict[int, int], dict[int, tuple[float, float, float]]]] = []
    original = prepare._balance

    def spy(scenario, grids, tracker_of, disks, assign, min_r):  # type: ignore[no-untyped-def]
        before = dict(assign)
        original(scenario, grids, tracker_of, disks, assign, min_r)
        seen.append((before, dict(assign), dict(disks)))

    monkeypatch.setattr(prepare, "_balance", spy)
    rng = np.random.default_rng(4)
    sc = allround_scenario(rng, n_ugvs=2, n_mavs=3, n_regions=12)
    prep = prepare._prepare(sc)
    assert [len(tr.mavs) for tr in prep.trackers] == [2, 1]
    before, after, disks = seen[0]
    count = [[sum(1 for t in a.values() if t == u) for u in (0, 1)] for a in (before, after)]
    assert count[0] == [3, 9]
    load = [max(c[0] / 2, c[1] / 1) for c in count]
    assert count[1][1] < 9 and load[1] < load[0]
    assert sorted(after) == sorted(before)  # every region still has exactly one tracker
    for i, u in after.items():
        x, y, r = disks[i]
        nb = sc.neighborhoods[i]
        # the disk a moved region is visited in lies inside the neighbourhood ...
        assert math.hypot(x - nb.x, y - nb.y) + r <= nb.radius + 1e-9
        # ... and the moved region is at most 3 m farther from its new UGV
        if u != before[i]:
            d_new = math.hypot(nb.x - sc.ugvs[u].x, nb.y - sc.ugvs[u].y)
            d_old = math.hypot(nb.x - sc.ugvs[before[i]].x, nb.y - sc.ugvs[before[i]].y)
            assert d_new <= d_old + 3.0 + 1e-9


def test_a_mav_starting_beside_a_first_ranked_path_leaves_it_instead_of_blocking_it() -> None:
    # MAV 1 starts 0.5 m beside MAV 0's straight path (within the 1 m separation) and flies
    # away from it; ranked after MAV 0 it used to stop there after its first step (every
    # option "in the way"), so that neither could move: it may now move as long as it comes
    # no closer to that path
    from covis.planning.timing import advance_jointly

    p0 = _straight_profile(np.array([2.0, 0.0, 1.0]), np.array([9.0, 0.0, 1.0]))
    p1 = _straight_profile(np.array([3.5, 0.5, 1.0]), np.array([3.5, 5.0, 1.0]))
    motion = advance_jointly([p0, p1], dt_s=0.05, accel_m_s2=0.38, window_rad=None,
                             max_steps=4000, separation_m=1.0, priority=[0, 1])
    assert motion.finished
    # positions on the two straight lines (closed form), densely between the samples
    t = np.linspace(0.0, motion.s_m.shape[0] - 1, 20 * motion.s_m.shape[0])
    s = np.column_stack([np.interp(t, np.arange(motion.s_m.shape[0]), motion.s_m[:, k]) for k in range(2)])
    a = np.column_stack([2.0 + s[:, 0], np.zeros_like(t)])
    b = np.column_stack([np.full_like(t, 3.5), 0.5 + s[:, 1]])
    assert np.linalg.norm(a - b, axis=1).min() >= 1.0
    assert s[-1, 0] == pytest.approx(7.0) and s[-1, 1] == pytest.approx(4.5)


def test_free_heading_leaves_toward_the_first_region_and_is_off_by_default() -> None:
    """``PlannerOptions.free_heading``: off (the default) the MAV leaves its start along
    the bearing from its tracker (the heading the planner assumes); on, it leaves straight
    toward its first region (the ray of its first displacement passes through that disk).
    Both plans pass the audit."""
    rng = np.random.default_rng(3)
    sc = allround_scenario(rng, n_ugvs=1, n_mavs=1, n_regions=4)
    assert sc.planner.free_heading  # the family turns it on
    mav, ugv = sc.mavs[0], sc.ugvs[0]
    radial = math.atan2(mav.y - ugv.y, mav.x - ugv.x)
    for free in (False, True):
        scn = sc.model_copy(update={"planner": sc.planner.model_copy(update={"free_heading": free})})
        plan = plan_mission(scn, rng=np.random.default_rng(0))
        assert audit_plan(plan, scn).ok
        xy = plan.mavs[0].samples[:, 1:3]
        moved = np.flatnonzero(np.hypot(*(xy - xy[0]).T) > 0.03)[0]
        d = xy[moved] - xy[0]
        heading = math.atan2(d[1], d[0])
        if not free:
            assert abs(math.remainder(heading - radial, 2.0 * math.pi)) < 0.1
            continue
        nb = scn.neighborhoods[plan.mavs[0].visits[0]]
        c = np.array([nb.x - xy[0, 0], nb.y - xy[0, 1]])
        u = d / np.linalg.norm(d)
        assert float(c @ u) > 0.0 and abs(float(c[0] * u[1] - c[1] * u[0])) < nb.radius
        assert abs(math.remainder(heading - radial, 2.0 * math.pi)) > 0.1  # a different start


def test_other_trackers_starts_are_kept_out_of_a_trackers_tube_but_not_its_own() -> None:
    from covis.planning.prepare import _tube

    rng = np.random.default_rng(5)
    sc = allround_scenario(rng, n_ugvs=2, n_mavs=2, n_regions=12)
    sc = sc.model_copy(update={"obstacles": ()})
    tracker_of = np.array([0, 1])
    plain, kept = _tube(sc, 0), _tube(sc, 0, tracker_of)
    own, other = sc.mavs[0], sc.mavs[1]
    gap = math.hypot(own.x - other.x, own.y - other.y)
    radius = min(sc.planner.min_separation_m + 0.3, gap - 0.15)
    ang = np.linspace(0.0, 2.0 * math.pi, 16, endpoint=False)
    ring = np.column_stack([np.cos(ang), np.sin(ang)])
    inside = np.array([other.x, other.y]) + 0.98 * radius * ring
    outside = np.array([other.x, other.y]) + 1.02 * radius * ring
    assert np.all(np.isfinite(plain.bounds(inside)[0]))
    assert np.all(np.isnan(kept.bounds(inside)[0]))  # no altitude within the keep-out
    lo_p, hi_p = plain.bounds(outside)
    lo_k, hi_k = kept.bounds(outside)
    assert np.array_equal(lo_p, lo_k, equal_nan=True) and np.array_equal(hi_p, hi_k, equal_nan=True)
    assert np.isfinite(kept.bounds(np.array([[own.x, own.y]]))[0][0])  # its own start stays


def _line_motion(u: int, a: tuple[float, float], b: tuple[float, float]):  # type: ignore[no-untyped-def]
    """A one-MAV tracker motion flying the straight line a -> b at 1 m/s (for the order rule)."""
    from covis.planning.dmtspn import _TrackerMotion
    from covis.planning.prepare import _Tracker
    from covis.planning.timing import PathProfile
    from covis.planning.tours import _Built

    n = 101
    xyz = np.column_stack([np.linspace(a[0], b[0], n), np.linspace(a[1], b[1], n), np.ones(n)])
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(xyz, axis=0), axis=1))]
    prof = PathProfile(s, xyz, np.ones(n), np.zeros(n), np.ones(n), 0.2)
    t = np.arange(0.0, s[-1] + 0.05, 0.05)
    hist = np.minimum(t, s[-1])[:, None]
    tracker = _Tracker(u, (u,), None, None, (), ((),))  # type: ignore[arg-type]
    return _TrackerMotion(tracker, [_Built(prof, np.zeros(n), ())], hist, np.ones_like(hist),
                          np.zeros(t.size))


def test_a_tracker_whose_path_passes_anothers_start_is_ordered_after_it() -> None:
    from covis.planning.dmtspn import _clear_of, _tracker_orders

    sc = allround_scenario(np.random.default_rng(5), n_ugvs=2, n_mavs=2, n_regions=12)
    # tracker 0 flies past tracker 1's start (0.9 m off) and ends 1.0 m from tracker 1's
    # path; tracker 1 flies away from its start, nowhere near tracker 0's start or end
    a = _line_motion(0, (3.0, 0.0), (10.0, 0.0))
    b = _line_motion(1, (9.0, 0.9), (9.0, 8.0))
    assert _tracker_orders(sc, [a, b], 1.0)[0] == (1, 0)
    # the other way round: tracker 1 is the one passing tracker 0's start
    assert _tracker_orders(sc, [b, a], 1.0)[0] == (0, 1)
    # at t = 0 the two MAVs are 6.06 m apart; tracker 0 reaches (9, 0) at 6 s while
    # tracker 1 is 6 m up its line: they never come within 1 m, so no re-timing is needed
    assert _clear_of([a, b], [], 1.0)
    late = _line_motion(1, (9.0, 8.0), (9.6, 0.6))  # ends 0.72 m from where tracker 0 hovers
    assert not _clear_of([a, late], [], 1.0)


def test_trackers_whose_mavs_cross_each_others_paths_are_coordinated_and_pass_the_audit() -> None:
    # 2 UGVs / 4 MAVs / 16 regions (family seed 0): planned alone, MAVs of the two
    # trackers come within the separation of each other; coordinated (parks, start
    # delays), the plan keeps them apart at every instant by the independent audit
    from covis.planning import dmtspn
    from covis.planning.prepare import _prepare

    rng = np.random.default_rng(0)
    sc = allround_scenario(rng, n_ugvs=2, n_mavs=4, n_regions=16)
    state = rng.bit_generator.state
    prep = _prepare(sc, free_space=False)
    alone = [dmtspn._solve_tracker(sc, prep, tr, rng, True, 0.05) for tr in prep.trackers]
    assert not dmtspn._clear_of(alone, [], sc.planner.min_separation_m)  # the case
    rng.bit_generator.state = state
    _assert_planned_and_audited(sc, rng)


def test_a_mav_with_no_visit_is_parked_from_where_it_stands() -> None:
    # closed form: MAV 0 stands 3 m east of ugv1, the others 5 m out: it parks 1.5 m
    # toward the UGV, facing it (an arrived MAV with no region used to be an IndexError)
    sc = allround_scenario(np.random.default_rng(4), n_ugvs=2, n_mavs=3, n_regions=30)
    u = sc.ugvs[1]
    positions = np.array([[u.x + 3.0, u.y, 1.0], [u.x, u.y + 5.0, 1.0], [u.x - 5.0, u.y, 1.0]])
    row = _park_config(sc, 1, np.zeros((0, 5)), positions, 0)
    assert row.shape == (5,)
    assert np.allclose(row[:2], [u.x + 1.5, u.y])
    assert math.isclose(abs(row[2]), math.pi)
    assert np.all(row[3:] == -1.0)
