"""An independent audit of a timed plan, continuous in time (not the planner's code path).

The planner refuses plans that fail its own sample check (``covis.planning.checker``);
this module re-checks a plan with its own geometry, sharing no code with the planner
(only the scenario and result types), so that a bug in one does not hide in the other.

Between two samples every robot is taken to move linearly (the plan's samples joined by
straight segments, the UGV yaw interpolated linearly on the unwrapped angle), and each
constraint is checked for *every instant*, not only at the samples:

- line of sight: while a MAV moves from ``p_i`` to ``p_i+1`` (the lidar fixed), the
  lidar-MAV segments sweep exactly the triangle ``(lidar, p_i, p_i+1)``: LoS holds at
  every instant iff that triangle misses every box (separating-axis test, 13 axes);
- collision: the segment ``p_i p_i+1`` misses every box (slab test);
- MAV-MAV separation: the relative position of two MAVs is linear in t, so the minimum
  distance over a step has a closed form;
- horizontal / vertical FoV: checked at ``substeps`` points per step plus a Lipschitz
  bound for what lies between them: the bearing moves at most ``|v_xy| / rho_min`` and
  the yaw at most ``|omega|`` (rad/s), the elevation at most ``|v| / d_min``, with
  ``rho_min`` / ``d_min`` the exact distance from the lidar to the step's segment;
- speed (constant on a step), acceleration (second difference: the acceleration of
  the parabola through three samples), UGV yaw rate, altitude (linear: end points);
- visits: a visited region's disk meets the MAV's polyline.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from covis.planning.results import MissionPlan
from covis.planning.scenario import PlanningScenario
from covis.rotations import wrap_angle

__all__ = ["PlanAudit", "audit_plan", "segment_min_distance", "triangles_hit_boxes"]

_REL = 1e-9


@dataclass(frozen=True)
class PlanAudit:
    """Worst value of every constraint over the whole plan (continuous in time)."""

    ok: bool
    problems: tuple[str, ...]
    max_fov_h_excess_rad: float      # > 0: some instant outside the horizontal FoV
    max_fov_v_excess_rad: float
    los_blocked_steps: int
    collision_steps: int
    min_separation_m: float          # over all MAV pairs and instants (inf: one MAV)
    max_speed_m_s: float
    max_accel_m_s2: float
    max_yaw_rate_rad_s: float
    altitude_range_m: tuple[float, float]
    unvisited: tuple[int, ...]
    details: dict[str, Any] = field(default_factory=dict)


def triangles_hit_boxes(a: np.ndarray, b: np.ndarray, c: np.ndarray, box_min: np.ndarray,
                        box_max: np.ndarray) -> np.ndarray:
    """Whether each closed triangle ``(a[i], b[i], c[i])`` (n, 3) meets any closed box.

    Separating-axis theorem: the 3 box axes, the triangle normal and the 9 cross
    products of box axes and triangle edges; degenerate triangles (segments, points)
    are handled by the same axes (a zero axis never separates).
    """
    a = np.asarray(a, dtype=np.float64).reshape(-1, 3)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 3)
    c = np.asarray(c, dtype=np.float64).reshape(-1, 3)
    lo = np.asarray(box_min, dtype=np.float64).reshape(-1, 3)
    hi = np.asarray(box_max, dtype=np.float64).reshape(-1, 3)
    n = a.shape[0]
    hit = np.zeros(n, dtype=bool)
    if n == 0 or lo.shape[0] == 0:
        return hit
    for k in range(lo.shape[0]):
        centre = 0.5 * (lo[k] + hi[k])
        half = 0.5 * (hi[k] - lo[k])
        v = np.stack([a - centre, b - centre, c - centre], axis=1)  # (n, 3 vertices, 3)
        edges = np.stack([v[:, 1] - v[:, 0], v[:, 2] - v[:, 1], v[:, 0] - v[:, 2]], axis=1)
        axes = [np.broadcast_to(np.eye(3)[j], (n, 3)) for j in range(3)]
        axes.append(np.cross(edges[:, 0], edges[:, 1]))
        for j in range(3):
            unit = np.eye(3)[j]
            for e in range(3):
                axes.append(np.cross(np.broadcast_to(unit, (n, 3)), edges[:, e]))
        separated = np.zeros(n, dtype=bool)
        for ax in axes:
            proj = np.einsum("nvk,nk->nv", v, ax)
            r = np.abs(ax) @ half
            scale = 1e-12 * (1.0 + np.abs(proj).max(axis=1) + r)
            separated |= (proj.min(axis=1) > r + scale) | (proj.max(axis=1) < -r - scale)
        hit |= ~separated
    return hit


def _segments_hit_boxes(p: np.ndarray, q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Closed segments p[i] -> q[i] against closed boxes (slab test), (n,) bool."""
    n = p.shape[0]
    out = np.zeros(n, dtype=bool)
    d = q - p
    for k in range(lo.shape[0]):
        t0 = np.zeros(n)
        t1 = np.ones(n)
        alive = np.ones(n, dtype=bool)
        for ax in range(3):
            dk = d[:, ax]
            par = np.abs(dk) < 1e-15
            inside = (p[:, ax] >= lo[k, ax]) & (p[:, ax] <= hi[k, ax])
            alive &= ~par | inside
            with np.errstate(divide="ignore", invalid="ignore"):
                ta = (lo[k, ax] - p[:, ax]) / dk
                tb = (hi[k, ax] - p[:, ax]) / dk
            lo_t = np.where(par, -np.inf, np.minimum(ta, tb))
            hi_t = np.where(par, np.inf, np.maximum(ta, tb))
            t0 = np.maximum(t0, lo_t)
            t1 = np.minimum(t1, hi_t)
        out |= alive & (t0 <= t1)
    return out


