"""LoS/FoV-constrained multi-MAV planning (the DMTSPN of Algorithm 2) and its baseline.

Formulation (default of the design): UGVs stay in place and only turn (yaw-rate
limit); every MAV has one tracker UGV and must stay, at every instant, inside the
tracker's horizontal FoV (bearing within yaw(t) +- fov_h/2), inside its vertical FoV
(elevation from the lidar within +- fov_v/2), in line of sight of the lidar (segment
clear of every box) and out of every box, with speed <= max and |acceleration| <= max.
MAV paths are *open*: a MAV's mission ends at its last neighbourhood (it hovers there).
The makespan is the time at which the last MAV arrives.

Steps of ``plan_mission`` (one named call each):
1. ``validate_scenario``: the formulation's assumptions (neighbourhoods beyond the UGVs'
   hull, enough neighbourhoods, every MAV starting in some UGV's FoV...).
2. ``assign_trackers``: one tracker per MAV (linear assignment, then nearest).
3. Observable part of each neighbourhood: the largest sub-disk of cells that some
   altitude sees from the tracker's lidar in LoS and vertical FoV and that is reachable
   from the MAVs' starts; none -> the neighbourhood is skipped with the reason.
4. ``sector_assignment``: contiguous bearing sectors per MAV, improved while the
   estimated makespan improves.
5. Tours per MAV: the DTSPN path (``solve_dtspn``, open from the MAV's start), the
   bearing sweeps (all MAVs counter-clockwise / clockwise / converging to the middle)
   and, as an alternative to the sectors, radial bands swept by all MAVs in the same
   direction (they then move through the bearings together); legs are Dubins paths,
   replaced by grid detours where they would cross a box or a LoS shadow; altitude is
   chosen inside the admissible tube along the path.
6. ``advance_jointly``: all MAVs of a tracker are timed together (MAVs wait for each
   other so their bearings fit in fov_h - 2 margin); the tracker first turns to the
   middle of its MAVs' bearings, then follows it. The candidate with the smallest
   makespan is kept. Closed tours (back to each MAV's start) are tried only when no
   open candidate can be timed: waiting MAVs then wait near the tracker's heading.
7. ``check_plan`` (``covis.planning.checker``) evaluates every sample independently; a constrained plan with any
   violation raises ``PlanningError`` (never a plan that silently violates).

The baseline (``constrained=False``) is the same DMTSPN without LoS/FoV: same
assignment and neighbourhoods, shortest tour per MAV, each MAV flying as fast as its
limits allow; its tracker turns toward the MAVs' mean bearing at its maximum rate.
"""

from __future__ import annotations

import itertools
import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from covis.errors import PlanningError
from covis.planning.assignment import sector_assignment
from covis.planning.checker import check_plan
from covis.planning.errors import UnreachableRegionError
from covis.planning.paths import fixed_order_configs
from covis.planning.prepare import (
    _aim,
    _bounds,
    _est_time,
    _order_length,
    _prepare,
    _Prepared,
    _start_config,
    _Tracker,
)
from covis.planning.results import MavTrajectory, MissionPlan, PlanPair, UgvTrajectory
from covis.planning.scenario import PlanningScenario, UgvStart
from covis.planning.timing import (
    BlockedError,
    JointMotion,
    Occupancy,
    PathProfile,
    _completion_exists,
    advance_jointly,
)
from covis.planning.tours import (
    _ACCEL_MARGIN,
    GATHER,
    _as_targets,
    _build_path,
    _Built,
    _Cand,
    _closed_dtspn,
    _follow_candidates,
    _gather_candidates,
    _sweep_candidates,
    _tail_candidates,
    _tracker_candidates,
    _truncate_followers,
)
from covis.planning.visibility import bearing_rad, wrap_angle

__all__ = ["plan_both", "plan_mission"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)  # holds arrays: identity equality
class _TrackerMotion:
    tracker: _Tracker
    built: list[_Built]
    s: np.ndarray        # (T, K)
    v: np.ndarray        # (T, K)
    yaw: np.ndarray      # (T,) tracker yaw
    choice: tuple[str, _Cand, int] | None = None  # the candidate timed (name, tours, sign)


CLOSED_DTSPN = "dtspn+return"


def _candidates(scenario: PlanningScenario, prep: _Prepared, tr: _Tracker,
                rng: np.random.Generator, constrained: bool
                ) -> list[tuple[str, _Cand | None, int]]:
    """All tour candidates of a tracker with the sweep sign each is timed with (0: the
    "one at a time" look-ahead); the bearing sweeps come before the closed tours. The
    closed DTSPN tours (``None``: a fallback that costs a DTSPN solve per MAV) are
    solved by ``_solve_tracker`` only when reached."""
    plain: list[tuple[str, _Cand | None, int]] = [
        (name, cand, 0) for name, cand in _tracker_candidates(scenario, prep, tr, rng, constrained)]
    if not constrained:
        return plain
    first_closed = next((i for i, c in enumerate(plain) if c[0].endswith("+return")), len(plain))
    return (plain[:first_closed] + list(_sweep_candidates(scenario, prep, tr))
            + list(_gather_candidates(scenario, prep, tr)) + [(CLOSED_DTSPN, None, 0)]
            + plain[first_closed:] + list(_tail_candidates(scenario, prep, tr))
            + list(_follow_candidates(scenario, prep, tr)))


def _free_heading(scenario: PlanningScenario, m: int) -> bool:
    """MAV m leaves toward its first configuration (``PlannerOptions.free_heading``)."""
    return scenario.planner.free_heading and scenario.mavs[m].yaw is None


def _fallback(name: str) -> bool:
    """Closed tours, sweeps with tails and the follow-the-leader sweep: tried only when
    no other candidate can be timed."""
    return name.endswith(("+return", "+tail")) or name.startswith("follow-")


def _faster(best: _TrackerMotion | None, tr: _Tracker, choice: tuple[str, _Cand, int],
            built: list[_Built], s_m: np.ndarray, v_m_s: np.ndarray, ugv: UgvStart, dt_s: float,
            constrained: bool, hold: int) -> _TrackerMotion:
    """The candidate just timed (its tracker yaw computed) if it is faster than ``best``,
    else ``best`` (a tie keeps ``best``)."""
    log.debug("tracker %s candidate %s: %.2f s", ugv.id, choice[0], s_m.shape[0] * dt_s)
    if best is not None and s_m.shape[0] >= best.s.shape[0]:
        return best
    yaw = _tracker_yaw(s_m, built, ugv.yaw, ugv.max_yaw_rate_rad_s, dt_s, constrained, hold)
    return _TrackerMotion(tr, built, s_m, v_m_s, yaw, (choice[0], list(choice[1]), choice[2]))


