"""The simulator as a message source for :class:`covis.mission.Mission`.

Steps the simulated world at the UWB rate (10 Hz), produces UWB ranges, VIO, range
finder, lidar scans and depth frames from the ``covis.sim`` sensor models, feeds them
to the mission, and moves the simulated robots by the commands the mission returns.
The pipeline itself lives in ``covis.mission``; this module only simulates and records
the ground truth next to the estimates (for evaluation, never given to the mission).

Closed loop: every robot moves by a dynamics model under a tracking controller that
only uses what the robot itself knows (``_Robots.apply``):

- MAV: a double integrator (acceleration and speed limits of the scenario's MAV, the
  climb rate limited to ``climb_speed_m_s``) under a PD controller with the setpoint's
  velocity as feed-forward, ``a = kp (p_sp - p_hat) + kd (v_sp - v_hat)``. In TRACK
  mode ``p_hat`` is the mission's *estimated* pose (common frame); in the take-off,
  altitude and calibration modes the MAV's own VIO (its odometry frame). The command is
  turned into the body frame by the *estimated* yaw and applied at the *true* yaw, so
  localization error, frame-offset error and VIO drift all become true trajectory error,
  as on a real team. Yaw turns toward the setpoint (estimated yaw) at its yaw-rate limit.
- UGV: turns in place toward the commanded yaw by its *estimated* yaw, at its yaw-rate
  limit; the calibration leg drives straight along its heading by its VIO.

The truth stays in this module and in ``SimRun`` (evaluation only). The common frame is
the origin UGV's odometry frame: ``SimRun.T_world_common`` (that UGV's true start pose)
maps it into the world for scoring. Simulated range messages carry no sigma (a real
receiver does not know its noise); the launch headings the team gets are a survey with
an error drawn here (``SimScenario.launch_heading_sigma_deg``).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from covis.errors import SimulationError
from covis.localization import (
    HealthRecord,
    LidarScan,
    LocalizationEpoch,
    LocalizerConfig,
    Pose,
    VioSample,
)
from covis.mission import (
    CameraMount,
    DepthFrame,
    MavCommand,
    MavMode,
    Mission,
    MissionConfig,
    MissionEpoch,
    MissionOutput,
    MissionPhase,
    MissionResult,
    TeamMav,
    TeamSpec,
    TeamUgv,
    UgvCommand,
    drive,
)
from covis.mission.frames import FrameOffset
from covis.mission.geometry import T_from_xy_yaw, yaw_from_wxyz
from covis.mission.planner import Planner
from covis.reconstruction import transform_points
from covis.rotations import wxyz_to_yaw
from covis.sim.robots import Ugv, mav_sphere, step_yaw, wrap_angle
from covis.sim.scenario import SimScenario
from covis.sim.vio import VioTrack
from covis.sim.world import World
from covis.stamps import stamp_ns

__all__ = ["DriverConfig", "SimRobots", "SimRun", "SimSource", "launch_survey_rng",
           "mission_config_for", "run_mission", "sim_run_of", "survey_launch_headings",
           "team_for"]

log = logging.getLogger(__name__)


_WAITS_FOR: dict[MissionPhase, str] = {
    MissionPhase.WAIT_CONNECTED: "it waits for a connected UWB ranging graph holding every node",
    MissionPhase.WAIT_RIGID: "it waits for a realization of the ranging graph placing every node",
    MissionPhase.LOCALIZE: "it waits for the realization to hold for localize_settle_s",
    MissionPhase.TAKE_OFF: "it waits for every MAV to reach its take-off height (a MAV "
                           "blocked by an obstacle never does)",
    MissionPhase.ORIENT: "it waits for the lidar to orient the frames",
    MissionPhase.CALIBRATE: "it waits for the calibration legs and every robot's pose",
    MissionPhase.UGV_SCAN: "it waits for the UGV scan sweep and the MAVs at altitude",
    MissionPhase.BLIND_SPOTS: "it waits for the blind spots",
    MissionPhase.PLAN: "it waits for the plan",
    MissionPhase.FLY: "it waits for the plan's makespan to elapse (the clock stops while "
                      "the localization is degraded)",
    MissionPhase.MERGE: "it waits for the clouds to merge",
    MissionPhase.DONE: "done",
}
"""What each phase waits for (the reason a run that ran out of time names)."""


class DriverConfig(BaseModel):
    """How much the simulator simulates (sensor rates and sizes)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    dt_s: float = Field(default=0.1, gt=0.0)
    max_time_s: float | None = Field(default=None, gt=0.0, description="None: the scenario's duration")
    lidar_points: int | None = Field(default=None, gt=0, description="points per scan (None: sensor)")
    depth_rate_hz: float = Field(default=2.0, gt=0.0)
    depth_width: int | None = Field(default=None, gt=1)
    depth_height: int | None = Field(default=None, gt=1)
    climb_speed_m_s: float = Field(default=0.5, gt=0.0)
    control_bandwidth_rad_s: float = Field(
        default=1.5, gt=0.0, description="MAV position controller: kp = w^2, kd = 2 w")
    log_scan_every: int = Field(default=5, ge=1, description="keep every n-th lidar scan for the MCAP")
    log_scan_points: int = Field(default=4000, gt=0)
    stop_at_phase: MissionPhase | None = Field(
        default=None, description="end the run at the epoch in which the mission enters this "
        "phase (also a phase that begins and ends within that epoch, as blind_spots and plan do)")


