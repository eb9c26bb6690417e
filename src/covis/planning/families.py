"""Seeded scenario families for the planner's benchmarks and tests.

``allround_scenario``: neighbourhoods all around the team (issue 11's family).
1-2 UGVs 7 m apart on the x axis, yaw 0, lidar at 0.4 m, horizontal FoV pi/2, vertical
FoV 25.1 deg, yaw rate <= 0.6 rad/s; MAVs split over the UGVs in turn, each starting
2.2-4.0 m in front of its UGV within +-0.6 rad, at 0.6-1.2 m altitude with an
elevation from the lidar within +-10 deg, at least 1.2 m from each other; 3 boxes per
UGV, 0.6-1.2 m wide, 0.3-0.6 m tall, centred 3-4.5 m from their UGV at any bearing
(redrawn if one would hide a MAV's start from its lidar or sit within the planner's
clearance of it); neighbourhoods of radius 0.4-0.8 m, 5-9 m from a UGV chosen uniformly
at a bearing uniform on the circle, centres at least 1 m apart, none meeting the UGVs'
hull; MAV speed <= 1 m/s, acceleration <= 0.5 m/s^2, turning radius 0.5 m, altitude
0.5-4 m. ``draw_allround`` draws the counts too (UGVs 1-2, MAVs 2-4, regions 12-30).
"""

from __future__ import annotations

import math

import numpy as np

from covis.errors import InputError
from covis.planning.scenario import (
    BoxObstacle,
    Limits,
    MavStart,
    NeighborhoodSpec,
    PlannerOptions,
    PlanningScenario,
    UgvStart,
    validate_scenario,
)
from covis.planning.visibility import segments_blocked

__all__ = ["allround_scenario", "draw_allround"]

FOV_H_RAD = math.pi / 2
FOV_V_RAD = math.radians(25.1)
UGV_SPACING_M = 7.0
LIDAR_HEIGHT_M = 0.4


def _dist_to_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    den = float(ab @ ab)
    t = 0.0 if den == 0.0 else float(np.clip((p - a) @ ab / den, 0.0, 1.0))
    return float(np.linalg.norm(p - (a + t * ab)))