def _solve_tracker(scenario: PlanningScenario, prep: _Prepared, tr: _Tracker,
                   rng: np.random.Generator, constrained: bool, dt_s: float,
                   occupancy: Occupancy | None = None,
                   only: tuple[str, _Cand, int] | None = None) -> _TrackerMotion:
    """The fastest candidate of the tracker that can be timed (``only``: that one
    candidate), kept clear of ``occupancy``."""
    lim = scenario.limits
    ugv = scenario.ugvs[tr.index]
    opt = scenario.planner
    window = scenario.fov_h_rad - 2.0 * opt.fov_margin_rad
    a_t = 0.8 * _ACCEL_MARGIN * lim.max_accel_m_s2
    best: _TrackerMotion | None = None
    errors: list[str] = []
    blamed: int | None = None  # the first region a candidate could not reach
    sep = opt.min_separation_m if constrained and opt.min_separation_m > 0 else None
    cands: list[tuple[str, _Cand | None, int]] = (
        [only] if only is not None else _candidates(scenario, prep, tr, rng, constrained))
    for lb_s, name, cand, sign in _ranked(scenario, tr, cands):
        if _fallback(name) and best is not None:
            break  # the fallbacks only when no other candidate can be timed
        if best is not None and lb_s >= best.s.shape[0] * dt_s:
            continue  # cannot beat the best candidate (lower bound)
        if cand is None:
            cand = _closed_dtspn(scenario, prep, tr, rng)
        if name.startswith("gather-"):
            try:
                g_motion, g_built, g_hold = _time_gather(
                    scenario, tr, cand, name, sign, dt_s=dt_s, accel_m_s2=a_t, window_rad=window,
                    separation_m=sep, occupancy=occupancy,
                    best_steps=None if best is None else best.s.shape[0])
            except PlanningError as exc:
                errors.append(str(exc))
                log.debug("tracker %s candidate %s failed: %s", ugv.id, name, exc)
                continue
            best = _faster(best, tr, (name, cand, sign), g_built, g_motion.s_m, g_motion.v_m_s,
                           ugv, dt_s, constrained, g_hold)
            continue
        if constrained and not _may_start(scenario, tr, cand, sign, window):
            errors.append("no order in which the MAVs, one at a time, stay inside the FoV window"
                          if not sign else
                          "the MAVs' sweeps do not start within the FoV window of each other")
            continue
        hold = 0
        staged = False
        try:
            cand = list(cand)
            build = [True] * len(cand)
            built: list[_Built] = []
            for _park in range(len(cand) + 1):
                built = [
                    _build_path(scenario, _start_config(scenario, m, tr.index),
                                scenario.mavs[m].altitude_m, order, conf,
                                tr.grid if constrained else prep.free_grids[scenario.mavs[m].altitude_m],
                                tr.tube if constrained else prep.free_tubes[scenario.mavs[m].altitude_m],
                                (ugv.x, ugv.y, ugv.yaw),
                                ugv.max_yaw_rate_rad_s if constrained else None, dt_s,
                                free_heading=_free_heading(scenario, m))
                    if build[q] else built[q]
                    for q, (m, (order, conf)) in enumerate(zip(tr.mavs, cand, strict=True))
                ]
                build = [False] * len(cand)
                if name.startswith("follow-"):
                    built = _truncate_followers(built, sign, opt.min_separation_m)
                profiles = [b.profile for b in built]
                longest = max(p.length_m for p in profiles)
                if best is not None and longest / lim.max_speed_m_s >= best.s.shape[0] * dt_s:
                    raise PlanningError("cannot beat the best candidate (path too long)")
                est = sum(_est_time(p.length_m, lim.max_speed_m_s, lim.max_accel_m_s2)
                          for p in profiles)
                max_steps = int(20.0 * (est + 10.0) / dt_s) + 100
                if best is not None:  # a candidate only counts if it is faster
                    max_steps = min(max_steps, best.s.shape[0])
                if not constrained:
                    motion = advance_jointly(profiles, dt_s=dt_s, accel_m_s2=a_t, window_rad=None,
                                             max_steps=max_steps)
                    break
                rel0 = np.array([p.bearing_rad[0] for p in profiles])
                mid0 = 0.5 * float(rel0.max() + rel0.min())
                rate = 0.95 * ugv.max_yaw_rate_rad_s
                hold = math.ceil(abs(mid0) / (rate * dt_s) - 1e-9)
                try:
                    motion = _time_sweep(profiles, built, name, sign, dt_s=dt_s, accel_m_s2=a_t,
                                         window_rad=window, max_steps=max_steps,
                                         hold_steps=hold, separation_m=sep, occupancy=occupancy)
                    break
                except BlockedError as exc:
                    if not sign or name.startswith("follow-"):
                        raise
                    if not exc.finished:
                        # nobody arrived: the MAVs starting in the others' way step aside
                        # first (once), to a waiting point off the others' paths
                        if staged or sep is None:
                            raise
                        staged = True
                        moved = _stage_aside(scenario, tr, cand, built, sep)
                        if not moved:
                            raise
                        for q, row in moved.items():
                            cand[q] = (cand[q][0], np.vstack([row[None, :], _as_targets(*cand[q])]))
                            build[q] = True
                        continue
                    # arrived MAVs in the way of the others: park them out of the way
                    for q in exc.finished:
                        order, conf = cand[q]
                        cand[q] = (order, np.vstack([conf, _park_config(
                            scenario, tr.index, conf, exc.positions, q)]))
                        build[q] = True
            else:
                raise PlanningError("the MAVs block each other, parked or not")
            if not motion.finished:
                raise PlanningError("step limit reached before every MAV arrived")
        except PlanningError as exc:
            errors.append(str(exc))
            if blamed is None and isinstance(exc, UnreachableRegionError):
                blamed = exc.region
            log.debug("tracker %s candidate %s failed: %s", ugv.id, name, exc)
            continue
        best = _faster(best, tr, (name, cand, sign), built, motion.s_m, motion.v_m_s, ugv, dt_s,
                       constrained, hold)
    if best is None:
        message = (f"tracker {ugv.id}: cannot time its MAVs' paths within the constraints ("
                   + "; ".join(dict.fromkeys(errors)) + ")")
        if blamed is not None:
            raise UnreachableRegionError(message, region=blamed)
        raise PlanningError(message)
    return best