@dataclass(frozen=True, eq=False)
class SimRun:
    """One simulated mission: per-epoch truth and estimates plus the mission's products."""

    scenario: SimScenario
    world: World
    team: TeamSpec
    mission_config: MissionConfig
    t_s: np.ndarray
    t_ns: np.ndarray  # the same epochs' stamps, integer ns (int64): durations from these
    phases: tuple[str, ...]
    states: tuple[str, ...]
    health: tuple[HealthRecord, ...]
    true_xyz: dict[str, np.ndarray]
    true_yaw: dict[str, np.ndarray]
    est_xyz: dict[str, np.ndarray]  # nan before the estimate exists in the common frame
    est_wxyz: dict[str, np.ndarray]
    est_raw_xyz: dict[str, np.ndarray]  # the localizer's own poses (before VIO-aided tracking)
    vio_yaw: dict[str, np.ndarray]  # each robot's VIO yaw reading (its odometry frame)
    est_positions_xy: dict[str, np.ndarray]  # the realization, common frame (nan until oriented)
    T_world_common: np.ndarray  # the origin UGV's true start pose (evaluation only)
    frames: dict[str, FrameOffset]  # the mission's frame offsets at the end
    T_world_cam_true: dict[tuple[str, float], np.ndarray]
    lidar_log: tuple[tuple[float, str, np.ndarray], ...]  # (t, ugv, world points, estimated)
    result: MissionResult
    wall_s: float
    phase_wall_s: dict[str, float]


def launch_survey_rng(seed: int) -> np.random.Generator:
    """The stream the launch-heading survey error of a run with ``seed`` is drawn from
    (the same one ``run_demo`` gives ``run_mission``: its 7th child)."""
    return np.random.default_rng(seed).spawn(7)[6]


def survey_launch_headings(scn: SimScenario, rng: np.random.Generator) -> dict[str, float]:
    """Surveyed heading of every robot but the origin UGV in the origin UGV's frame: the
    true launch heading plus an error N(0, sigma) drawn here (simulator side).  Empty
    when the scenario has no survey (``launch_heading_sigma_deg`` None)."""
    if scn.launch_heading_sigma_deg is None:
        return {}
    sigma = math.radians(scn.launch_heading_sigma_deg)
    yaw0 = scn.ugvs[0].yaw_rad
    robots = [(u.id, u.yaw_rad) for u in scn.ugvs[1:]] + [(m.id, m.yaw_rad) for m in scn.mavs]
    err = rng.normal(0.0, sigma, size=len(robots))
    return {rid: float(wrap_angle(yaw - yaw0 + e))
            for (rid, yaw), e in zip(robots, err, strict=True)}


