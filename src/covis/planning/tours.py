"""Tour candidates per tracker (step 5 of ``covis.planning.dmtspn``) and the 3D path of
one MAV along a visit order (legs, detours, altitude, admissible speed).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from covis.errors import PlanningError
from covis.planning.dtspn import solve_dtspn
from covis.planning.errors import UnreachableRegionError
from covis.planning.paths import (
    FreeGrid,
    Tube,
    altitude_profile,
    fixed_order_configs,
    leg_xy,
    tube_along,
)
from covis.planning.prepare import (
    _aim,
    _aim_radius,
    _order_length,
    _Prepared,
    _rel_bearing,
    _start_config,
    _sweep_order,
    _Tracker,
)
from covis.planning.scenario import PlanningScenario
from covis.planning.timing import PathProfile, admissible_speed, turn_caps
from covis.planning.visibility import wrap_angle

_PATH_STEP_M = 0.01      # spacing of the dense path polylines
_TUBE_STEP_M = 0.05      # spacing of the altitude-tube evaluation along paths
_SPEED_MARGIN = 0.98     # fraction of the speed limit used by the planner
_ACCEL_MARGIN = 0.95     # fraction of the acceleration limit used by the planner
_YAW_RATE_MARGIN = 0.9   # fraction of the yaw-rate limit left to MAV bearing rates


@dataclass(frozen=True, eq=False)  # holds arrays: identity equality
class _Built:
    profile: PathProfile
    heading: np.ndarray  # (n,) unwrapped heading along the path
    visits: tuple[int, ...]


def _build_path(scenario: PlanningScenario, start: np.ndarray, z0: float,
                order: list[int], configs: np.ndarray, grid: FreeGrid, tube: Tube,
                bearing_origin: tuple[float, float, float], yaw_rate_rad_s: float | None,
                dt_s: float, free_heading: bool = False) -> _Built:
    """The dense timed-ready path from ``start`` through ``configs``. ``free_heading``:
    the MAV is at rest at the start with no heading given (a multirotor yaws in place),
    so the first leg leaves toward the first configuration instead of along the start's
    heading (no turning loop at the start)."""
    lim = scenario.limits
    if free_heading and configs.shape[0]:
        start = np.array([start[0], start[1], math.atan2(float(configs[0, 1] - start[1]),
                                                          float(configs[0, 0] - start[0]))])
    # a 4th column names the region of each configuration (-1: a waypoint on the way)
    target = (configs[:, 3].astype(np.int64) if configs.shape[1] == 4 else
              np.array([order[k] if k < len(order) else -1 for k in range(configs.shape[0])],
                       dtype=np.int64))
    configs = configs[:, :3]
    # a Dubins leg is checked at the tube's stations along the leg alone; the joined
    # path's stations differ and may fall on an inadmissible sliver the leg grazes:
    # that leg is then replaced by its grid detour (eroded by a cell) and the path rebuilt
    detour = np.zeros(configs.shape[0], dtype=bool)
    while True:
        xy, h, leg_end = _legs(lim.turning_radius_m, start, configs, target, grid, tube, detour)
        lo, hi = tube_along(tube, xy, h, _TUBE_STEP_M)
        # a start within one altitude step of the tube (admitted by the exact start test)
        # leaves toward it at the gentlest slope over the first stretch
        fade = (h <= 0.5) & np.isfinite(lo)
        lo[fade] = np.minimum(lo[fade], z0 + 0.25 * h[fade])
        hi[fade] = np.maximum(hi[fade], z0 - 0.25 * h[fade])
        if np.all(np.isfinite(lo)):
            break
        k = int(np.argmax(~np.isfinite(lo)))
        leg = min(int(np.searchsorted(leg_end, h[k])), configs.shape[0] - 1)
        if leg < 0 or detour[leg]:
            raise PlanningError(
                f"path leaves the admissible space at ({xy[k, 0]:.2f}, {xy[k, 1]:.2f})")
        detour[leg] = True
    z = _altitudes(h, lo, hi, z0)
    xyz = np.column_stack([xy, z])
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(xyz, axis=0), axis=1))]
    a_tot = _ACCEL_MARGIN * lim.max_accel_m_s2
    v_max = _SPEED_MARGIN * lim.max_speed_m_s
    caps = turn_caps(xyz, s, dt_s=dt_s, a_lat_m_s2=0.6 * a_tot, v_max_m_s=v_max)
    ox, oy, yaw0 = bearing_origin
    rel = np.unwrap(wrap_angle(np.arctan2(xy[:, 1] - oy, xy[:, 0] - ox) - yaw0))
    if yaw_rate_rad_s is not None and s.size > 1:
        # bearing-rate cap: the tracker's yaw must be able to follow every MAV
        dbeta = np.abs(np.gradient(rel, s))
        caps = np.minimum(caps, _YAW_RATE_MARGIN * yaw_rate_rad_s / np.maximum(dbeta, 1e-9))
    decel = 0.5 * 0.8 * a_tot
    speed = admissible_speed(s, caps, decel_m_s2=decel)
    free = admissible_speed(s, caps, decel_m_s2=decel, stop_at_end=False)
    d = np.diff(xy, axis=0)
    head = np.arctan2(d[:, 1], d[:, 0]) if d.size else np.array([start[2]])
    head = np.unwrap(np.r_[head, head[-1]]) if d.size else np.array([start[2]])
    return _Built(PathProfile(s, xyz, speed, rel, free, decel), head, tuple(order))


def _legs(rho: float, start: np.ndarray, configs: np.ndarray, target: np.ndarray,
          grid: FreeGrid, tube: Tube, detour: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The xy polyline through the configurations (legs from ``leg_xy``, a grid detour
    where ``detour`` says so), resampled uniformly; its arc length and the arc length at
    the end of each leg."""
    pieces = [start[None, :2]]
    ends = []
    q_prev = start
    for k, q in enumerate(configs):
        try:
            pts, _ = leg_xy(q_prev, q, rho, _PATH_STEP_M, grid, tube, _TUBE_STEP_M,
                            detour=bool(detour[k]))
        except PlanningError as exc:
            if detour[k]:  # the Dubins leg passed its own check: not the region's fault
                raise PlanningError(f"path leaves the admissible space on the leg to "
                                    f"({q[0]:.2f}, {q[1]:.2f}), detour or not") from None
            nxt = [int(r) for r in target[k:] if r >= 0]
            if nxt:  # a leg toward a region (not the return to the start)
                raise UnreachableRegionError(str(exc), region=nxt[0]) from None
            raise
        pieces.append(pts[1:])
        ends.append(sum(p.shape[0] for p in pieces) - 1)
        q_prev = q
    xy = np.vstack(pieces)
    seg = np.hypot(*np.diff(xy, axis=0).T)
    h_raw = np.r_[0.0, np.cumsum(seg)]
    leg_end = h_raw[np.asarray(ends, dtype=np.int64)] if ends else np.zeros(0)
    keep = np.r_[True, seg > 1e-9]
    xy = xy[keep]
    # uniform spacing for the altitude smoothing
    h = np.r_[0.0, np.cumsum(np.hypot(*np.diff(xy, axis=0).T))]
    if h[-1] > 0:
        n = max(int(np.ceil(h[-1] / _PATH_STEP_M)), 1)
        hq = np.linspace(0.0, h[-1], n + 1)
        xy = np.column_stack([np.interp(hq, h, xy[:, 0]), np.interp(hq, h, xy[:, 1])])
        h = hq
    return xy, h, leg_end