def _time_gather(scenario: PlanningScenario, tr: _Tracker, cand: _Cand, name: str, sign: int, *,
                 dt_s: float, accel_m_s2: float, window_rad: float, separation_m: float | None,
                 occupancy: Occupancy | None, best_steps: int | None
                 ) -> tuple[JointMotion, list[_Built], int]:
    """A gather candidate (``covis.planning.tours._gather_candidates``): the legs to the
    gather points timed as a sweep toward them (the direction their bearings move), then,
    from rest there, the sweep; one motion over the joined paths."""
    lim = scenario.limits
    ugv = scenario.ugvs[tr.index]
    origin = (ugv.x, ugv.y, ugv.yaw)
    first: list[_Built] = []
    second: list[_Built] = []
    for m, (order, conf) in zip(tr.mavs, cand, strict=True):
        i = int(np.flatnonzero(conf[:, 3] == GATHER)[0])
        b1 = _build_path(scenario, _start_config(scenario, m, tr.index),
                         scenario.mavs[m].altitude_m, [], conf[:i + 1, :3], tr.grid, tr.tube,
                         origin, ugv.max_yaw_rate_rad_s, dt_s, free_heading=_free_heading(scenario, m))
        b2 = _build_path(scenario, conf[i, :3], float(b1.profile.xyz[-1, 2]), order, conf[i + 1:],
                         tr.grid, tr.tube, origin, ugv.max_yaw_rate_rad_s, dt_s)
        first.append(b1)
        second.append(b2)
    longest = max(a.profile.length_m + b.profile.length_m for a, b in zip(first, second, strict=True))
    if best_steps is not None and longest / lim.max_speed_m_s >= best_steps * dt_s:
        raise PlanningError("cannot beat the best candidate (path too long)")
    # the direction the gather legs move the bearings in
    move = float(np.mean([b.profile.bearing_rad[-1] - b.profile.bearing_rad[0] for b in first]))
    sign1 = 1 if move >= 0.0 else -1
    rel0 = np.array([b.profile.bearing_rad[0] for b in first])
    mid0 = 0.5 * float(rel0.max() + rel0.min())
    hold = math.ceil(abs(mid0) / (0.95 * ugv.max_yaw_rate_rad_s * dt_s) - 1e-9)

    def steps(built: list[_Built]) -> int:
        est = sum(_est_time(b.profile.length_m, lim.max_speed_m_s, lim.max_accel_m_s2) for b in built)
        n = int(20.0 * (est + 10.0) / dt_s) + 100
        return n if best_steps is None else min(n, best_steps)

    m1 = _time_sweep([b.profile for b in first], first, name, sign1, dt_s=dt_s,
                     accel_m_s2=accel_m_s2, window_rad=window_rad, max_steps=steps(first),
                     hold_steps=hold, separation_m=separation_m, occupancy=occupancy)
    if not m1.finished:
        raise PlanningError("step limit reached before every MAV gathered")
    t1 = m1.s_m.shape[0]
    joined = [_join(a, b) for a, b in zip(first, second, strict=True)]
    # the sweep from the gather points, its bearings continuing those of the gather legs
    tails = [_shifted(a, b) for a, b in zip(first, second, strict=True)]
    kw = {"dt_s": dt_s, "accel_m_s2": accel_m_s2, "window_rad": window_rad,
          "max_steps": steps(second) if best_steps is None else max(best_steps - t1, 1),
          "hold_steps": t1 - 1, "separation_m": separation_m, "occupancy": occupancy}
    try:
        m2 = _time_sweep([t.profile for t in tails], tails, name, sign, **kw)
    except BlockedError:
        if separation_m is None:
            raise
        # the MAVs leave the gather points outward to their bands: the one going farthest
        # out first, or the innermost first
        r0 = np.array([float(np.hypot(t.profile.xyz[0, 0] - ugv.x, t.profile.xyz[0, 1] - ugv.y))
                       for t in tails])
        found: JointMotion | None = None
        for by_r in (np.argsort(-r0, kind="stable"), np.argsort(r0, kind="stable")):
            ranks = [0] * len(tails)
            for n, q in enumerate(by_r):
                ranks[int(q)] = n
            try:
                found = advance_jointly([t.profile for t in tails], sweep_sign=sign,
                                        priority=ranks, **kw)
                break
            except BlockedError:
                continue
        if found is None:
            found = _time_ordered([t.profile for t in tails], name, [
                _follow_ranks(tails, sign), _clearing_ranks(tails, _follow_ranks(tails, sign),
                                                           separation_m)], {**kw, "sweep_sign": sign})
        if found is None:
            raise PlanningError("the MAVs block each other after the gather phase") from None
        m2 = found
    if not m2.finished:
        raise PlanningError("step limit reached before every MAV arrived")
    l1 = np.array([b.profile.length_m for b in first])
    s = np.vstack([m1.s_m, m2.s_m[t1:] + l1[None, :]])
    v = np.vstack([m1.v_m_s, m2.v_m_s[t1:]])
    return JointMotion(s, v, True), joined, hold


def _join(a: _Built, b: _Built) -> _Built:
    """Path ``a`` then path ``b`` (which starts where ``a`` ends), bearings and headings
    continued without a 2 pi jump; the speed is 0 at the junction."""
    pa, pb = a.profile, b.profile
    shift = 2.0 * math.pi * round((float(pa.bearing_rad[-1]) - float(pb.bearing_rad[0])) / (2.0 * math.pi))
    head_shift = 2.0 * math.pi * round((float(a.heading[-1]) - float(b.heading[0])) / (2.0 * math.pi))
    prof = PathProfile(np.r_[pa.s_m, pa.s_m[-1] + pb.s_m[1:]], np.vstack([pa.xyz, pb.xyz[1:]]),
                       np.r_[pa.speed_m_s, pb.speed_m_s[1:]],
                       np.r_[pa.bearing_rad, pb.bearing_rad[1:] + shift],
                       np.r_[pa.free_speed_m_s, pb.free_speed_m_s[1:]], pb.decel_m_s2)
    return _Built(prof, np.r_[a.heading, b.heading[1:] + head_shift], b.visits)


