"""The simulator as a message source for :class:`covis.mission.Mission`.

Steps the simulated world at the UWB rate (10 Hz), produces UWB ranges, VIO, range
finder, lidar scans and depth frames from the ``covis.sim`` sensor models, feeds them
to the mission, and moves the simulated robots by the commands the mission returns.
The pipeline itself lives in ``covis.mission``; this module only simulates and records
the ground truth next to the estimates (for evaluation, never given to the mission).

Actuation model: a MAV in TRACK mode reaches its setpoint by the next epoch (the plan
is smooth and time-parameterized within the speed and acceleration limits); take-off
climbs vertically at ``climb_speed_m_s``; a UGV turns with its yaw-rate limit.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from covis.errors import SimulationError
from covis.localization import (
    HealthRecord,
    LidarScan,
    LocalizationEpoch,
    LocalizerConfig,
    VioSample,
)
from covis.mission import (
    CameraMount,
    DepthFrame,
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
    drive,
)
from covis.mission.geometry import T_from_xy_yaw, yaw_from_wxyz
from covis.mission.planner import Planner
from covis.reconstruction import transform_points
from covis.sim.robots import Ugv, mav_sphere, step_yaw, wrap_angle
from covis.sim.scenario import SimScenario
from covis.sim.vio import VioTrack
from covis.sim.world import World

__all__ = ["DriverConfig", "SimRun", "SimSource", "mission_config_for", "run_mission",
           "team_for"]

log = logging.getLogger(__name__)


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
    log_scan_every: int = Field(default=5, ge=1, description="keep every n-th lidar scan for the MCAP")
    log_scan_points: int = Field(default=4000, gt=0)
    stop_at_phase: MissionPhase | None = Field(
        default=None, description="end the run when the mission enters this phase")


@dataclass(frozen=True, eq=False)
class SimRun:
    """One simulated mission: per-epoch truth and estimates plus the mission's products."""

    scenario: SimScenario
    world: World
    team: TeamSpec
    mission_config: MissionConfig
    t_s: np.ndarray
    phases: tuple[str, ...]
    states: tuple[str, ...]
    health: tuple[HealthRecord, ...]
    true_xyz: dict[str, np.ndarray]
    true_yaw: dict[str, np.ndarray]
    est_xyz: dict[str, np.ndarray]  # nan before the estimate exists in the common frame
    est_wxyz: dict[str, np.ndarray]
    est_raw_xyz: dict[str, np.ndarray]  # the localizer's own poses (before VIO-aided tracking)
    T_world_cam_true: dict[tuple[str, float], np.ndarray]
    lidar_log: tuple[tuple[float, str, np.ndarray], ...]  # (t, ugv, world points, estimated)
    result: MissionResult
    wall_s: float
    phase_wall_s: dict[str, float]


def team_for(scn: SimScenario) -> TeamSpec:
    """The operator's description of the team: ids, gauge, mounts, launch layout."""
    fov_h = scn.lidar.fov_h_rad
    mavs = []
    for m in scn.mavs:
        # Which UGV has this MAV in front of its lidar at launch (the launch layout).
        best, best_d = None, math.inf
        for u in scn.ugvs:
            dx, dy = m.x - u.x, m.y - u.y
            bearing = abs(float(wrap_angle(math.atan2(dy, dx) - u.yaw_rad)))
            d = math.hypot(dx, dy)
            if bearing <= fov_h / 2 and d < best_d:
                best, best_d = u.id, d
        mavs.append(TeamMav(id=m.id, start_in_view_of=best))
    axis = scn.static_nodes[0].id if scn.static_nodes else scn.mavs[0].id
    pitch = {m.camera_pitch_down_deg for m in scn.mavs} or {36.0}
    return TeamSpec(
        ugvs=tuple(
            TeamUgv(id=u.id, lidar_height_m=u.lidar_height_m,
                    max_yaw_rate_rad_s=u.max_yaw_rate_rad_s)
            for u in scn.ugvs
        ),
        mavs=tuple(mavs),
        static_nodes=tuple(s.id for s in scn.static_nodes),
        origin=scn.ugvs[0].id,
        axis=axis,
        camera=CameraMount(pitch_down_rad=math.radians(pitch.pop())),
        fov_h_rad=fov_h,
        fov_v_rad=scn.lidar.fov_v_rad,
        lidar_max_range_m=min(scn.lidar.max_range_m, 40.0),
        # The launch layout: every robot placed facing its scenario heading. The origin
        # UGV's odometry frame is the common frame; the others' headings at launch are
        # part of the setup (a real team would survey them).
        launch_yaw_rad={rid: float(wrap_angle(yaw - scn.ugvs[0].yaw_rad))
                        for rid, yaw in [(u.id, u.yaw_rad) for u in scn.ugvs]
                        + [(m.id, m.yaw_rad) for m in scn.mavs] if rid != scn.ugvs[0].id},
    )