_Cand = list[tuple[list[int], np.ndarray]]


def _altitudes(h: np.ndarray, lo: np.ndarray, hi: np.ndarray, z0: float) -> np.ndarray:
    """Altitude profile, allowing steeper climbs only where gentle ones cannot fit."""
    if h.size == 1:
        return np.array([z0])
    err: PlanningError | None = None
    for slope in (0.3, 0.8, 2.0, 8.0):
        try:
            return altitude_profile(h, lo, hi, z0, slope=slope)
        except PlanningError as exc:
            err = exc
    assert err is not None
    raise err


def _tracker_candidates(scenario: PlanningScenario, prep: _Prepared, tr: _Tracker,
                        rng: np.random.Generator, constrained: bool) -> list[tuple[str, _Cand]]:
    """Named candidates, each one (visit order, configurations) per MAV of the tracker.

    Open paths: DTSPN, all-CCW and all-CW bearing sweeps, and converging sweeps (each
    MAV ends at the side of its sector nearest the middle of the tracker's span).
    ``*+return`` variants append a return to the MAV's start (closed tours): waiting
    MAVs then wait near the tracker's initial heading instead of at their far sector
    ends. Configurations of a return include the start as the last row.
    """
    lim = scenario.limits
    keys = ("dtspn", "ccw", "cw", "converge")
    # the closed DTSPN tours (a fallback) are solved only when reached: _closed_dtspn
    out: dict[str, _Cand] = {k: [] for k in (*keys, *(f"{k}+return" for k in keys[1:]))}
    all_regs = [r for sec in tr.sectors for r in sec]
    centre = 0.0
    if all_regs:
        b_all = _rel_bearing(scenario, tr.index, np.array([prep.disks[r][:2] for r in all_regs]))
        centre = 0.5 * float(b_all.max() + b_all.min())
    for m, regs in zip(tr.mavs, tr.sectors, strict=True):
        start = _start_config(scenario, m, tr.index)
        if not regs:
            for key in out:
                out[key].append(([], np.zeros((0, 3))))
            continue
        centers = np.array([prep.disks[r][:2] for r in regs])
        out["dtspn"].append(_dtspn_path(scenario, prep, regs, start, rng, closed=False,
                                        constrained=constrained))
        b_sec = _rel_bearing(scenario, tr.index, centers)
        lower = 0.5 * float(b_sec.max() + b_sec.min()) <= centre
        for key, ccw in (("ccw", True), ("cw", False), ("converge", lower)):
            order = _sweep_order(scenario, tr.index, regs, prep.disks, ccw)
            conf = fixed_order_configs(start[:2], np.array([_aim(prep.disks[r]) for r in order]))
            out[key].append((order, conf))
            home = np.array([start[0], start[1], math.atan2(start[1] - conf[-1, 1],
                                                            start[0] - conf[-1, 0])])
            out[f"{key}+return"].append((order, np.vstack([conf, home])))
    if constrained:
        return _ring_candidates(scenario, prep, tr) + list(out.items())
    # baseline: the shortest open path of each MAV, flown independently
    best = []
    for k in range(len(tr.mavs)):
        start = _start_config(scenario, tr.mavs[k], tr.index)
        cands = [out[key][k] for key in keys]
        lengths = [_order_length(start, c[1], lim.turning_radius_m) if len(c[0]) else 0.0
                   for c in cands]
        best.append(cands[int(np.argmin(lengths))])
    return [("shortest", best)]


