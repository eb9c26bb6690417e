"""Preparation of a planning scenario (steps 1-4 of ``covis.planning.dmtspn``): validation,
trackers, observable sub-disks of the neighbourhoods, bearing sectors per MAV.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from covis.errors import PlanningError
from covis.planning.assignment import assign_trackers, sector_assignment
from covis.planning.dubins import dubins_lengths
from covis.planning.paths import (
    FreeGrid,
    Tube,
    build_free_grid,
    fixed_order_configs,
    observable_subdisk,
)
from covis.planning.results import SkippedRegion
from covis.planning.scenario import (
    NeighborhoodSpec,
    PlanningScenario,
    mav_in_fov,
    validate_scenario,
)
from covis.planning.visibility import bearing_rad, segments_blocked, wrap_angle

log = logging.getLogger("covis.planning.dmtspn")


@dataclass(frozen=True, eq=False)  # holds arrays: identity equality
class _Tracker:
    index: int                     # UGV index
    mavs: tuple[int, ...]          # MAV indices
    tube: Tube                     # constrained admissible altitudes
    grid: FreeGrid                 # constrained free space
    regions: tuple[int, ...]       # region indices assigned to this tracker
    sectors: tuple[tuple[int, ...], ...]  # regions per MAV (aligned with mavs)


@dataclass(frozen=True, eq=False)  # holds arrays: identity equality
class _Prepared:
    trackers: tuple[_Tracker, ...]
    tracker_of: np.ndarray         # UGV index per MAV
    disks: dict[int, tuple[float, float, float]]
    skipped: tuple[SkippedRegion, ...]
    free_tubes: dict[float, Tube]  # baseline: clearance only, at each MAV's start altitude
    free_grids: dict[float, FreeGrid]


def _z_grid(scenario: PlanningScenario) -> np.ndarray:
    lim = scenario.limits
    step = scenario.planner.altitude_step_m
    return np.arange(lim.min_altitude_m, lim.max_altitude_m + 0.5 * step, step)


def _bounds(scenario: PlanningScenario) -> tuple[float, float, float, float]:
    pts = [[u.x, u.y] for u in scenario.ugvs] + [[m.x, m.y] for m in scenario.mavs]
    reg = scenario.regions()
    pts += (reg[:, :2] + reg[:, 2:3]).tolist() + (reg[:, :2] - reg[:, 2:3]).tolist()
    lo, hi = scenario.boxes()
    if lo.shape[0]:
        pts += lo[:, :2].tolist() + hi[:, :2].tolist()
    arr = np.array(pts, dtype=np.float64)
    margin = 2.0 + 2.0 * scenario.limits.turning_radius_m
    x0, y0 = arr.min(axis=0) - margin
    x1, y1 = arr.max(axis=0) + margin
    return float(x0), float(y0), float(x1), float(y1)


_KEEPOUT_MARGIN_M = 0.3  # keep-out radius beyond the separation round other trackers' starts


def _tube(scenario: PlanningScenario, ugv_index: int | None,
          tracker_of: np.ndarray | None = None) -> Tube:
    """The admissible altitudes of the MAVs of UGV ``ugv_index`` (None: the baseline's
    clearance-only space). With ``tracker_of`` and the separation on, the starts of the
    other trackers' MAVs are kept out (``min_separation_m`` + 0.3 m, less where one of
    this tracker's starts is nearer): a MAV that has not left yet holds its start for
    the trackers timed before it (``covis.planning.dmtspn._coordinated``), so their paths
    go round it."""
    lo, hi = scenario.boxes()
    opt = scenario.planner
    if ugv_index is None:  # baseline: boxes only (it keeps its start altitude where it can)
        return Tube(None, None, lo, hi, _z_grid(scenario), opt.clearance_m, 0.0, min_cells=1)
    u = scenario.ugvs[ugv_index]
    keep_xy, keep_r = np.zeros((0, 2)), np.zeros(0)
    if tracker_of is not None and opt.min_separation_m > 0.0:
        xy = np.array([[m.x, m.y] for m in scenario.mavs]).reshape(-1, 2)
        own = xy[tracker_of == ugv_index]
        keep_xy = xy[tracker_of != ugv_index]
        if keep_xy.shape[0] and own.shape[0]:
            gap = np.linalg.norm(keep_xy[:, None, :] - own[None, :, :], axis=2).min(axis=1)
            keep_r = np.minimum(opt.min_separation_m + _KEEPOUT_MARGIN_M, gap - 0.15)
        else:
            keep_r = np.full(keep_xy.shape[0], opt.min_separation_m + _KEEPOUT_MARGIN_M)
    return Tube(np.array([u.x, u.y, u.lidar_height_m]),
                scenario.fov_v_rad / 2.0 - opt.fov_margin_rad, lo, hi, _z_grid(scenario),
                opt.clearance_m, min(0.1, max(opt.clearance_m, 0.02)), keepout_xy=keep_xy,
                keepout_r_m=keep_r)


def _start_admissible(scenario: PlanningScenario, tube: Tube, x: float, y: float,
                      z: float) -> bool:
    """Whether a MAV start is admissible for a tracker's tube: inside the tube's altitude
    run at (x, y), or within one altitude step of it (the tube is sampled on a grid) and
    admissible by the exact tests the tube samples: elevation from the lidar within the
    vertical FoV minus margin, the sight line clear of the boxes grown by the LoS margin,
    the point outside the boxes grown by the clearance. ``_build_path`` lets the path's
    first stretch leave such a start toward the tube."""
    zlo, zhi = tube.bounds(np.array([[x, y]]))
    if not np.isfinite(zlo[0]):
        return False
    if zlo[0] <= z <= zhi[0]:
        return True
    step = scenario.planner.altitude_step_m
    if not (zlo[0] - step <= z <= zhi[0] + step):
        return False
    assert tube.lidar_xyz is not None and tube.half_fov_v_rad is not None
    lid = tube.lidar_xyz
    p = np.array([x, y, z])
    if abs(math.atan2(z - lid[2], math.hypot(x - lid[0], y - lid[1]))) > tube.half_fov_v_rad:
        return False
    lo, hi = tube.box_min, tube.box_max
    if lo.shape[0] == 0:
        return True
    if np.any(np.all((p >= lo - tube.clearance_m) & (p <= hi + tube.clearance_m), axis=1)):
        return False
    return not bool(segments_blocked(lid[None, :], p[None, :], lo - tube.los_margin_m,
                                     hi + tube.los_margin_m)[0])


def _rel_bearing(scenario: PlanningScenario, u: int, xy: np.ndarray) -> np.ndarray:
    ugv = scenario.ugvs[u]
    return np.asarray(wrap_angle(bearing_rad(np.array([ugv.x, ugv.y]), xy) - ugv.yaw))


def _start_config(scenario: PlanningScenario, m: int, u: int) -> np.ndarray:
    mav = scenario.mavs[m]
    ugv = scenario.ugvs[u]
    yaw = mav.yaw if mav.yaw is not None else math.atan2(mav.y - ugv.y, mav.x - ugv.x)
    return np.array([mav.x, mav.y, yaw])


def _aim_radius(radius_m: float) -> float:
    return radius_m - min(0.06, 0.5 * radius_m)


def _aim(disk: tuple[float, float, float]) -> tuple[float, float, float]:
    return (disk[0], disk[1], _aim_radius(disk[2]))


def _est_time(length_m: float, v: float, a: float) -> float:
    """Trapezoidal time for a straight run of ``length_m`` from rest to rest."""
    if length_m <= v * v / a:
        return 2.0 * math.sqrt(length_m / a)
    return length_m / v + v / a


def _sweep_order(scenario: PlanningScenario, u: int, regions: tuple[int, ...],
                 disks: dict[int, tuple[float, float, float]], ccw: bool) -> list[int]:
    xy = np.array([disks[r][:2] for r in regions])
    b = _rel_bearing(scenario, u, xy)
    idx = np.argsort(b if ccw else -b, kind="stable")
    return [regions[int(i)] for i in idx]


def _order_length(start: np.ndarray, configs: np.ndarray, rho: float) -> float:
    q = np.vstack([start, configs])
    lengths, _ = dubins_lengths(q[:-1], q[1:], rho)
    return float(lengths.sum())


def _prepare(scenario: PlanningScenario, *, free_space: bool = True) -> _Prepared:
    """Trackers, observable disks and sectors; ``free_space``: also the baseline's
    clearance-only tube and grid (``free_tubes``, ``free_grids``; empty otherwise)."""
    validate_scenario(scenario)
    n_u = len(scenario.ugvs)
    ugv_xy = np.array([[u.x, u.y] for u in scenario.ugvs])
    mav_xy = np.array([[m.x, m.y] for m in scenario.mavs])
    adm = np.array([[mav_in_fov(u, m.x, m.y, scenario.fov_h_rad) for m in scenario.mavs]
                    for u in scenario.ugvs])
    tracker_of = assign_trackers(ugv_xy, mav_xy, adm)
    bounds = _bounds(scenario)
    cell = scenario.planner.grid_m
    opt = scenario.planner
    window = scenario.fov_h_rad - 2.0 * opt.fov_margin_rad

    tubes: dict[int, Tube] = {}
    grids: dict[int, FreeGrid] = {}
    for u in range(n_u):
        mavs = np.flatnonzero(tracker_of == u)
        if mavs.size == 0:
            continue
        tubes[u] = _tube(scenario, u, tracker_of)
        for m_i in mavs:
            mav = scenario.mavs[int(m_i)]
            if not _start_admissible(scenario, tubes[u], mav.x, mav.y, mav.altitude_m):
                raise PlanningError(
                    f"mavs[{int(m_i)}] ({mav.id}): start altitude {mav.altitude_m:g} m is not in "
                    f"line of sight / vertical FoV of its tracker {scenario.ugvs[u].id} "
                    f"(with {opt.fov_margin_rad:g} rad margin and {opt.clearance_m:g} m clearance)")
        rel = _rel_bearing(scenario, u, mav_xy[mavs])
        if rel.size > 1 and float(rel.max() - rel.min()) > window:
            raise PlanningError(
                f"MAVs of tracker {scenario.ugvs[u].id} start {float(rel.max() - rel.min()):.3f} rad "
                f"apart, more than the FoV minus margins ({window:.3f} rad)")
        grids[u] = build_free_grid(tubes[u], bounds, cell, mav_xy[mavs])

    # observable part of each region, tracker by distance
    disks: dict[int, tuple[float, float, float]] = {}
    region_tracker: dict[int, int] = {}
    skipped: list[SkippedRegion] = []
    min_r = max(cell, 0.1)
    home_rel = {u: _rel_bearing(scenario, u, mav_xy[tracker_of == u]) for u in grids}
    for i, nb in enumerate(scenario.neighborhoods):
        def rank(u: int, _nb: NeighborhoodSpec = nb) -> tuple[float, float]:
            # a tracker whose MAVs' starts all lie within the window of the region first
            b = float(_rel_bearing(scenario, u, np.array([[_nb.x, _nb.y]]))[0])
            excess = max(0.0, float(np.max(np.abs(b - home_rel[u]))) - window)
            return excess, float(np.hypot(_nb.x - ugv_xy[u, 0], _nb.y - ugv_xy[u, 1]))

        order = sorted(grids, key=rank)
        for u in order:
            sub = observable_subdisk(grids[u], nb.x, nb.y, nb.radius, min_r)
            if sub is not None:
                disks[i] = sub
                region_tracker[i] = u
                break
        else:
            skipped.append(SkippedRegion(i, _skip_reason(scenario, tubes, nb.x, nb.y, nb.radius)))
            log.info("skipping neighbourhood %d: %s", i, skipped[-1].reason)
    if not disks:
        raise PlanningError("no neighbourhood can be observed: every one was skipped ("
                            + "; ".join(f"[{s.index}] {s.reason}" for s in skipped[:3]) + ")")

    def build(assign: dict[int, int]) -> tuple[list[_Tracker], float]:
        out, worst = [], 0.0
        for u in sorted(grids):
            t_mavs = tuple(int(m) for m in np.flatnonzero(tracker_of == u))
            regs = tuple(i for i in sorted(disks) if assign[i] == u)
            sectors_r = (_sectors(scenario, u, t_mavs, regs, disks) if regs
                         else tuple(() for _ in t_mavs))
            worst = max(worst, _sectors_time(scenario, u, t_mavs, sectors_r, disks))
            out.append(_Tracker(u, t_mavs, tubes[u], grids[u], regs, sectors_r))
        return out, worst

    trackers, est = build(region_tracker)
    if len(grids) > 1:
        # regions balanced over the trackers, kept if the estimated makespan is lower
        alt_disks, alt_assign = dict(disks), dict(region_tracker)
        _balance(scenario, grids, tracker_of, alt_disks, alt_assign, min_r)
        if alt_assign != region_tracker:
            kept = dict(disks)
            disks.update(alt_disks)
            alt_trackers, alt_est = build(alt_assign)
            if alt_est < est:
                trackers = alt_trackers
                log.debug("regions balanced over the trackers: estimated %.1f s instead of %.1f s",
                          alt_est, est)
            else:
                disks.clear()
                disks.update(kept)
    free_tubes: dict[float, Tube] = {}
    free_grids: dict[float, FreeGrid] = {}
    if free_space:  # the baseline's clearance-only space
        free_tube = _tube(scenario, None)
        free_grid = build_free_grid(free_tube, bounds, cell, mav_xy)
        free_tubes = {mv.altitude_m: free_tube for mv in scenario.mavs}
        free_grids = {mv.altitude_m: free_grid for mv in scenario.mavs}
    return _Prepared(tuple(trackers), tracker_of, disks, tuple(skipped), free_tubes, free_grids)


_BALANCE_DETOUR_M = 3.0  # how much farther from its new UGV a moved region may be


def _balance(scenario: PlanningScenario, grids: dict[int, FreeGrid], tracker_of: np.ndarray,
             disks: dict[int, tuple[float, float, float]], region_tracker: dict[int, int],
             min_r: float) -> None:
    """Regions per MAV balanced over the trackers (in place): while the tracker with the
    most regions per MAV can give one to the one with the fewest (observable from it,
    at most ``_BALANCE_DETOUR_M`` farther from its UGV than from the giver's) and that
    lowers the larger of the two loads, the region whose distance grows least moves.
    The nearest tracker alone leaves a tracker with one MAV as much to do as one with
    three."""
    n_m = {u: int(np.sum(tracker_of == u)) for u in grids}
    ugv = {u: np.array([scenario.ugvs[u].x, scenario.ugvs[u].y]) for u in grids}
    nb = scenario.neighborhoods
    refused: set[tuple[int, int]] = set()
    for _ in range(len(disks)):
        count = {u: sum(1 for t in region_tracker.values() if t == u) for u in grids}
        load = {u: count[u] / n_m[u] for u in grids}
        heavy = max(grids, key=lambda u: load[u])
        light = min(grids, key=lambda u: load[u])
        if max(load[heavy] - 1.0 / n_m[heavy], load[light] + 1.0 / n_m[light]) >= load[heavy]:
            return
        cands = []
        for i, t in region_tracker.items():
            if t != heavy or (i, light) in refused:
                continue
            p = np.array([nb[i].x, nb[i].y])
            extra = float(np.hypot(*(p - ugv[light])) - np.hypot(*(p - ugv[heavy])))
            if extra <= _BALANCE_DETOUR_M:
                cands.append((extra, i))
        for _extra, i in sorted(cands):
            sub = observable_subdisk(grids[light], nb[i].x, nb[i].y, nb[i].radius, min_r)
            if sub is None:
                refused.add((i, light))
                continue
            disks[i] = sub
            region_tracker[i] = light
            break
        else:
            return


def _sectors_time(scenario: PlanningScenario, u: int, mavs: tuple[int, ...],
                  sectors: tuple[tuple[int, ...], ...],
                  disks: dict[int, tuple[float, float, float]]) -> float:
    """The longest estimated time of a MAV sweeping its sector (either direction)."""
    lim = scenario.limits
    worst = 0.0
    for m, sec in zip(mavs, sectors, strict=True):
        if not sec:
            continue
        start = _start_config(scenario, m, u)
        best = math.inf
        for ccw in (True, False):
            order = _sweep_order(scenario, u, sec, disks, ccw)
            conf = fixed_order_configs(start[:2], np.array([_aim(disks[r]) for r in order]))
            best = min(best, _order_length(start, conf, lim.turning_radius_m))
        worst = max(worst, _est_time(best, lim.max_speed_m_s, lim.max_accel_m_s2))
    return worst


def _sectors(scenario: PlanningScenario, u: int, mavs: tuple[int, ...], regs: tuple[int, ...],
             disks: dict[int, tuple[float, float, float]]) -> tuple[tuple[int, ...], ...]:
    """Bearing sectors of ``regs`` per MAV, improved on the estimated (sweep) makespan."""
    lim = scenario.limits
    starts = {m: _start_config(scenario, m, u) for m in mavs}

    def est(k: int, idx: tuple[int, ...]) -> float:
        m = mavs[k]
        rs = tuple(regs[i] for i in idx)
        best = math.inf
        for ccw in (True, False):
            order = _sweep_order(scenario, u, rs, disks, ccw)
            conf = fixed_order_configs(starts[m][:2], np.array([_aim(disks[r]) for r in order]))
            best = min(best, _order_length(starts[m], conf, lim.turning_radius_m))
        return _est_time(best, lim.max_speed_m_s, lim.max_accel_m_s2)

    mav_xy = np.array([[scenario.mavs[m].x, scenario.mavs[m].y] for m in mavs])
    sectors = sector_assignment(
        _rel_bearing(scenario, u, np.array([disks[r][:2] for r in regs])),
        _rel_bearing(scenario, u, mav_xy), est, max_iterations=scenario.planner.max_iterations)
    return tuple(tuple(regs[i] for i in sec) for sec in sectors)


def _skip_reason(scenario: PlanningScenario, tubes: dict[int, Tube], x: float, y: float,
                 r: float) -> str:
    ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    rr = np.r_[0.0, np.repeat([0.5 * r, r], 24)]
    aa = np.r_[0.0, np.tile(ang, 2)]
    pts = np.column_stack([x + rr * np.cos(aa), y + rr * np.sin(aa)])
    lim = scenario.limits
    if any(np.isfinite(t.bounds(pts)[0]).any() for t in tubes.values()):
        return ("its observable part is too small or not reachable from the MAVs' starts "
                "without leaving line of sight / vertical FoV")
    return (f"no altitude in [{lim.min_altitude_m:g}, {lim.max_altitude_m:g}] m is in line of "
            "sight of a tracker lidar within the vertical FoV (and clear of obstacles)")