def team_for(scn: SimScenario, survey_rng: np.random.Generator | None = None) -> TeamSpec:
    """The operator's description of the team: ids, gauge, mounts, the launch layout as
    the scenario declares it (``start_in_view_of``), and, with ``survey_rng``, the
    surveyed launch headings (an error drawn from it; never the true headings)."""
    fov_h = scn.lidar.fov_h_rad
    axis = scn.static_nodes[0].id if scn.static_nodes else scn.mavs[0].id
    pitch = {m.camera_pitch_down_deg for m in scn.mavs} or {36.0}
    prior = {} if survey_rng is None else survey_launch_headings(scn, survey_rng)
    sigma = scn.launch_heading_sigma_deg
    return TeamSpec(
        ugvs=tuple(
            TeamUgv(id=u.id, lidar_height_m=u.lidar_height_m,
                    max_yaw_rate_rad_s=u.max_yaw_rate_rad_s, antenna_m=u.antenna_m)
            for u in scn.ugvs
        ),
        mavs=tuple(TeamMav(id=m.id, start_in_view_of=m.start_in_view_of, antenna_m=m.antenna_m)
                   for m in scn.mavs),
        static_nodes=tuple(s.id for s in scn.static_nodes),
        origin=scn.ugvs[0].id,
        axis=axis,
        camera=CameraMount(pitch_down_rad=math.radians(pitch.pop())),
        fov_h_rad=fov_h,
        fov_v_rad=scn.lidar.fov_v_rad,
        lidar_max_range_m=min(scn.lidar.max_range_m, 40.0),
        launch_heading_prior_rad=prior,
        launch_heading_sigma_rad=math.radians(sigma) if sigma else math.radians(5.0),
    )


def mission_config_for(scn: SimScenario, **overrides: object) -> MissionConfig:
    """Mission tunables matching the scenario's robots (take-off height, MAV limits)."""
    base: dict[str, object] = {}
    if scn.mavs:
        base["max_speed_m_s"] = min(m.max_speed_mps for m in scn.mavs)
        base["max_accel_m_s2"] = min(0.5, min(m.max_accel_mps2 for m in scn.mavs))
    base.update(overrides)
    return MissionConfig.model_validate(base)


def _rot2(yaw: float) -> np.ndarray:
    c, sn = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -sn], [sn, c]])