_BASELINE_DTSPN_CAP_S = 10.0
"""CPU cap of the baseline's DTSPN solves: a safety cap that its round and LKH trial
budgets end before (the baseline is a comparison, outside our planning time), so the
baseline is a function of the scenario and the seed."""


def _dtspn_path(scenario: PlanningScenario, prep: _Prepared, regs: tuple[int, ...],
                start: np.ndarray, rng: np.random.Generator, *, closed: bool,
                constrained: bool = True) -> tuple[list[int], np.ndarray]:
    """The DTSPN path (``closed``: tour back to the start) of one MAV through ``regs``:
    one perturbation round within ``dtspn_time_limit_s`` CPU seconds (ours) or
    ``_BASELINE_DTSPN_CAP_S`` (the baseline, ``constrained=False``)."""
    lim = scenario.limits
    cap = scenario.planner.dtspn_time_limit_s if constrained else max(
        scenario.planner.dtspn_time_limit_s, _BASELINE_DTSPN_CAP_S)
    centers = np.array([prep.disks[r][:2] for r in regs])
    # aim inside the disk so that a sample (<= v dt apart) falls in it
    radii = np.array([_aim_radius(prep.disks[r][2]) for r in regs])
    tour = solve_dtspn(centers, radii, lim.turning_radius_m,
                       time_limit_s=cap, rng=rng, start=start,
                       closed=closed, max_rounds=1, clock=time.process_time)
    conf = np.asarray(tour.configs)
    if closed:
        conf = np.vstack([conf, start])
    return [regs[i] for i in tour.order], conf


def _closed_dtspn(scenario: PlanningScenario, prep: _Prepared, tr: _Tracker,
                  rng: np.random.Generator) -> _Cand:
    """The ``dtspn+return`` candidate: closed DTSPN tours back to each MAV's start."""
    return [(_dtspn_path(scenario, prep, regs, _start_config(scenario, m, tr.index), rng,
                         closed=True) if regs else ([], np.zeros((0, 3))))
            for m, regs in zip(tr.mavs, tr.sectors, strict=True)]


