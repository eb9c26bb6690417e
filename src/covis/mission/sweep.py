"""Algorithm 2, steps 1-2: the UGVs' lidar sweep and the blind spots it leaves.

``UgvSweep.accumulate`` keeps each UGV scan (MAV returns cut out) with the UGV's
estimated pose and tracks the yaw arc each UGV swept; ``done`` says when every UGV swept
its arc and turned back; ``blind_spots`` registers each UGV's scans (below), places them
in the common frame and builds the elevation map, the reachable region, the obstacle
boxes and the blind-spot neighbourhoods the planner visits.

The estimated yaw of a UGV is its odometry's, which drifts with time (0.5 deg/min): a
sweep some time after the start is rotated by the drift since then, and the UGV's
estimated position (the VIO-aided tracker's) is a few cm off. ``UgvSweep.reference``
keeps the origin UGV's first scans (the orientation's, before the sweep, the UGV still
at its start pose), placed with its odometry pose (its odometry frame is the common
frame, by definition, up to the drift since the start). At the end each scan of the
sweep is placed along the UGV's odometry and registered onto them in x, y and yaw
(:func:`covis.reconstruction.scan_registration.register_planar`: degeneracy-aware),
and a pose graph over the sweep (the odometry increments, the registrations, a prior
of the odometry's drift bound) spreads the correction over the scans that do not see
the reference's view (:func:`~covis.reconstruction.scan_registration.correct_sweep`). A UGV
without a reference (not the origin, or no scan before the sweep) is registered onto
its own first sweep scan: the sweep is made consistent with itself (the loop closes
where it turns back to its start heading).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from covis.errors import PlanningError, ReconstructionError
from covis.localization import LidarScan, LocalizationResult, VioSample
from covis.mission.config import MissionConfig, TeamSpec
from covis.mission.frames import FrameConfig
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
    RegistrationTarget,
    SensorView,
    blind_spot_mask,
    elevation_map,
    neighborhoods_from_mask,
    transform_points,
)
from covis.reconstruction.scan_registration import (
    PlanarFit,
    SweepCorrection,
    correct_sweep,
    planar_transform,
    register_planar,
)
from covis.rotations import wrap_angle

__all__ = ["BlindSpots", "SweepScan", "UgvSweep", "ugv_pose_T"]

log = logging.getLogger(__name__)

_PRIOR_XY_M = 0.05            # the sweep's first pose: the tracker's xy (a few cm)
_PRIOR_YAW_FLOOR_RAD = 1e-4   # its yaw: the odometry's drift since the reference, floored
_ODOM_AGREE_M = 0.5           # the origin's odometry pose is its common-frame pose when the
_ODOM_AGREE_RAD = math.radians(5.0)  # estimate agrees with it this well


def _vio_pose(sample: VioSample) -> tuple[float, float, float]:
    p = np.asarray(sample.position_xyz, dtype=np.float64)
    return float(p[0]), float(p[1]), float(yaw_from_wxyz(sample.orientation_wxyz))


def _chain(mine: list[SweepScan], origin: bool) -> np.ndarray:
    """The scans' poses ``(n, 3)`` for the pose graph: the odometry's increments (VIO;
    exact over a sweep but for its yaw drift) from the first scan's pose, which is the
    estimated one, or for the origin UGV its odometry pose itself (its odometry frame is
    the common frame; unless the two disagree by more than a tracking error, as after an
    odometry restart); the estimated poses where an epoch has no odometry."""
    est = np.array([sc.pose for sc in mine], dtype=np.float64).reshape(-1, 3)
    if not mine or any(sc.odom is None for sc in mine):
        return est
    odo = np.array([sc.odom for sc in mine], dtype=np.float64)
    gap = est[0] - odo[0]
    if origin and math.hypot(gap[0], gap[1]) <= _ODOM_AGREE_M \
            and abs(wrap_angle(gap[2])) <= _ODOM_AGREE_RAD:
        return odo
    T0 = planar_transform(est[0]) @ np.linalg.inv(planar_transform(odo[0]))
    xy = odo[:, :2] @ T0[:2, :2].T + T0[:2, 3]
    yaw = wrap_angle(odo[:, 2] + math.atan2(T0[1, 0], T0[0, 0]))
    return np.column_stack((xy, yaw))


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


@dataclass(frozen=True, eq=False)
class SweepScan:
    """One scan of the sweep: body-frame points (MAV returns cut out), the UGV's
    estimated pose ``(x, y, yaw)`` in the common frame, its odometry (VIO) pose if the
    epoch had one, and the scan's stamp (s)."""

    ugv: str
    t_s: float
    points_body: np.ndarray
    pose: tuple[float, float, float]
    odom: tuple[float, float, float] | None = None   # the UGV's VIO pose (its odometry frame)