class _Robots:
    """True state of every robot; moved only by :meth:`apply` (dynamics + controllers)."""

    def __init__(self, scn: SimScenario) -> None:
        self.ugvs: dict[str, Ugv] = {u.id: u.ugv() for u in scn.ugvs}
        self.mav_xyz: dict[str, np.ndarray] = {m.id: m.start_xyz.astype(float) for m in scn.mavs}
        self.mav_vel: dict[str, np.ndarray] = {m.id: np.zeros(3) for m in scn.mavs}
        self.mav_yaw: dict[str, float] = {m.id: float(m.yaw_rad) for m in scn.mavs}
        self.mav_radius = {m.id: m.body_radius_m for m in scn.mavs}
        self.mav_spec = {m.id: m for m in scn.mavs}
        self.static_xyz = {s.id: s.position_xyz for s in scn.static_nodes}
        # What each MAV's own controller holds in its odometry frame (xy) when not tracking.
        self._hold_odom: dict[str, np.ndarray] = {m.id: np.zeros(2) for m in scn.mavs}
        self._z_ref: dict[str, float] = {}

    def uwb_positions(self) -> dict[str, np.ndarray]:
        """True antenna positions: body origin + R(yaw) antenna_m."""
        out = {u: ugv.position_xyz for u, ugv in self.ugvs.items()}
        for m, p in self.mav_xyz.items():
            ax, ay, az = self.mav_spec[m].antenna_m
            out[m] = p + np.array([*(_rot2(self.mav_yaw[m]) @ np.array([ax, ay])), az])
        out.update(self.static_xyz)
        return out

    def pose(self, robot: str) -> tuple[np.ndarray, float]:
        if robot in self.ugvs:
            u = self.ugvs[robot]
            return np.array([u.x, u.y, 0.0]), float(u.yaw_rad)
        return self.mav_xyz[robot].copy(), self.mav_yaw[robot]

    def reference_heights(self, vio: dict[str, VioSample],
                          rangefinder: dict[str, float | None]) -> None:
        """Each MAV references its VIO height to its first range-finder reading."""
        for m, h in rangefinder.items():
            if m not in self._z_ref and h is not None and m in vio:
                self._z_ref[m] = h - float(vio[m].position_xyz[2])

    def apply(self, out: MissionOutput, dt: float, drv: DriverConfig,
              vio: dict[str, VioSample]) -> None:
        poses = out.localization.poses or {}
        for m, cmd in out.mav_commands.items():
            self._fly(m, cmd, dt, drv, vio[m], poses.get(m))
        for u, ucmd in out.ugv_commands.items():
            self._drive(u, ucmd, dt, vio[u], poses.get(u))

    def command(self, robot: str, cmd: MavCommand | UgvCommand, dt: float, drv: DriverConfig,
                vio: VioSample, est: Pose | None) -> None:
        """Move one robot by its command for ``dt`` (what :meth:`apply` does per robot; a
        robot process of the distributed runtime moves itself with it)."""
        if isinstance(cmd, MavCommand) and robot in self.mav_xyz:
            self._fly(robot, cmd, dt, drv, vio, est)
        elif isinstance(cmd, UgvCommand) and robot in self.ugvs:
            self._drive(robot, cmd, dt, vio, est)

    def _fly(self, m: str, cmd: MavCommand, dt: float, drv: DriverConfig, vio: VioSample,
             est: Pose | None) -> None:
        spec, p, v, yaw = self.mav_spec[m], self.mav_xyz[m], self.mav_vel[m], self.mav_yaw[m]
        if cmd.mode is MavMode.GROUND and p[2] <= spec.z + 1e-6:
            self.mav_vel[m] = np.zeros(3)
            return
        v_odom = np.asarray(vio.position_xyz, dtype=np.float64)
        yaw_odom = wxyz_to_yaw(np.asarray(vio.orientation_wxyz, dtype=np.float64))
        z_hat = v_odom[2] + self._z_ref.get(m, spec.z)
        v_ff = np.zeros(3)
        yaw_sp: float | None = None
        if cmd.mode is MavMode.TRACK and cmd.position_xyz is not None and est is not None:
            # The mission's estimated pose, common frame.
            p_hat = np.asarray(est.position_xyz, dtype=np.float64)
            yaw_hat = wxyz_to_yaw(np.asarray(est.orientation_wxyz, dtype=np.float64))
            sp = np.asarray(cmd.position_xyz, dtype=np.float64)
            if cmd.velocity_xyz is not None:
                v_ff = np.asarray(cmd.velocity_xyz, dtype=np.float64)
            yaw_sp = cmd.yaw_rad
        else:
            # The MAV's own VIO, odometry frame: hold (or go to) a point there.
            p_hat = np.array([v_odom[0], v_odom[1], z_hat])
            yaw_hat = yaw_odom
            if cmd.mode is MavMode.ODOM and cmd.position_xyz is not None:
                self._hold_odom[m] = np.asarray(cmd.position_xyz, dtype=np.float64)[:2].copy()
            elif cmd.mode in (MavMode.TRACK, MavMode.HOLD):
                self._hold_odom[m] = v_odom[:2].copy()
            alt = cmd.altitude_m if cmd.altitude_m is not None else (
                float(cmd.position_xyz[2]) if cmd.mode is MavMode.ODOM
                and cmd.position_xyz is not None else z_hat)
            if cmd.mode is MavMode.GROUND:
                alt = 0.0
            sp = np.array([*self._hold_odom[m], alt])
        # The velocity as the MAV measures it, in the controller's frame.
        R_hat = _rot2(yaw_hat) @ _rot2(yaw).T
        v_hat = np.array([*(R_hat @ v[:2]), v[2]])
        w = drv.control_bandwidth_rad_s
        a = w * w * (sp - p_hat) + 2.0 * w * (v_ff - v_hat)
        a_max = spec.max_accel_mps2
        na = float(np.linalg.norm(a))
        if na > a_max:
            a *= a_max / na
        # Applied at the true heading: control frame -> body (estimated yaw) -> world.
        a_world = np.array([*(R_hat.T @ a[:2]), a[2]])
        v = v + a_world * dt
        sp_xy = float(np.linalg.norm(v[:2]))
        if sp_xy > spec.max_speed_mps:
            v[:2] *= spec.max_speed_mps / sp_xy
        v[2] = float(np.clip(v[2], -drv.climb_speed_m_s, drv.climb_speed_m_s))
        p_new = p + v * dt
        if p_new[2] < 0.0:
            p_new[2], v[2] = 0.0, 0.0
        self.mav_xyz[m], self.mav_vel[m] = p_new, v
        if yaw_sp is not None:
            target = yaw + float(wrap_angle(yaw_sp - yaw_hat))
            self.mav_yaw[m] = step_yaw(yaw, target, dt, spec.max_yaw_rate_rad_s)

    def _drive(self, u: str, cmd: UgvCommand, dt: float, vio: VioSample,
               est: Pose | None) -> None:
        ugv = self.ugvs[u]
        if cmd.odom_x_m is not None:
            # Straight along the heading until the VIO says the leg is done.
            err = cmd.odom_x_m - float(np.asarray(vio.position_xyz)[0])
            step = float(np.clip(err, -ugv.max_speed_mps * dt, ugv.max_speed_mps * dt))
            self.ugvs[u] = ugv.moved_to(ugv.x + math.cos(ugv.yaw_rad) * step,
                                        ugv.y + math.sin(ugv.yaw_rad) * step, ugv.yaw_rad)
        elif cmd.yaw_rad is not None and est is not None:
            # Turn by the estimated heading error (the estimate, not the truth, is steered).
            yaw_hat = wxyz_to_yaw(np.asarray(est.orientation_wxyz, dtype=np.float64))
            target = ugv.yaw_rad + float(wrap_angle(cmd.yaw_rad - yaw_hat))
            self.ugvs[u] = ugv.turned_toward(target, dt)
        elif cmd.yaw_rate_rad_s is not None:
            rate = float(np.clip(cmd.yaw_rate_rad_s, -ugv.max_yaw_rate_rad_s,
                                 ugv.max_yaw_rate_rad_s))
            target = ugv.yaw_rad + rate * dt
            new_yaw = step_yaw(ugv.yaw_rad, target, dt, ugv.max_yaw_rate_rad_s)
            self.ugvs[u] = ugv.moved_to(ugv.x, ugv.y, new_yaw)