def _ring_candidates(scenario: PlanningScenario, prep: _Prepared,
                     tr: _Tracker) -> list[tuple[str, _Cand]]:
    """Radial bands instead of bearing sectors: the tracker's regions sorted by range and
    split into one band per MAV, every MAV sweeping its band in the same direction, so
    that the MAVs move through the bearings together (tried alongside the sectors)."""
    regs = [r for sec in tr.sectors for r in sec]
    k = len(tr.mavs)
    if k < 2 or len(regs) < k:
        return []
    ugv = scenario.ugvs[tr.index]
    rng_m = np.array([math.hypot(prep.disks[r][0] - ugv.x, prep.disks[r][1] - ugv.y) for r in regs])
    bands = [tuple(regs[i] for i in idx) for idx in np.array_split(np.argsort(rng_m, kind="stable"), k)]
    starts = {m: _start_config(scenario, m, tr.index) for m in tr.mavs}
    mav_order = sorted(tr.mavs, key=lambda m: math.hypot(starts[m][0] - ugv.x, starts[m][1] - ugv.y))
    band_of = dict(zip(mav_order, bands, strict=True))
    out: list[tuple[str, _Cand]] = []
    for key, ccw in (("rings-ccw", True), ("rings-cw", False)):
        cand: _Cand = []
        for m in tr.mavs:
            order = _sweep_order(scenario, tr.index, band_of[m], prep.disks, ccw)
            conf = fixed_order_configs(starts[m][:2], np.array([_aim(prep.disks[r]) for r in order]))
            cand.append((order, conf))
        out.append((key, cand))
        # finished MAVs parked at the far end of the sweep block the others; coming
        # back to the start lets them finish one at a time if need be
        out.append((f"{key}-home", [
            (order, np.vstack([conf, [starts[m][0], starts[m][1], math.atan2(
                starts[m][1] - conf[-1, 1], starts[m][0] - conf[-1, 0])]]))
            for m, (order, conf) in zip(tr.mavs, cand, strict=True)]))
    return out


def _sweep_candidates(scenario: PlanningScenario, prep: _Prepared,
                      tr: _Tracker) -> list[tuple[str, _Cand, int]]:
    """Bearing-ordered tours for a tracker whose regions lie all around it.

    All MAVs sweep the bearings in one direction (counter-clockwise: sign +1, or
    clockwise: -1), starting from the leading MAV's bearing, so that they move through
    the bearings together and the tracker turns with them. Two assignments: radial
    bands (the tracker's regions split by range, the MAV starting nearest the UGV
    taking the inner band) and dealt in bearing order (region i to MAV i mod K, the
    leading MAV first). Each MAV visits its regions in bearing order, shortened by
    reversals that stay within a small bearing span (the order stays a sweep).
    """
    regs = [r for sec in tr.sectors for r in sec]
    k = len(tr.mavs)
    if not regs:
        return []
    ugv = scenario.ugvs[tr.index]
    starts = {m: _start_config(scenario, m, tr.index) for m in tr.mavs}
    b_start = _rel_bearing(scenario, tr.index, np.array([starts[m][:2] for m in tr.mavs]))
    xy = np.array([prep.disks[r][:2] for r in regs])
    b_reg = _rel_bearing(scenario, tr.index, xy)
    r_reg = np.hypot(xy[:, 0] - ugv.x, xy[:, 1] - ugv.y)
    r_start = {m: math.hypot(starts[m][0] - ugv.x, starts[m][1] - ugv.y) for m in tr.mavs}
    window = scenario.fov_h_rad - 2.0 * scenario.planner.fov_margin_rad
    out: list[tuple[str, _Cand, int]] = []
    for sign in (1, -1):
        ref = float(np.max(sign * b_start))
        ang = np.mod(sign * b_reg - ref, 2.0 * math.pi)
        by_angle = np.argsort(ang, kind="stable")
        assignments: dict[str, dict[int, list[int]]] = {}
        bands = np.array_split(np.argsort(r_reg, kind="stable"), k)
        assignments["bands"] = {m: [int(i) for i in b] for m, b in
                                zip(sorted(tr.mavs, key=lambda m: r_start[m]), bands, strict=True)}
        if k > 1:
            lead_first = sorted(range(k), key=lambda i: -sign * float(b_start[i]))
            assignments["dealt"] = {tr.mavs[i]: [int(j) for j in by_angle[n::k]]
                                    for n, i in enumerate(lead_first)}
        for name, asg in assignments.items():
            cand: _Cand = []
            for m in tr.mavs:
                idx = sorted(asg[m], key=lambda i: float(ang[i]))
                idx = _span_limited_two_opt(starts[m][:2], xy, ang, idx, 0.25 * window)
                order = [regs[i] for i in idx]
                conf = (fixed_order_configs(starts[m][:2], np.array([_aim(prep.disks[r]) for r in order]))
                        if order else np.zeros((0, 3)))
                cand.append((order, _with_waypoints(scenario, tr, starts[m], order, conf, sign)))
            out.append((f"sweep-{name}-{'ccw' if sign > 0 else 'cw'}", cand, sign))
    return out