def mission_config_for(scn: SimScenario, **overrides: object) -> MissionConfig:
    """Mission tunables matching the scenario's robots (take-off height, MAV limits)."""
    base: dict[str, object] = {}
    if scn.mavs:
        base["max_speed_m_s"] = min(m.max_speed_mps for m in scn.mavs)
        base["max_accel_m_s2"] = min(0.5, min(m.max_accel_mps2 for m in scn.mavs))
    base.update(overrides)
    return MissionConfig.model_validate(base)


class _Robots:
    """True state of every robot; moved only by :meth:`apply`."""

    def __init__(self, scn: SimScenario) -> None:
        self.ugvs: dict[str, Ugv] = {u.id: u.ugv() for u in scn.ugvs}
        self.mav_xyz: dict[str, np.ndarray] = {m.id: m.start_xyz.astype(float) for m in scn.mavs}
        self.mav_yaw: dict[str, float] = {m.id: float(m.yaw_rad) for m in scn.mavs}
        self.mav_radius = {m.id: m.body_radius_m for m in scn.mavs}
        self.static_xyz = {s.id: s.position_xyz for s in scn.static_nodes}

    def uwb_positions(self) -> dict[str, np.ndarray]:
        out = {u: ugv.position_xyz for u, ugv in self.ugvs.items()}
        out.update({m: p.copy() for m, p in self.mav_xyz.items()})
        out.update(self.static_xyz)
        return out

    def pose(self, robot: str) -> tuple[np.ndarray, float]:
        if robot in self.ugvs:
            u = self.ugvs[robot]
            return np.array([u.x, u.y, 0.0]), float(u.yaw_rad)
        return self.mav_xyz[robot].copy(), self.mav_yaw[robot]

    def apply(self, out: MissionOutput, dt: float, climb_speed: float) -> None:
        for m, cmd in out.mav_commands.items():
            p = self.mav_xyz[m]
            if cmd.mode in (MavMode.TAKE_OFF, MavMode.ALTITUDE) and cmd.altitude_m is not None:
                dz = cmd.altitude_m - p[2]
                p[2] += float(np.clip(dz, -climb_speed * dt, climb_speed * dt))
            elif cmd.mode is MavMode.TRACK and cmd.position_xyz is not None:
                self.mav_xyz[m] = np.asarray(cmd.position_xyz, dtype=np.float64).copy()
                if cmd.yaw_rad is not None:
                    self.mav_yaw[m] = float(cmd.yaw_rad)
        for u, ucmd in out.ugv_commands.items():
            ugv = self.ugvs[u]
            if ucmd.yaw_rad is not None:
                self.ugvs[u] = ugv.turned_toward(ucmd.yaw_rad, dt)
            elif ucmd.yaw_rate_rad_s is not None:
                rate = float(np.clip(ucmd.yaw_rate_rad_s, -ugv.max_yaw_rate_rad_s,
                                     ugv.max_yaw_rate_rad_s))
                target = ugv.yaw_rad + rate * dt
                new_yaw = step_yaw(ugv.yaw_rad, target, dt, ugv.max_yaw_rate_rad_s)
                self.ugvs[u] = ugv.moved_to(ugv.x, ugv.y, new_yaw)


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
        self.phases: list[str] = []
        self.states: list[str] = []
        self.health: list[HealthRecord] = []
        self.true_xyz: dict[str, list[np.ndarray]] = {r: [] for r in self.all_ids}
        self.true_yaw: dict[str, list[float]] = {r: [] for r in self.all_ids}
        self.est_xyz: dict[str, list[np.ndarray]] = {r: [] for r in self.all_ids}
        self.est_wxyz: dict[str, list[np.ndarray]] = {r: [] for r in self.all_ids}
        self.est_raw: dict[str, list[np.ndarray]] = {r: [] for r in self.all_ids}
        self.cams_true: dict[tuple[str, float], np.ndarray] = {}
        self.lidar_log: list[tuple[float, str, np.ndarray]] = []
        self._scans: list[LidarScan] = []
        self._n_scan = 0
        self._last: MissionOutput | None = None
        self.last_phase: MissionPhase = MissionPhase.WAIT_CONNECTED

    def epochs(self) -> Iterator[MissionEpoch]:
        drv, scn, world, robots = self.drv, self.scn, self.world, self.robots
        camera, T_body_cam = self.camera, self._T_body_cam
        depth_period = 1.0 / drv.depth_rate_hz
        next_depth_t = 0.0
        max_time = drv.max_time_s or scn.duration_s
        request_lidar = request_depth = False
        k = 0
        while True:
            t = round(k * drv.dt_s, 9)
            if t > max_time:
                raise SimulationError(
                    f"mission did not finish within {max_time:.0f} s of simulated time "
                    f"(stuck in phase {self.last_phase.value})"
                )
            # 1. Sensors at the current true state.
            ranges = scn.uwb.measure(world, robots.uwb_positions(), t, self._rng_uwb)
            vio_samples = {}
            for rid in self._robot_ids:
                p, yaw = robots.pose(rid)
                r = self._vio[rid].update(t, p, yaw, self._rng_vio)
                vio_samples[rid] = VioSample(t_s=t, position_xyz=r.position_xyz,
                                             orientation_wxyz=r.orientation_wxyz)
            mav_ids = list(robots.mav_xyz)
            heights = scn.rangefinder.measure_many(
                world, np.array([robots.mav_xyz[m] for m in mav_ids]).reshape(-1, 3),
                self._rng_rf
            ) if mav_ids else np.zeros(0)
            rangefinder = {m: (None if np.isnan(h) else float(h))
                           for m, h in zip(mav_ids, heights, strict=True)}
            spheres = [mav_sphere(robots.mav_xyz[m], robots.mav_radius[m], m) for m in mav_ids
                       if robots.mav_xyz[m][2] > robots.mav_radius[m]]
            scans: list[LidarScan] = []
            if request_lidar:
                for uid, ugv in robots.ugvs.items():
                    pts = scn.lidar.scan(world, ugv.T_world_lidar, t, drv.lidar_points,
                                         self._rng_lidar, spheres)
                    pts_body = pts + np.array([0.0, 0.0, ugv.lidar_height_m])
                    scans.append(LidarScan(ugv=uid, t_s=t, points_xyz=pts_body,
                                           visible_mavs=()))
            frames: list[DepthFrame] = []
            if request_depth and t + 1e-9 >= next_depth_t:
                next_depth_t = t + depth_period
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
                                             fy=camera.fy, cx=camera.cx, cy=camera.cy))
                    self.cams_true[(m, t)] = T_wc
            self._scans = scans
            # 2. The mission (the consumer steps it and calls act()).
            yield MissionEpoch(
                localization=LocalizationEpoch(t_s=t, ranges=tuple(ranges), vio=vio_samples,
                                               rangefinder_m=rangefinder, lidar=tuple(scans)),
                depth=tuple(frames), t_ns=k * round(drv.dt_s * 1e9),
            )
            out = self._last
            if out is None:
                raise SimulationError("the mission's output was not given back (act())")
            if out.phase is MissionPhase.DONE or out.phase is drv.stop_at_phase:
                return
            # 4. Act on the commands until the next epoch.
            robots.apply(out, drv.dt_s, drv.climb_speed_m_s)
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
        self.phases.append(out.phase.value)
        self.states.append(str(out.localization.state))
        self.health.append(out.localization.health)
        for rid in self.all_ids:
            if rid in robots.static_xyz:
                p, yaw = robots.static_xyz[rid], 0.0
            else:
                p, yaw = robots.pose(rid)
                if rid in robots.ugvs:
                    p = robots.ugvs[rid].position_xyz
            self.true_xyz[rid].append(np.asarray(p, dtype=np.float64))
            self.true_yaw[rid].append(float(yaw))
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
    team = team_for(scn)
    mcfg = mission_config or mission_config_for(scn)
    rng_uwb, rng_vio, rng_rf, rng_lidar, rng_cam, rng_mission = rng.spawn(6)
    mission = Mission(team, config=mcfg, rng=rng_mission, planner=planner,
                      localizer_config=localizer_config)
    source = SimSource(scn, team, rng_uwb=rng_uwb, rng_vio=rng_vio, rng_rf=rng_rf,
                       rng_lidar=rng_lidar, rng_cam=rng_cam, driver=driver)
    for _ in drive(mission, source if on_epoch is None else _Tapped(source, on_epoch),
                   on_output=progress):
        pass
    res = mission.result()
    src = source
    return SimRun(
        scenario=scn,
        world=src.world,
        team=team,
        mission_config=mcfg,
        t_s=np.asarray(src.t_log),
        phases=tuple(src.phases),
        states=tuple(src.states),
        health=tuple(src.health),
        true_xyz={r: np.array(v).reshape(-1, 3) for r, v in src.true_xyz.items()},
        true_yaw={r: np.asarray(v) for r, v in src.true_yaw.items()},
        est_xyz={r: np.array(v).reshape(-1, 3) for r, v in src.est_xyz.items()},
        est_wxyz={r: np.array(v).reshape(-1, 4) for r, v in src.est_wxyz.items()},
        est_raw_xyz={r: np.array(v).reshape(-1, 3) for r, v in src.est_raw.items()},
        T_world_cam_true=src.cams_true,
        lidar_log=tuple(src.lidar_log),
        result=res,
        wall_s=time.perf_counter() - wall0,
        phase_wall_s=dict(res.phase_wall_s),
    )