def _shifted(a: _Built, b: _Built) -> _Built:
    """Path ``b`` with its bearings continuing those of ``a`` (no 2 pi jump)."""
    pa, pb = a.profile, b.profile
    shift = 2.0 * math.pi * round((float(pa.bearing_rad[-1]) - float(pb.bearing_rad[0])) / (2.0 * math.pi))
    return _Built(PathProfile(pb.s_m, pb.xyz, pb.speed_m_s, pb.bearing_rad + shift,
                              pb.free_speed_m_s, pb.decel_m_s2), b.heading, b.visits)


def _time_sweep(profiles: list[PathProfile], built: list[_Built], name: str, sign: int, *,
                dt_s: float, accel_m_s2: float, window_rad: float, max_steps: int,
                hold_steps: int, separation_m: float | None,
                occupancy: Occupancy | None) -> JointMotion:
    """The joint timing of a candidate; a candidate whose MAVs block each other is timed
    again with a priority order (``_follow_ranks``: the MAV leading the sweep first): MAVs ranked
    later keep clear of the path just ahead of those ranked before them, so a waiting MAV
    does not stop in the way of another. A follow-the-leader candidate always has it."""
    kw = {"dt_s": dt_s, "accel_m_s2": accel_m_s2, "window_rad": window_rad,
          "max_steps": max_steps, "hold_steps": hold_steps, "sweep_sign": sign,
          "separation_m": separation_m, "occupancy": occupancy}
    ranks = _follow_ranks(built, sign)
    if name.startswith("follow-") or separation_m is None:
        return advance_jointly(profiles, **kw,  # type: ignore[arg-type]
                               priority=ranks if name.startswith("follow-") and separation_m else None)
    try:
        return advance_jointly(profiles, **kw)  # type: ignore[arg-type]
    except BlockedError as first:
        log.debug("candidate %s blocked: timed again with priorities %s", name, ranks)
        try:
            return advance_jointly(profiles, **kw, priority=ranks)  # type: ignore[arg-type]
        except BlockedError as second:
            cleared = _clearing_ranks(built, ranks, separation_m)
            if cleared != ranks:
                log.debug("candidate %s blocked: timed again with priorities %s", name, cleared)
                try:
                    return advance_jointly(profiles, **kw, priority=cleared)  # type: ignore[arg-type]
                except BlockedError:
                    pass
            ordered = _time_ordered(profiles, name, [ranks, cleared], kw)
            if ordered is not None:
                return ordered
            # the parking retry moves the arrived MAVs in the way: those of the priority
            # timing if any arrived, else those of the first
            raise (second if second.finished else first) from None


def _order_gap(window_rad: float, k: int) -> float:
    """Bearing between consecutive MAVs of an ordered sweep: 0.3 rad (1.06 m, the
    separation with its slack, at 3.6 m from the tracker), less with more MAVs so that
    the gaps take at most half the window."""
    return min(0.3, 0.5 * window_rad / max(k - 1, 1))


def _time_ordered(profiles: list[PathProfile], name: str, orders: list[list[int]],
                  kw: Mapping[str, Any]) -> JointMotion | None:
    """The sweep timed with the MAVs kept in a bearing order (``advance_jointly``'s
    ``bearing_order``: they cannot overtake each other, so their paths, ``_order_gap``
    apart in bearing, do not cross beyond a few metres from the tracker), each order
    of ``orders`` in turn; None if the MAVs still block each other in every one."""
    if len(profiles) < 2 or not kw.get("sweep_sign"):
        return None
    gap = _order_gap(float(kw["window_rad"]), len(profiles))
    for order in dict.fromkeys(tuple(o) for o in orders):
        log.debug("candidate %s blocked: timed in the bearing order %s", name, order)
        try:
            return advance_jointly(profiles, **kw, bearing_order=list(order), order_gap_rad=gap)
        except BlockedError:
            continue
    return None


_CLEAR_AHEAD_M = 6.0  # path of a MAV checked against the others' starts (``_clearing_ranks``)


def _clearing_ranks(built: list[_Built], ranks: list[int], sep_m: float) -> list[int]:
    """Ranks in which a MAV starting in the way of another (within the separation, plus
    a margin, of the first ``_CLEAR_AHEAD_M`` of its path) goes before it, so that it
    leaves before the other comes; ties and cycles keep the order of ``ranks``."""
    k = len(built)
    before: list[set[int]] = [set() for _ in range(k)]  # before[q]: MAVs that go before q
    for q in range(k):
        p = built[q].profile
        ahead = p.xyz[: int(np.searchsorted(p.s_m, _CLEAR_AHEAD_M)) + 1]
        for j in range(k):
            if j != q:
                d = float(np.min(np.linalg.norm(ahead - built[j].profile.xyz[0], axis=1)))
                if d < sep_m + 0.25:
                    before[q].add(j)
    order: list[int] = []
    left = sorted(range(k), key=lambda q: ranks[q])
    while left:
        # the first (by rank) MAV whose predecessors are all placed; a cycle: the first left
        q = next((q for q in left if before[q] <= set(order)), left[0])
        order.append(q)
        left.remove(q)
    out = [0] * k
    for n, q in enumerate(order):
        out[q] = n
    return out


def _follow_ranks(built: list[_Built], sign: int) -> list[int]:
    """Rank per MAV: the MAVs with visits first (a follow-the-leader candidate: the
    leader), then by start bearing ahead in the sweep direction (no sweep: the longest
    path first)."""
    def key(q: int) -> tuple[bool, float]:
        p = built[q].profile
        return (not built[q].visits,
                -sign * float(p.bearing_rad[0]) if sign else -p.length_m)

    order = sorted(range(len(built)), key=key)
    ranks = [0] * len(built)
    for n, q in enumerate(order):
        ranks[q] = n
    return ranks


def _ranked(scenario: PlanningScenario, tr: _Tracker,
            cands: list[tuple[str, _Cand | None, int]]
            ) -> list[tuple[float, str, _Cand | None, int]]:
    """The candidates with a lower bound of their makespan (the longest polyline through
    a MAV's start and visit points, flown from rest to rest at the limits; 0 for one not
    solved yet), open ones by increasing bound, then the closed tours in their order."""
    lim = scenario.limits
    out = []
    for name, cand, sign in cands:
        lb = 0.0
        for m, (_order, conf) in zip(tr.mavs, cand or [], strict=cand is not None):
            if conf.size:
                st = _start_config(scenario, m, tr.index)
                pts = np.vstack([st[None, :2], conf[:, :2]])
                length = float(np.hypot(*np.diff(pts, axis=0).T).sum())
                lb = max(lb, _est_time(length, lim.max_speed_m_s, lim.max_accel_m_s2))
        out.append((lb, name, cand, sign))
    closed = [c for c in out if _fallback(c[1])]
    opened = sorted((c for c in out if not _fallback(c[1])), key=lambda c: c[0])
    return opened + closed