def _span_limited_two_opt(start_xy: np.ndarray, xy: np.ndarray, ang: np.ndarray,
                          idx: list[int], max_span_rad: float) -> list[int]:
    """2-opt on the open path start -> idx (Euclidean), reversing only stretches whose
    bearings span at most ``max_span_rad`` (so that the order stays a sweep)."""
    order = list(idx)
    n = len(order)
    if n < 3:
        return order

    def pt(i: int) -> np.ndarray:
        return start_xy if i < 0 else xy[order[i]]

    improved = True
    while improved:
        improved = False
        for i in range(n - 1):
            for j in range(i + 1, n):
                seg = [float(ang[order[q]]) for q in range(i, j + 1)]
                if max(seg) - min(seg) > max_span_rad:
                    break
                a, b = pt(i - 1), pt(i)
                c = pt(j)
                before = float(np.hypot(*(b - a))) + (float(np.hypot(*(xy[order[j + 1]] - c)))
                                                       if j + 1 < n else 0.0)
                after = float(np.hypot(*(c - a))) + (float(np.hypot(*(xy[order[j + 1]] - b)))
                                                      if j + 1 < n else 0.0)
                if after < before - 1e-9:
                    order[i:j + 1] = order[i:j + 1][::-1]
                    improved = True
    return order


def _with_waypoints(scenario: PlanningScenario, tr: _Tracker, start: np.ndarray,
                    order: list[int], conf: np.ndarray, sign: int,
                    max_step_rad: float = 1.5) -> np.ndarray:
    """Visit configurations (a 4th column: the region, -1 for a waypoint) with waypoints
    on the way wherever two consecutive visits are more than ``max_step_rad`` apart in
    bearing: a straight leg would cut across (even go round the other side of the UGV,
    against the sweep); the waypoints follow the sweep direction, the range varying
    linearly, each moved in or out to the nearest free cell."""
    ugv = scenario.ugvs[tr.index]
    c = np.array([ugv.x, ugv.y])
    rows: list[list[float]] = []
    prev = start[:2]
    for k, q in enumerate(conf):
        b0 = math.atan2(prev[1] - c[1], prev[0] - c[0])
        b1 = math.atan2(q[1] - c[1], q[0] - c[0])
        gap = (sign * (b1 - b0)) % (2.0 * math.pi)  # in the sweep direction
        if gap > max_step_rad and gap < 2.0 * math.pi - 0.3:
            r0, r1 = float(np.hypot(*(prev - c))), float(np.hypot(*(q[:2] - c)))
            n = math.ceil(gap / max_step_rad)
            for i in range(1, n):
                f = i / n
                b = b0 + sign * f * gap
                for dr in (0.0, 0.5, -0.5, 1.0, -1.0):
                    r = r0 + f * (r1 - r0) + dr
                    p = c + r * np.array([math.cos(b), math.sin(b)])
                    if bool(tr.grid.free_at(p[None, :])[0]):
                        head = math.atan2(q[1] - prev[1], q[0] - prev[0])  # along the chord
                        rows.append([float(p[0]), float(p[1]), head, -1.0])
                        break
        rows.append([float(q[0]), float(q[1]), float(q[2]), float(order[k])])
        prev = q[:2]
    return np.array(rows, dtype=np.float64).reshape(-1, 4)


