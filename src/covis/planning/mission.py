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
7. ``check_plan`` evaluates every sample independently; a constrained plan with any
   violation raises ``PlanningError`` (never a plan that silently violates).

The baseline (``constrained=False``) is the same DMTSPN without LoS/FoV: same
assignment and neighbourhoods, shortest tour per MAV, each MAV flying as fast as its
limits allow; its tracker turns toward the MAVs' mean bearing at its maximum rate.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from covis.errors import PlanningError
from covis.planning.assignment import assign_trackers, sector_assignment
from covis.planning.dtspn import solve_dtspn
from covis.planning.dubins import dubins_lengths
from covis.planning.paths import (
    FreeGrid,
    Tube,
    altitude_profile,
    build_free_grid,
    fixed_order_configs,
    leg_xy,
    observable_subdisk,
    tube_along,
)
from covis.planning.scenario import (
    NeighborhoodSpec,
    PlanningScenario,
    mav_in_fov,
    validate_scenario,
)
from covis.planning.timing import PathProfile, admissible_speed, advance_jointly, turn_caps
from covis.planning.visibility import (
    bearing_rad,
    points_in_boxes,
    segments_blocked,
    wrap_angle,
)

__all__ = [
    "ConstraintReport",
    "MavTrajectory",
    "MissionPlan",
    "PlanPair",
    "SkippedRegion",
    "UgvTrajectory",
    "check_plan",
    "mav_state_at",
    "plan_both",
    "plan_mission",
    "ugv_yaw_at",
]

log = logging.getLogger(__name__)

_PATH_STEP_M = 0.01      # spacing of the dense path polylines
_TUBE_STEP_M = 0.05      # spacing of the altitude-tube evaluation along paths
_SPEED_MARGIN = 0.98     # fraction of the speed limit used by the planner
_ACCEL_MARGIN = 0.95     # fraction of the acceleration limit used by the planner
_YAW_RATE_MARGIN = 0.9   # fraction of the yaw-rate limit left to MAV bearing rates
_TOL = 1e-9


# --------------------------------------------------------------------------- results
@dataclass(frozen=True, eq=False)  # holds arrays: identity equality
class UgvTrajectory:
    id: str
    samples: np.ndarray  # (T, 4): t, x, y, yaw


@dataclass(frozen=True, eq=False)  # holds arrays: identity equality
class MavTrajectory:
    id: str
    tracker: str
    visits: tuple[int, ...]
    samples: np.ndarray  # (T, 6): t, x, y, z, yaw, speed


@dataclass(frozen=True)
class SkippedRegion:
    index: int
    reason: str


@dataclass(frozen=True, eq=False)  # holds arrays: identity equality
class MissionPlan:
    """A timed plan for all robots on one time grid."""

    makespan_s: float
    dt_s: float
    constrained: bool
    ugvs: tuple[UgvTrajectory, ...]
    mavs: tuple[MavTrajectory, ...]
    visit_disks: dict[int, tuple[float, float, float]] = field(default_factory=dict)
    """Disk actually aimed at for each visited region (inside the region's disk)."""
    skipped: tuple[SkippedRegion, ...] = ()

    @property
    def t_s(self) -> np.ndarray:
        return self.ugvs[0].samples[:, 0]

    def to_contract(self) -> dict[str, Any]:
        """The PLAN object of issue 4's plan.json."""
        return {
            "makespan_s": round(float(self.makespan_s), 6),
            "ugvs": [{"id": u.id, "samples": np.round(u.samples, 6).tolist()} for u in self.ugvs],
            "mavs": [{"id": m.id, "tracker": m.tracker, "visits": [int(v) for v in m.visits],
                      "samples": np.round(m.samples, 6).tolist()} for m in self.mavs],
        }


@dataclass(frozen=True, eq=False)  # holds arrays: identity equality
class PlanPair:
    ours: MissionPlan
    baseline: MissionPlan
    skipped: tuple[SkippedRegion, ...]

    def to_contract(self, fov_h_rad: float) -> dict[str, Any]:
        return {
            "fov_h_rad": float(fov_h_rad),
            "ours": self.ours.to_contract(),
            "baseline": self.baseline.to_contract(),
            "skipped": [{"region": s.index, "reason": s.reason} for s in self.skipped],
        }