@dataclass
class UgvSweep:
    """Accumulated UGV sweep (scans with their poses) and the yaw range each UGV swept."""

    team: TeamSpec
    config: MissionConfig
    yaw_drift_rad_s: float = FrameConfig().vio_yaw_drift_rad_s  # the odometry's spec
    scans: list[SweepScan] = field(default_factory=list)
    reference_scans: list[tuple[float, np.ndarray]] = field(default_factory=list)  # t, common
    mav_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # latest estimate
    corrections: dict[str, SweepCorrection] = field(default_factory=dict)
    yaw_start: dict[str, float] = field(default_factory=dict)
    yaw_last: dict[str, float] = field(default_factory=dict)
    swept: dict[str, float] = field(default_factory=dict)
    origins: dict[str, np.ndarray] = field(default_factory=dict)
    swept_arc: set[str] = field(default_factory=set)  # UGVs that completed their arc
    arc: dict[str, tuple[float, float]] = field(default_factory=dict)  # (min, max) swept

    def reference(self, vio: Mapping[str, VioSample], scans: tuple[LidarScan, ...]) -> bool:
        """Before the sweep: keep the origin UGV's first scans (up to
        ``sweep_reference_scans``) placed with its odometry pose (its odometry frame is the
        common frame); True while more are wanted."""
        want = self.config.sweep_reference_scans
        for scan in scans:
            sample = vio.get(scan.ugv)
            if scan.ugv != self.team.origin or sample is None or len(self.reference_scans) >= want:
                continue
            T = planar_transform(_vio_pose(sample))
            pts = transform_points(T, np.asarray(scan.points_xyz, dtype=np.float64))
            self.reference_scans.append((float(scan.t_s), pts))
        return len(self.reference_scans) < want

    def accumulate(self, loc: LocalizationResult, scans: tuple[LidarScan, ...],
                   vio: Mapping[str, VioSample] | None = None) -> None:
        """Add this epoch's scans, taken at the poses the previous output commanded
        (``vio``: the epoch's odometry samples)."""
        if not scans or not loc.poses:
            return
        mav_xyz = np.array(
            [loc.poses[m].position_xyz for m in self.team.mav_ids if m in loc.poses]
        ).reshape(-1, 3)
        self.mav_xy = mav_xyz[:, :2]
        for scan in scans:
            if scan.ugv not in loc.poses:
                continue
            T, yaw = ugv_pose_T(loc, scan.ugv)
            body = np.asarray(scan.points_xyz, dtype=np.float64)
            pts = transform_points(T, body)
            if mav_xyz.shape[0] and pts.shape[0]:
                d2 = ((pts[:, None, :] - mav_xyz[None, :, :]) ** 2).sum(axis=2)
                body = body[d2.min(axis=1) > self.config.mav_exclusion_radius_m**2]
            sample = (vio or {}).get(scan.ugv)
            self.scans.append(SweepScan(scan.ugv, float(scan.t_s), body,
                                        (float(T[0, 3]), float(T[1, 3]), float(yaw)),
                                        None if sample is None else _vio_pose(sample)))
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

    def _reference_target(self, ugv: str, mine: list[SweepScan]) -> tuple[np.ndarray, float]:
        """The cloud ``ugv``'s scans are registered onto (common frame) and its stamp:
        the origin's reference scans without the columns above the MAVs (they stood
        there on the ground), else the UGV's own first sweep scan."""
        if ugv == self.team.origin and self.reference_scans:
            pts = np.concatenate([p for _, p in self.reference_scans])
            if self.mav_xy.shape[0]:
                d2 = ((pts[:, None, :2] - self.mav_xy[None, :, :]) ** 2).sum(axis=2)
                pts = pts[d2.min(axis=1) > self.config.mav_exclusion_radius_m**2]
            return pts, self.reference_scans[0][0]
        first = mine[0]
        pose0 = _chain(mine[:1], ugv == self.team.origin)[0]
        return transform_points(planar_transform(pose0), first.points_body), first.t_s

    def registered_poses(self, ugv: str) -> np.ndarray:
        """``ugv``'s scan poses ``(n, 3)``: registered (``sweep_registration``) or as
        estimated."""
        mine = [sc for sc in self.scans if sc.ugv == ugv]
        if not self.config.sweep_registration or not mine:
            return np.array([sc.pose for sc in mine], dtype=np.float64).reshape(-1, 3)
        odo = _chain(mine, ugv == self.team.origin)
        if ugv not in self.corrections:
            ref, t_ref = self._reference_target(ugv, mine)
            try:
                target = RegistrationTarget(ref, self.config.merge_voxel_m)
            except ReconstructionError:
                return odo
            fits: list[PlanarFit | None] = [
                register_planar(sc.points_body, target, p) for sc, p in zip(mine, odo, strict=True)]
            t = np.array([sc.t_s for sc in mine])
            drift_s = max(float(t[0]) - t_ref, 0.0)
            corr = correct_sweep(
                odo, t, fits, prior_sigma_xy_m=_PRIOR_XY_M,
                prior_sigma_yaw_rad=self.yaw_drift_rad_s * drift_s + _PRIOR_YAW_FLOOR_RAD,
                yaw_drift_rad_s=self.yaw_drift_rad_s)
            self.corrections[ugv] = corr
            log.info("sweep of %s: %d of %d scans registered, yaw correction %+.3f .. %+.3f "
                     "deg, xy up to %.3f m", ugv, corr.registered, len(mine),
                     math.degrees(corr.delta[:, 2].min()), math.degrees(corr.delta[:, 2].max()),
                     float(np.hypot(corr.delta[:, 0], corr.delta[:, 1]).max()))
        return self.corrections[ugv].poses

    def cloud(self) -> np.ndarray:
        """The sweep's points in the common frame, each scan at its registered pose."""
        out = []
        for u in self.team.ugv_ids:
            mine = [sc for sc in self.scans if sc.ugv == u]
            for sc, pose in zip(mine, self.registered_poses(u), strict=True):
                out.append(transform_points(planar_transform(pose), sc.points_body))
        return np.concatenate(out) if out else np.zeros((0, 3))

    def blind_spots(self) -> BlindSpots:
        """Elevation map, reachable region, obstacles and blind-spot neighbourhoods."""
        cfg = self.config
        cloud = self.cloud()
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
