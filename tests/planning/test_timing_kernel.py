"""The compiled joint timing (``advance_jointly``) against its pure-Python reference
(``advance_jointly_python``): the same histories, bit for bit, and the same errors, on
small cases that exercise the window (pairwise with the look-ahead, and the sweep), the
MAV-MAV separation, the priority yield and another tracker's occupancy; and the
compiled start-delay search of the trackers' coordination against a brute force."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from covis.errors import PlanningError
from covis.planning.timing import (
    Occupancy,
    PathProfile,
    admissible_speed,
    advance_jointly,
    advance_jointly_python,
)


def _profile(points: list[tuple[float, float, float]], step_m: float = 0.01) -> PathProfile:
    pts = np.asarray(points, dtype=np.float64)
    seg = []
    for a, b in itertools.pairwise(pts):
        n = max(int(np.ceil(np.linalg.norm(b - a) / step_m)), 1)
        seg.append(a + np.linspace(0.0, 1.0, n, endpoint=False)[:, None] * (b - a))
    xyz = np.vstack([*seg, pts[-1:]])
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(xyz, axis=0), axis=1))]
    caps = np.full(s.shape[0], 0.95)
    caps[np.argmin(np.abs(s - 0.5 * s[-1]))] = 0.2  # a slow point half-way
    decel = 0.3
    return PathProfile(s, xyz, admissible_speed(s, caps, decel_m_s2=decel),
                       np.unwrap(np.arctan2(xyz[:, 1], xyz[:, 0])),
                       admissible_speed(s, caps, decel_m_s2=decel, stop_at_end=False), decel)


def _arc(radius_m: float, b0: float, b1: float) -> list[tuple[float, float, float]]:
    return [(radius_m * np.cos(b), radius_m * np.sin(b), 1.0) for b in np.linspace(b0, b1, 12)]


def _run(fn, paths, **kw):  # type: ignore[no-untyped-def]
    try:
        return fn(paths, dt_s=0.05, accel_m_s2=0.38, **kw)
    except PlanningError as exc:
        return (type(exc).__name__, str(exc), getattr(exc, "finished", None))


CASES = {
    # two MAVs on arcs around the tracker at the origin, one at a time in the window
    # (the first must wait: its end is 1.77 rad from the second's start)
    "window": dict(paths=[[(3.0, 0.0, 1.0), (1.0, 3.7, 1.0)],
                          [(3.0, -1.5, 1.0), (4.0, 1.0, 1.2)]],
                   window_rad=1.2, max_steps=3000),
    # three MAVs sweeping counter-clockwise together on arcs 1.5 m apart
    "sweep": dict(paths=[_arc(3.0, -0.3, 1.2), _arc(4.5, 0.0, 1.5), _arc(6.0, 0.2, 1.4)],
                  window_rad=1.3, max_steps=3000, sweep_sign=1, separation_m=1.0),
    # a crossing, the second MAV ranked first
    "priority": dict(paths=[[(2.0, 0.0, 1.0), (9.0, 0.0, 1.0)],
                            [(5.0, -3.0, 1.0), (5.0, 4.0, 1.0)]],
                     window_rad=None, max_steps=4000, separation_m=1.0, priority=[1, 0]),
    # the second-ranked MAV starts beside the first one's path and leaves it
    "priority-leave": dict(paths=[[(2.0, 0.0, 1.0), (9.0, 0.0, 1.0)],
                                  [(3.5, 0.5, 1.0), (3.5, 5.0, 1.0)]],
                           window_rad=None, max_steps=4000, separation_m=1.0, priority=[0, 1]),
    # the inner MAV is faster in bearing and would overtake the outer one: kept behind it
    "ordered": dict(paths=[_arc(6.0, 0.3, 1.5), _arc(2.5, -0.2, 1.3)],
                    window_rad=1.4, max_steps=3000, sweep_sign=1, separation_m=1.0,
                    bearing_order=[0, 1], order_gap_rad=0.3),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_compiled_timing_equals_the_python_reference(name: str) -> None:
    case = dict(CASES[name])
    paths = [_profile(p) for p in case.pop("paths")]
    ref = _run(advance_jointly_python, paths, **case)
    got = _run(advance_jointly, paths, **case)
    assert not isinstance(ref, tuple), ref  # the cases are feasible
    assert not isinstance(got, tuple), got
    assert ref.finished and got.finished
    assert np.array_equal(ref.s_m, got.s_m) and np.array_equal(ref.v_m_s, got.v_m_s)


def test_compiled_timing_waits_for_another_trackers_mav_like_the_reference() -> None:
    # another tracker's MAV flies across the path (and hovers far away afterwards)
    mine = [_profile([(2.0, 0.0, 1.0), (8.0, 0.0, 1.0)])]
    other = np.column_stack([np.full(400, 5.0), np.linspace(-4.0, 12.0, 400), np.ones(400)])
    occ = Occupancy((-2.0, -6.0, 12.0, 14.0), 1.0)
    occ.add(other)
    kw = dict(window_rad=None, max_steps=4000, separation_m=1.0, occupancy=occ)
    ref = _run(advance_jointly_python, mine, **kw)
    got = _run(advance_jointly, mine, **kw)
    assert not isinstance(ref, tuple), ref
    assert np.array_equal(ref.s_m, got.s_m) and np.array_equal(ref.v_m_s, got.v_m_s)
    # it really waited: the crossing point x = 5 is passed only after the other left it
    pos_x = np.interp(got.s_m[:, 0], mine[0].s_m, mine[0].xyz[:, 0])
    near = np.flatnonzero(np.abs(other[:, 1]) < 1.5)
    assert np.argmax(pos_x >= 4.0) > near.min()


def test_compiled_timing_refuses_like_the_reference() -> None:
    # two MAVs on opposite sides of the tracker: no order keeps them in one window
    paths = [_profile([(3.0, 0.0, 1.0), (3.0, 1.0, 1.0)]),
             _profile([(-3.0, 0.0, 1.0), (-3.0, 1.0, 1.0)])]
    kw = dict(window_rad=1.0, max_steps=2000)
    ref = _run(advance_jointly_python, paths, **kw)
    got = _run(advance_jointly, paths, **kw)
    assert isinstance(ref, tuple) and ref == got
    # and too few steps to arrive: the step limit, from both
    paths = [_profile([(3.0, 0.0, 1.0), (3.0, 2.0, 1.0)])]
    ref = _run(advance_jointly_python, paths, window_rad=1.0, max_steps=30)
    got = _run(advance_jointly, paths, window_rad=1.0, max_steps=30)
    assert isinstance(ref, tuple) and ref == got and "step limit" in ref[1]


def test_bearing_order_keeps_the_mavs_apart_in_bearing_until_the_leader_arrives() -> None:
    case = dict(CASES["ordered"])
    paths = [_profile(p) for p in case.pop("paths")]
    gap = case["order_gap_rad"]
    got = _run(advance_jointly, paths, **case)
    assert not isinstance(got, tuple), got
    bear = np.column_stack([np.interp(got.s_m[:, j], p.s_m, p.bearing_rad)
                            for j, p in enumerate(paths)])
    lead_done = np.flatnonzero(got.s_m[:, 0] >= paths[0].length_m)[0]
    # from the start (0.5 rad apart) until the leader arrives, the inner MAV stays at
    # least the gap (less one 0.05 s step of its bearing rate) behind the leader
    behind = bear[:lead_done, 0] - bear[:lead_done, 1]
    assert behind.min() >= gap - 0.02
    # and it was held back: without the order it passes the leader's bearing
    free = _run(advance_jointly, paths, **{k: v for k, v in case.items()
                                           if k not in ("bearing_order", "order_gap_rad")})
    assert not isinstance(free, tuple), free
    bear_free = np.column_stack([np.interp(free.s_m[:, j], p.s_m, p.bearing_rad)
                                 for j, p in enumerate(paths)])
    assert (bear_free[:, 1] > bear_free[:, 0]).any()  # overtakes
    # both reach their ends
    assert got.finished and np.allclose(got.s_m[-1], [p.length_m for p in paths])


def _first_clear_delay_brute(own: list[np.ndarray], others: list[np.ndarray], step: int,
                             min_dist: float) -> int:
    """Every delay in turn, every trajectory padded to a common length (held at its
    start for the delay, at its end after it), all distances at once."""
    horizon = max(p.shape[0] for p in others)
    for delay in range(0, horizon + step, step):
        t_n = max(horizon, delay + max(p.shape[0] for p in own))

        def pad(p: np.ndarray, d: int, t_n: int = t_n) -> np.ndarray:
            return np.vstack([np.repeat(p[:1], d, axis=0), p,
                              np.repeat(p[-1:], t_n - d - p.shape[0], axis=0)])

        if all(np.linalg.norm(pad(a, delay) - pad(b, 0), axis=1).min() >= min_dist
               for a in own for b in others):
            return delay
    return -1


def test_first_clear_delay_matches_the_brute_force() -> None:
    from covis.planning._timing_jit import first_clear_delay

    rng = np.random.default_rng(12)
    found = {True: 0, False: 0}
    for _ in range(60):
        def walk(n: int, start: np.ndarray) -> np.ndarray:
            return start + np.cumsum(rng.normal(0.0, 0.05, (n, 3)), axis=0)

        own = [walk(int(rng.integers(5, 200)), rng.uniform(-3.0, 3.0, 3))
               for _ in range(int(rng.integers(1, 4)))]
        others = [walk(int(rng.integers(5, 200)), rng.uniform(-3.0, 3.0, 3))
                  for _ in range(int(rng.integers(1, 4)))]

        def joined(ps: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
            return np.vstack(ps), np.r_[0, np.cumsum([p.shape[0] for p in ps])].astype(np.int64)

        min_dist = float(rng.uniform(0.5, 2.0))
        step = int(rng.integers(1, 12))
        got = first_clear_delay(*joined(own), *joined(others), step, min_dist)
        assert got == _first_clear_delay_brute(own, others, step, min_dist)
        found[got >= 0] += 1
    assert found[True] and found[False]  # both outcomes occur