def _may_start(scenario: PlanningScenario, tr: _Tracker, cand: _Cand, sign: int,
               window: float) -> bool:
    """Necessary condition of the timing's start test on the visit points alone (cheap:
    a path's bearings cover at least those of its visit points), to skip building paths
    that cannot be timed."""
    if len(tr.mavs) < 2:
        return True
    ugv = scenario.ugvs[tr.index]
    seqs = []
    for m, (_order, conf) in zip(tr.mavs, cand, strict=True):
        st = _start_config(scenario, m, tr.index)
        pts = np.vstack([st[None, :2], conf[:, :2]]) if conf.size else st[None, :2]
        b = np.unwrap(wrap_angle(bearing_rad(np.array([ugv.x, ugv.y]), pts) - ugv.yaw))
        seqs.append(b)
    b0 = np.array([q[0] for q in seqs])
    if sign:
        ahead = np.array([float(np.min(sign * q)) for q in seqs])
        gap = sign * b0[:, None] - ahead[None, :]
        np.fill_diagonal(gap, -np.inf)
        return bool(gap.max() <= window)
    lo = np.array([float(q.min()) for q in seqs])
    hi = np.array([float(q.max()) for q in seqs])
    ends = np.array([float(q[-1]) for q in seqs])
    perms = list(itertools.permutations(range(len(seqs))))
    return _completion_exists(b0, b0, lo, hi, ends, window, perms)


_STAGE_AHEAD_M = 8.0  # path of the other MAVs a waiting point keeps clear of


def _stage_aside(scenario: PlanningScenario, tr: _Tracker, cand: _Cand, built: list[_Built],
                 sep_m: float) -> dict[int, np.ndarray]:
    """Waiting points for the MAVs that start in another MAV's way (within the separation,
    plus a margin, of the first ``_STAGE_AHEAD_M`` of its path): per such MAV, the nearest
    free point 0.8-2.4 m from its start (12 directions) that keeps ``sep_m`` + 0.3 m from
    the first stretch of every other MAV's path, from the other starts and from the
    waiting points already chosen; a configuration row ``(x, y, heading, -1)`` headed
    toward the MAV's first configuration. MAVs without a clear point are left as they are."""
    k = len(built)
    clear = sep_m + 0.3
    heads = []
    for b in built:
        p = b.profile
        heads.append(p.xyz[: int(np.searchsorted(p.s_m, _STAGE_AHEAD_M)) + 1:5, :2])
    starts = np.array([b.profile.xyz[0, :2] for b in built])
    chosen: dict[int, np.ndarray] = {}
    for j in range(k):
        in_way = any(float(np.min(np.linalg.norm(heads[q] - starts[j], axis=1))) < clear
                     for q in range(k) if q != j)
        if not in_way or not cand[j][1].size:
            continue
        best: np.ndarray | None = None
        for r in (0.8, 1.2, 1.6, 2.0, 2.4):
            ang = np.linspace(0.0, 2.0 * math.pi, 12, endpoint=False)
            pts = starts[j] + r * np.column_stack([np.cos(ang), np.sin(ang)])
            ok = np.asarray(tr.grid.free_at(pts), dtype=bool)
            for q in range(k):
                if q == j:
                    continue
                d = np.linalg.norm(pts[:, None, :] - heads[q][None, :, :], axis=2).min(axis=1)
                ok &= d >= clear
                ok &= np.linalg.norm(pts - starts[q], axis=1) >= clear
            for row in chosen.values():
                ok &= np.linalg.norm(pts - row[:2], axis=1) >= clear
            if ok.any():
                best = pts[int(np.flatnonzero(ok)[0])]
                break
        if best is None:
            continue
        nxt = cand[j][1][0, :2]
        chosen[j] = np.array([best[0], best[1], math.atan2(nxt[1] - best[1], nxt[0] - best[0]), -1.0])
    return chosen


def _park_config(scenario: PlanningScenario, u: int, conf: np.ndarray, positions: np.ndarray,
                 q: int, step_m: float = 1.5) -> np.ndarray:
    """A parking configuration ``step_m`` radially away from MAV q's last visit, or from
    where it stands if it has none (toward the UGV if the other MAVs stand farther out,
    else outward), same bearing."""
    ugv = scenario.ugvs[u]
    end = conf[-1, :2] if conf.shape[0] else np.asarray(positions[q][:2], dtype=np.float64)
    d = end - np.array([ugv.x, ugv.y])
    r = float(np.hypot(*d))
    others = [float(np.hypot(*(p[:2] - np.array([ugv.x, ugv.y]))))
              for i, p in enumerate(positions) if i != q]
    sign = -1.0 if others and r <= float(np.median(others)) else 1.0
    unit = d / max(r, 1e-9)
    park = end + sign * step_m * unit
    row = [park[0], park[1], math.atan2(sign * unit[1], sign * unit[0])]
    return np.array(row + [-1.0] * (conf.shape[1] - 3))


def _positions(built: _Built, s: np.ndarray) -> np.ndarray:
    p = built.profile
    return np.column_stack([np.interp(s, p.s_m, p.xyz[:, k]) for k in range(3)])


def _tracker_yaw(s_hist: np.ndarray, built: list[_Built], yaw0: float, max_rate: float,
                 dt_s: float, constrained: bool, hold: int) -> np.ndarray:
    t_n = s_hist.shape[0]
    rel = np.column_stack([np.interp(s_hist[:, k], b.profile.s_m, b.profile.bearing_rad)
                           for k, b in enumerate(built)])
    if constrained:
        mid = 0.5 * (rel.max(axis=1) + rel.min(axis=1))
        yaw = mid.copy()
        rate = 0.95 * max_rate
        target = mid[0]
        for i in range(min(hold + 1, t_n)):
            yaw[i] = math.copysign(min(abs(target), i * rate * dt_s), target)
        return np.asarray(yaw0 + yaw)
    # baseline: turn toward the circular mean bearing at the maximum rate
    mean = np.arctan2(np.sin(rel).mean(axis=1), np.cos(rel).mean(axis=1))
    yaw = np.empty(t_n)
    cur = 0.0
    step = 0.999 * max_rate * dt_s
    for i in range(t_n):
        if i > 0:
            cur += float(np.clip(wrap_angle(mean[i] - cur), -step, step))
        yaw[i] = cur
    return np.asarray(yaw0 + yaw)