@dataclass(frozen=True, eq=False)  # holds arrays: identity equality
class ConstraintReport:
    """Per-sample evaluation of a plan (fractions over all MAV samples)."""

    n_samples: int
    fov_violation_fraction: float      # horizontal or vertical FoV
    fov_h_violation_fraction: float
    fov_v_violation_fraction: float
    los_violation_fraction: float
    collision_fraction: float
    speed_violation_fraction: float
    accel_violation_fraction: float
    yaw_rate_violation_fraction: float  # over UGV samples
    max_angular_separation_rad: float
    max_speed_m_s: float
    max_accel_m_s2: float
    max_yaw_rate_rad_s: float
    grid_ok: bool
    unvisited: tuple[int, ...]
    separation_rad: dict[str, np.ndarray] = field(default_factory=dict)
    """Per tracker with >= 2 MAVs: the largest pairwise bearing separation at each sample."""

    @property
    def any_violation_fraction(self) -> float:
        return max(self.fov_violation_fraction, self.los_violation_fraction,
                   self.collision_fraction, self.speed_violation_fraction,
                   self.accel_violation_fraction, self.yaw_rate_violation_fraction)

    @property
    def ok(self) -> bool:
        return self.any_violation_fraction == 0.0 and self.grid_ok and not self.unvisited

    def problems(self) -> list[str]:
        out = []
        for name in ("fov_h", "fov_v", "los", "speed", "accel", "yaw_rate"):
            frac = getattr(self, f"{name}_violation_fraction")
            if frac > 0:
                out.append(f"{name} violated at {100 * frac:.2f}% of samples")
        if self.collision_fraction > 0:
            out.append(f"inside an obstacle at {100 * self.collision_fraction:.2f}% of samples")
        if not self.grid_ok:
            out.append("robots not on one time grid with dt <= 0.05 s")
        if self.unvisited:
            out.append(f"regions {list(self.unvisited)} not reached")
        return out

    def summary(self) -> dict[str, Any]:
        return {k: (float(v) if isinstance(v, float | np.floating) else v)
                for k, v in self.__dict__.items() if k != "separation_rad"} | {
            "ok": self.ok, "any_violation_fraction": self.any_violation_fraction,
            "unvisited": list(self.unvisited)}


