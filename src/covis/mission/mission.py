"""The whole mission as one streaming component: Algorithm 1 then Algorithm 2.

``Mission.step(epoch)`` takes one epoch of sensor messages and returns the phase, the
localization result and one command per robot. It never sees where the messages come
from (simulator, bag replay, live DDS) and never sees ground truth.

Phases: wait connected -> wait rigid -> localize -> take off -> orientation from the
lidar -> UGV scan -> blind spots -> LoS-FoV DMTSPN -> MAVs fly it with online
localization -> merged cloud.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from covis.errors import PlanningError, ReconstructionError
from covis.localization import (
    CollaborativeLocalizer,
    LidarScan,
    LocalizationEpoch,
    LocalizationResult,
    LocalizerState,
)
from covis.mission.config import MissionConfig, TeamSpec
from covis.mission.fusion import VioPoseTracker
from covis.mission.geometry import (
    ObstacleBox,
    T_from_pose,
    T_from_xy_yaw,
    constrained_translation,
    fill_small_obstacles,
    obstacles_from_map,
    reachable_region,
    yaw_from_wxyz,
)
from covis.mission.messages import (
    DepthFrame,
    MavCommand,
    MavMode,
    MissionEpoch,
    MissionOutput,
    MissionPhase,
    PlanOutcome,
    SensorRequest,
    UgvCommand,
)
from covis.mission.planner import DmtspnPlanner, Planner
from covis.reconstruction import (
    ElevationMap,
    Neighborhood,
    SensorView,
    backproject_depth,
    blind_spot_mask,
    elevation_map,
    merge_clouds,
    neighborhoods_from_mask,
    register,
    transform_points,
    voxel_downsample,
)

__all__ = ["FrameRecord", "Mission", "MissionResult"]

log = logging.getLogger(__name__)

_ORIENTED = (LocalizerState.ORIENTED, LocalizerState.TRACKING)


@dataclass(frozen=True, eq=False)
class FrameRecord:
    """One MAV depth frame as the mission used it (camera-frame points + estimated pose)."""

    mav: str
    t_s: float
    points_cam: np.ndarray
    T_world_cam_est: np.ndarray
    T_world_cam_refined: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class MissionResult:
    """Everything the mission produced (estimates only; no ground truth in here)."""

    phase_starts_s: Mapping[str, float]
    phase_wall_s: Mapping[str, float]
    orientation_rad: float | None
    mirrored: bool | None
    ugv_cloud_world: np.ndarray
    elevation: ElevationMap | None
    neighborhoods: tuple[Neighborhood, ...]
    obstacles: tuple[ObstacleBox, ...]
    scenario: Any  # the validated PlanningScenario given to the planner
    scenario_dict: dict[str, Any] | None
    plan: PlanOutcome | None
    frames: tuple[FrameRecord, ...]
    merged_cloud: np.ndarray
    refined_frames: int


@dataclass
class _Scan:
    """Accumulated UGV sweep (world points) and the yaw range each UGV swept."""

    clouds: list[np.ndarray] = field(default_factory=list)
    yaw_start: dict[str, float] = field(default_factory=dict)
    yaw_last: dict[str, float] = field(default_factory=dict)
    swept: dict[str, float] = field(default_factory=dict)
    origins: dict[str, np.ndarray] = field(default_factory=dict)
    swept_arc: set[str] = field(default_factory=set)  # UGVs that completed their arc
    arc: dict[str, tuple[float, float]] = field(default_factory=dict)  # (min, max) swept


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class Mission:
    """Algorithms 1 and 2 of the design driven one epoch at a time."""

    def __init__(
        self,
        team: TeamSpec,
        *,
        config: MissionConfig | None = None,
        rng: np.random.Generator,
        localizer: CollaborativeLocalizer | None = None,
        planner: Planner | None = None,
    ) -> None:
        self.team = team
        self.config = config or MissionConfig()
        if self.config.mode == "full" and (not team.ugvs or not team.mavs):
            raise PlanningError("the full mission needs at least one UGV and one MAV "
                                "(a team of other nodes runs in mode 'localize')")
        self._rng = rng
        self.localizer = localizer or CollaborativeLocalizer(
            team.nodes, team.origin, team.axis, ugvs=team.ugv_ids, mavs=team.mav_ids,
            vio_yaw_offsets_rad=dict(team.launch_yaw_rad) or None,
        )
        self.planner: Planner = planner or DmtspnPlanner()
        self._fusion = VioPoseTracker(team.ugv_ids + team.mav_ids, self.config.fusion)
        self.phase = MissionPhase.WAIT_CONNECTED
        self._phase_t0 = 0.0
        self._phase_starts: dict[str, float] = {}
        self._phase_wall: dict[str, float] = {}
        self._wall_t0 = time.perf_counter()
        self._last: LocalizationResult | None = None
        self._scan = _Scan()
        self._emap: ElevationMap | None = None
        self._neighborhoods: tuple[Neighborhood, ...] = ()
        self._obstacles: tuple[ObstacleBox, ...] = ()
        self._scenario: Any = None
        self._scenario_dict: dict[str, Any] | None = None
        self._plan: PlanOutcome | None = None
        self._plan_clock_s = 0.0
        self._frames: list[FrameRecord] = []
        self._ugv_cloud = np.zeros((0, 3))
        self._merged = np.zeros((0, 3))
        self._refined = 0
        self._T_body_cam = team.camera.T_body_cam()
        self._t_prev: float | None = None

    # -- the epoch -----------------------------------------------------------------------
    def step(self, epoch: MissionEpoch) -> MissionOutput:
        """One epoch in, one output out."""
        t = epoch.t_s
        if not self._phase_starts:
            self._enter(MissionPhase.WAIT_CONNECTED, t)
        events: list[str] = []
        # 1. Algorithm 1: the localizer sees the ranges every epoch; the lidar only once
        #    the MAVs are airborne (orientation needs them as isolated blobs).
        raw = self.localizer.step(self._localization_input(epoch.localization))
        #    VIO-aided tracking of the poses (the localizer's positions + VIO motion).
        loc = replace(raw, poses=self._fusion.step(raw, epoch.localization.vio))
        self._last = loc
        new_plan: PlanOutcome | None = None
        # 2. Phase logic.
        before = self.phase
        self._advance(loc, epoch, t)
        if self.phase is MissionPhase.PLAN:
            new_plan = self._plan_mission(loc, t)
            self._enter(MissionPhase.FLY, t)
        elif self.phase is MissionPhase.FLY:
            self._record_depth(loc, epoch.depth)
            self._plan_clock_s += 0.0 if loc.state is LocalizerState.DEGRADED else self._dt(t)
            assert self._plan is not None
            if self._plan_clock_s >= self._plan.ours.makespan_s + self.config.hover_after_plan_s:
                self._enter(MissionPhase.MERGE, t)
                self._merge()
                self._enter(MissionPhase.DONE, t)
        if self.phase is not before:
            events.append(f"{before.value} -> {self.phase.value}")
        self._t_prev = t
        return MissionOutput(
            t_s=t,
            phase=self.phase,
            localization=loc,
            localization_raw=raw,
            mav_commands=self._mav_commands(loc),
            ugv_commands=self._ugv_commands(loc),
            request=self._request(),
            plan=new_plan,
            events=tuple(events),
        )

    def result(self) -> MissionResult:
        """The mission's products so far (complete once the phase is DONE)."""
        loc = self._last
        return MissionResult(
            phase_starts_s=dict(self._phase_starts),
            phase_wall_s=dict(self._phase_wall),
            orientation_rad=None if loc is None else loc.orientation_rad,
            mirrored=None if loc is None else loc.mirrored,
            ugv_cloud_world=self._ugv_cloud,
            elevation=self._emap,
            neighborhoods=self._neighborhoods,
            obstacles=self._obstacles,
            scenario=self._scenario,
            scenario_dict=self._scenario_dict,
            plan=self._plan,
            frames=tuple(self._frames),
            merged_cloud=self._merged,
            refined_frames=self._refined,
        )

    # -- phase machine -------------------------------------------------------------------
    def _dt(self, t: float) -> float:
        """Time since the previous epoch (0 for the first)."""
        return 0.0 if self._t_prev is None else max(t - self._t_prev, 0.0)

    def _enter(self, phase: MissionPhase, t: float) -> None:
        now = time.perf_counter()
        if self._phase_starts:
            self._phase_wall[self.phase.value] = (
                self._phase_wall.get(self.phase.value, 0.0) + now - self._wall_t0
            )
        self._wall_t0 = now
        if self._phase_starts:
            log.info("t=%.1f s: phase %s -> %s", t, self.phase.value, phase.value)
        self.phase = phase
        self._phase_t0 = t
        self._phase_starts.setdefault(phase.value, t)

    def _advance(self, loc: LocalizationResult, epoch: MissionEpoch, t: float) -> None:
        cfg = self.config
        P = MissionPhase
        # The whole team must be in the graph (the localizer realizes what it has heard).
        everyone = loc.health.n_nodes >= len(self.team.nodes)
        if self.phase is P.WAIT_CONNECTED and loc.health.connected and everyone:
            self._enter(P.WAIT_RIGID, t)
        if (
            self.phase is P.WAIT_RIGID
            and loc.state not in (LocalizerState.WAIT_CONNECTED, LocalizerState.WAIT_RIGID)
            and set(self.team.nodes) <= set(loc.positions_xy)
        ):
            self._enter(P.LOCALIZE, t)
        if cfg.mode == "localize":   # Algorithm 1 only: no take-off, lidar or planning
            return
        if self.phase is P.LOCALIZE and t - self._phase_t0 >= cfg.localize_settle_s:
            self._enter(P.TAKE_OFF, t)
        if self.phase is P.TAKE_OFF and self._at_altitude(epoch, "take_off"):
            self._enter(P.ORIENT, t)
        if self.phase is P.ORIENT:
            if loc.state in _ORIENTED:
                self._enter(P.UGV_SCAN, t)
            elif t - self._phase_t0 > cfg.orient_timeout_s:
                raise PlanningError(
                    f"orientation from the lidar did not succeed within {cfg.orient_timeout_s} s "
                    "(are the MAVs in front of their UGV's lidar?)"
                )
        if self.phase is P.UGV_SCAN:
            # The epoch's scans were taken at the pose commanded by the previous output.
            self._accumulate_scans(loc, epoch.localization.lidar)
            if self._sweep_done() and self._at_altitude(epoch, None):
                self._enter(P.BLIND_SPOTS, t)
                self._find_blind_spots()
                self._enter(P.PLAN, t)

    def _at_altitude(self, epoch: MissionEpoch, which: str | None) -> bool:
        """Every MAV's range finder within tolerance of its take-off ("take_off") or
        plan-start (None) altitude."""
        cfg = self.config
        heights = epoch.localization.rangefinder_m
        for k, mav in enumerate(self.team.mav_ids):
            h = heights.get(mav)
            target = cfg.takeoff_altitude_for(k) if which else cfg.plan_start_altitude_m
            if h is None or abs(h - target) > cfg.takeoff_tolerance_m:
                return False
        return True

    def _terrain_rangefinder(self, loc_epoch: LocalizationEpoch) -> LocalizationEpoch:
        """Range finder readings over a mapped obstacle measure the height above its top:
        once the elevation map exists, add the mapped surface height under the MAV's
        current estimate so the localizer gets the height above the ground plane."""
        emap, last = self._emap, self._last
        if emap is None or last is None or not last.poses:
            return loc_epoch
        fixed = dict(loc_epoch.rangefinder_m)
        for mav, h in loc_epoch.rangefinder_m.items():
            pose = last.poses.get(mav)
            if h is None or pose is None:
                continue
            ix, iy, inside = emap.cell_index(np.asarray(pose.position_xyz[:2]).reshape(1, 2))
            if inside[0] and emap.occupied[ix[0], iy[0]]:
                fixed[mav] = float(h) + float(emap.height_m[ix[0], iy[0]]) - emap.ground_z
        return replace(loc_epoch, rangefinder_m=fixed)

    def _localization_input(self, loc_epoch: LocalizationEpoch) -> LocalizationEpoch:
        """Strip lidar before take-off; tell the localizer which MAVs each UGV has in view;
        range finder heights relative to the mapped terrain."""
        loc_epoch = self._terrain_rangefinder(loc_epoch)
        if self.config.mode == "localize" or (
                self.phase not in (MissionPhase.ORIENT,) and not self._oriented()):
            return replace(loc_epoch, lidar=())
        scans = []
        for scan in loc_epoch.lidar:
            if not scan.visible_mavs:
                in_view = tuple(
                    m.id
                    for m in self.team.mavs
                    if m.start_in_view_of in (None, scan.ugv)
                )
                scan = LidarScan(
                    ugv=scan.ugv, t_s=scan.t_s, points_xyz=scan.points_xyz, visible_mavs=in_view
                )
            scans.append(scan)
        return replace(loc_epoch, lidar=tuple(scans))

    def _oriented(self) -> bool:
        return self._last is not None and self._last.state in _ORIENTED

    # -- UGV scan and blind spots ----------------------------------------------------------
    def _ugv_pose_T(self, loc: LocalizationResult, ugv: str) -> tuple[np.ndarray, float]:
        """UGV base pose in the common frame (ground vehicle: z = 0, yaw only)."""
        pose = loc.poses[ugv]
        yaw = yaw_from_wxyz(pose.orientation_wxyz)
        p = np.asarray(pose.position_xyz, dtype=np.float64)
        return T_from_xy_yaw(float(p[0]), float(p[1]), 0.0, yaw), yaw

    def _accumulate_scans(self, loc: LocalizationResult, scans: tuple[LidarScan, ...]) -> None:
        if not scans or not loc.poses:
            return
        mav_xyz = np.array(
            [loc.poses[m].position_xyz for m in self.team.mav_ids if m in loc.poses]
        ).reshape(-1, 3)
        for scan in scans:
            if scan.ugv not in loc.poses:
                continue
            T, yaw = self._ugv_pose_T(loc, scan.ugv)
            pts = transform_points(T, np.asarray(scan.points_xyz, dtype=np.float64))
            if mav_xyz.shape[0] and pts.shape[0]:
                d2 = ((pts[:, None, :] - mav_xyz[None, :, :]) ** 2).sum(axis=2)
                pts = pts[d2.min(axis=1) > self.config.mav_exclusion_radius_m**2]
            self._scan.clouds.append(pts)
            s = self._scan
            if scan.ugv not in s.yaw_start:
                s.yaw_start[scan.ugv] = yaw
                s.yaw_last[scan.ugv] = yaw
                s.swept[scan.ugv] = 0.0
            s.swept[scan.ugv] += _wrap(yaw - s.yaw_last[scan.ugv])
            s.yaw_last[scan.ugv] = yaw
            lo, hi = s.arc.get(scan.ugv, (0.0, 0.0))
            s.arc[scan.ugv] = (min(lo, s.swept[scan.ugv]), max(hi, s.swept[scan.ugv]))
            height = self.team.ugv(scan.ugv).lidar_height_m
            s.origins[scan.ugv] = np.array([T[0, 3], T[1, 3], height])

    def _swept(self, ugv: str) -> bool:
        """The UGV completed its arc (latched: turning back does not undo it)."""
        s = self._scan
        if abs(s.swept.get(ugv, 0.0)) >= self.config.scan_sweep_rad - 1e-6:
            s.swept_arc.add(ugv)
        return ugv in s.swept_arc

    def _sweep_done(self) -> bool:
        """Every UGV swept its arc and turned back to its start heading (where its MAVs
        are, in its FoV, as the planner requires)."""
        s = self._scan
        tol = self.config.scan_return_tolerance_rad
        return bool(s.swept) and all(
            self._swept(u) and abs(_wrap(s.yaw_last[u] - s.yaw_start[u])) <= tol
            for u in self.team.ugv_ids
        )

    def _find_blind_spots(self) -> None:
        cfg = self.config
        cloud = np.concatenate(self._scan.clouds) if self._scan.clouds else np.zeros((0, 3))
        self._ugv_cloud = cloud
        if cloud.shape[0] == 0:
            raise PlanningError("the UGV scan produced no lidar points")
        lo = cloud[:, :2].min(axis=0) - cfg.map_margin_m
        hi = cloud[:, :2].max(axis=0) + cfg.map_margin_m
        self._emap = elevation_map(
            cloud,
            cell_m=cfg.map_cell_m,
            bounds_xy=(lo[0], lo[1], hi[0], hi[1]),
            obstacle_height_m=cfg.obstacle_height_m,
        )
        sensors = []
        for u in self.team.ugv_ids:
            if u not in self._scan.origins:
                continue
            y0 = self._scan.yaw_start[u]
            lo, hi = self._scan.arc[u]
            sensors.append(
                SensorView(
                    origin_xyz=self._scan.origins[u],
                    yaw_min_rad=y0 + lo,
                    yaw_max_rad=y0 + hi,
                    fov_h_rad=self.team.fov_h_rad,
                    fov_v_rad=self.team.fov_v_rad,
                    max_range_m=self.team.lidar_max_range_m,
                )
            )
        region = reachable_region(self._emap, [v.origin_xyz[:2] for v in sensors],
                                  wall_gap_cells=cfg.wall_gap_cells)
        footprint, heights = fill_small_obstacles(self._emap,
                                                  max_extent_m=cfg.fill_obstacle_max_m)
        mask = blind_spot_mask(self._emap, sensors, region_mask=region & ~footprint,
                               fill_obstacles=False)
        hoods = neighborhoods_from_mask(self._emap, mask, min_area_m2=cfg.blind_min_area_m2,
                                        max_radius_m=cfg.blind_max_radius_m)
        if cfg.max_neighborhoods is not None:
            hoods = hoods[: cfg.max_neighborhoods]
        self._neighborhoods = tuple(hoods)
        self._obstacles = tuple(
            obstacles_from_map(self._emap, occupied=footprint, height_m=heights)
        )
        log.info(
            "blind spots: %d neighbourhoods, %d obstacle boxes from %d points",
            len(hoods), len(self._obstacles), cloud.shape[0],
        )

    # -- planning ------------------------------------------------------------------------
    def _plan_mission(self, loc: LocalizationResult, t: float) -> PlanOutcome:
        cfg = self.config
        ugvs = []
        for u in self.team.ugvs:
            T, yaw = self._ugv_pose_T(loc, u.id)
            ugvs.append(
                {
                    "id": u.id, "x": float(T[0, 3]), "y": float(T[1, 3]), "yaw": yaw,
                    "lidar_height_m": u.lidar_height_m,
                    "max_yaw_rate_rad_s": u.max_yaw_rate_rad_s,
                }
            )
        mavs = []
        for m in self.team.mav_ids:
            p = np.asarray(loc.poses[m].position_xyz, dtype=np.float64)
            mavs.append({"id": m, "x": float(p[0]), "y": float(p[1]),
                         "altitude_m": cfg.plan_start_altitude_m})
        scenario_dict = (
            {
                "fov_h_rad": self.team.fov_h_rad,
                "fov_v_rad": self.team.fov_v_rad,
                "ugvs": ugvs,
                "mavs": mavs,
                "limits": {
                    "max_speed_m_s": cfg.max_speed_m_s,
                    "max_accel_m_s2": cfg.max_accel_m_s2,
                    "turning_radius_m": cfg.turning_radius_m,
                    "min_altitude_m": cfg.min_altitude_m,
                    "max_altitude_m": cfg.max_altitude_m,
                },
                "obstacles": [b.to_contract() for b in self._obstacles],
                "neighborhoods": [nb.to_contract() for nb in self._neighborhoods],
            }
        )
        self._scenario_dict = scenario_dict
        self._scenario, outcome = self.planner.plan(scenario_dict, rng=self._rng, t_start_s=t)
        self._plan = outcome
        self._plan_clock_s = 0.0
        return outcome

    # -- flight and reconstruction -------------------------------------------------------
    def _record_depth(self, loc: LocalizationResult, frames: tuple[DepthFrame, ...]) -> None:
        cfg = self.config
        for f in frames:
            pose = loc.poses.get(f.mav)
            if pose is None:
                continue
            pts = backproject_depth(f.depth_m, f.fx, f.fy, f.cx, f.cy, max_depth_m=cfg.depth_max_m)
            if pts.shape[0] == 0:
                continue
            pts = voxel_downsample(pts, cfg.depth_voxel_m)
            T = T_from_pose(pose.position_xyz, pose.orientation_wxyz) @ self._T_body_cam
            self._frames.append(FrameRecord(f.mav, f.t_s, pts, T))

    def _merge(self) -> None:
        """Merge the MAV depth clouds with the UGV cloud; optional refinement.

        Refinement works on short windows of consecutive frames of one MAV: within a
        window the VIO-aided poses are consistent to a few centimetres, and the union of
        the frames holds enough structure (walls, box faces, ground) to be registered
        onto the UGV cloud; the window's correction is applied to each of its frames.
        """
        cfg = self.config
        frames = list(self._frames)
        if cfg.refine and frames and self._ugv_cloud.shape[0] > 0:
            target = voxel_downsample(self._ugv_cloud, cfg.merge_voxel_m)
            out: list[FrameRecord] = []
            for mav in self.team.mav_ids:
                mine = sorted((f for f in frames if f.mav == mav), key=lambda f: f.t_s)
                windows = [mine[k : k + cfg.refine_window_frames]
                           for k in range(0, len(mine), cfg.refine_window_frames)]
                corrections = [self._refine(w, target) for w in windows]
                out += _apply_corrections(windows, corrections, cfg.refine_max_gap_s)
            frames = sorted(out, key=lambda f: (f.t_s, f.mav))
            self._refined = sum(
                f.T_world_cam_refined is not None
                and not np.array_equal(f.T_world_cam_refined, f.T_world_cam_est) for f in frames
            )
            self._frames = frames
        clouds: list[tuple[np.ndarray, np.ndarray]] = [(self._ugv_cloud, np.eye(4))]
        for f in frames:
            T = f.T_world_cam_refined if f.T_world_cam_refined is not None else f.T_world_cam_est
            clouds.append((f.points_cam, T))
        self._merged = merge_clouds(clouds, cfg.merge_voxel_m)

    def _refine(self, window: list[FrameRecord], target: np.ndarray) -> np.ndarray | None:
        """Translation correction (4x4) registering a window of frames onto the UGV cloud.

        None unless the registration converged on enough overlap, the correction stays
        within the bounds a localization error can explain, and its well-constrained
        part improves the fit (see ``constrained_translation``).
        """
        cfg = self.config
        keep = None
        src = voxel_downsample(
            np.concatenate([transform_points(f.T_world_cam_est, f.points_cam) for f in window]),
            cfg.merge_voxel_m,
        )
        lo = src.min(axis=0) - cfg.refine_margin_m
        hi = src.max(axis=0) + cfg.refine_margin_m
        tgt = target[np.all((target >= lo) & (target <= hi), axis=1)]
        if tgt.shape[0] < 50 or src.shape[0] < 50:
            return keep
        try:
            reg = register(src, tgt, voxel_m=cfg.merge_voxel_m,
                           max_correspondence_m=cfg.refine_max_correction_m)
        except ReconstructionError as exc:
            log.debug("refinement failed for %s at %.2f: %s", window[0].mav, window[0].t_s, exc)
            return keep
        dT = np.asarray(reg.T_target_source, dtype=np.float64)
        c = src.mean(axis=0)
        t_local = dT[:3, :3] @ c + dT[:3, 3] - c  # how the window's centre moves
        ok = (
            reg.converged
            and reg.n_inliers >= cfg.refine_min_inlier_fraction * src.shape[0]
            and bool(np.all(np.isfinite(dT)))
            and float(np.linalg.norm(t_local)) <= cfg.refine_max_correction_m
            and _rot_angle(dT[:3, :3]) <= cfg.refine_max_correction_rad
        )
        if not ok:
            return None
        # Keep only what the surfaces constrain, and only if it improves the fit; the
        # rotation (VIO heading, tenths of a degree) is not corrected.
        t = constrained_translation(src, tgt, t_local, max_pair_m=cfg.refine_max_correction_m)
        if t is None:
            return None
        out = np.eye(4)
        out[:3, 3] = t
        return out

    # -- commands ------------------------------------------------------------------------
    def _mav_commands(self, loc: LocalizationResult) -> dict[str, MavCommand]:
        P = MissionPhase
        cfg = self.config
        if self.phase in (P.WAIT_CONNECTED, P.WAIT_RIGID, P.LOCALIZE):
            return {m: MavCommand(MavMode.GROUND) for m in self.team.mav_ids}
        if self.phase is P.TAKE_OFF:
            return {
                m: MavCommand(MavMode.TAKE_OFF, altitude_m=cfg.takeoff_altitude_for(k))
                for k, m in enumerate(self.team.mav_ids)
            }
        if self.phase is P.UGV_SCAN:
            return {m: MavCommand(MavMode.ALTITUDE, altitude_m=cfg.plan_start_altitude_m)
                    for m in self.team.mav_ids}
        if self.phase is P.FLY and self._plan is not None:
            out = {}
            for m in self.team.mav_ids:
                x, y, z, yaw = self.planner.mav_state(self._plan.ours, m, self._plan_clock_s)
                out[m] = MavCommand(
                    MavMode.TRACK, position_xyz=np.array([x, y, z]), yaw_rad=float(yaw)
                )
            return out
        return {m: MavCommand(MavMode.HOLD) for m in self.team.mav_ids}

    def _ugv_commands(self, loc: LocalizationResult) -> dict[str, UgvCommand]:
        P = MissionPhase
        if self.phase is P.UGV_SCAN:
            rate = self.config.scan_yaw_rate_rad_s
            out = {}
            for u in self.team.ugvs:
                if u.id in self._scan.swept and self._swept(u.id):
                    out[u.id] = UgvCommand(yaw_rad=self._scan.yaw_start[u.id])  # turn back
                else:
                    out[u.id] = UgvCommand(yaw_rate_rad_s=min(rate, u.max_yaw_rate_rad_s))
            return out
        if self.phase is P.FLY and self._plan is not None:
            return {
                u: UgvCommand(yaw_rad=self.planner.ugv_yaw(self._plan.ours, u, self._plan_clock_s))
                for u in self.team.ugv_ids
            }
        return {u: UgvCommand() for u in self.team.ugv_ids}

    def _request(self) -> SensorRequest:
        P = MissionPhase
        if self.phase in (P.ORIENT, P.UGV_SCAN):
            return SensorRequest(lidar=True, depth=False)
        if self.phase is P.FLY:
            return SensorRequest(lidar=False, depth=True)
        return SensorRequest()