def _solve(scenario: PlanningScenario, prep: _Prepared, rng: np.random.Generator,
           constrained: bool, dt_s: float) -> MissionPlan:
    motions = _coordinated(scenario, prep, rng, constrained, dt_s)
    t_n = max(m.s.shape[0] for m in motions)
    t = np.arange(t_n) * dt_s
    ugvs = []
    mavs: dict[int, MavTrajectory] = {}
    yaw_of: dict[int, np.ndarray] = {}
    for mo in motions:
        pad = t_n - mo.s.shape[0]
        s = np.vstack([mo.s, np.repeat(mo.s[-1:], pad, axis=0)])
        v = np.vstack([mo.v, np.zeros((pad, mo.v.shape[1]))])
        yaw_of[mo.tracker.index] = np.r_[mo.yaw, np.full(pad, mo.yaw[-1])]
        for k, (m, b) in enumerate(zip(mo.tracker.mavs, mo.built, strict=True)):
            p = _positions(b, s[:, k])
            head = np.interp(s[:, k], b.profile.s_m, b.heading)
            samples = np.column_stack([t, p, wrap_angle(head), v[:, k]])
            mavs[m] = MavTrajectory(scenario.mavs[m].id, scenario.ugvs[mo.tracker.index].id,
                                    b.visits, samples)
    for u, spec in enumerate(scenario.ugvs):
        yaw = yaw_of.get(u, np.full(t_n, spec.yaw))
        ugvs.append(UgvTrajectory(spec.id, np.column_stack(
            [t, np.full(t_n, spec.x), np.full(t_n, spec.y), wrap_angle(yaw)])))
    # MAVs without a tracker holding regions: hover at the start
    for m, mspec in enumerate(scenario.mavs):
        if m not in mavs:
            u = int(prep.tracker_of[m])
            samples = np.column_stack([t, np.full(t_n, mspec.x), np.full(t_n, mspec.y),
                                       np.full(t_n, mspec.altitude_m),
                                       np.full(t_n, _start_config(scenario, m, u)[2]),
                                       np.zeros(t_n)])
            mavs[m] = MavTrajectory(mspec.id, scenario.ugvs[u].id, (), samples)
    return MissionPlan(round(float(t[-1]), 9), dt_s, constrained, tuple(ugvs),
                       tuple(mavs[m] for m in range(len(scenario.mavs))), dict(prep.disks),
                       prep.skipped)


def _coordinated(scenario: PlanningScenario, prep: _Prepared, rng: np.random.Generator,
                 constrained: bool, dt_s: float) -> list[_TrackerMotion]:
    """The motions of all trackers, MAVs of different trackers kept apart.

    Every tracker is first planned alone (its fastest candidate, no other tracker; the
    other trackers' MAV starts are kept out of its tube). If the MAVs of different
    trackers then keep the separation at every instant, that is the plan. Otherwise the
    trackers are taken in a priority order (``_tracker_orders``): a MAV that would end
    where a later tracker's path passes gets a parking leg off every other MAV's path
    (``_cross_parks``, its tracker re-timed alone), and each tracker starts after the
    shortest delay that keeps its MAVs clear of the trackers before it at every instant
    (``_delayed``; at worst it starts when they are done). Only if that fails are the
    trackers searched one after the other against an occupancy grid of the ones before
    (``_time_trackers``), in the default order, then reversed."""
    sep = scenario.planner.min_separation_m
    alone = [_solve_tracker(scenario, prep, tr, rng, constrained, dt_s) for tr in prep.trackers]
    if not constrained or sep <= 0.0 or len(alone) < 2 or _clear_of(alone, [], sep):
        return alone
    for order in _tracker_orders(scenario, alone, sep)[:2]:
        try:
            return _in_order(scenario, prep, alone, order, rng, dt_s)
        except PlanningError as exc:
            log.debug("trackers in the order %s: %s", order, exc)
    try:
        return _time_trackers(scenario, prep, prep.trackers, rng, constrained, dt_s)
    except PlanningError:
        # trackers are timed one after the other, each keeping clear of those before:
        # the other order may leave room where this one did not
        log.debug("timing the trackers in the reverse order")
        motions = _time_trackers(scenario, prep, prep.trackers[::-1], rng, constrained, dt_s)
        motions.reverse()
        return motions


_CROSS_SLACK_M = 0.08  # sampled distance margin: two MAVs close in by <= 0.1 m per 0.05 s step
_NEAR_M = 0.25         # margin of the order and parking tests: the occupancy's reach (its
                       # cells) beyond the separation, less than the start keep-outs'
_PARK_CLEAR_M = 0.4    # margin beyond the separation between a park and the other paths


def _trajectories(mo: _TrackerMotion) -> list[np.ndarray]:
    return [_positions(b, mo.s[:, k]) for k, b in enumerate(mo.built)]


def _clear_of(motions: list[_TrackerMotion], fixed: list[_TrackerMotion], sep: float) -> bool:
    """Whether every MAV of ``motions`` keeps ``sep`` (with the sampling slack) from every
    MAV of another tracker in ``motions`` + ``fixed`` at every sample (a MAV that is done
    hovers at its end)."""
    groups = [(mo.tracker.index, _trajectories(mo)) for mo in motions + fixed]
    t_n = max(p.shape[0] for _u, ps in groups for p in ps)

    def pad(p: np.ndarray) -> np.ndarray:
        return np.vstack([p, np.repeat(p[-1:], t_n - p.shape[0], axis=0)])

    padded = [(u, [pad(p) for p in ps]) for u, ps in groups]
    for a in range(len(motions)):
        for b in range(len(padded)):
            if b == a or (b < len(motions) and b < a) or padded[a][0] == padded[b][0]:
                continue
            for pa in padded[a][1]:
                for pb in padded[b][1]:
                    if float(np.min(np.linalg.norm(pa - pb, axis=1))) < sep + _CROSS_SLACK_M:
                        return False
    return True


def _near(path: np.ndarray, pts: np.ndarray, dist: float) -> bool:
    """Whether some point of ``pts`` (N, 3) is within ``dist`` (horizontally) of the path."""
    d = np.linalg.norm(path[::5, None, :2] - pts[None, :, :2], axis=2)
    return bool(d.size and float(d.min()) < dist)