# ------------------------------------------------------------------------- checking
def check_plan(plan: MissionPlan, scenario: PlanningScenario) -> ConstraintReport:
    """Evaluate every sample of ``plan`` against ``scenario``'s constraints.

    Independent of the planner: horizontal FoV with the UGV's actual yaw samples,
    vertical FoV, LoS by the slab test, collision (sample inside a box or a segment
    between consecutive samples crossing one), speed and acceleration by finite
    differences (and the reported speed), UGV yaw rate, a common time grid, visits.
    """
    lim = scenario.limits
    ugv_spec = {u.id: u for u in scenario.ugvs}
    ugv_traj = {u.id: u for u in plan.ugvs}
    box_lo, box_hi = scenario.boxes()
    t = plan.ugvs[0].samples[:, 0]
    dt = np.diff(t)
    grid_ok = bool(t.size >= 2 and np.all(dt > 0) and np.all(dt <= 0.05 + 1e-9))
    for samples in [u.samples for u in plan.ugvs] + [m.samples for m in plan.mavs]:
        if samples.shape[0] != t.size or not np.array_equal(samples[:, 0], t):
            grid_ok = False
    n_total = 0
    cnt = {k: 0 for k in ("h", "v", "los", "col", "speed", "accel")}
    max_speed = max_acc = 0.0
    bearings: dict[str, list[np.ndarray]] = {}
    unvisited: list[int] = []
    regions = scenario.regions()
    for m in plan.mavs:
        s = m.samples
        u = ugv_spec[m.tracker]
        us = ugv_traj[m.tracker].samples
        if s.shape[0] != us.shape[0]:
            raise PlanningError(f"MAV {m.id} and UGV {u.id} have different sample counts")
        n = s.shape[0]
        n_total += n
        p = s[:, 1:4]
        lidar = np.column_stack([us[:, 1], us[:, 2], np.full(n, u.lidar_height_m)])
        rel = p - lidar
        b = np.arctan2(rel[:, 1], rel[:, 0])
        bearings.setdefault(m.tracker, []).append(b)
        cnt["h"] += int(np.sum(np.abs(wrap_angle(b - us[:, 3])) > scenario.fov_h_rad / 2 + _TOL))
        elev = np.arctan2(rel[:, 2], np.hypot(rel[:, 0], rel[:, 1]))
        cnt["v"] += int(np.sum(np.abs(elev) > scenario.fov_v_rad / 2 + _TOL))
        cnt["los"] += int(np.sum(segments_blocked(lidar, p, box_lo, box_hi)))
        inside = points_in_boxes(p, box_lo, box_hi)
        inside[1:] |= segments_blocked(p[:-1], p[1:], box_lo, box_hi)
        cnt["col"] += int(np.sum(inside))
        d = np.diff(t)
        if n >= 2:
            vel = np.linalg.norm(np.diff(p, axis=0), axis=1) / d
            spd = np.maximum(np.r_[vel, 0.0], s[:, 5])
            cnt["speed"] += int(np.sum(spd > lim.max_speed_m_s * (1 + 1e-6) + _TOL))
            max_speed = max(max_speed, float(spd.max()))
        if n >= 3:
            acc = np.linalg.norm(p[2:] - 2 * p[1:-1] + p[:-2], axis=1) / (d[1:] * d[:-1])
            cnt["accel"] += int(np.sum(acc > lim.max_accel_m_s2 * (1 + 1e-6) + _TOL))
            max_acc = max(max_acc, float(acc.max()))
        for r in m.visits:
            cx, cy, rad = regions[r]
            if np.min(np.hypot(p[:, 0] - cx, p[:, 1] - cy)) > rad + 1e-6:
                unvisited.append(int(r))
    yaw_viol = 0
    n_yaw = 0
    max_rate = 0.0
    for ut in plan.ugvs:
        us = ut.samples
        rate = np.abs(wrap_angle(np.diff(us[:, 3]))) / np.diff(us[:, 0])
        n_yaw += rate.size
        yaw_viol += int(np.sum(rate > ugv_spec[ut.id].max_yaw_rate_rad_s * (1 + 1e-6) + _TOL))
        if rate.size:
            max_rate = max(max_rate, float(rate.max()))
    seps: dict[str, np.ndarray] = {}
    for tid, bs in bearings.items():
        if len(bs) < 2:
            continue
        arr = np.array(bs)  # (K, T)
        diff = np.abs(wrap_angle(arr[:, None, :] - arr[None, :, :]))
        seps[tid] = diff.max(axis=(0, 1))
    max_sep = max((float(v.max()) for v in seps.values()), default=0.0)
    nt = max(n_total, 1)
    return ConstraintReport(
        n_samples=n_total,
        fov_violation_fraction=_fov_union(plan, scenario) / nt,
        fov_h_violation_fraction=cnt["h"] / nt,
        fov_v_violation_fraction=cnt["v"] / nt,
        los_violation_fraction=cnt["los"] / nt,
        collision_fraction=cnt["col"] / nt,
        speed_violation_fraction=cnt["speed"] / nt,
        accel_violation_fraction=cnt["accel"] / nt,
        yaw_rate_violation_fraction=yaw_viol / max(n_yaw, 1),
        max_angular_separation_rad=max_sep,
        max_speed_m_s=max_speed,
        max_accel_m_s2=max_acc,
        max_yaw_rate_rad_s=max_rate,
        grid_ok=grid_ok,
        unvisited=tuple(sorted(set(unvisited))),
        separation_rad=seps,
    )