def _follow_candidates(scenario: PlanningScenario, prep: _Prepared,
                       tr: _Tracker) -> list[tuple[str, _Cand, int]]:
    """The fallback of a tracker whose MAVs block each other in every other candidate:
    one MAV (the leader, the one furthest ahead in the sweep direction) sweeps all the
    tracker's regions in bearing order; the others (followers, by their bearing behind
    it) fly to the leader's first configuration and then along the leader's path, each ending
    ``_follow_spacing`` metres per rank before its end (``_truncate_followers``). MAVs
    on one path in one direction, timed with separation, only ever wait for the one in
    front, which never waits for them for long (it stays within the window of the
    followers' bearings a few metres behind): no standstill. The makespan is that of a
    single MAV doing all the work."""
    regs = [r for sec in tr.sectors for r in sec]
    if len(tr.mavs) < 2 or not regs:
        return []
    starts = {m: _start_config(scenario, m, tr.index) for m in tr.mavs}
    b_start = _rel_bearing(scenario, tr.index, np.array([starts[m][:2] for m in tr.mavs]))
    xy = np.array([prep.disks[r][:2] for r in regs])
    b_reg = _rel_bearing(scenario, tr.index, xy)
    window = scenario.fov_h_rad - 2.0 * scenario.planner.fov_margin_rad
    out: list[tuple[str, _Cand, int]] = []
    for sign in (1, -1):
        rank = sorted(range(len(tr.mavs)), key=lambda i: -sign * float(b_start[i]))
        lead = tr.mavs[rank[0]]
        ang = np.mod(sign * b_reg - sign * float(b_start[rank[0]]), 2.0 * math.pi)
        idx = sorted(range(len(regs)), key=lambda i: float(ang[i]))
        idx = _span_limited_two_opt(starts[lead][:2], xy, ang, idx, 0.25 * window)
        order = [regs[i] for i in idx]
        conf = fixed_order_configs(starts[lead][:2], np.array([_aim(prep.disks[r]) for r in order]))
        lead_conf = _with_waypoints(scenario, tr, starts[lead], order, conf, sign)
        by_mav: dict[int, tuple[list[int], np.ndarray]] = {lead: (order, lead_conf)}
        for n, i in enumerate(rank[1:], start=1):
            follow = lead_conf.copy()
            follow[:, 3] = -1.0  # the leader visits; a follower only keeps up
            # a chain: through the starts of the MAVs ahead of it (nearest first) to the
            # leader's, so that it queues behind them instead of cutting across
            chain = [starts[tr.mavs[rank[q]]][:2] for q in range(n - 1, -1, -1)]
            rows = []
            for c, p in enumerate(chain):
                nxt = chain[c + 1] if c + 1 < len(chain) else follow[0, :2]
                rows.append([float(p[0]), float(p[1]),
                             math.atan2(float(nxt[1] - p[1]), float(nxt[0] - p[0])), -1.0])
            by_mav[tr.mavs[i]] = ([], np.vstack([np.array(rows), follow]))
        cand: _Cand = [by_mav[m] for m in tr.mavs]
        out.append((f"follow-{'ccw' if sign > 0 else 'cw'}", cand, sign))
    return out


_FOLLOW_SPACING_M = 1.6  # arc length between the ends of consecutive MAVs on one path


def _truncate_followers(built: list[_Built], sign: int, sep_m: float) -> list[_Built]:
    """Cut the followers' paths (the leader: the path with visits; the followers ranked by
    their start bearing behind it in the sweep direction) so that each ends at least
    ``rank * _FOLLOW_SPACING_M`` of path before the leader's end and farther than the
    separation (with room) from every end before it."""
    lead = next(q for q, b in enumerate(built) if b.visits)
    ranks = sorted((q for q in range(len(built)) if q != lead),
                   key=lambda q: -sign * float(built[q].profile.bearing_rad[0]))
    ends = [built[lead].profile.xyz[-1]]
    out = list(built)
    for n, q in enumerate(ranks, start=1):
        p = built[q].profile
        cut = p.s_m[-1] - n * _FOLLOW_SPACING_M
        while cut > 0.0:
            i = int(np.searchsorted(p.s_m, cut))
            if all(float(np.linalg.norm(p.xyz[i] - e)) >= sep_m + 0.4 for e in ends):
                break
            cut -= 0.25
        i = max(int(np.searchsorted(p.s_m, max(cut, 0.0))), 1)
        out[q] = _cut_built(built[q], i + 1)
        ends.append(out[q].profile.xyz[-1])
    return out


