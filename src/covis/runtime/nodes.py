"""The processes of a team on the bus: a simulated robot node and the team node.

Robot node (``covis node --role ugv|mav|anchor --id ID --sim SCENARIO``).  Under ``--sim``
the robot owns its true state and moves by its commands with the simulator's current
robot model (the one ``covis.sim.mission_driver`` uses: a MAV in TRACK reaches its
setpoint by the next epoch, climbs at ``climb_speed_m_s``; a UGV turns with its yaw-rate
limit); the closed-loop dynamics of the honest-demo issue do not exist yet.  The world
state is shared on the simulator-only topics ``/sim/truth/{id}`` (each robot's true pose;
the team node never subscribes to them); each robot steps its own sensors from it: UWB
ranges to every robot with a larger id (two-way ranging: one result per pair, published
by the initiator), VIO odometry, the MAV range finder, and, while the team asks for them
(the ``request`` key of its health record), UGV lidar scans and MAV depth images.  A MAV
whose last command is older than ``command_timeout_s`` holds its position.  Wall-clock
time; ``--clock-offset-s`` shifts the robot's stamps (a robot whose clock is off).

Team node (``covis node --role team``).  The Mission fed by :class:`BusSource`; every
epoch it publishes the commands (``/{id}/cmd``), the estimated poses (``/tf``) and the
health record (``/team/health``), which also lists each robot as OK or LOST (no message
from or about it for ``lost_after_s``) and marks the team DEGRADED when a robot is lost
while the rest is not rigid or while a MAV is flying a plan.  If the mission itself fails (a CovisError from
``Mission.step``), the node keeps publishing health with state FAILED and the error,
sends no more commands (the MAVs hold), and keeps watching the robots.  A ``--standby`` team node
runs the same mission on the same messages all along (hot standby) but publishes nothing
while another team node's health arrives; ``takeover_after_s`` without it, it takes over.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from covis.errors import CovisError, InputError
from covis.mission.messages import MavCommand, MavMode, MissionOutput, MissionPhase, UgvCommand
from covis.rotations import wxyz_to_yaw, yaw_to_wxyz
from covis.runtime import msgs
from covis.runtime.bus import Bus
from covis.runtime.convert import (
    camera_info_msg,
    cloud_msg,
    depth_image_msg,
    health_fields,
    health_msg,
    odom_msg,
    range_msg,
)
from covis.runtime.qos import QosProfile
from covis.runtime.source import BusSource, SourceConfig, TeamLayout
from covis.runtime.topics import HEALTH, TF, range_topic, robot_topic

__all__ = [
    "NodeConfig",
    "RobotNode",
    "TeamNode",
    "command_from_msg",
    "command_msg",
    "team_layout_of",
    "truth_topic",
]

log = logging.getLogger(__name__)

Role = Literal["ugv", "mav", "anchor"]


class NodeConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    rate_hz: float = Field(default=10.0, gt=0)
    command_timeout_s: float = Field(default=0.5, gt=0)
    climb_speed_m_s: float = Field(default=0.5, gt=0)
    clock_offset_s: float = 0.0
    lost_after_s: float = Field(default=0.5, gt=0)
    lidar_points: int = Field(default=6000, gt=0, description="beams per simulated scan")
    depth_width: int = Field(default=106, gt=1)
    depth_height: int = Field(default=60, gt=1)
    depth_rate_hz: float = Field(default=1.0, gt=0)
    takeover_after_s: float = Field(default=1.0, gt=0)


def truth_topic(robot: str) -> str:
    """The simulator-only topic of a robot's true pose (never read by the team)."""
    return f"/sim/truth/{robot}"


# --- commands on /{id}/cmd (geometry_msgs/PoseStamped) ----------------------------------
# frame_id "common/<mode>": the mode; position = setpoint (MAV track: x, y, z; altitude
# modes: z); orientation = yaw setpoint; NaN marks a field the command does not set.
# UGV: "common/ugv_yaw" (orientation) or "common/ugv_rate" (position.x = yaw rate rad/s).