def _tracker_orders(scenario: PlanningScenario, alone: list[_TrackerMotion],
                    sep: float) -> list[tuple[int, ...]]:
    """Orders of the trackers (indices into ``alone``), the best first: a tracker whose
    paths pass near another's MAV starts should come after it (the starts of the trackers
    not yet timed are held for ever), one whose paths pass near another's MAV ends after
    it too (an end hovers for ever; it costs a parking leg). Ties keep the default order."""
    near = sep + _NEAR_M
    paths = [_trajectories(mo) for mo in alone]
    starts = [np.array([p[0] for p in ps]) for ps in paths]
    ends = [np.array([p[-1] for p in ps]) for ps in paths]
    n = len(alone)
    at_start = [[a != b and any(_near(p, starts[b], near) for p in paths[a]) for b in range(n)]
                for a in range(n)]
    at_end = [[a != b and any(_near(p, ends[b], near) for p in paths[a]) for b in range(n)]
              for a in range(n)]

    def cost(order: tuple[int, ...]) -> int:
        c = 0
        for i, a in enumerate(order):
            for b in order[i + 1:]:  # a before b
                c += 10 * at_start[a][b] + at_end[b][a]
        return c

    return sorted(itertools.permutations(range(n)), key=cost)


def _in_order(scenario: PlanningScenario, prep: _Prepared, alone: list[_TrackerMotion],
              order: tuple[int, ...], rng: np.random.Generator,
              dt_s: float) -> list[_TrackerMotion]:
    """The trackers in ``order``: each as planned alone (with parking legs for the MAVs
    that end in a later tracker's way, re-timed alone), started as early as it keeps
    clear of the ones before it (``_delayed``)."""
    sep = scenario.planner.min_separation_m
    final: dict[int, _TrackerMotion] = {}
    paths = {i: _trajectories(alone[i]) for i in order}
    for n, i in enumerate(order):
        mo = alone[i]
        parks = _cross_parks(scenario, i, mo, paths, list(order[n + 1:]), sep)
        if parks:
            assert mo.choice is not None
            name, cand, sign = mo.choice
            cand = list(cand)
            for q, row in parks.items():
                cand[q] = (cand[q][0], np.vstack([cand[q][1], row[: cand[q][1].shape[1]]]))
            try:
                mo = _solve_tracker(scenario, prep, mo.tracker, rng, True, dt_s,
                                    only=(name, cand, sign))
                paths[i] = _trajectories(mo)  # the parks, for the later trackers' parks
                log.debug("tracker %s: %d MAVs parked", scenario.ugvs[mo.tracker.index].id,
                          len(parks))
            except PlanningError as exc:  # keep it as it was: a delay may still do
                log.debug("tracker %s: no parking (%s)", scenario.ugvs[mo.tracker.index].id, exc)
        final[i] = _delayed(scenario, mo, [final[j] for j in order[:n]], sep, dt_s)
    return [final[i] for i in range(len(alone))]


_DELAY_STEP_S = 0.5  # resolution of the start delays tried