def _cut_built(b: _Built, n: int) -> _Built:
    """The first ``n`` points of a built path, braking to rest at its new end."""
    p = b.profile
    free = p.free_speed_m_s[:n]
    speed = admissible_speed(p.s_m[:n], free, decel_m_s2=p.decel_m_s2)
    return _Built(PathProfile(p.s_m[:n], p.xyz[:n], speed, p.bearing_rad[:n], free, p.decel_m_s2),
                  b.heading[:n], b.visits)


GATHER = -2.0  # 4th column of the configuration that ends a gather phase


def _gather_candidates(scenario: PlanningScenario, prep: _Prepared,
                       tr: _Tracker) -> list[tuple[str, _Cand, int]]:
    """Sweeps that start with a gather phase: the MAVs' formation first turns about the
    UGV (every MAV along an arc at its start range, all by the same angle, so that the
    formation keeps its shape and its spacing) until its leading MAV is at the start
    of the sweep (just before the first region past the largest gap between the
    tracker's regions, in the sweep direction: every region lies ahead of every MAV);
    the tracker turns with it. Then the
    MAVs sweep the regions together from there. The configuration that ends the gather
    phase is marked by ``GATHER`` in the 4th column; the timing runs the two phases one
    after the other (``covis.planning.dmtspn``). For regions that span more than the
    FoV on both sides of the MAVs' starts, where no MAV can start its sweep within the
    window of the others."""
    regs = [r for sec in tr.sectors for r in sec]
    k = len(tr.mavs)
    if k < 2 or len(regs) < 2:
        return []
    ugv = scenario.ugvs[tr.index]
    c = np.array([ugv.x, ugv.y])
    starts = {m: _start_config(scenario, m, tr.index) for m in tr.mavs}
    xy = np.array([prep.disks[r][:2] for r in regs])
    b_reg = _rel_bearing(scenario, tr.index, xy)
    r_reg = np.hypot(xy[:, 0] - ugv.x, xy[:, 1] - ugv.y)
    b_start = {m: float(_rel_bearing(scenario, tr.index, starts[m][None, :2])[0]) for m in tr.mavs}
    r_start = {m: math.hypot(starts[m][0] - ugv.x, starts[m][1] - ugv.y) for m in tr.mavs}
    window = scenario.fov_h_rad - 2.0 * scenario.planner.fov_margin_rad
    srt = np.sort(b_reg)
    gaps = np.r_[np.diff(srt), srt[0] + 2.0 * math.pi - srt[-1]]
    i_gap = int(np.argmax(gaps))
    out: list[tuple[str, _Cand, int]] = []
    inner_first = sorted(tr.mavs, key=lambda m: r_start[m])
    for sign in (1, -1):
        # the sweep starts at the region just past the gap, a little before it
        first = float(srt[(i_gap + 1) % srt.size]) if sign > 0 else float(srt[i_gap])
        g = first - sign * min(0.1, 0.25 * float(gaps[i_gap]))
        lead = max(sign * b_start[m] for m in tr.mavs)  # the formation's leading bearing
        turn = float(wrap_angle(sign * g - lead))       # in the sweep direction
        paths = {m: _arc_configs(tr, c, r_start[m], ugv.yaw + b_start[m], sign * turn)
                 for m in tr.mavs}
        if any(p is None for p in paths.values()):
            continue
        ang = np.mod(sign * (b_reg - g), 2.0 * math.pi)
        bands = np.array_split(np.argsort(r_reg, kind="stable"), k)
        assignments = {"bands": {m: [int(i) for i in b] for m, b in zip(inner_first, bands, strict=True)}}
        by_angle = np.argsort(ang, kind="stable")
        lead_first = sorted(tr.mavs, key=lambda m: -sign * b_start[m])
        assignments["dealt"] = {m: [int(j) for j in by_angle[n::k]] for n, m in enumerate(lead_first)}
        for name, asg in assignments.items():
            cand: _Cand = []
            for m in tr.mavs:
                arc = paths[m]
                assert arc is not None
                gp = arc[-1]
                idx = sorted(asg[m], key=lambda i: float(ang[i]))
                idx = _span_limited_two_opt(gp[:2], xy, ang, idx, 0.25 * window)
                order = [regs[i] for i in idx]
                conf = (fixed_order_configs(gp[:2], np.array([_aim(prep.disks[r]) for r in order]))
                        if order else np.zeros((0, 3)))
                rows = _with_waypoints(scenario, tr, gp, order, conf, sign)
                marks = np.full((arc.shape[0], 1), -1.0)
                marks[-1] = GATHER
                cand.append((order, np.vstack([np.hstack([arc, marks]), rows])))
            out.append((f"gather-{name}-{'ccw' if sign > 0 else 'cw'}", cand, sign))
    return out


