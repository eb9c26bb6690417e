"""Algorithm 2, steps 1-2: the UGVs' lidar sweep and the blind spots it leaves.

``UgvSweep.accumulate`` places each UGV scan in the common frame (estimated UGV pose,
MAV returns cut out) and tracks the yaw arc each UGV swept; ``done`` says when every
UGV swept its arc and turned back; ``blind_spots`` builds the elevation map, the
reachable region, the obstacle boxes and the blind-spot neighbourhoods the planner
visits.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from covis.errors import PlanningError
from covis.localization import LidarScan, LocalizationResult
from covis.mission.config import MissionConfig, TeamSpec
from covis.mission.geometry import (
    ObstacleBox,
    T_from_xy_yaw,
    fill_small_obstacles,
    obstacles_from_map,
    reachable_region,
    yaw_from_wxyz,
)
from covis.reconstruction import (
    ElevationMap,
    Neighborhood,
    SensorView,
    blind_spot_mask,
    elevation_map,
    neighborhoods_from_mask,
    transform_points,
)
from covis.rotations import wrap_angle

__all__ = ["BlindSpots", "UgvSweep", "ugv_pose_T"]

log = logging.getLogger(__name__)


def ugv_pose_T(loc: LocalizationResult, ugv: str) -> tuple[np.ndarray, float]:
    """UGV base pose in the common frame (ground vehicle: z = 0, yaw only)."""
    pose = loc.poses[ugv]
    yaw = yaw_from_wxyz(pose.orientation_wxyz)
    p = np.asarray(pose.position_xyz, dtype=np.float64)
    return T_from_xy_yaw(float(p[0]), float(p[1]), 0.0, yaw), yaw


@dataclass(frozen=True, eq=False)
class BlindSpots:
    """What the sweep left to the MAVs: the map, the neighbourhoods, the obstacles."""

    ugv_cloud_world: np.ndarray
    elevation: ElevationMap
    neighborhoods: tuple[Neighborhood, ...]
    obstacles: tuple[ObstacleBox, ...]


@dataclass
class UgvSweep:
    """Accumulated UGV sweep (world points) and the yaw range each UGV swept."""

    team: TeamSpec
    config: MissionConfig
    clouds: list[np.ndarray] = field(default_factory=list)
    yaw_start: dict[str, float] = field(default_factory=dict)
    yaw_last: dict[str, float] = field(default_factory=dict)
    swept: dict[str, float] = field(default_factory=dict)
    origins: dict[str, np.ndarray] = field(default_factory=dict)
    swept_arc: set[str] = field(default_factory=set)  # UGVs that completed their arc
    arc: dict[str, tuple[float, float]] = field(default_factory=dict)  # (min, max) swept

    def accumulate(self, loc: LocalizationResult, scans: tuple[LidarScan, ...]) -> None:
        """Add this epoch's scans, taken at the poses the previous output commanded."""
        if not scans or not loc.poses:
            return
        mav_xyz = np.array(
            [loc.poses[m].position_xyz for m in self.team.mav_ids if m in loc.poses]
        ).reshape(-1, 3)
        for scan in scans:
            if scan.ugv not in loc.poses:
                continue
            T, yaw = ugv_pose_T(loc, scan.ugv)
            pts = transform_points(T, np.asarray(scan.points_xyz, dtype=np.float64))
            if mav_xyz.shape[0] and pts.shape[0]:
                d2 = ((pts[:, None, :] - mav_xyz[None, :, :]) ** 2).sum(axis=2)
                pts = pts[d2.min(axis=1) > self.config.mav_exclusion_radius_m**2]
            self.clouds.append(pts)
            if scan.ugv not in self.yaw_start:
                self.yaw_start[scan.ugv] = yaw
                self.yaw_last[scan.ugv] = yaw
                self.swept[scan.ugv] = 0.0
            self.swept[scan.ugv] += wrap_angle(yaw - self.yaw_last[scan.ugv])
            self.yaw_last[scan.ugv] = yaw
            lo, hi = self.arc.get(scan.ugv, (0.0, 0.0))
            self.arc[scan.ugv] = (min(lo, self.swept[scan.ugv]), max(hi, self.swept[scan.ugv]))
            height = self.team.ugv(scan.ugv).lidar_height_m
            self.origins[scan.ugv] = np.array([T[0, 3], T[1, 3], height])

    def completed_arc(self, ugv: str) -> bool:
        """The UGV completed its arc (latched: turning back does not undo it)."""
        if abs(self.swept.get(ugv, 0.0)) >= self.config.scan_sweep_rad - 1e-6:
            self.swept_arc.add(ugv)
        return ugv in self.swept_arc

    def done(self) -> bool:
        """Every UGV swept its arc and turned back to its start heading (where its MAVs
        are, in its FoV, as the planner requires)."""
        tol = self.config.scan_return_tolerance_rad
        return bool(self.swept) and all(
            self.completed_arc(u) and abs(wrap_angle(self.yaw_last[u] - self.yaw_start[u])) <= tol
            for u in self.team.ugv_ids
        )

    def blind_spots(self) -> BlindSpots:
        """Elevation map, reachable region, obstacles and blind-spot neighbourhoods."""
        cfg = self.config
        cloud = np.concatenate(self.clouds) if self.clouds else np.zeros((0, 3))
        if cloud.shape[0] == 0:
            raise PlanningError("the UGV scan produced no lidar points")
        lo = cloud[:, :2].min(axis=0) - cfg.map_margin_m
        hi = cloud[:, :2].max(axis=0) + cfg.map_margin_m
        emap = elevation_map(
            cloud,
            cell_m=cfg.map_cell_m,
            bounds_xy=(lo[0], lo[1], hi[0], hi[1]),
            obstacle_height_m=cfg.obstacle_height_m,
        )
        sensors = []
        for u in self.team.ugv_ids:
            if u not in self.origins:
                continue
            y0 = self.yaw_start[u]
            lo, hi = self.arc[u]
            sensors.append(
                SensorView(
                    origin_xyz=self.origins[u],
                    yaw_min_rad=y0 + lo,
                    yaw_max_rad=y0 + hi,
                    fov_h_rad=self.team.fov_h_rad,
                    fov_v_rad=self.team.fov_v_rad,
                    max_range_m=self.team.lidar_max_range_m,
                )
            )
        region = reachable_region(emap, [v.origin_xyz[:2] for v in sensors],
                                  wall_gap_cells=cfg.wall_gap_cells)
        footprint, heights = fill_small_obstacles(emap, max_extent_m=cfg.fill_obstacle_max_m)
        mask = blind_spot_mask(emap, sensors, region_mask=region & ~footprint,
                               fill_obstacles=False)
        hoods = neighborhoods_from_mask(emap, mask, min_area_m2=cfg.blind_min_area_m2,
                                        max_radius_m=cfg.blind_max_radius_m)
        if cfg.max_neighborhoods is not None:
            hoods = hoods[: cfg.max_neighborhoods]
        # the boxes may also hold the gaps of sparse walls and the cells the team cannot
        # reach (behind the walls): far fewer boxes, every occupied cell still covered
        obstacles = tuple(obstacles_from_map(emap, occupied=footprint, height_m=heights,
                                             gap_cells=cfg.wall_gap_cells, may_cover=~region))
        log.info(
            "blind spots: %d neighbourhoods, %d obstacle boxes from %d points",
            len(hoods), len(obstacles), cloud.shape[0],
        )
        return BlindSpots(cloud, emap, tuple(hoods), obstacles)