def _window_centre(w: list[FrameRecord]) -> np.ndarray:
    return np.asarray(np.mean([f.T_world_cam_est[:3, 3] for f in w], axis=0), dtype=np.float64)


def _apply_corrections(
    windows: list[list[FrameRecord]], corrections: list[np.ndarray | None], max_gap_s: float
) -> list[FrameRecord]:
    """Apply each window's correction; windows without one (too little structure to
    register) borrow the corrections of the nearest registered windows before and after
    (within ``max_gap_s``): expressed about each window's centre, the translations are
    interpolated in time and the rotation is the nearer window's."""
    t_mid = [0.5 * (w[0].t_s + w[-1].t_s) for w in windows]
    centres = [_window_centre(w) for w in windows]
    local: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for i, c in enumerate(corrections):
        if c is not None:
            R = c[:3, :3]
            local[i] = (R, R @ centres[i] + c[:3, 3] - centres[i])
    out: list[FrameRecord] = []
    for i, w in enumerate(windows):
        Rt: tuple[np.ndarray, np.ndarray] | None = local.get(i)
        if Rt is None and local:
            before = [j for j in local if j < i]
            after = [j for j in local if j > i]
            cands = [j for j in (before[-1:] + after[:1]) if abs(t_mid[j] - t_mid[i]) <= max_gap_s]
            if len(cands) == 2:
                a, b = cands
                wgt = (t_mid[i] - t_mid[a]) / max(t_mid[b] - t_mid[a], 1e-9)
                Rt = (local[a][0] if wgt < 0.5 else local[b][0],
                      (1 - wgt) * local[a][1] + wgt * local[b][1])
            elif len(cands) == 1:
                Rt = local[cands[0]]
        dT = None
        if Rt is not None:
            R, t_loc = Rt
            dT = np.eye(4)
            dT[:3, :3] = R
            dT[:3, 3] = centres[i] + t_loc - R @ centres[i]
        for f in w:
            T = f.T_world_cam_est if dT is None else dT @ f.T_world_cam_est
            out.append(replace(f, T_world_cam_refined=T))
    return out


def _rot_angle(R: np.ndarray) -> float:
    c = (float(np.trace(R)) - 1.0) / 2.0
    return math.acos(max(-1.0, min(1.0, c)))