def allround_scenario(rng: np.random.Generator, *, n_ugvs: int, n_mavs: int, n_regions: int,
                      boxes_per_ugv: int = 3, max_tries: int = 500,
                      planner: PlannerOptions | None = None) -> PlanningScenario:
    """One scenario of the all-around family (module doc) with the given counts."""
    if n_ugvs < 1 or n_mavs < 1 or n_regions < n_mavs:
        raise InputError(f"bad counts: {n_ugvs} UGVs, {n_mavs} MAVs, {n_regions} regions")
    # ours: a DTSPN cap of 0.2 s CPU (it binds: ours can vary with the CPU's speed; with
    # a cap that never binds the DTSPN costs 4 s more of the 2/4/30 case's planning time);
    # the baseline's DTSPN runs on its round and trial budgets (``tours._BASELINE_DTSPN_CAP_S``)
    opts = planner if planner is not None else PlannerOptions(
        dtspn_time_limit_s=0.2, max_iterations=10, free_heading=True)
    limits = Limits(max_speed_m_s=1.0, max_accel_m_s2=0.5, turning_radius_m=0.5,
                    min_altitude_m=0.5, max_altitude_m=4.0)
    ugvs = [UgvStart(id=f"ugv{u + 1}", x=UGV_SPACING_M * u, y=0.0, yaw=0.0,
                    lidar_height_m=LIDAR_HEIGHT_M, max_yaw_rate_rad_s=0.6)
            for u in range(n_ugvs)]
    owners = [k % n_ugvs for k in range(n_mavs)]
    for _ in range(max_tries):
        # MAV starts: in front of their UGV, inside the vertical FoV with margin, apart
        starts: list[np.ndarray] = []
        for o in owners:
            for _attempt in range(200):
                d = float(rng.uniform(2.2, 4.0))
                b = float(rng.uniform(-0.6, 0.6))
                z = float(rng.uniform(0.6, 1.2))
                p = np.array([ugvs[o].x + d * math.cos(b), ugvs[o].y + d * math.sin(b), z])
                if abs(math.atan2(z - LIDAR_HEIGHT_M, d)) > math.radians(10.0):
                    continue
                if all(float(np.linalg.norm(p - q)) >= 1.2 for q in starts):
                    starts.append(p)
                    break
            else:
                break
        if len(starts) < n_mavs:
            continue
        # boxes: 3 per UGV at any bearing, clear of the MAVs and of their lines of sight
        boxes: list[BoxObstacle] = []
        clearance = opts.clearance_m + 0.05
        for u in ugvs:
            for _b in range(boxes_per_ugv):
                for _attempt in range(200):
                    d = float(rng.uniform(3.0, 4.5))
                    b = float(rng.uniform(-math.pi, math.pi))
                    sx, sy = (float(w) for w in rng.uniform(0.6, 1.2, 2))
                    h = float(rng.uniform(0.3, 0.6))
                    cx, cy = u.x + d * math.cos(b), u.y + d * math.sin(b)
                    lo = np.array([cx - sx / 2, cy - sy / 2, 0.0])
                    hi = np.array([cx + sx / 2, cy + sy / 2, h])
                    near = any(np.all((p >= lo - clearance) & (p <= hi + clearance))
                               for p in starts)
                    lidars = np.array([[ugvs[o].x, ugvs[o].y, LIDAR_HEIGHT_M] for o in owners])
                    hidden = bool(np.any(segments_blocked(lidars, np.array(starts), lo - 0.12,
                                                          hi + 0.12)))
                    if not near and not hidden:
                        boxes.append(BoxObstacle.model_validate({"min": lo.tolist(),
                                                                 "max": hi.tolist()}))
                        break
        if len(boxes) < boxes_per_ugv * n_ugvs:
            continue
        # neighbourhoods: all around a UGV chosen uniformly, apart, beyond the UGVs' hull
        regions: list[NeighborhoodSpec] = []
        seg_a = np.array([ugvs[0].x, ugvs[0].y])
        seg_b = np.array([ugvs[-1].x, ugvs[-1].y])
        for _attempt in range(200 * n_regions):
            if len(regions) == n_regions:
                break
            u = ugvs[int(rng.integers(n_ugvs))]
            d = float(rng.uniform(5.0, 9.0))
            b = float(rng.uniform(-math.pi, math.pi))
            r = float(rng.uniform(0.4, 0.8))
            c = np.array([u.x + d * math.cos(b), u.y + d * math.sin(b)])
            if _dist_to_segment(c, seg_a, seg_b) <= r:
                continue
            if any(math.hypot(c[0] - q.x, c[1] - q.y) < 1.0 for q in regions):
                continue
            regions.append(NeighborhoodSpec(x=float(c[0]), y=float(c[1]), radius=r))
        if len(regions) < n_regions:
            continue
        mavs = tuple(MavStart(id=f"mav{k + 1}", x=float(p[0]), y=float(p[1]),
                             altitude_m=float(p[2])) for k, p in enumerate(starts))
        scenario = PlanningScenario(fov_h_rad=FOV_H_RAD, fov_v_rad=FOV_V_RAD, ugvs=tuple(ugvs),
                                    mavs=mavs, limits=limits, obstacles=tuple(boxes),
                                    neighborhoods=tuple(regions), planner=opts)
        try:
            validate_scenario(scenario)
        except InputError:
            continue
        return scenario
    raise InputError("could not draw a valid all-around scenario")


def draw_allround(rng: np.random.Generator) -> tuple[tuple[int, int, int], PlanningScenario]:
    """Counts (UGVs 1-2, MAVs 2-4, regions 12-30, uniform) and a scenario with them."""
    n_u = int(rng.integers(1, 3))
    n_m = int(rng.integers(2, 5))
    n_r = int(rng.integers(12, 31))
    return (n_u, n_m, n_r), allround_scenario(rng, n_ugvs=n_u, n_mavs=n_m, n_regions=n_r)
