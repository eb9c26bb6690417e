"""Tour candidates per tracker (step 5 of ``covis.planning.dmtspn``) and the 3D path of
one MAV along a visit order (legs, detours, altitude, admissible speed).
"""

from __future__ import annotations

import math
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
                dt_s: float) -> _Built:
    lim = scenario.limits
    pieces = [start[None, :2]]
    q_prev = start
    for k, q in enumerate(configs):
        try:
            pts, _ = leg_xy(q_prev, q, lim.turning_radius_m, _PATH_STEP_M, grid, tube,
                            _TUBE_STEP_M)
        except PlanningError as exc:
            if k < len(order):  # a leg to a region (not the return to the start)
                raise UnreachableRegionError(str(exc), region=order[k]) from None
            raise
        pieces.append(pts[1:])
        q_prev = q
    xy = np.vstack(pieces)
    seg = np.hypot(*np.diff(xy, axis=0).T)
    keep = np.r_[True, seg > 1e-9]
    xy = xy[keep]
    # uniform spacing for the altitude smoothing
    h = np.r_[0.0, np.cumsum(np.hypot(*np.diff(xy, axis=0).T))]
    if h[-1] > 0:
        n = max(int(np.ceil(h[-1] / _PATH_STEP_M)), 1)
        hq = np.linspace(0.0, h[-1], n + 1)
        xy = np.column_stack([np.interp(hq, h, xy[:, 0]), np.interp(hq, h, xy[:, 1])])
        h = hq
    lo, hi = tube_along(tube, xy, h, _TUBE_STEP_M)
    if not np.all(np.isfinite(lo)):
        k = int(np.argmax(~np.isfinite(lo)))
        raise PlanningError(f"path leaves the admissible space at ({xy[k, 0]:.2f}, {xy[k, 1]:.2f})")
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
    opt = scenario.planner
    keys = ("dtspn", "ccw", "cw", "converge")
    out: dict[str, _Cand] = {k: [] for k in (*keys, *(f"{k}+return" for k in keys))}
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
        # aim inside the disk so that a sample (<= v dt apart) falls in it
        radii = np.array([_aim_radius(prep.disks[r][2]) for r in regs])
        for closed in (False, True):
            tour = solve_dtspn(centers, radii, lim.turning_radius_m,
                               time_limit_s=opt.dtspn_time_limit_s, rng=rng, start=start,
                               closed=closed, max_rounds=1)
            conf = np.asarray(tour.configs)
            if closed:
                conf = np.vstack([conf, start])
            out["dtspn+return" if closed else "dtspn"].append(([regs[i] for i in tour.order], conf))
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
