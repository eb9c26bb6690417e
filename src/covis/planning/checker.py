"""The planner's own check of a timed plan, sample by sample (``check_plan``): a
constrained plan that fails it is never returned.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from covis.errors import PlanningError
from covis.planning.results import MissionPlan
from covis.planning.scenario import PlanningScenario
from covis.planning.visibility import points_in_boxes, segments_blocked, wrap_angle

__all__ = ["ConstraintReport", "check_plan"]

_TOL = 1e-9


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
    min_mav_distance_m: float = float("inf")
    """Smallest MAV-MAV distance (3D) at the samples."""
    mav_distance_ok: bool = True
    """Whether it is at least the scenario's ``planner.min_separation_m``."""

    @property
    def any_violation_fraction(self) -> float:
        return max(self.fov_violation_fraction, self.los_violation_fraction,
                   self.collision_fraction, self.speed_violation_fraction,
                   self.accel_violation_fraction, self.yaw_rate_violation_fraction)

    @property
    def ok(self) -> bool:
        return (self.any_violation_fraction == 0.0 and self.grid_ok and not self.unvisited
                and self.mav_distance_ok)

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
        if not self.mav_distance_ok:
            out.append(f"MAVs {self.min_mav_distance_m:.3f} m apart at a sample")
        return out

    def summary(self) -> dict[str, Any]:
        return {k: ((float(v) if np.isfinite(v) else None) if isinstance(v, float | np.floating)
                    else v)
                for k, v in self.__dict__.items() if k != "separation_rad"} | {
            "ok": self.ok, "any_violation_fraction": self.any_violation_fraction,
            "unvisited": list(self.unvisited)}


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
    min_dist = float("inf")
    for i in range(len(plan.mavs)):
        for j in range(i + 1, len(plan.mavs)):
            if plan.mavs[i].samples.shape == plan.mavs[j].samples.shape:
                d = np.linalg.norm(plan.mavs[i].samples[:, 1:4] - plan.mavs[j].samples[:, 1:4], axis=1)
                min_dist = min(min_dist, float(d.min()))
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
        min_mav_distance_m=min_dist,
        mav_distance_ok=min_dist >= scenario.planner.min_separation_m,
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