def command_msg(cmd: MavCommand | UgvCommand, stamp_ns: int) -> msgs.PoseStamped:
    nan = math.nan
    pos = [nan, nan, nan]
    yaw: float | None = None
    if isinstance(cmd, MavCommand):
        mode = cmd.mode.value
        if cmd.position_xyz is not None:
            pos = [float(v) for v in np.asarray(cmd.position_xyz).reshape(3)]
        if cmd.altitude_m is not None:
            pos[2] = float(cmd.altitude_m)
        yaw = cmd.yaw_rad
    elif cmd.yaw_rad is not None:
        mode, yaw = "ugv_yaw", cmd.yaw_rad
    elif cmd.yaw_rate_rad_s is not None:
        mode, pos[0] = "ugv_rate", float(cmd.yaw_rate_rad_s)
    else:
        mode = "ugv_hold"
    q = yaw_to_wxyz(yaw) if yaw is not None else np.full(4, nan)
    return msgs.PoseStamped(
        header=msgs.header(stamp_ns, f"common/{mode}"),
        pose=msgs.Pose(position=msgs.Point(x=pos[0], y=pos[1], z=pos[2]),
                       orientation=msgs.Quaternion(x=float(q[1]), y=float(q[2]),
                                                   z=float(q[3]), w=float(q[0]))))


def command_from_msg(msg: msgs.PoseStamped) -> MavCommand | UgvCommand | None:
    """Inverse of :func:`command_msg`; None for a message that is not a covis command."""
    frame = msg.header.frame_id
    if not frame.startswith("common/"):
        return None
    mode = frame.removeprefix("common/")
    p = np.array([msg.pose.position.x, msg.pose.position.y, msg.pose.position.z])
    q = np.array([msg.pose.orientation.w, msg.pose.orientation.x, msg.pose.orientation.y,
                  msg.pose.orientation.z])
    yaw = wxyz_to_yaw(q) if np.all(np.isfinite(q)) else None
    if mode == "ugv_yaw":
        return UgvCommand(yaw_rad=yaw)
    if mode == "ugv_rate":
        return UgvCommand(yaw_rate_rad_s=float(p[0])) if math.isfinite(p[0]) else None
    if mode == "ugv_hold":
        return UgvCommand()
    try:
        mav_mode = MavMode(mode)
    except ValueError:
        return None
    return MavCommand(mode=mav_mode,
                      altitude_m=float(p[2]) if math.isfinite(p[2]) else None,
                      position_xyz=p if np.all(np.isfinite(p)) else None, yaw_rad=yaw)


def team_layout_of(scn: Any) -> TeamLayout:
    roles: dict[str, Role] = {u.id: "ugv" for u in scn.ugvs}
    roles.update({m.id: "mav" for m in scn.mavs})
    roles.update({s.id: "anchor" for s in scn.static_nodes})
    return TeamLayout(roles)


def _pose_msg(p: np.ndarray, yaw: float, stamp_ns: int, frame: str = "world") -> msgs.PoseStamped:
    q = yaw_to_wxyz(yaw)
    return msgs.PoseStamped(
        header=msgs.header(stamp_ns, frame),
        pose=msgs.Pose(position=msgs.Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                       orientation=msgs.Quaternion(x=float(q[1]), y=float(q[2]), z=float(q[3]),
                                                   w=float(q[0]))))