def segment_min_distance(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray,
                         b1: np.ndarray) -> np.ndarray:
    """Minimum over t in [0, 1] of ``|(a0 + t (a1 - a0)) - (b0 + t (b1 - b0))|`` per row:
    two points moving linearly over the same step (closed form)."""
    w0 = np.asarray(a0, dtype=np.float64) - np.asarray(b0, dtype=np.float64)
    dw = (np.asarray(a1, dtype=np.float64) - np.asarray(b1, dtype=np.float64)) - w0
    den = np.einsum("ij,ij->i", dw, dw)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(den > 0, -np.einsum("ij,ij->i", w0, dw) / den, 0.0)
    t = np.clip(t, 0.0, 1.0)
    return np.asarray(np.linalg.norm(w0 + t[:, None] * dw, axis=1))


def _point_segment_distance(o: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Distance from the point ``o`` to each segment p[i] q[i] (any dimension)."""
    d = q - p
    den = np.einsum("ij,ij->i", d, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(den > 0, np.einsum("ij,ij->i", o[None, :] - p, d) / den, 0.0)
    t = np.clip(t, 0.0, 1.0)
    return np.asarray(np.linalg.norm(p + t[:, None] * d - o[None, :], axis=1))


def audit_plan(plan: MissionPlan, scenario: PlanningScenario, *, substeps: int = 8,
               min_separation_m: float = 1.0) -> PlanAudit:
    """Check ``plan`` against ``scenario`` at every instant (see the module doc)."""
    lim = scenario.limits
    lo, hi = scenario.boxes()
    ugv_spec = {u.id: u for u in scenario.ugvs}
    ugvs = {u.id: u.samples for u in plan.ugvs}
    problems: list[str] = []
    t = plan.ugvs[0].samples[:, 0]
    dt = np.diff(t)
    if t.size < 2 or np.any(dt <= 0) or np.any(dt > 0.05 + 1e-9):
        problems.append("time grid not increasing with steps <= 0.05 s")
    for s in [u.samples for u in plan.ugvs] + [m.samples for m in plan.mavs]:
        if s.shape[0] != t.size or not np.array_equal(s[:, 0], t):
            problems.append("robots not on one time grid")
            break
    if problems:
        return PlanAudit(False, tuple(problems), math.inf, math.inf, 0, 0, 0.0, math.inf,
                         math.inf, math.inf, (math.nan, math.nan), ())
    frac = (np.arange(substeps + 1) / substeps)[None, :]  # (1, S+1)
    h = dt / substeps  # substep duration per step
    fov_h_ex = fov_v_ex = -math.inf
    los_bad = col_bad = 0
    max_speed = max_acc = 0.0
    z_lo, z_hi = math.inf, -math.inf
    unvisited: list[int] = []
    regions = scenario.regions()
    for m in plan.mavs:
        us = ugvs[m.tracker]
        spec = ugv_spec[m.tracker]
        p = m.samples[:, 1:4]
        p0, p1 = p[:-1], p[1:]
        if not (np.ptp(us[:, 1]) == 0.0 and np.ptp(us[:, 2]) == 0.0):
            problems.append(f"UGV {m.tracker} moves: the audit assumes UGVs that only turn")
        lidar = np.array([us[0, 1], us[0, 2], spec.lidar_height_m])
        yaw = np.unwrap(us[:, 3])
        omega = np.abs(np.diff(yaw)) / dt
        vel = np.linalg.norm(p1 - p0, axis=1) / dt
        vxy = np.linalg.norm(p1[:, :2] - p0[:, :2], axis=1) / dt
        # substep points of every step: (T-1, S+1, 3)
        pts = p0[:, None, :] + frac[..., None] * (p1 - p0)[:, None, :]
        yw = yaw[:-1, None] + frac * np.diff(yaw)[:, None]
        rel = pts - lidar
        rho = np.hypot(rel[..., 0], rel[..., 1])
        bearing_off = np.abs(wrap_angle(np.asarray(np.arctan2(rel[..., 1], rel[..., 0]) - yw)))
        elev = np.abs(np.arctan2(rel[..., 2], rho))
        rho_min = _point_segment_distance(lidar[:2], p0[:, :2], p1[:, :2])
        d_min = _point_segment_distance(lidar, p0, p1)
        with np.errstate(divide="ignore"):
            slack_h = (vxy / rho_min + omega) * h / 2.0
            slack_v = vel / d_min * h / 2.0
        fov_h_ex = max(fov_h_ex, float(np.max(bearing_off.max(axis=1) + slack_h)
                                       - scenario.fov_h_rad / 2))
        fov_v_ex = max(fov_v_ex, float(np.max(elev.max(axis=1) + slack_v)
                                       - scenario.fov_v_rad / 2))
        if lo.shape[0]:
            los_bad += int(triangles_hit_boxes(np.broadcast_to(lidar, p0.shape), p0, p1,
                                               lo, hi).sum())
            col_bad += int(_segments_hit_boxes(p0, p1, lo, hi).sum())
        max_speed = max(max_speed, float(vel.max(initial=0.0)))
        if p.shape[0] >= 3:
            acc = np.linalg.norm(p[2:] - 2 * p[1:-1] + p[:-2], axis=1) / (dt[1:] * dt[:-1])
            max_acc = max(max_acc, float(acc.max()))
        z_lo, z_hi = min(z_lo, float(p[:, 2].min())), max(z_hi, float(p[:, 2].max()))
        for r in m.visits:
            cx, cy, rad = regions[r]
            d = _point_segment_distance(np.array([cx, cy]), p0[:, :2], p1[:, :2])
            if d.size == 0 or float(d.min()) > rad * (1 + _REL):
                unvisited.append(int(r))
    max_rate = 0.0
    for u in plan.ugvs:
        rate = np.abs(np.diff(np.unwrap(u.samples[:, 3]))) / dt
        max_rate = max(max_rate, float(rate.max(initial=0.0)))
        if float(rate.max(initial=0.0)) > ugv_spec[u.id].max_yaw_rate_rad_s * (1 + _REL):
            problems.append(f"UGV {u.id} yaw rate {float(rate.max()):.4f} rad/s over its limit")
    sep = math.inf
    for i in range(len(plan.mavs)):
        for j in range(i + 1, len(plan.mavs)):
            a, b = plan.mavs[i].samples[:, 1:4], plan.mavs[j].samples[:, 1:4]
            sep = min(sep, float(segment_min_distance(a[:-1], a[1:], b[:-1], b[1:]).min()))
    if fov_h_ex > 1e-12:
        problems.append(f"horizontal FoV exceeded by up to {fov_h_ex:.2e} rad")
    if fov_v_ex > 1e-12:
        problems.append(f"vertical FoV exceeded by up to {fov_v_ex:.2e} rad")
    if los_bad:
        problems.append(f"line of sight blocked during {los_bad} steps")
    if col_bad:
        problems.append(f"inside an obstacle during {col_bad} steps")
    if sep < min_separation_m * (1 - _REL):
        problems.append(f"MAV-MAV separation down to {sep:.3f} m (< {min_separation_m:g} m)")
    if max_speed > lim.max_speed_m_s * (1 + _REL):
        problems.append(f"speed up to {max_speed:.4f} m/s over the limit")
    if max_acc > lim.max_accel_m_s2 * (1 + _REL):
        problems.append(f"acceleration up to {max_acc:.4f} m/s^2 over the limit")
    if z_lo < lim.min_altitude_m - 1e-9 or z_hi > lim.max_altitude_m + 1e-9:
        problems.append(f"altitude range [{z_lo:.3f}, {z_hi:.3f}] m outside the limits")
    if unvisited:
        problems.append(f"regions {sorted(set(unvisited))} not reached")
    planned = {int(v) for m in plan.mavs for v in m.visits} | {s.index for s in plan.skipped}
    missing = sorted(set(range(len(scenario.neighborhoods))) - planned)
    if missing:
        problems.append(f"regions {missing} neither visited nor reported as skipped")
    return PlanAudit(not problems, tuple(problems), fov_h_ex, fov_v_ex, los_bad, col_bad, sep,
                     max_speed, max_acc, max_rate, (z_lo, z_hi), tuple(sorted(set(unvisited))))