def _fov_union(plan: MissionPlan, scenario: PlanningScenario) -> int:
    """Number of MAV samples outside the horizontal or the vertical FoV."""
    ugv_spec = {u.id: u for u in scenario.ugvs}
    ugv_traj = {u.id: u for u in plan.ugvs}
    total = 0
    for m in plan.mavs:
        us = ugv_traj[m.tracker].samples
        rel = m.samples[:, 1:4] - np.column_stack(
            [us[:, 1], us[:, 2], np.full(us.shape[0], ugv_spec[m.tracker].lidar_height_m)])
        b = np.arctan2(rel[:, 1], rel[:, 0])
        elev = np.arctan2(rel[:, 2], np.hypot(rel[:, 0], rel[:, 1]))
        bad = (np.abs(wrap_angle(b - us[:, 3])) > scenario.fov_h_rad / 2 + _TOL) | (
            np.abs(elev) > scenario.fov_v_rad / 2 + _TOL)
        total += int(bad.sum())
    return total


# ------------------------------------------------------------------ state queries
def _row_at(samples: np.ndarray, t_s: float) -> np.ndarray:
    t = samples[:, 0]
    return np.array([np.interp(t_s, t, samples[:, k]) for k in range(samples.shape[1])])


def mav_state_at(plan: MissionPlan, mav_id: str, t_s: float) -> tuple[float, float, float, float]:
    """Interpolated (x, y, z, yaw) of a MAV at time ``t_s`` (clamped to the plan)."""
    for m in plan.mavs:
        if m.id == mav_id:
            s = m.samples
            row = _row_at(s, t_s)
            yaw = float(np.interp(t_s, s[:, 0], np.unwrap(s[:, 4])))
            return float(row[1]), float(row[2]), float(row[3]), float(wrap_angle(yaw))
    raise PlanningError(f"unknown MAV {mav_id!r}")


def ugv_yaw_at(plan: MissionPlan, ugv_id: str, t_s: float) -> float:
    """Interpolated yaw of a UGV at time ``t_s`` (clamped to the plan)."""
    for u in plan.ugvs:
        if u.id == ugv_id:
            s = u.samples
            return float(wrap_angle(np.interp(t_s, s[:, 0], np.unwrap(s[:, 3]))))
    raise PlanningError(f"unknown UGV {ugv_id!r}")


# ------------------------------------------------------------------- preparation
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


def _tube(scenario: PlanningScenario, ugv_index: int | None) -> Tube:
    lo, hi = scenario.boxes()
    opt = scenario.planner
    if ugv_index is None:  # baseline: boxes only (it keeps its start altitude where it can)
        return Tube(None, None, lo, hi, _z_grid(scenario), opt.clearance_m, 0.0, min_cells=1)
    u = scenario.ugvs[ugv_index]
    return Tube(np.array([u.x, u.y, u.lidar_height_m]),
                scenario.fov_v_rad / 2.0 - opt.fov_margin_rad, lo, hi, _z_grid(scenario),
                opt.clearance_m, min(0.1, max(opt.clearance_m, 0.02)))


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


def _prepare(scenario: PlanningScenario) -> _Prepared:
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
        tubes[u] = _tube(scenario, u)
        for m_i in mavs:
            mav = scenario.mavs[int(m_i)]
            zlo, zhi = tubes[u].bounds(np.array([[mav.x, mav.y]]))
            if not (zlo[0] <= mav.altitude_m <= zhi[0]):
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

    trackers = []
    for u in sorted(grids):
        t_mavs = tuple(int(m) for m in np.flatnonzero(tracker_of == u))
        regs = tuple(i for i in sorted(disks) if region_tracker[i] == u)
        sectors_r = (_sectors(scenario, u, t_mavs, regs, disks) if regs
                     else tuple(() for _ in t_mavs))
        trackers.append(_Tracker(u, t_mavs, tubes[u], grids[u], regs, sectors_r))
    free_tube = _tube(scenario, None)
    free_grid = build_free_grid(free_tube, bounds, cell, mav_xy)
    free_tubes = {mv.altitude_m: free_tube for mv in scenario.mavs}
    free_grids = {mv.altitude_m: free_grid for mv in scenario.mavs}
    return _Prepared(tuple(trackers), tracker_of, disks, tuple(skipped), free_tubes, free_grids)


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