_GATHER_STEP_RAD = 0.3  # bearing between the waypoints of a gather arc


def _arc_configs(tr: _Tracker, c: np.ndarray, radius_m: float, bearing: float,
                 turn_rad: float) -> np.ndarray | None:
    """Waypoints (x, y, heading along the arc) every ``_GATHER_STEP_RAD`` on the arc of
    ``radius_m`` about ``c`` from ``bearing`` turning by ``turn_rad`` (world frame), the
    last one at the end; a waypoint not in a free cell of the tracker's grid moves in or
    out by up to 1 m (None if none is free)."""
    n = max(math.ceil(abs(turn_rad) / _GATHER_STEP_RAD), 1)
    rot = 1.0 if turn_rad >= 0.0 else -1.0
    rows = []
    for i in range(1, n + 1):
        b = bearing + turn_rad * i / n
        for dr in (0.0, 0.25, -0.25, 0.5, -0.5, 1.0, -1.0):
            p = c + (radius_m + dr) * np.array([math.cos(b), math.sin(b)])
            if bool(tr.grid.free_at(p[None, :])[0]):
                rows.append([float(p[0]), float(p[1]), b + rot * 0.5 * math.pi])
                break
        else:
            return None
    return np.array(rows, dtype=np.float64)



_TAIL_STEP_RAD = 0.3  # bearing between the ends of the MAVs of a ``+tail`` candidate


def _tail_candidates(scenario: PlanningScenario, prep: _Prepared,
                     tr: _Tracker) -> list[tuple[str, _Cand, int]]:
    """The sweep and gather candidates with tails (``NAME+tail``, a fallback): every MAV
    that ends its visits behind the others (in the sweep direction) goes on along an
    arc at its last range, so that the MAVs end ``_TAIL_STEP_RAD`` apart in bearing
    behind the one that ends furthest. Without them a MAV that is done hovers where it
    ends, and the FoV window then stops the others within ``fov_h`` of it: the last
    MAVs cannot finish their sweep."""
    ugv = scenario.ugvs[tr.index]
    c = np.array([ugv.x, ugv.y])
    out: list[tuple[str, _Cand, int]] = []
    for name, cand, sign in _sweep_candidates(scenario, prep, tr) + _gather_candidates(scenario, prep, tr):
        ends = []
        for m, (_order, conf) in zip(tr.mavs, cand, strict=True):
            pts = np.vstack([_start_config(scenario, m, tr.index)[None, :2], conf[:, :2]])
            b = np.unwrap(wrap_angle(np.arctan2(pts[:, 1] - c[1], pts[:, 0] - c[0]) - ugv.yaw))
            ends.append(sign * float(b[-1]))
        far = max(ends)
        tailed: _Cand = list(cand)
        for n, q in enumerate(sorted(range(len(cand)), key=lambda q: -ends[q])):
            order, conf = cand[q]
            turn = far - _TAIL_STEP_RAD * n - ends[q]
            if n == 0 or turn <= 0.05 or not conf.size:
                continue
            end = conf[-1, :2]
            arc = _arc_configs(tr, c, float(np.hypot(*(end - c))),
                               math.atan2(end[1] - c[1], end[0] - c[0]), sign * turn)
            if arc is None:
                break
            tailed[q] = (order, np.vstack([_as_targets(order, conf),
                                           np.hstack([arc, np.full((arc.shape[0], 1), -1.0)])]))
        else:
            if any(t is not o for t, o in zip(tailed, cand, strict=True)):
                out.append((f"{name}+tail", tailed, sign))
    return out


def _as_targets(order: list[int], conf: np.ndarray) -> np.ndarray:
    """Configurations with a 4th column naming each one's region (-1: a waypoint)."""
    if conf.shape[1] == 4:
        return conf
    target = [float(order[k]) if k < len(order) else -1.0 for k in range(conf.shape[0])]
    return np.column_stack([conf[:, :3], target])
