"""The whole mission as one streaming component: Algorithm 1 then Algorithm 2.

``Mission.step(epoch)`` takes one epoch of sensor messages and returns the phase, the
localization result and one command per robot. It never sees where the messages come
from (simulator, bag replay, live DDS) and never sees ground truth.

Phases: wait connected -> wait rigid -> localize -> take off -> orientation from the
lidar -> calibration manoeuvre (each robot's odometry-frame yaw from its UWB + VIO
motion, ``mission.frames``) -> UGV scan -> blind spots -> LoS-FoV DMTSPN -> MAVs fly it
with online localization -> merged cloud.  No pose is published for a robot whose
frame offset is not yet known.  This module is the phase machine; the steps live beside
it: the UGV sweep and its blind spots (``mission.sweep``), the planner adapter
(``mission.planner``), the depth frames and the merged cloud (``mission.depth_merge``).
With ``MissionConfig.mode = "localize"`` the phase stops at LOCALIZE (Algorithm 1 only).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from covis.errors import PlanningError
from covis.localization import (
    CollaborativeLocalizer,
    LocalizationEpoch,
    LocalizationResult,
    LocalizerConfig,
    LocalizerState,
    Pose,
    VioSample,
)
from covis.localization.types import Localizer
from covis.mission.config import MissionConfig, TeamSpec
from covis.mission.depth_merge import DepthMerge, FrameRecord
from covis.mission.frames import FrameOffsets
from covis.mission.fusion import VioPoseTracker
from covis.mission.geometry import ObstacleBox, blocked_pairs, quat_wxyz_to_R
from covis.mission.messages import (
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
from covis.mission.replan import plan_reachable
from covis.mission.sweep import BlindSpots, UgvSweep, ugv_pose_T
from covis.reconstruction import ElevationMap, Neighborhood
from covis.rotations import quat_mul_wxyz, yaw_to_wxyz
from covis.stamps import Elapsed

__all__ = ["FrameRecord", "Mission", "MissionResult"]

log = logging.getLogger(__name__)

_ORIENTED = (LocalizerState.ORIENTED, LocalizerState.TRACKING)
_AFTER_CALIBRATION = (MissionPhase.UGV_SCAN, MissionPhase.BLIND_SPOTS, MissionPhase.PLAN,
                      MissionPhase.FLY)
# No unique realization yet: the team stays on the ground (issue 9's contract: the
# mission treats AMBIGUOUS and INCONSISTENT like WAIT_RIGID).
_NOT_REALIZED = (LocalizerState.WAIT_CONNECTED, LocalizerState.WAIT_RIGID,
                 LocalizerState.AMBIGUOUS, LocalizerState.INCONSISTENT)


def orientation_sigma_rad(team: TeamSpec, positions_xy: Mapping[str, np.ndarray],
                          crlb_m: Mapping[str, float], floor_m: float = 0.05) -> float | None:
    """1-sigma (rad) of the lidar orientation of the realization from its geometry.

    The orientation matches the MAVs seen by a UGV's lidar with their positions relative
    to that UGV; MAV m at distance r_m with planar errors sigma_m (its CRLB, at least
    ``floor_m``: the realization's errors exceed the bound) and the UGV's sigma_u give a bearing error sqrt(sigma_m^2 + sigma_u^2) / r_m, and the fit
    over the MAVs in view: sigma^-2 = sum_m r_m^2 / (sigma_m^2 + sigma_u^2). The largest
    over the UGVs with MAVs in view (None: no UGV with a bound)."""
    out: list[float] = []
    for u in team.ugvs:
        pu, su = positions_xy.get(u.id), crlb_m.get(u.id)
        if pu is None or su is None or not math.isfinite(su):
            continue
        su = max(su, floor_m)
        info = 0.0
        for m in team.mavs:
            pm, sm = positions_xy.get(m.id), crlb_m.get(m.id)
            if m.start_in_view_of not in (None, u.id) or pm is None or sm is None \
                    or not math.isfinite(sm):
                continue
            r2 = float(np.sum((np.asarray(pm) - np.asarray(pu)) ** 2))
            info += r2 / (max(sm, floor_m)**2 + su**2)
        if info > 0.0:
            out.append(1.0 / math.sqrt(info))
    return max(out) if out else None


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
    nlos_weighted_ranges: int = 0
    """Ranges given ``nlos_range_sigma_m`` (their path crossed a mapped obstacle)."""
    phase_starts_ns: Mapping[str, int] = field(default_factory=dict)
    """``phase_starts_s`` as the integer stamps (durations between them are exact)."""


class Mission:
    """Algorithms 1 and 2 of the design driven one epoch at a time."""

    def __init__(
        self,
        team: TeamSpec,
        *,
        config: MissionConfig | None = None,
        rng: np.random.Generator,
        localizer: Localizer | None = None,
        planner: Planner | None = None,
        localizer_config: LocalizerConfig | None = None,
    ) -> None:
        self.team = team
        self.config = config or MissionConfig()
        if self.config.mode == "full" and (not team.ugvs or not team.mavs):
            raise PlanningError("the full mission needs at least one UGV and one MAV "
                                "(a team of other nodes runs in mode 'localize')")
        self._rng = rng
        self.localizer: Localizer = localizer or CollaborativeLocalizer(
            team.nodes, team.origin, team.axis, ugvs=team.ugv_ids, mavs=team.mav_ids,
            config=localizer_config,
        )
        # The odometry frames' yaw offsets: estimated from motion (the survey only a prior).
        self.frames = FrameOffsets(
            team.ugv_ids + team.mav_ids, team.origin,
            priors_rad=team.launch_heading_prior_rad,
            prior_sigma_rad=team.launch_heading_sigma_rad,
            prior_sigmas_rad=team.launch_heading_sigma_by_robot_rad,
            known_sigma_rad=self.config.frame_known_sigma_rad,
        )
        self.planner: Planner = planner or DmtspnPlanner()
        self._fusion = VioPoseTracker(team.ugv_ids + team.mav_ids, self.config.fusion)
        self.phase = MissionPhase.WAIT_CONNECTED
        # Time: the source's stamps as integer ns; durations from integer differences.
        self._clock = Elapsed()                 # seconds since the first epoch
        self._now: tuple[float, int] = (0.0, 0)  # this epoch's stamp (source s, ns)
        self._phase_t0_ns = 0
        self._phase_starts: dict[str, float] = {}
        self._entered: list[tuple[MissionPhase, MissionPhase]] = []
        self._phase_starts_ns: dict[str, int] = {}
        self._phase_wall: dict[str, float] = {}
        self._wall_t0 = time.perf_counter()
        self._last: LocalizationResult | None = None
        self._sweep = UgvSweep(team, self.config)
        self._blind: BlindSpots | None = None
        self._scenario: Any = None
        self._scenario_dict: dict[str, Any] | None = None
        self._plan: PlanOutcome | None = None
        self._plan_clock_s = 0.0
        self._depth = DepthMerge(team, self.config, T_body_cam_by_mav={
            m.id: np.asarray(m.T_body_cam) for m in team.mavs if m.T_body_cam is not None})
        self._t_prev_ns: int | None = None
        self._frame_sigma_set = False
        self.nlos_flagged = 0   # ranges weighted down as through a mapped obstacle
        self._yaw_given: dict[str, float] = {}   # handed to the localizer this epoch
        self._refine_seen_ns: int | None = None  # the localizer's latest frame refinement
        self._fly_lidar_ns: int | None = None    # the latest lidar request in flight
        # robot -> (when its odometry restarted (FrameOffsets.watch), when its leg ends
        # once the offset is known again): a MAV after the calibration flies the leg
        # again meanwhile, and back to where it restarted
        self._restarted_s: dict[str, tuple[float, float | None]] = {}
        # the origin UGV after its odometry restarted: (its latest raw VIO position, that
        # position in the common frame) once its new frame's offset is known
        self._origin_odom: tuple[np.ndarray, np.ndarray] | None = None

    # -- the epoch -----------------------------------------------------------------------
    def step(self, epoch: MissionEpoch) -> MissionOutput:
        """One epoch in, one output out."""
        t_ns = epoch.stamp_ns
        t = self._clock.s(t_ns)        # seconds since the first epoch (integer origin)
        self._now = (epoch.t_s, t_ns)
        if not self._phase_starts:
            self._enter(MissionPhase.WAIT_CONNECTED)
            self.frames.start(t)       # the VIO yaw drift counts from the first epoch
        self._entered = []             # every phase change of this epoch, in order
        # 1. Algorithm 1: the localizer sees the ranges every epoch; the lidar only once
        #    the MAVs are airborne (orientation needs them as isolated blobs).
        if self.config.mode == "full":
            self._watch_odometry(t, epoch.localization.vio)
        given = self._localization_input(epoch.localization)
        raw = self.localizer.step(given)
        #    The frames' yaw offsets; poses only for robots whose offset is known.
        self._yaw_given = {}
        if self.config.mode == "full":
            raw = self._gate_poses(raw, epoch.localization.vio, t)
        elif epoch.localizer_yaw_offsets_rad:
            # a recorded mission's offsets, handed on as it did (after the step)
            self._yaw_given = dict(epoch.localizer_yaw_offsets_rad)
            if isinstance(self.localizer, CollaborativeLocalizer):
                self.localizer.set_yaw_offsets(self._yaw_given)
        #    VIO-aided tracking of the poses (the localizer's positions + VIO motion).
        loc = replace(raw, poses=self._fusion.step(raw, epoch.localization.vio, given.ranges))
        self._last = loc
        new_plan: PlanOutcome | None = None
        # 2. Phase logic.
        self._advance(loc, epoch)
        if self.phase is MissionPhase.PLAN:
            new_plan = self._plan_mission(loc)
            self._enter(MissionPhase.FLY)
        elif self.phase is MissionPhase.FLY:
            self._depth.record(loc, epoch.depth)
            self._plan_clock_s += 0.0 if loc.state is LocalizerState.DEGRADED else self._dt()
            assert self._plan is not None
            if self._plan_clock_s >= self._plan.ours.makespan_s + self.config.hover_after_plan_s:
                self._enter(MissionPhase.MERGE)
                self._depth.merge(self._ugv_cloud())
                self._enter(MissionPhase.DONE)
        self._t_prev_ns = t_ns
        return MissionOutput(
            t_s=epoch.t_s,
            t_ns=t_ns,
            phase=self.phase,
            localization=loc,
            localization_raw=raw,
            mav_commands=self._mav_commands(loc),
            ugv_commands=self._ugv_commands(loc),
            request=self._request(),
            plan=new_plan,
            events=tuple(f"{a.value} -> {b.value}" for a, b in self._entered),
            phases_entered=tuple(b for _, b in self._entered),
            frames=self.frames.offsets(),
            localizer_input=given,
            localizer_yaw_offsets_rad=self._yaw_given,
        )

    def result(self) -> MissionResult:
        """The mission's products so far (complete once the phase is DONE)."""
        loc, blind = self._last, self._blind
        return MissionResult(
            phase_starts_s=dict(self._phase_starts),
            phase_wall_s=dict(self._phase_wall),
            orientation_rad=None if loc is None else loc.orientation_rad,
            mirrored=None if loc is None else loc.mirrored,
            ugv_cloud_world=self._ugv_cloud(),
            elevation=None if blind is None else blind.elevation,
            neighborhoods=() if blind is None else blind.neighborhoods,
            obstacles=() if blind is None else blind.obstacles,
            scenario=self._scenario,
            scenario_dict=self._scenario_dict,
            plan=self._plan,
            frames=tuple(self._depth.frames),
            merged_cloud=self._depth.merged,
            refined_frames=self._depth.refined,
            nlos_weighted_ranges=self.nlos_flagged,
            phase_starts_ns=dict(self._phase_starts_ns),
        )

    def _watch_odometry(self, t: float, vio: Mapping[str, VioSample]) -> None:
        """Before the localizer steps: a robot whose odometry restarted at a new origin
        has its frame offset estimated anew, by the mission and by the localizer (which
        must not rotate the new odometry by the old offset, nor take a displacement
        across the restart). The origin UGV's too once the common frame is fixed (its
        first odometry frame): its new frame's offset is estimated as any robot's, and
        meanwhile the localizer does not get its odometry (:meth:`_origin_odometry`)."""
        restarted = self.frames.watch(t, vio)
        for r in restarted:
            if not self.frames.offset(r).known:   # (not the origin before orientation)
                self._restarted_s[r] = (t, None)
        if restarted and isinstance(self.localizer, CollaborativeLocalizer):
            self.localizer.odometry_restarted(restarted)

    def _gate_poses(self, raw: LocalizationResult, vio: Mapping[str, VioSample],
                    t: float) -> LocalizationResult:
        """Update the frame offsets (once oriented: positions in the common frame) and
        publish a pose only for the robots whose offset is known, oriented by it."""
        if raw.state in _ORIENTED:
            self._follow_frame_refinement()
            if not self._frame_sigma_set:
                sigma = orientation_sigma_rad(self.team, raw.positions_xy, raw.crlb_m,
                                              self.frames.config.position_sigma_floor_m)
                if sigma is not None:
                    self.frames.set_frame_sigma(sigma)
                    log.info("common frame orientation sigma %.2f deg", math.degrees(sigma))
                self._frame_sigma_set = True
            self.frames.update(t, raw.positions_xy, vio, raw.crlb_m)
            # The localizer rotates the VIO displacements by the same offsets.
            if isinstance(self.localizer, CollaborativeLocalizer):
                self._yaw_given = {r: fo.yaw_rad for r, fo in self.frames.offsets().items()
                                   if fo.known and fo.yaw_rad is not None}
                self.localizer.set_yaw_offsets(self._yaw_given)
        poses: dict[str, Pose] = {}
        for r, pose in (raw.poses or {}).items():
            fo = self.frames.offset(r) if r in self.frames.robots else None
            sample = vio.get(r)
            if fo is None or not fo.known or fo.yaw_rad is None or sample is None:
                continue
            q = quat_mul_wxyz(yaw_to_wxyz(fo.yaw_rad),
                              np.asarray(sample.orientation_wxyz, dtype=np.float64))
            poses[r] = Pose(np.asarray(pose.position_xyz, dtype=np.float64), q)
        return replace(raw, poses=poses)

    def _follow_frame_refinement(self) -> None:
        """The localizer re-oriented the common frame from a lidar scan: turn the frame
        offsets' samples with it. (The frame's sigma stays the first scan's geometric
        one: the refinement's own sigma assumes the scans' errors independent up to its
        inflation, and the planner's FoV margin rests on it.)"""
        if not isinstance(self.localizer, CollaborativeLocalizer):
            return
        ref = self.localizer.frame_refinement
        if ref.t_ns is None or ref.t_ns == self._refine_seen_ns:
            return
        self._refine_seen_ns = ref.t_ns
        if ref.last_delta_rad != 0.0:
            self.frames.rotate_frame(ref.last_delta_rad, np.asarray(ref.pivot_xy))

    # -- phase machine -------------------------------------------------------------------
    def _dt(self) -> float:
        """Time since the previous epoch (0 for the first)."""
        return 0.0 if self._t_prev_ns is None else max(self._now[1] - self._t_prev_ns, 0) / 1e9

    def _in_phase_s(self) -> float:
        """Time since the current phase began (from the integer stamps)."""
        return (self._now[1] - self._phase_t0_ns) / 1e9

    def _enter(self, phase: MissionPhase) -> None:
        t = self._now[0]
        now = time.perf_counter()
        if self._phase_starts:
            self._phase_wall[self.phase.value] = (
                self._phase_wall.get(self.phase.value, 0.0) + now - self._wall_t0
            )
        self._wall_t0 = now
        if self._phase_starts:
            log.info("t=%.1f s: phase %s -> %s", t, self.phase.value, phase.value)
            self._entered.append((self.phase, phase))
        self.phase = phase
        self._phase_t0_ns = self._now[1]
        self._phase_starts.setdefault(phase.value, t)
        self._phase_starts_ns.setdefault(phase.value, self._now[1])

    def _advance(self, loc: LocalizationResult, epoch: MissionEpoch) -> None:
        cfg = self.config
        P = MissionPhase
        # The whole team must be in the graph (the localizer realizes what it has heard).
        everyone = loc.health.n_nodes >= len(self.team.nodes)
        if self.phase is P.WAIT_CONNECTED and loc.health.connected and everyone:
            self._enter(P.WAIT_RIGID)
        if self.phase is P.LOCALIZE and loc.state in _NOT_REALIZED:
            self._enter(P.WAIT_RIGID)   # still on the ground: wait (the settle restarts)
        if (
            self.phase is P.WAIT_RIGID
            and loc.state not in _NOT_REALIZED
            and set(self.team.nodes) <= set(loc.positions_xy)
        ):
            self._enter(P.LOCALIZE)
        if cfg.mode == "localize":   # Algorithm 1 only: no take-off, lidar or planning
            return
        if self.phase is P.LOCALIZE and self._in_phase_s() >= cfg.localize_settle_s:
            self._enter(P.TAKE_OFF)
        if self.phase is P.TAKE_OFF and self._at_altitude(epoch, "take_off"):
            self._enter(P.ORIENT)
        if self.phase is P.ORIENT:
            if loc.state in _ORIENTED:
                self._enter(P.CALIBRATE)
            elif self._in_phase_s() > cfg.orient_timeout_s:
                raise PlanningError(
                    f"orientation from the lidar did not succeed within {cfg.orient_timeout_s} s "
                    "(are the MAVs in front of their UGV's lidar?)"
                )
        if self.phase is P.CALIBRATE:
            legs_done = self._in_phase_s() >= 2 * self._leg_time_s()
            robots = self.team.ugv_ids + self.team.mav_ids
            if legs_done and all(r in loc.poses for r in robots):
                self._enter(P.UGV_SCAN)
            elif self._in_phase_s() > cfg.calibrate_timeout_s:
                missing = sorted(r for r in robots if r not in loc.poses)
                raise PlanningError(
                    f"the frame offsets of {missing} are not known after the calibration "
                    f"manoeuvre ({cfg.calibrate_timeout_s:.0f} s)")
        if self.phase is P.UGV_SCAN:
            # The epoch's scans were taken at the pose commanded by the previous output.
            self._sweep.accumulate(loc, epoch.localization.lidar)
            # (not while a robot's odometry restarted: no plan for a robot without a pose)
            if self._sweep.done() and self._at_altitude(epoch, None) and not self._restarted_s:
                self._enter(P.BLIND_SPOTS)
                self._blind = self._sweep.blind_spots()
                self._enter(P.PLAN)

    def _leg_time_s(self) -> float:
        """Duration of one half (out or back) of the calibration manoeuvre."""
        cfg = self.config
        # (the UGVs' leg too: a UGV drives it again after its odometry restarted, the
        # origin as well)
        leg = max(math.hypot(*cfg.calibrate_leg_odom_xy_m), abs(cfg.calibrate_ugv_leg_m))
        return leg / cfg.calibrate_speed_m_s + cfg.calibrate_settle_s

    def _calibration_out(self, elapsed_s: float | None = None) -> bool:
        """Out on the leg (True) or back to the start (False) ``elapsed_s`` into the
        manoeuvre (default: the phase's time); repeated until known."""
        half = self._leg_time_s()
        t = self._in_phase_s() if elapsed_s is None else elapsed_s
        return (t % (2 * half)) < half

    def _calibration_leg(self, k: int, out: bool) -> MavCommand:
        """The calibration leg's setpoint of the k-th MAV, in its own odometry frame (the
        frame's origin is where its odometry started)."""
        cfg = self.config
        leg = np.array(cfg.calibrate_leg_odom_xy_m) if out else np.zeros(2)
        alt = cfg.takeoff_altitude_for(k)
        return MavCommand(MavMode.ODOM, altitude_m=alt,
                          position_xyz=np.array([leg[0], leg[1], alt]))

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
        emap = None if self._blind is None else self._blind.elevation
        last = self._last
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

    def _nlos_ranges(self, loc_epoch: LocalizationEpoch) -> LocalizationEpoch:
        """Once the obstacles are mapped, the ranges whose path between the nodes'
        current estimates passes through a mapped obstacle get
        ``nlos_range_sigma_m`` (the localizer weights them down)."""
        sigma = self.config.nlos_range_sigma_m
        blind, last = self._blind, self._last
        if sigma is None or blind is None or not blind.obstacles or last is None \
                or last.state not in _ORIENTED or not loc_epoch.ranges:
            return loc_epoch
        pos = self._node_positions_xyz(last)
        pairs = [(str(m.a), str(m.b)) for m in loc_epoch.ranges]
        hit = blocked_pairs(pairs, pos, blind.obstacles)
        if not hit.any():
            return loc_epoch
        self.nlos_flagged += int(hit.sum())
        ranges = tuple(replace(m, sigma_m=max(sigma, m.sigma_m or 0.0)) if h else m
                       for m, h in zip(loc_epoch.ranges, hit, strict=True))
        return replace(loc_epoch, ranges=ranges)

    def _node_positions_xyz(self, loc: LocalizationResult) -> dict[str, np.ndarray]:
        """Every node's estimated UWB antenna position (common frame): a robot's pose
        (its body antenna offset rotated by its orientation), else the realization's
        planar position at the antenna's mount height (static nodes on the ground)."""
        mounts = {u.id: u.antenna_m for u in self.team.ugvs}
        mounts.update({m.id: m.antenna_m for m in self.team.mavs})
        out: dict[str, np.ndarray] = {}
        for r, xy in loc.positions_xy.items():
            ant = np.asarray(mounts.get(r, (0.0, 0.0, 0.0)), dtype=np.float64)
            pose = loc.poses.get(r)
            if pose is not None:
                R = quat_wxyz_to_R(np.asarray(pose.orientation_wxyz, dtype=np.float64))
                out[r] = np.asarray(pose.position_xyz, dtype=np.float64) + R @ ant
            else:
                out[r] = np.array([float(xy[0]), float(xy[1]), float(ant[2])])
        return out

    def _localization_input(self, loc_epoch: LocalizationEpoch) -> LocalizationEpoch:
        """Strip lidar before take-off; tell the localizer which MAVs each UGV has in view;
        range finder heights relative to the mapped terrain; ranges through mapped
        obstacles weighted down."""
        loc_epoch = self._nlos_ranges(self._terrain_rangefinder(loc_epoch))
        if self.config.mode == "full":
            loc_epoch = self._origin_odometry(loc_epoch)
        if self.config.mode == "localize":
            if not self.config.localize_lidar:
                return replace(loc_epoch, lidar=())
        elif self.phase not in (MissionPhase.ORIENT,) and not self._oriented():
            return replace(loc_epoch, lidar=())
        scans = []
        for scan in loc_epoch.lidar:
            if not scan.visible_mavs:
                in_view = tuple(
                    m.id
                    for m in self.team.mavs
                    if m.start_in_view_of in (None, scan.ugv)
                )
                scan = replace(scan, visible_mavs=in_view)   # its stamps (t_ns) kept
            scans.append(scan)
        return replace(loc_epoch, lidar=tuple(scans))

    def _origin_odometry(self, loc_epoch: LocalizationEpoch) -> LocalizationEpoch:
        """The origin UGV's odometry as the localizer gets it: the localizer takes that
        robot's odometry frame for the common frame, which is its *first* one. After its
        odometry restarted (:meth:`_watch_odometry`) its samples are withheld until the
        new frame's offset psi is known, then given in the common frame: each
        displacement turned by psi, starting from its estimated position when psi
        became known, and its orientation turned by psi."""
        o = self.team.origin
        fo = self.frames.offset(o)
        s = loc_epoch.vio.get(o)
        if fo.source == "origin" or s is None:   # its odometry frame is the common one
            return loc_epoch
        vio = dict(loc_epoch.vio)
        if not fo.known or fo.yaw_rad is None:
            self._origin_odom = None
            del vio[o]
            return replace(loc_epoch, vio=vio)
        v = np.asarray(s.position_xyz, dtype=np.float64)
        c, sn = math.cos(fo.yaw_rad), math.sin(fo.yaw_rad)
        R = np.array([[c, -sn], [sn, c]])
        if self._origin_odom is not None:
            v_prev, p_prev = self._origin_odom
            p = p_prev + R @ (v[:2] - v_prev[:2])
        else:
            last = None if self._last is None else self._last.positions_xy.get(o)
            p = R @ v[:2] if last is None else np.asarray(last, dtype=np.float64)[:2]
        self._origin_odom = (v, p)
        vio[o] = replace(s, position_xyz=np.array([p[0], p[1], v[2]]),
                         orientation_wxyz=quat_mul_wxyz(
                             yaw_to_wxyz(fo.yaw_rad),
                             np.asarray(s.orientation_wxyz, dtype=np.float64)))
        return replace(loc_epoch, vio=vio)

    def _ugv_cloud(self) -> np.ndarray:
        return np.zeros((0, 3)) if self._blind is None else self._blind.ugv_cloud_world

    def _oriented(self) -> bool:
        return self._last is not None and self._last.state in _ORIENTED

    # -- UGV scan and blind spots ----------------------------------------------------------
    # -- planning ------------------------------------------------------------------------
    def _plan_mission(self, loc: LocalizationResult) -> PlanOutcome:
        cfg = self.config
        blind = self._blind
        if blind is None:
            raise PlanningError("planning needs the blind spots of the UGV sweep")
        ugvs = []
        margin = self._fov_margin_rad(loc)
        for u in self.team.ugvs:
            T, yaw = ugv_pose_T(loc, u.id)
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
                "obstacles": [b.to_contract() for b in blind.obstacles],
                "neighborhoods": [nb.to_contract() for nb in blind.neighborhoods],
                "planner": {"fov_margin_rad": margin},
            }
        )
        self._scenario_dict = scenario_dict
        # An unreachable neighbourhood is skipped (with the reason), the rest flown.
        self._scenario, outcome = plan_reachable(self.planner, scenario_dict, rng=self._rng,
                                                 t_start_s=self._now[0])
        outcome = replace(outcome, t_start_ns=self._now[1])   # the exact stamp beside it
        self._plan = outcome
        self._plan_clock_s = 0.0
        return outcome

    def _fov_margin_rad(self, loc: LocalizationResult) -> float:
        """FoV margin from the predicted localization uncertainty: ``fov_margin_sigmas``
        times (the MAVs' predicted position sigma seen at ``fov_margin_range_m``, plus
        the largest tracker-yaw sigma of the frame offsets), at most
        ``fov_margin_max_rad``."""
        cfg = self.config
        crlb = [float(loc.crlb_m[m]) for m in self.team.mav_ids
                if loc.crlb_m and m in loc.crlb_m and math.isfinite(loc.crlb_m[m])]
        s_xy = max([cfg.fusion.meas_sigma_floor_m, *crlb])
        s_yaw = max(self.frames.offset(u).sigma_rad for u in self.team.ugv_ids)
        margin = cfg.fov_margin_sigmas * (math.atan2(s_xy, cfg.fov_margin_range_m) + s_yaw)
        log.info("planner FoV margin %.3f rad (position sigma %.3f m, yaw sigma %.4f rad; "
                 "cap %.3f rad)", margin, s_xy, s_yaw, cfg.fov_margin_max_rad)
        return float(min(margin, cfg.fov_margin_max_rad))

    # -- flight and reconstruction -------------------------------------------------------
    # -- commands ------------------------------------------------------------------------
    def _mav_commands(self, loc: LocalizationResult) -> dict[str, MavCommand]:
        """The phase's commands; after the calibration a MAV whose odometry restarted
        (no pose: its offset unknown) flies the calibration leg in its new odometry frame
        until its offset is known again, then back to where it restarted (it cannot
        track a plan without a pose)."""
        out = self._phase_mav_commands(loc)
        for k, m in enumerate(self.team.mav_ids):
            leg_out = self._recalibration_out(m)
            if leg_out is not None:
                out[m] = self._calibration_leg(k, leg_out)
        return out

    def _recalibration_out(self, robot: str) -> bool | None:
        """After the calibration, a robot whose odometry restarted repeats the calibration
        manoeuvre until its offset is known again and the manoeuvre's cycle is complete
        (back where it restarted): out on the leg (True) or back (False); None when it
        does not (any more). The origin UGV too: its new odometry frame is not the common
        frame (:meth:`_origin_odometry`)."""
        if self.phase not in _AFTER_CALIBRATION or robot not in self._restarted_s:
            return None
        now = self._clock.s(self._now[1])
        cycle = 2 * self._leg_time_s()
        t0, t_end = self._restarted_s[robot]
        if t_end is None and self.frames.offset(robot).known:   # the cycle's back half too
            t_end = t0 + math.ceil((now - t0) / cycle) * cycle
            self._restarted_s[robot] = (t0, t_end)
        if t_end is not None and now >= t_end:
            del self._restarted_s[robot]
            return None
        return self._calibration_out(now - t0)

    def _phase_mav_commands(self, loc: LocalizationResult) -> dict[str, MavCommand]:
        P = MissionPhase
        cfg = self.config
        if self.phase in (P.WAIT_CONNECTED, P.WAIT_RIGID, P.LOCALIZE):
            return {m: MavCommand(MavMode.GROUND) for m in self.team.mav_ids}
        if self.phase is P.TAKE_OFF:
            return {
                m: MavCommand(MavMode.TAKE_OFF, altitude_m=cfg.takeoff_altitude_for(k))
                for k, m in enumerate(self.team.mav_ids)
            }
        if self.phase is P.CALIBRATE:
            # The leg in each MAV's own odometry frame (its take-off point is the origin).
            leg_out = self._calibration_out()
            return {m: self._calibration_leg(k, leg_out)
                    for k, m in enumerate(self.team.mav_ids)}
        if self.phase is P.UGV_SCAN:
            return {m: MavCommand(MavMode.ALTITUDE, altitude_m=cfg.plan_start_altitude_m)
                    for m in self.team.mav_ids}
        if self.phase is P.FLY and self._plan is not None:
            out = {}
            h = 0.5 * cfg.plan_dt_s
            for m in self.team.mav_ids:
                x, y, z, yaw = self.planner.mav_state(self._plan.ours, m, self._plan_clock_s)
                a = self.planner.mav_state(self._plan.ours, m, max(self._plan_clock_s - h, 0))
                b = self.planner.mav_state(self._plan.ours, m, self._plan_clock_s + h)
                span = self._plan_clock_s + h - max(self._plan_clock_s - h, 0.0)
                vel = (np.array(b[:3]) - np.array(a[:3])) / span
                out[m] = MavCommand(
                    MavMode.TRACK, position_xyz=np.array([x, y, z]), yaw_rad=float(yaw),
                    velocity_xyz=vel,
                )
            return out
        return {m: MavCommand(MavMode.HOLD) for m in self.team.mav_ids}

    def _ugv_commands(self, loc: LocalizationResult) -> dict[str, UgvCommand]:
        """The phase's commands; after the calibration a UGV (the origin too) whose
        odometry restarted drives the calibration leg again in its new odometry frame,
        as a MAV flies it (:meth:`_mav_commands`)."""
        out = self._phase_ugv_commands(loc)
        for u in self.team.ugv_ids:
            leg_out = self._recalibration_out(u)
            if leg_out is not None:
                out[u] = self._calibration_ugv_leg(leg_out)
        return out

    def _calibration_ugv_leg(self, out: bool) -> UgvCommand:
        """The calibration leg of a UGV along its own odometry x axis (in the calibration
        phase not the origin's: its frame is the common one until it restarts)."""
        return UgvCommand(odom_x_m=self.config.calibrate_ugv_leg_m if out else 0.0)

    def _phase_ugv_commands(self, loc: LocalizationResult) -> dict[str, UgvCommand]:
        P = MissionPhase
        if self.phase is P.CALIBRATE:
            leg_out = self._calibration_out()
            return {u: self._calibration_ugv_leg(leg_out) if u != self.team.origin
                    else UgvCommand() for u in self.team.ugv_ids}
        if self.phase is P.UGV_SCAN:
            rate = self.config.scan_yaw_rate_rad_s
            out = {}
            for u in self.team.ugvs:
                if u.id in self._sweep.swept and self._sweep.completed_arc(u.id):
                    out[u.id] = UgvCommand(yaw_rad=self._sweep.yaw_start[u.id])  # turn back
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
            return SensorRequest(lidar=self._fly_lidar_due(), depth=True)
        return SensorRequest()

    def _fly_lidar_due(self) -> bool:
        """A lidar scan in flight once every ``fly_lidar_period_s`` (for the frame's
        refinement), from the integer stamps."""
        period = self.config.fly_lidar_period_s
        if period is None:
            return False
        t_ns = self._now[1]
        if self._fly_lidar_ns is None or t_ns - self._fly_lidar_ns >= round(period * 1e9) - 1_000_000:
            self._fly_lidar_ns = t_ns
            return True
        return False