def _delayed(scenario: PlanningScenario, mo: _TrackerMotion, fixed: list[_TrackerMotion],
             sep: float, dt_s: float) -> _TrackerMotion:
    """``mo`` started after the shortest delay (a multiple of ``_DELAY_STEP_S``; its MAVs
    wait at their starts, its UGV at its initial yaw) with which its MAVs keep ``sep`` (with
    the sampling slack) from every MAV of ``fixed`` at every sample; at most until the
    last of them is done, when only their final positions are left."""
    if not fixed:
        return mo
    from covis.planning._timing_jit import first_clear_delay  # lazy: numba is slow to import

    def joined(ps: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        off = np.r_[0, np.cumsum([p.shape[0] for p in ps])].astype(np.int64)
        return np.ascontiguousarray(np.vstack(ps), dtype=np.float64), off

    own, own_off = joined(_trajectories(mo))
    others, oth_off = joined([p for f in fixed for p in _trajectories(f)])
    step = max(round(_DELAY_STEP_S / dt_s), 1)
    delay = first_clear_delay(own, own_off, others, oth_off, step, sep + _CROSS_SLACK_M)
    if delay >= 0:
        if delay:
            log.debug("tracker %s starts %.1f s late", scenario.ugvs[mo.tracker.index].id,
                      delay * dt_s)
            k = mo.s.shape[1]
            mo = replace(mo, s=np.vstack([np.zeros((delay, k)), mo.s]),
                         v=np.vstack([np.zeros((delay, k)), mo.v]),
                         yaw=np.r_[np.full(delay, mo.yaw[0]), mo.yaw])
        return mo
    raise PlanningError(f"tracker {scenario.ugvs[mo.tracker.index].id}: no start delay keeps its "
                        "MAVs clear of the trackers before it")


_PARK_RADII_M = (1.2, 1.6, 2.0, 2.5, 3.0)


def _cross_parks(scenario: PlanningScenario, i: int, mo: _TrackerMotion,
                 paths: dict[int, list[np.ndarray]], later: list[int],
                 sep: float) -> dict[int, np.ndarray]:
    """Parking configurations ``(x, y, heading, -1)`` per MAV (index in its tracker) of
    tracker ``i`` (motion ``mo``, trajectories ``paths[i]``) that ends within ``sep`` +
    margin of the path of a MAV of a ``later`` tracker (re-timed, it may pass there at
    any time): the nearest free point of the tracker's grid, radially out or in first,
    then all round, 1.2-3 m from the end, clear of every other MAV's path (start
    included) and of the parks already chosen."""
    near = sep + _NEAR_M
    clear = sep + _PARK_CLEAR_M
    parks: dict[int, np.ndarray] = {}
    ugv = scenario.ugvs[mo.tracker.index]
    c = np.array([ugv.x, ugv.y])
    for k, p in enumerate(paths[i]):
        end = p[-1]
        if not any(_near(q, end[None, :], near) for j in later for q in paths[j]):
            continue
        others = [q for j, ps in paths.items() for n, q in enumerate(ps) if (j, n) != (i, k)]
        base = math.atan2(end[1] - c[1], end[0] - c[0])
        dirs = [base, base + math.pi] + [base + a for a in np.linspace(0.0, 2.0 * math.pi, 13)[1:-1]]
        for r, a in itertools.product(_PARK_RADII_M, dirs):
            pt = end[:2] + r * np.array([math.cos(a), math.sin(a)])
            if not bool(mo.tracker.grid.free_at(pt[None, :])[0]):
                continue
            pt3 = np.array([[pt[0], pt[1], end[2]]])
            if any(_near(q, pt3, clear) for q in others) or any(
                    float(np.hypot(*(pt - row[:2]))) < clear for row in parks.values()):
                continue
            parks[k] = np.array([pt[0], pt[1], a, -1.0])
            break
    return parks


def _time_trackers(scenario: PlanningScenario, prep: _Prepared, order: tuple[_Tracker, ...],
                   rng: np.random.Generator, constrained: bool,
                   dt_s: float) -> list[_TrackerMotion]:
    """Time the trackers in ``order``; with the separation, each keeps clear of the MAVs
    of the trackers timed before it (their trajectories) and after it (their starts)."""
    sep = scenario.planner.min_separation_m
    motions: list[_TrackerMotion] = []
    for tr in order:
        occupancy = None  # one tracker: its MAVs are kept apart by the joint timing
        if constrained and sep > 0 and len(order) > 1:
            occupancy = Occupancy(_bounds(scenario), sep)
            for mo in motions:  # the trackers timed so far: their trajectories
                for k, b in enumerate(mo.built):
                    occupancy.add(_positions(b, mo.s[:, k]))
            for other in order:  # the others: their starts, for ever
                if other is not tr and all(mo.tracker is not other for mo in motions):
                    for m in other.mavs:
                        occupancy.add(np.array([[scenario.mavs[m].x, scenario.mavs[m].y, 0.0]]))
        motions.append(_solve_tracker(scenario, prep, tr, rng, constrained, dt_s, occupancy))
    return motions


def _check_dt(dt_s: float) -> float:
    if not (math.isfinite(dt_s) and 0.0 < dt_s <= 0.05):
        raise PlanningError(f"dt_s must be in (0, 0.05] s, got {dt_s!r}")
    return float(dt_s)


def _assert_ok(plan: MissionPlan, scenario: PlanningScenario) -> None:
    rep = check_plan(plan, scenario)
    if not rep.ok:
        raise PlanningError("the constrained plan fails its own check: " + "; ".join(rep.problems()))


def plan_mission(scenario: PlanningScenario, *, rng: np.random.Generator,
                 constrained: bool = True, dt_s: float = 0.05) -> MissionPlan:
    """Plan the mission (``constrained``: with LoS/FoV, else the baseline).

    A constrained plan is checked sample by sample; any violation raises ``PlanningError``.
    """
    dt = _check_dt(dt_s)
    prep = _prepare(scenario, free_space=not constrained)
    plan = _solve(scenario, prep, rng, constrained, dt)
    if constrained:
        _assert_ok(plan, scenario)
    return plan


def plan_both(scenario: PlanningScenario, *, rng: np.random.Generator,
              dt_s: float = 0.05) -> PlanPair:
    """Ours (LoS/FoV-constrained, checked) and the unconstrained baseline on one time step."""
    dt = _check_dt(dt_s)
    prep = _prepare(scenario)
    rng_ours, rng_base = rng.spawn(2)
    ours = _solve(scenario, prep, rng_ours, True, dt)
    _assert_ok(ours, scenario)
    rng_b1, rng_b2 = rng_base.spawn(2)
    baseline = _solve(scenario, prep, rng_b1, False, dt)
    # the baseline's own assignment: regions split over all MAVs regardless of trackers
    own = _solve(scenario, _global_sectors(scenario, prep), rng_b2, False, dt)
    if own.makespan_s < baseline.makespan_s:
        baseline = own
    # both on one time grid: pad the shorter one with its final state
    t_n = max(ours.t_s.size, baseline.t_s.size)
    return PlanPair(_pad(ours, t_n), _pad(baseline, t_n), prep.skipped)


def _global_sectors(scenario: PlanningScenario, prep: _Prepared) -> _Prepared:
    """The unconstrained baseline's own assignment: every observable region to some MAV,
    trackers ignored: bearing sectors around the UGVs' centroid over all MAVs, improved
    on the estimated makespan (``sector_assignment``); each MAV keeps its tracker only
    for the tracker's yaw."""
    lim = scenario.limits
    centre = np.mean([[u.x, u.y] for u in scenario.ugvs], axis=0)
    regs = tuple(sorted(prep.disks))
    mavs = tuple(range(len(scenario.mavs)))
    starts = {m: _start_config(scenario, m, int(prep.tracker_of[m])) for m in mavs}
    xy = np.array([prep.disks[r][:2] for r in regs])
    b_reg = bearing_rad(centre, xy)

    def est(k: int, idx: tuple[int, ...]) -> float:
        best = math.inf
        for sign in (1.0, -1.0):
            order = sorted(idx, key=lambda i: sign * float(b_reg[i]))
            conf = fixed_order_configs(starts[k][:2], np.array([_aim(prep.disks[regs[i]])
                                                                for i in order]))
            best = min(best, _order_length(starts[k], conf, lim.turning_radius_m))
        return _est_time(best, lim.max_speed_m_s, lim.max_accel_m_s2)

    sectors = sector_assignment(b_reg, bearing_rad(centre, np.array([s[:2] for s in starts.values()])),
                                est, max_iterations=scenario.planner.max_iterations)
    trackers = []
    for tr in prep.trackers:
        sec = tuple(tuple(regs[i] for i in sectors[m]) for m in tr.mavs)
        trackers.append(replace(tr, sectors=sec, regions=tuple(r for s in sec for r in s)))
    return replace(prep, trackers=tuple(trackers))


def _pad(plan: MissionPlan, t_n: int) -> MissionPlan:
    n = plan.t_s.size
    if n == t_n:
        return plan
    t = np.arange(t_n) * plan.dt_s

    def ext(a: np.ndarray, zero_cols: tuple[int, ...] = ()) -> np.ndarray:
        tail = np.repeat(a[-1:], t_n - n, axis=0)
        tail[:, list(zero_cols)] = 0.0
        out = np.vstack([a, tail])
        out[:, 0] = t
        return out

    return MissionPlan(plan.makespan_s, plan.dt_s, plan.constrained,
                       tuple(UgvTrajectory(u.id, ext(u.samples)) for u in plan.ugvs),
                       tuple(MavTrajectory(m.id, m.tracker, m.visits, ext(m.samples, (5,)))
                             for m in plan.mavs), plan.visit_disks, plan.skipped)