SimRobots = _Robots
"""The simulated robots' true state, dynamics and controllers (public for the runtime's
robot processes, which must move exactly as the in-process simulator does)."""


class SimSource:
    """The simulated team as a :class:`covis.mission.MessageSource` (closed loop).

    ``epochs()`` steps the world at ``driver.dt_s`` and yields each epoch's sensor
    messages; ``act()`` records the truth beside the mission's estimates and moves the
    robots by the commands before the next epoch.  The stream ends when the mission is
    DONE (or reaches ``driver.stop_at_phase``).  The truth stays in here.
    """

    def __init__(self, scn: SimScenario, team: TeamSpec, *, rng_uwb: np.random.Generator,
                 rng_vio: np.random.Generator, rng_rf: np.random.Generator,
                 rng_lidar: np.random.Generator, rng_cam: np.random.Generator,
                 driver: DriverConfig | None = None) -> None:
        self.scn, self.team = scn, team
        self.drv = drv = driver or DriverConfig()
        self.world = scn.world()
        camera = scn.camera
        if drv.depth_width is not None or drv.depth_height is not None:
            camera = camera.model_copy(update={
                k: v for k, v in (("width", drv.depth_width), ("height", drv.depth_height))
                if v is not None
            })
        self.camera = camera
        self._rng_uwb, self._rng_vio, self._rng_rf = rng_uwb, rng_vio, rng_rf
        self._rng_lidar, self._rng_cam = rng_lidar, rng_cam
        self.robots = robots = _Robots(scn)
        self._T_body_cam = team.camera.T_body_cam()
        self._vio: dict[str, VioTrack] = {}
        for rid in list(robots.ugvs) + list(robots.mav_xyz):
            p, yaw = robots.pose(rid)
            self._vio[rid] = scn.vio.start(0.0, p, yaw, rng_vio)
        self._robot_ids = list(robots.ugvs) + list(robots.mav_xyz)
        self.all_ids = self._robot_ids + list(robots.static_xyz)
        self.t_log: list[float] = []
        self.t_ns_log: list[int] = []
        self.phases: list[str] = []
        self.states: list[str] = []
        self.health: list[HealthRecord] = []
        self.true_xyz: dict[str, list[np.ndarray]] = {r: [] for r in self.all_ids}
        self.true_yaw: dict[str, list[float]] = {r: [] for r in self.all_ids}
        self.est_xyz: dict[str, list[np.ndarray]] = {r: [] for r in self.all_ids}
        self.est_wxyz: dict[str, list[np.ndarray]] = {r: [] for r in self.all_ids}
        self.est_raw: dict[str, list[np.ndarray]] = {r: [] for r in self.all_ids}
        self.vio_yaw: dict[str, list[float]] = {r: [] for r in self._robot_ids}
        self.est_pos_xy: dict[str, list[np.ndarray]] = {r: [] for r in self.all_ids}
        self._vio_now: dict[str, VioSample] = {}
        self.frames: dict[str, FrameOffset] = {}
        self.cams_true: dict[tuple[str, float], np.ndarray] = {}
        self.lidar_log: list[tuple[float, str, np.ndarray]] = []
        self._scans: list[LidarScan] = []
        self._n_scan = 0
        self._last: MissionOutput | None = None
        self.last_phase: MissionPhase = MissionPhase.WAIT_CONNECTED

    def epochs(self) -> Iterator[MissionEpoch]:
        drv, scn, world, robots = self.drv, self.scn, self.world, self.robots
        camera, T_body_cam = self.camera, self._T_body_cam
        depth_period_ns = round(1e9 / drv.depth_rate_hz)
        next_depth_ns = 0
        max_time = drv.max_time_s or scn.duration_s
        request_lidar = request_depth = False
        k = 0
        while True:
            t = round(k * drv.dt_s, 9)
            t_ns = k * round(drv.dt_s * 1e9)       # the stamps: integer ns
            if t > max_time:
                raise SimulationError(
                    f"mission did not finish within {max_time:g} s of simulated time "
                    f"(stuck in phase {self.last_phase.value}: {_WAITS_FOR[self.last_phase]})"
                )
            # 1. Sensors at the current true state.
            # A receiver reports the range, not its noise: no sigma in the messages.
            ranges = [replace(r, sigma_m=None, t_ns=t_ns)
                      for r in scn.uwb.measure(world, robots.uwb_positions(), t, self._rng_uwb)]
            vio_samples = {}
            for rid in self._robot_ids:
                p, yaw = robots.pose(rid)
                r = self._vio[rid].update(t, p, yaw, self._rng_vio)
                vio_samples[rid] = VioSample(t_s=t, position_xyz=r.position_xyz,
                                             orientation_wxyz=r.orientation_wxyz, t_ns=t_ns)
            mav_ids = list(robots.mav_xyz)
            heights = scn.rangefinder.measure_many(
                world, np.array([robots.mav_xyz[m] for m in mav_ids]).reshape(-1, 3),
                self._rng_rf
            ) if mav_ids else np.zeros(0)
            rangefinder = {m: (None if np.isnan(h) else float(h))
                           for m, h in zip(mav_ids, heights, strict=True)}
            self._vio_now = vio_samples
            robots.reference_heights(vio_samples, rangefinder)
            spheres = [mav_sphere(robots.mav_xyz[m], robots.mav_radius[m], m) for m in mav_ids
                       if robots.mav_xyz[m][2] > robots.mav_radius[m]]
            scans: list[LidarScan] = []
            if request_lidar:
                for uid, ugv in robots.ugvs.items():
                    pts = scn.lidar.scan(world, ugv.T_world_lidar, t, drv.lidar_points,
                                         self._rng_lidar, spheres)
                    pts_body = pts + np.array([0.0, 0.0, ugv.lidar_height_m])
                    scans.append(LidarScan(ugv=uid, t_s=t, points_xyz=pts_body,
                                           visible_mavs=(), t_ns=t_ns))
            frames: list[DepthFrame] = []
            if request_depth and t_ns >= next_depth_ns:
                next_depth_ns = t_ns + depth_period_ns
                for m in mav_ids:
                    p, yaw = robots.pose(m)
                    T_wb = np.eye(4)
                    c, s = math.cos(yaw), math.sin(yaw)
                    T_wb[:2, :2] = [[c, -s], [s, c]]
                    T_wb[:3, 3] = p
                    T_wc = T_wb @ T_body_cam
                    others = [sp for sp in spheres if sp.label != m]
                    depth = camera.capture(world, T_wc, self._rng_cam, others)
                    frames.append(DepthFrame(mav=m, t_s=t, depth_m=depth, fx=camera.fx,
                                             fy=camera.fy, cx=camera.cx, cy=camera.cy,
                                             t_ns=t_ns))
                    self.cams_true[(m, t)] = T_wc
            self._scans = scans
            # 2. The mission (the consumer steps it and calls act()).
            yield MissionEpoch(
                localization=LocalizationEpoch(t_s=t, ranges=tuple(ranges), vio=vio_samples,
                                               rangefinder_m=rangefinder, lidar=tuple(scans),
                                               t_ns=t_ns),
                depth=tuple(frames), t_ns=t_ns,
            )
            out = self._last
            if out is None:
                raise SimulationError("the mission's output was not given back (act())")
            if out.phase is MissionPhase.DONE or out.phase is drv.stop_at_phase \
                    or drv.stop_at_phase in out.phases_entered:
                return
            # 4. Act on the commands until the next epoch.
            robots.apply(out, drv.dt_s, drv, self._vio_now)
            request_lidar, request_depth = out.request.lidar, out.request.depth
            self._last = None
            k += 1

    def act(self, output: MissionOutput) -> None:
        """3. Record truth and estimates of the epoch just stepped."""
        out, robots, drv = output, self.robots, self.drv
        nan3, nan4 = np.full(3, np.nan), np.full(4, np.nan)
        self._last = out
        self.last_phase = out.phase
        self.t_log.append(out.t_s)
        self.t_ns_log.append(stamp_ns(out.t_ns, out.t_s))
        self.phases.append(out.phase.value)
        self.states.append(str(out.localization.state))
        self.health.append(out.localization.health)
        self.frames = dict(out.frames)
        for rid, sample in self._vio_now.items():
            self.vio_yaw[rid].append(wxyz_to_yaw(np.asarray(sample.orientation_wxyz)))
        for rid in self.all_ids:
            if rid in robots.static_xyz:
                p, yaw = robots.static_xyz[rid], 0.0
            else:
                p, yaw = robots.pose(rid)   # body origin (UGV base on the ground)
            self.true_xyz[rid].append(np.asarray(p, dtype=np.float64))
            self.true_yaw[rid].append(float(yaw))
            xy = (out.localization_raw.positions_xy.get(rid)
                  if out.localization_raw.orientation_rad is not None else None)
            self.est_pos_xy[rid].append(np.full(2, np.nan) if xy is None
                                        else np.asarray(xy, dtype=np.float64)[:2])
            raw = out.localization_raw.poses.get(rid) if out.localization_raw.poses else None
            self.est_raw[rid].append(nan3 if raw is None
                                     else np.asarray(raw.position_xyz, dtype=np.float64))
            pose = out.localization.poses.get(rid) if out.localization.poses else None
            if pose is None:
                self.est_xyz[rid].append(nan3)
                self.est_wxyz[rid].append(nan4)
            else:
                self.est_xyz[rid].append(np.asarray(pose.position_xyz, dtype=np.float64))
                self.est_wxyz[rid].append(np.asarray(pose.orientation_wxyz, dtype=np.float64))
        for scan in self._scans:
            self._n_scan += 1
            pose = out.localization.poses.get(scan.ugv) if out.localization.poses else None
            if pose is not None and self._n_scan % drv.log_scan_every == 0:
                T = T_from_xy_yaw(float(pose.position_xyz[0]), float(pose.position_xyz[1]), 0.0,
                                  yaw_from_wxyz(pose.orientation_wxyz))
                sub = scan.points_xyz[:: max(1, len(scan.points_xyz) // drv.log_scan_points)]
                self.lidar_log.append((out.t_s, scan.ugv, transform_points(T, sub)))


class _Tapped:
    """A source whose every (epoch, output) is also handed to ``on_epoch``."""

    def __init__(self, inner: SimSource,
                 on_epoch: Callable[[MissionEpoch, MissionOutput], None]) -> None:
        self.inner, self.on_epoch = inner, on_epoch
        self._epoch: MissionEpoch | None = None

    def epochs(self) -> Iterator[MissionEpoch]:
        for epoch in self.inner.epochs():
            self._epoch = epoch
            yield epoch

    def act(self, output: MissionOutput) -> None:
        self.inner.act(output)
        if self._epoch is not None:
            self.on_epoch(self._epoch, output)


def run_mission(
    scn: SimScenario,
    *,
    rng: np.random.Generator,
    mission_config: MissionConfig | None = None,
    driver: DriverConfig | None = None,
    progress: Callable[[MissionOutput], None] | None = None,
    planner: Planner | None = None,
    localizer_config: LocalizerConfig | None = None,
    on_epoch: Callable[[MissionEpoch, MissionOutput], None] | None = None,
) -> SimRun:
    """Simulate the scenario and run the whole mission on its sensor messages.

    ``on_epoch`` sees every epoch's messages with the mission's output (a recorder)."""
    wall0 = time.perf_counter()
    mcfg = mission_config or mission_config_for(scn)
    rng_uwb, rng_vio, rng_rf, rng_lidar, rng_cam, rng_mission, rng_survey = rng.spawn(7)
    team = team_for(scn, survey_rng=rng_survey)
    mission = Mission(team, config=mcfg, rng=rng_mission, planner=planner,
                      localizer_config=localizer_config)
    source = SimSource(scn, team, rng_uwb=rng_uwb, rng_vio=rng_vio, rng_rf=rng_rf,
                       rng_lidar=rng_lidar, rng_cam=rng_cam, driver=driver)
    for _ in drive(mission, source if on_epoch is None else _Tapped(source, on_epoch),
                   on_output=progress):
        pass
    return sim_run_of(source, mission, mcfg, wall_s=time.perf_counter() - wall0)


def sim_run_of(src: SimSource, mission: Mission, mcfg: MissionConfig, *,
               wall_s: float) -> SimRun:
    """The :class:`SimRun` of a source the mission was driven by to its end (also used
    by the runtime to rebuild a run from a recording of the bus)."""
    res = mission.result()
    scn = src.scn
    return SimRun(
        scenario=scn,
        world=src.world,
        team=src.team,
        mission_config=mcfg,
        t_s=np.asarray(src.t_log),
        t_ns=np.asarray(src.t_ns_log, dtype=np.int64),
        phases=tuple(src.phases),
        states=tuple(src.states),
        health=tuple(src.health),
        true_xyz={r: np.array(v).reshape(-1, 3) for r, v in src.true_xyz.items()},
        true_yaw={r: np.asarray(v) for r, v in src.true_yaw.items()},
        est_xyz={r: np.array(v).reshape(-1, 3) for r, v in src.est_xyz.items()},
        est_wxyz={r: np.array(v).reshape(-1, 4) for r, v in src.est_wxyz.items()},
        est_raw_xyz={r: np.array(v).reshape(-1, 3) for r, v in src.est_raw.items()},
        vio_yaw={r: np.asarray(v) for r, v in src.vio_yaw.items()},
        est_positions_xy={r: np.array(v).reshape(-1, 2) for r, v in src.est_pos_xy.items()},
        T_world_common=T_from_xy_yaw(scn.ugvs[0].x, scn.ugvs[0].y, 0.0, scn.ugvs[0].yaw_rad),
        frames=dict(src.frames),
        T_world_cam_true=src.cams_true,
        lidar_log=tuple(src.lidar_log),
        result=res,
        wall_s=wall_s,
        phase_wall_s=dict(res.phase_wall_s),
    )