# --------------------------------------------------------------------- solving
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
    for q in configs:
        pts, _ = leg_xy(q_prev, q, lim.turning_radius_m, _PATH_STEP_M, grid, tube, _TUBE_STEP_M)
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


@dataclass(frozen=True, eq=False)  # holds arrays: identity equality
class _TrackerMotion:
    tracker: _Tracker
    built: list[_Built]
    s: np.ndarray        # (T, K)
    v: np.ndarray        # (T, K)
    yaw: np.ndarray      # (T,) tracker yaw


def _solve_tracker(scenario: PlanningScenario, prep: _Prepared, tr: _Tracker,
                   rng: np.random.Generator, constrained: bool, dt_s: float) -> _TrackerMotion:
    lim = scenario.limits
    ugv = scenario.ugvs[tr.index]
    opt = scenario.planner
    window = scenario.fov_h_rad - 2.0 * opt.fov_margin_rad
    a_t = 0.8 * _ACCEL_MARGIN * lim.max_accel_m_s2
    best: _TrackerMotion | None = None
    errors: list[str] = []
    for name, cand in _tracker_candidates(scenario, prep, tr, rng, constrained):
        if name.endswith("+return") and best is not None:
            break  # closed tours only when no open candidate can be timed
        try:
            built = [
                _build_path(scenario, _start_config(scenario, m, tr.index),
                            scenario.mavs[m].altitude_m, order, conf,
                            tr.grid if constrained else prep.free_grids[scenario.mavs[m].altitude_m],
                            tr.tube if constrained else prep.free_tubes[scenario.mavs[m].altitude_m],
                            (ugv.x, ugv.y, ugv.yaw),
                            ugv.max_yaw_rate_rad_s if constrained else None, dt_s)
                for m, (order, conf) in zip(tr.mavs, cand, strict=True)
            ]
            profiles = [b.profile for b in built]
            est = sum(_est_time(p.length_m, lim.max_speed_m_s, lim.max_accel_m_s2)
                      for p in profiles)
            max_steps = int(20.0 * (est + 10.0) / dt_s) + 100
            if constrained:
                rel0 = np.array([p.bearing_rad[0] for p in profiles])
                mid0 = 0.5 * float(rel0.max() + rel0.min())
                rate = 0.95 * ugv.max_yaw_rate_rad_s
                hold = math.ceil(abs(mid0) / (rate * dt_s) - 1e-9)
                motion = advance_jointly(profiles, dt_s=dt_s, accel_m_s2=a_t, window_rad=window,
                                         max_steps=max_steps, hold_steps=hold)
            else:
                motion = advance_jointly(profiles, dt_s=dt_s, accel_m_s2=a_t, window_rad=None,
                                         max_steps=max_steps)
            if not motion.finished:
                raise PlanningError("step limit reached before every MAV arrived")
        except PlanningError as exc:
            errors.append(str(exc))
            log.debug("tracker %s candidate %s failed: %s", ugv.id, name, exc)
            continue
        log.debug("tracker %s candidate %s: %.2f s", ugv.id, name, motion.s_m.shape[0] * dt_s)
        if best is None or motion.s_m.shape[0] < best.s.shape[0]:
            yaw = _tracker_yaw(motion.s_m, built, ugv.yaw, ugv.max_yaw_rate_rad_s, dt_s,
                               constrained, hold if constrained else 0)
            best = _TrackerMotion(tr, built, motion.s_m, motion.v_m_s, yaw)
    if best is None:
        raise PlanningError(
            f"tracker {ugv.id}: cannot time its MAVs' paths within the constraints ("
            + "; ".join(dict.fromkeys(errors)) + ")")
    return best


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
    motions = [_solve_tracker(scenario, prep, tr, rng, constrained, dt_s) for tr in prep.trackers]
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
    prep = _prepare(scenario)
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
    baseline = _solve(scenario, prep, rng_base, False, dt)
    # both on one time grid: pad the shorter one with its final state
    t_n = max(ours.t_s.size, baseline.t_s.size)
    return PlanPair(_pad(ours, t_n), _pad(baseline, t_n), prep.skipped)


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