class RobotNode:
    """One simulated robot on the bus (see the module docstring)."""

    def __init__(self, bus: Bus, scn: Any, robot: str, rng: np.random.Generator,
                 config: NodeConfig | None = None,
                 now_ns: Callable[[], int] = time.time_ns) -> None:
        from covis.sim.robots import Ugv

        self.bus, self.scn, self.id = bus, scn, robot
        self.cfg = config if config is not None else NodeConfig()
        self._now_ns = now_ns
        layout = team_layout_of(scn)
        if robot not in layout.roles:
            raise InputError(f"robot {robot!r} is not in scenario {scn.name!r} "
                             f"(robots: {', '.join(layout.ids)})")
        self.role: Role = layout.roles[robot]
        self.world = scn.world()
        self._rng_uwb, self._rng_vio, self._rng_rf = rng.spawn(3)
        self.ugv: Ugv | None = None
        self.mav_radius = 0.2
        if self.role == "ugv":
            self.ugv = next(u for u in scn.ugvs if u.id == robot).ugv()
            self.position_xyz = np.array([self.ugv.x, self.ugv.y, 0.0])
            self.yaw_rad = self.ugv.yaw_rad
            self.uwb_offset_z = self.ugv.uwb_height_m
        elif self.role == "mav":
            spec = next(m for m in scn.mavs if m.id == robot)
            self.position_xyz = spec.start_xyz.astype(float)
            self.yaw_rad = float(spec.yaw_rad)
            self.uwb_offset_z = 0.0
        else:
            spec = next(s for s in scn.static_nodes if s.id == robot)
            self.position_xyz = np.asarray(spec.position_xyz, dtype=float)
            self.yaw_rad = 0.0
            self.uwb_offset_z = 0.0
        t0 = self._now_ns() * 1e-9
        self.vio = scn.vio.start(t0, self.position_xyz, self.yaw_rad, self._rng_vio)
        self.peers = [r for r in layout.ids if r > robot]
        self._truth_w = bus.writer(truth_topic(robot), msgs.PoseStamped, QosProfile.SENSOR)
        self._truth_r = {r: bus.reader(truth_topic(r), msgs.PoseStamped, QosProfile.SENSOR)
                         for r in layout.ids if r != robot}
        self._peer_xyz: dict[str, tuple[int, np.ndarray]] = {}
        self._range_w = {r: bus.writer(range_topic(robot, r), msgs.Range) for r in self.peers}
        self._odom_w = (bus.writer(robot_topic(robot, "odom"), msgs.Odometry)
                        if self.role != "anchor" else None)
        self._rf_w = (bus.writer(robot_topic(robot, "rangefinder"), msgs.Range)
                      if self.role == "mav" else None)
        self._cmd_r = (bus.reader(robot_topic(robot, "cmd"), msgs.PoseStamped,
                                  QosProfile.RELIABLE) if self.role != "anchor" else None)
        self._cmd: tuple[int, MavCommand | UgvCommand] | None = None
        # what the team asks for (lidar / depth), read from its health record
        self._health_r = bus.reader(HEALTH, msgs.DiagnosticArray, QosProfile.RELIABLE_DEEP)
        self._request: set[str] = set()
        self._rng_lidar, self._rng_cam = rng.spawn(2)
        self._mav_radius = {m.id: float(m.body_radius_m) for m in scn.mavs}
        self._lidar_w = (bus.writer(robot_topic(robot, "lidar/points"), msgs.PointCloud2)
                         if self.role == "ugv" else None)
        self._depth_w = self._info_w = None
        self._next_depth_ns = 0
        if self.role == "mav":
            from covis.sim.mission_driver import team_for

            self._depth_w = bus.writer(robot_topic(robot, "depth/image"), msgs.Image)
            self._info_w = bus.writer(robot_topic(robot, "depth/camera_info"), msgs.CameraInfo)
            self._camera = scn.camera.model_copy(update={"width": self.cfg.depth_width,
                                                         "height": self.cfg.depth_height})
            self._T_body_cam = team_for(scn).camera.T_body_cam()
        self.steps = 0

    def _stamp(self, t_ns: int) -> int:
        return t_ns + round(self.cfg.clock_offset_s * 1e9)

    def step(self) -> None:
        """One epoch: read commands and the world, move, publish the sensors."""
        now = self._now_ns()
        dt = 1.0 / self.cfg.rate_hz
        if self._cmd_r is not None:
            for rec in self._cmd_r.take():
                cmd = command_from_msg(rec.msg)
                if cmd is not None:
                    self._cmd = (rec.recv_ns, cmd)
        for rec in self._health_r.take():
            team, _ = health_fields(rec.msg)
            self._request = {x for x in team.get("request", "").split(",") if x}
        self._move(now, dt)
        for r, reader in self._truth_r.items():
            for rec in reader.take():
                p = rec.msg.pose.position
                self._peer_xyz[r] = (rec.recv_ns, np.array([p.x, p.y, p.z]))
        uwb_self = self.position_xyz + np.array([0.0, 0.0, self.uwb_offset_z])
        self._truth_w.write(_pose_msg(uwb_self, self.yaw_rad, now))
        stamp = self._stamp(now)
        fresh = {r: p for r, (t, p) in self._peer_xyz.items()
                 if r in self._range_w and now - t < 200_000_000}   # a dead peer: no ranging
        if fresh:
            positions = {self.id: uwb_self, **fresh}
            for m in self.scn.uwb.measure(self.world, positions, now * 1e-9, self._rng_uwb):
                other = m.b if m.a == self.id else m.a
                if self.id in (m.a, m.b) and other in self._range_w:
                    self._range_w[other].write(range_msg(self.id, other, m.range_m, stamp))
        if self._odom_w is not None:
            r = self.vio.update(now * 1e-9, self.position_xyz, self.yaw_rad, self._rng_vio)
            self._odom_w.write(odom_msg(self.id, stamp, r.position_xyz, r.orientation_wxyz))
        if self._rf_w is not None:
            h = self.scn.rangefinder.measure(self.world, self.position_xyz, self._rng_rf)
            self._rf_w.write(msgs.Range(header=msgs.header(stamp, f"{self.id}/rangefinder"),
                                        radiation_type=1, min_range=0.0,
                                        max_range=float(self.scn.rangefinder.max_range_m),
                                        range=math.nan if h is None else float(h)))
        if "lidar" in self._request and self._lidar_w is not None:
            self._publish_scan(now, stamp)
        if ("depth" in self._request and self._depth_w is not None
                and now >= self._next_depth_ns):
            self._next_depth_ns = now + round(1e9 / self.cfg.depth_rate_hz)
            self._publish_depth(now, stamp)
        self.steps += 1

    def _spheres(self, now: int, exclude: str = "") -> list[Any]:
        """The MAVs in the air, as spheres (what the lidar and cameras see of them)."""
        from covis.sim.robots import mav_sphere

        out = []
        for m, radius in self._mav_radius.items():
            if m == exclude:
                continue
            if m == self.id:
                p = self.position_xyz
            elif m in self._peer_xyz and now - self._peer_xyz[m][0] < 200_000_000:
                p = self._peer_xyz[m][1]
            else:
                continue
            if p[2] > radius:
                out.append(mav_sphere(p, radius, m))
        return out

    def _publish_scan(self, now: int, stamp: int) -> None:
        assert self.ugv is not None and self._lidar_w is not None
        pts = self.scn.lidar.scan(self.world, self.ugv.T_world_lidar, now * 1e-9,
                                  self.cfg.lidar_points, self._rng_lidar, self._spheres(now))
        body = pts + np.array([0.0, 0.0, self.ugv.lidar_height_m])
        self._lidar_w.write(cloud_msg(body, stamp, f"{self.id}/base_link"))

    def _publish_depth(self, now: int, stamp: int) -> None:
        from covis.sim.camera import pose_matrix

        assert self._depth_w is not None and self._info_w is not None
        cam = self._camera
        T_wc = pose_matrix(self.position_xyz, self.yaw_rad) @ self._T_body_cam
        depth = cam.capture(self.world, T_wc, self._rng_cam, self._spheres(now, exclude=self.id))
        frame = f"{self.id}/camera"
        self._info_w.write(camera_info_msg(cam.fx, cam.fy, cam.cx, cam.cy, cam.width,
                                           cam.height, stamp, frame))
        self._depth_w.write(depth_image_msg(depth, stamp, frame))

    def _move(self, now: int, dt: float) -> None:
        cmd = None
        if self._cmd is not None and now - self._cmd[0] <= self.cfg.command_timeout_s * 1e9:
            cmd = self._cmd[1]
        if self.role == "mav":
            if not isinstance(cmd, MavCommand):
                return                                   # no fresh command: hold position
            p = self.position_xyz
            if cmd.mode in (MavMode.TAKE_OFF, MavMode.ALTITUDE) and cmd.altitude_m is not None:
                lim = self.cfg.climb_speed_m_s * dt
                p[2] += float(np.clip(cmd.altitude_m - p[2], -lim, lim))
            elif cmd.mode is MavMode.TRACK and cmd.position_xyz is not None:
                self.position_xyz = np.asarray(cmd.position_xyz, dtype=np.float64).copy()
                if cmd.yaw_rad is not None:
                    self.yaw_rad = float(cmd.yaw_rad)
        elif self.role == "ugv" and self.ugv is not None and isinstance(cmd, UgvCommand):
            from covis.sim.robots import step_yaw

            if cmd.yaw_rad is not None:
                self.ugv = self.ugv.turned_toward(cmd.yaw_rad, dt)
            elif cmd.yaw_rate_rad_s is not None:
                rate = float(np.clip(cmd.yaw_rate_rad_s, -self.ugv.max_yaw_rate_rad_s,
                                     self.ugv.max_yaw_rate_rad_s))
                yaw = step_yaw(self.ugv.yaw_rad, self.ugv.yaw_rad + rate * dt, dt,
                               self.ugv.max_yaw_rate_rad_s)
                self.ugv = self.ugv.moved_to(self.ugv.x, self.ugv.y, yaw)
            self.yaw_rad = self.ugv.yaw_rad

    def spin(self, should_stop: Callable[[], bool]) -> None:
        period_ns = round(1e9 / self.cfg.rate_hz)
        next_ns = (self._now_ns() // period_ns + 1) * period_ns
        while not should_stop():
            delay = (next_ns - self._now_ns()) * 1e-9
            if delay > 0:
                time.sleep(min(delay, 0.05))
                continue
            self.step()
            next_ns += period_ns


@dataclass(frozen=True)
class TeamStatus:
    t_ns: int
    phase: str
    state: str
    lost: tuple[str, ...]
    degraded: bool
    active: bool


class TeamNode:
    """The Mission on the bus (primary or hot standby), see the module docstring."""

    def __init__(self, bus: Bus, scn: Any, rng: np.random.Generator, *, name: str = "team",
                 standby: bool = False, config: NodeConfig | None = None,
                 source_config: SourceConfig | None = None,
                 now_ns: Callable[[], int] = time.time_ns) -> None:
        from covis.mission import Mission
        from covis.sim.mission_driver import mission_config_for, team_for

        self.cfg = config if config is not None else NodeConfig()
        self.name = name
        self.active = not standby
        self._now_ns = now_ns
        self.layout = team_layout_of(scn)
        self.mission = Mission(team_for(scn), config=mission_config_for(scn), rng=rng)
        self.source = BusSource(bus, self.layout, source_config, now_ns=now_ns)
        self._health_w = bus.writer(HEALTH, msgs.DiagnosticArray, QosProfile.RELIABLE)
        self._health_r = bus.reader(HEALTH, msgs.DiagnosticArray, QosProfile.RELIABLE)
        self._tf_w = bus.writer(TF, msgs.TFMessage)
        self._cmd_w = {r: bus.writer(robot_topic(r, "cmd"), msgs.PoseStamped,
                                     QosProfile.RELIABLE)
                       for r, role in self.layout.roles.items() if role != "anchor"}
        self._last_other_health_ns = self._now_ns()
        self._last_seen: dict[str, int] = {}
        self._last_out: MissionOutput | None = None
        self.error: str | None = None
        self.status: TeamStatus | None = None

    def _liveness(self, epoch: Any, now: int) -> tuple[str, ...]:
        loc = epoch.localization
        for m in loc.ranges:
            self._last_seen[m.a] = now
            self._last_seen[m.b] = now
        for r in loc.vio:
            self._last_seen[r] = now
        start = self._last_seen.setdefault("__start__", now)
        grace = self.cfg.lost_after_s * 1e9
        return tuple(r for r in self.layout.ids
                     if now - self._last_seen.get(r, start) > grace)

    def step(self) -> TeamStatus | None:
        epoch = self.source.next_epoch()
        if epoch is None:
            return None
        now = self._now_ns()
        for rec in self._health_r.take():
            team, _ = health_fields(rec.msg)
            if team.get("instance") != self.name:
                self._last_other_health_ns = rec.recv_ns
        if not self.active and now - self._last_other_health_ns > self.cfg.takeover_after_s * 1e9:
            log.warning("%s: no team health for %.1f s: taking over", self.name,
                        (now - self._last_other_health_ns) * 1e-9)
            self.active = True
        lost = self._liveness(epoch, now)
        if self.error is None:
            try:
                self._last_out = self.mission.step(epoch)
            except CovisError as exc:   # the mission cannot go on: say so, keep publishing
                self.error = str(exc)
                log.error("%s: mission failed: %s", self.name, exc)
        out = self._last_out
        if out is None:
            return None
        flying = out.phase in (MissionPhase.FLY,)
        degraded = bool(lost) and (flying or not out.localization.health.infinitesimally_rigid)
        state = ("FAILED" if self.error is not None else
                 "DEGRADED" if degraded else out.localization.state.value)
        self.status = TeamStatus(now, out.phase.value, state, lost, degraded, self.active)
        if self.active:
            self._publish(out, now, lost, state, commands=self.error is None)
        return self.status

    def _publish(self, out: MissionOutput, now: int, lost: tuple[str, ...], state: str,
                 commands: bool = True) -> None:
        h = out.localization.health
        summary = {"instance": self.name, "phase": out.phase.value, "state": state,
                   "n_nodes": h.n_nodes, "n_edges": h.n_edges, "connected": h.connected,
                   "rigid": h.infinitesimally_rigid,
                   "rigidity_eigenvalue": f"{h.rigidity_eigenvalue:.6g}",
                   "crlb_rmse_m": "" if h.crlb_rmse_m is None else f"{h.crlb_rmse_m:.4g}",
                   "lost": ",".join(lost), "error": self.error or "",
                   "request": ",".join(k for k, on in (("lidar", out.request.lidar),
                                                        ("depth", out.request.depth)) if on),
                   "dropped": ",".join(f"{k}={v}" for k, v in
                                       sorted(self.source.stats.dropped.items()))}
        robots = {r: ((2, "LOST") if r in lost else (0, "OK")) for r in self.layout.ids}
        level = 2 if state in ("DEGRADED", "FAILED") else (1 if lost else 0)
        self._health_w.write(health_msg(now, summary, robots, level=level, message=state))
        tfs = []
        for rid, pose in (out.localization.poses or {}).items():
            p, q = pose.position_xyz, pose.orientation_wxyz
            tfs.append(msgs.TransformStamped(
                header=msgs.header(now, "common"), child_frame_id=f"{rid}/base_link",
                transform=msgs.Transform(
                    translation=msgs.Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                    rotation=msgs.Quaternion(x=float(q[1]), y=float(q[2]), z=float(q[3]),
                                             w=float(q[0])))))
        self._tf_w.write(msgs.TFMessage(transforms=tfs))
        if not commands:
            return                                       # no commands: the MAVs hold
        for rid, mcmd in out.mav_commands.items():
            if rid in self._cmd_w:
                self._cmd_w[rid].write(command_msg(mcmd, now))
        for rid, ucmd in out.ugv_commands.items():
            if rid in self._cmd_w:
                self._cmd_w[rid].write(command_msg(ucmd, now))

    def spin(self, should_stop: Callable[[], bool],
             on_status: Callable[[TeamStatus], None] | None = None) -> None:
        while not should_stop():
            st = self.step()
            if st is not None and on_status is not None:
                on_status(st)
