"""The processes of a team on the bus: a simulated robot node and the team node.

Robot node (``covis node --role ugv|mav|anchor --id ID --sim SCENARIO``).  Under ``--sim``
the robot owns its true state and moves by its commands with the simulator's current
robot model (the one ``covis.sim.mission_driver`` uses: a MAV in TRACK reaches its
setpoint by the next epoch, climbs at ``climb_speed_m_s``; a UGV turns with its yaw-rate
limit); the closed-loop dynamics of the honest-demo issue are not here yet.  The world
state is shared on the simulator-only topics ``/sim/truth/{id}`` (each robot's true pose;
the team node never subscribes to them); each robot steps its own sensors from it: UWB
ranges to every robot with a larger id (two-way ranging: one result per pair, published
by the initiator), VIO odometry, the MAV range finder, and, while the team asks for them
(the ``request`` key of its health record), UGV lidar scans and MAV depth images.  A MAV
whose last command is older than ``command_timeout_s`` holds its position.  Wall-clock
time; ``--clock-offset-s`` shifts the robot's stamps (a robot whose clock is off).

Team node (``covis node --role team``).  ``drive(mission, BusSource)``: the source yields
the epochs and its ``act`` publishes each output, the commands (``/{id}/cmd``), the plans
(``/{mav}/plan``), the estimated poses (``/tf``) and the health record (``/team/health``),
which also lists each robot as OK or LOST (nothing from or about it for ``lost_after_s``,
judged on arrival) and marks the team DEGRADED when a robot is lost while the rest is not
rigid or while a MAV is flying a plan.  A heartbeat thread re-sends the health record at
``heartbeat_hz`` and updates its robot states between epochs.  If the mission itself
fails (a CovisError from ``Mission.step``), the node keeps publishing health with state
FAILED and the error, sends no more commands (the MAVs hold), and keeps watching the
robots.  A ``--standby`` team node runs the same mission on the same messages all along
(hot standby) but publishes nothing while another team node's health arrives;
``takeover_after_s`` without it (judged by the heartbeat thread, so a long mission step
does not delay it), it takes over and publishes its latest output at once.  A primary
listens for ``join_listen_s`` after its first output before it publishes: when another
instance is active (its standby took over while it was down) it stands by instead (the
hand-back; its mission starts at the epoch it joined, so it holds the history from then).

Lock-step (``NodeConfig.clock = "sim"``, ``covis team up``): see
:mod:`covis.runtime.lockstep`; the robots then draw the simulator's shared noise streams
and every stamp is simulation time.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from covis.errors import CovisError, InputError
from covis.io.localize_outputs import rigidity_eigenvalue_text
from covis.localization.types import Pose, VioSample
from covis.mission.messages import MavCommand, MavMode, MissionOutput, MissionPhase, UgvCommand
from covis.rotations import wxyz_to_yaw, yaw_to_wxyz
from covis.runtime import msgs
from covis.runtime.bus import Bus, Waiter
from covis.runtime.convert import (
    camera_info_msg,
    cloud_msg,
    depth_image_msg,
    health_fields,
    health_msg,
    odom_msg,
    path_msg,
    range_msg,
)
from covis.runtime.handover import (
    HandoverError,
    Snapshot,
    SnapshotAssembler,
    config_digest,
    decode_snapshot,
    encode_snapshot,
    request_msg,
    request_of,
    snapshot_chunks,
)
from covis.runtime.lockstep import SharedSensors, SimState, place_robots, step_msg, step_topic
from covis.runtime.qos import QosProfile
from covis.runtime.source import BusSource, SourceConfig, TeamLayout
from covis.runtime.topics import (
    CLOCK,
    HEALTH,
    SNAPSHOT,
    SNAPSHOT_REQUEST,
    TF,
    range_topic,
    robot_topic,
)

__all__ = [
    "SENSOR_SIZES",
    "NodeConfig",
    "RobotNode",
    "TeamNode",
    "command_from_msg",
    "command_msg",
    "sensor_driver",
    "sensor_sizes",
    "team_layout_of",
    "team_mission",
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
    lidar_points: int | None = Field(default=6000, gt=0, description="beams per simulated "
                                     "scan (None: the scenario's lidar)")
    depth_width: int | None = Field(default=106, gt=1, description="None: the scenario's camera")
    depth_height: int | None = Field(default=60, gt=1, description="None: the scenario's camera")
    depth_rate_hz: float = Field(default=1.0, gt=0)
    takeover_after_s: float = Field(default=1.0, gt=0)
    handover_retry_s: float = Field(default=10.0, gt=0)
    """Team, joining: ask again for the active instance's state after this long."""
    handover_silence_s: float = Field(default=5.0, gt=0)
    """Team, standing by: the silence after which it takes over from an instance whose
    last health record said it is sending a snapshot (``handover``; pickling the
    mission holds the interpreter lock: 0.6-1.1 s measured for 37-39 MB under load)."""
    handover_ack_s: float = Field(default=5.0, gt=0)
    """Team, answering: how long the writer thread waits for the readers' acknowledgement
    of one snapshot chunk before it writes the next one anyway."""
    handover_replay_epochs: int = Field(default=600, ge=1)
    """Team, joining: epochs kept since it asked, replayed on the snapshot's mission (the
    snapshot is of an epoch it may have stepped past while the chunks were on the way)."""
    join_listen_s: float = Field(default=0.3, gt=0)
    """Team: how long a primary listens, after its first output, for another active
    instance before it publishes (one is there: it stands by; the hand-back)."""
    standby_first_wait_s: float = Field(default=30.0, gt=0)
    """Team standby: before it has heard any other instance, it takes over only after this
    long (not ``takeover_after_s``): at start-up a primary slower than its standby to its
    first output (a loaded host) is not a dead primary."""
    clock: Literal["wall", "sim"] = "wall"
    """``sim``: lock-stepped on ``/clock`` (``covis.runtime.lockstep``), reliable sensors."""
    wait_s: float = Field(default=3.0, gt=0)
    """Lock-step: a peer silent this long (wall) is not waited for; also how long a robot
    waits for the team's command."""
    start_wait_s: float = Field(default=120.0, gt=0)
    """Lock-step: the same for the first epoch (every peer is waited for: a robot that
    takes long to its first step on a loaded machine must not be left out of tick 0, or
    the run differs from the in-process one)."""
    heartbeat_hz: float = Field(default=10.0, gt=0)
    """Team: how often (wall) the last health record is re-sent while the mission works."""


def truth_topic(robot: str) -> str:
    """The simulator-only topic of a robot's true pose (never read by the team)."""
    return f"/sim/truth/{robot}"


SENSOR_SIZES = ("quick", "full")
"""``covis node`` / ``covis team up --sensors``: ``quick``, ``covis demo --quick``'s sizes
(6000-beam scans, 106 x 60 depth at 1 Hz: the NodeConfig defaults); ``full``, a full-size
``covis demo``'s (the scenario's lidar and camera, depth at the simulator's default rate)."""


def sensor_driver(name: str) -> Any:
    """The in-process simulator's ``DriverConfig`` of the sensor sizes ``name``
    (``SENSOR_SIZES``)."""
    from covis.sim.demo_config import QUICK_DRIVER
    from covis.sim.mission_driver import DriverConfig

    if name not in SENSOR_SIZES:
        raise ValueError(f"sensor sizes {name!r}: expected one of {', '.join(SENSOR_SIZES)}")
    return QUICK_DRIVER if name == "quick" else DriverConfig()


def sensor_sizes(name: str) -> dict[str, Any]:
    """The :class:`NodeConfig` fields of the sensor sizes ``name``."""
    drv = sensor_driver(name)
    return {k: getattr(drv, k) for k in ("lidar_points", "depth_width", "depth_height",
                                         "depth_rate_hz")}


def _driver_config(cfg: NodeConfig) -> Any:
    """The simulator's settings for a robot node: ``covis demo --quick``'s, with the
    node's rates and sizes."""
    from covis.sim.demo_config import QUICK_DRIVER

    return QUICK_DRIVER.model_copy(update={
        "dt_s": 1.0 / cfg.rate_hz, "lidar_points": cfg.lidar_points,
        "depth_width": cfg.depth_width, "depth_height": cfg.depth_height,
        "depth_rate_hz": cfg.depth_rate_hz, "climb_speed_m_s": cfg.climb_speed_m_s})


def _steers_by_estimate(cmd: tuple[int, MavCommand | UgvCommand] | None) -> bool:
    """Whether the controller needs the team's estimate of the robot for this command."""
    if cmd is None:
        return False
    c = cmd[1]
    if isinstance(c, MavCommand):
        return c.mode is MavMode.TRACK
    return c.yaw_rad is not None and c.odom_x_m is None


def _keep_newest(by_stamp: dict[int, Any], n: int) -> None:
    for stamp in sorted(by_stamp)[:-n]:
        del by_stamp[stamp]


def _state_from_truth(msg: msgs.PoseStamped) -> SimState:
    p, q = msg.pose.position, msg.pose.orientation
    return SimState(np.array([p.x, p.y, p.z]), float(wxyz_to_yaw(np.array([q.w, q.x, q.y, q.z]))))


def _pose_from_transform(tf: msgs.TransformStamped) -> Pose:
    t, q = tf.transform.translation, tf.transform.rotation
    return Pose(position_xyz=np.array([t.x, t.y, t.z]),
                orientation_wxyz=np.array([q.w, q.x, q.y, q.z]))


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
    elif cmd.odom_x_m is not None:
        mode, pos[0] = "ugv_odom_x", float(cmd.odom_x_m)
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
    if mode == "ugv_odom_x":
        return UgvCommand(odom_x_m=float(p[0])) if math.isfinite(p[0]) else None
    if mode == "ugv_hold":
        return UgvCommand()
    try:
        mav_mode = MavMode(mode)
    except ValueError:
        return None
    return MavCommand(mode=mav_mode,
                      altitude_m=float(p[2]) if math.isfinite(p[2]) else None,
                      position_xyz=p if np.all(np.isfinite(p)) else None, yaw_rad=yaw)


def velocity_msg(cmd: MavCommand, stamp_ns: int) -> msgs.TwistStamped:
    """A MAV command's setpoint velocity on ``/{id}/cmd/velocity`` (``twist.linear``, same
    frame and stamp as the command; NaN: none)."""
    v = ([float(x) for x in np.asarray(cmd.velocity_xyz).reshape(3)]
         if cmd.velocity_xyz is not None else [math.nan] * 3)
    return msgs.TwistStamped(header=msgs.header(stamp_ns, f"common/{cmd.mode.value}"),
                             twist=msgs.Twist(linear=msgs.Vector3(x=v[0], y=v[1], z=v[2])))


def velocity_from_msg(msg: msgs.TwistStamped) -> np.ndarray | None:
    v = np.array([msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z])
    return v if np.all(np.isfinite(v)) else None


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
                 now_ns: Callable[[], int] = time.time_ns, seed: int = 0) -> None:
        from covis.sim.mission_driver import SimRobots

        self.bus, self.scn, self.id = bus, scn, robot
        self.cfg = config if config is not None else NodeConfig()
        self.lockstep = self.cfg.clock == "sim"
        sensor_qos = QosProfile.RELIABLE_DEEP if self.lockstep else QosProfile.SENSOR
        self._now_ns = now_ns
        layout = team_layout_of(scn)
        if robot not in layout.roles:
            raise InputError(f"robot {robot!r} is not in scenario {scn.name!r} "
                             f"(robots: {', '.join(layout.ids)})")
        self.role: Role = layout.roles[robot]
        self.world = scn.world()
        self._rng_uwb, self._rng_vio, self._rng_rf = rng.spawn(3)
        # The simulator's own robot model: this robot's true state, dynamics and controller
        # (only its entry moves); a second copy places the peers for the UWB geometry.
        self._dyn = SimRobots(scn)
        self._peers_placed = SimRobots(scn)
        self._drv = _driver_config(self.cfg)
        self._vio_now: VioSample | None = None
        # the sensor models' clock: seconds since this integer origin (the bus clock may be
        # absolute, 1.7e9 s, where float seconds lose ~1e-7 s per step)
        self._t0_ns = self._now_ns()
        self.vio = scn.vio.start(0.0, self.position_xyz, self.yaw_rad, self._rng_vio)
        self.peers = [r for r in layout.ids if r > robot]
        # lock-step: latched (a robot that joins gets every peer's latest truth; depth 1 is
        # enough: nobody writes the next epoch's truth before every live peer has this one)
        truth_qos = QosProfile.LATCHED if self.lockstep else QosProfile.SENSOR
        self._truth_w = bus.writer(truth_topic(robot), msgs.PoseStamped, truth_qos)
        self._truth_r = {r: bus.reader(truth_topic(r), msgs.PoseStamped, truth_qos)
                         for r in layout.ids if r != robot}
        self._peer_xyz: dict[str, tuple[int, np.ndarray]] = {}
        self._peer_state: dict[str, SimState] = {}
        self._range_w = {r: bus.writer(range_topic(robot, r), msgs.Range, sensor_qos)
                         for r in self.peers}
        self._odom_w = (bus.writer(robot_topic(robot, "odom"), msgs.Odometry, sensor_qos)
                        if self.role != "anchor" else None)
        self._rf_w = (bus.writer(robot_topic(robot, "rangefinder"), msgs.Range, sensor_qos)
                      if self.role == "mav" else None)
        self._cmd_r = (bus.reader(robot_topic(robot, "cmd"), msgs.PoseStamped,
                                  QosProfile.RELIABLE_DEEP) if self.role != "anchor" else None)
        self._cmd: tuple[int, MavCommand | UgvCommand] | None = None
        self._cmd_stamp_ns = -1
        # the setpoint's velocity (MAVs) and the team's estimate of this robot (/tf), by
        # stamp: the controller pairs them with the command of the same stamp
        self._vel_r = (bus.reader(robot_topic(robot, "cmd/velocity"), msgs.TwistStamped,
                                  QosProfile.RELIABLE_DEEP) if self.role == "mav" else None)
        self._vel: dict[int, np.ndarray | None] = {}
        self._vel_stamp_ns = -1
        self._tf_r = (bus.reader(TF, msgs.TFMessage, QosProfile.RELIABLE_DEEP if self.lockstep
                                 else QosProfile.SENSOR) if self.role != "anchor" else None)
        self._est: dict[int, Pose | None] = {}
        self._tf_stamp_ns = -1
        # what the team asks for (lidar / depth), read from its health record
        self._health_r = bus.reader(HEALTH, msgs.DiagnosticArray, QosProfile.RELIABLE_DEEP)
        self._request: set[str] = set()
        self._health_stamp_ns = -1
        self._team_failed = False
        self._rng_lidar, self._rng_cam = rng.spawn(2)
        self._mav_radius = {m.id: float(m.body_radius_m) for m in scn.mavs}
        self._lidar_w = (bus.writer(robot_topic(robot, "lidar/points"), msgs.PointCloud2,
                                    sensor_qos) if self.role == "ugv" else None)
        self._depth_w = self._info_w = None
        self._next_depth_ns = 0
        if self.role == "mav":
            from covis.sim.mission_driver import team_for

            self._depth_w = bus.writer(robot_topic(robot, "depth/image"), msgs.Image, sensor_qos)
            self._info_w = bus.writer(robot_topic(robot, "depth/camera_info"), msgs.CameraInfo,
                                      sensor_qos)
            self._camera = scn.camera.model_copy(update={
                k: v for k, v in (("width", self.cfg.depth_width),
                                  ("height", self.cfg.depth_height)) if v is not None})
            self._T_body_cam = team_for(scn).camera.T_body_cam()
        self.steps = 0
        # lock-step on /clock: the simulator's shared noise streams, step markers
        self.shared: SharedSensors | None = None
        self._truth_at: dict[str, tuple[int, SimState]] = {}
        self._truth_seen: dict[str, float] = {}
        self._t_prev_ns: int | None = None
        if self.lockstep:
            kinds = {"uwb"} | ({"vio"} if self.role != "anchor" else set())
            kinds |= {"ugv": {"lidar"}, "mav": {"rangefinder", "depth"}}.get(self.role, set())
            self.shared = SharedSensors(scn, self._drv, seed, kinds)
            self._init_state = self.shared.initial_state()
            self._clock_r = bus.reader(CLOCK, msgs.Clock, QosProfile.RELIABLE_DEEP)
            self._step_w = bus.writer(step_topic(robot), msgs.DiagnosticArray,
                                      QosProfile.RELIABLE_DEEP)
            self._beacon_r = {r: bus.reader(step_topic(r), msgs.DiagnosticArray,
                                            QosProfile.RELIABLE_DEEP)
                              for r in layout.ids if r != robot}
            self._first_truths = True
            self._truth_waiter = Waiter(bus, [*self._truth_r.values(), *self._beacon_r.values()])
            self._team_waiter = Waiter(bus, [r for r in (self._cmd_r, self._health_r)
                                             if r is not None])
            self._last_step_ns = 0
            self._beacon_stop = threading.Event()
            threading.Thread(target=self._beacon, name="covis-robot-beacon",
                             daemon=True).start()
            bus.on_close(self._beacon_stop.set)

    @property
    def position_xyz(self) -> np.ndarray:
        """True base (UGV) / body (MAV) position; an anchor's fixed position."""
        if self.role == "anchor":
            return np.asarray(self._dyn.static_xyz[self.id], dtype=np.float64)
        return np.asarray(self._dyn.pose(self.id)[0])

    @property
    def yaw_rad(self) -> float:
        return 0.0 if self.role == "anchor" else float(self._dyn.pose(self.id)[1])

    @property
    def ugv(self) -> Any:
        """The UGV's true state (``covis.sim.robots.Ugv``); None for other roles."""
        return self._dyn.ugvs.get(self.id)

    def _sim_s(self, t_ns: int) -> float:
        """Seconds since the node started, from integer ns (the sensor models' clock)."""
        return (t_ns - self._t0_ns) / 1e9

    def _stamp(self, t_ns: int) -> int:
        return t_ns + round(self.cfg.clock_offset_s * 1e9)

    def step(self) -> None:
        """One epoch: read commands and the world, move, publish the sensors."""
        now = self._now_ns()
        dt = 1.0 / self.cfg.rate_hz
        self._take_commands()
        self._move(now, dt)
        for r, reader in self._truth_r.items():
            for rec in reader.take():
                st = _state_from_truth(rec.msg)
                self._peer_xyz[r] = (rec.recv_ns, st.position_xyz)
                self._peer_state[r] = st
        me = self._state()
        self._truth_w.write(_pose_msg(me.position_xyz, me.yaw_rad, now))
        stamp = self._stamp(now)
        antennas = place_robots(self._peers_placed,
                                {**self._peer_state, self.id: me}).uwb_positions()
        fresh = {r: antennas[r] for r, (t, _) in self._peer_xyz.items()
                 if r in self._range_w and now - t < 200_000_000}   # a dead peer: no ranging
        if fresh:
            positions = {self.id: antennas[self.id], **fresh}
            for m in self.scn.uwb.measure(self.world, positions, self._sim_s(now),
                                          self._rng_uwb):
                other = m.b if m.a == self.id else m.a
                if self.id in (m.a, m.b) and other in self._range_w:
                    self._range_w[other].write(range_msg(self.id, other, m.range_m, stamp))
        if self._odom_w is not None:
            r = self.vio.update(self._sim_s(now), self.position_xyz, self.yaw_rad, self._rng_vio)
            self._odom_w.write(odom_msg(self.id, stamp, r.position_xyz, r.orientation_wxyz))
            self._vio_now = VioSample(t_s=now * 1e-9, position_xyz=r.position_xyz,
                                      orientation_wxyz=r.orientation_wxyz)
        if self._rf_w is not None:
            h = self.scn.rangefinder.measure(self.world, self.position_xyz, self._rng_rf)
            if self._vio_now is not None:
                self._dyn.reference_heights({self.id: self._vio_now}, {self.id: h})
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
        pts = self.scn.lidar.scan(self.world, self.ugv.T_world_lidar, self._sim_s(now),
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

    def _take_commands(self) -> None:
        """The newest command (by stamp), setpoint velocities and estimates of this robot
        (by stamp), and the team's newest sensor request."""
        if self._cmd_r is not None:
            for rec in self._cmd_r.take():
                cmd = command_from_msg(rec.msg)
                stamp = msgs.ns_from_time(rec.msg.header.stamp)
                if cmd is not None and stamp >= self._cmd_stamp_ns:
                    self._cmd_stamp_ns = stamp
                    # wall time: freshness by receive time; lock-step: by stamp
                    self._cmd = (stamp if self.lockstep else rec.recv_ns, cmd)
        if self._vel_r is not None:
            for rec in self._vel_r.take():
                stamp = msgs.ns_from_time(rec.msg.header.stamp)
                self._vel[stamp] = velocity_from_msg(rec.msg)
                self._vel_stamp_ns = max(self._vel_stamp_ns, stamp)
            _keep_newest(self._vel, 50)
        if self._tf_r is not None:
            child = f"{self.id}/base_link"
            for rec in self._tf_r.take():
                stamps = [msgs.ns_from_time(tf.header.stamp) for tf in rec.msg.transforms]
                mine = next((tf for tf in rec.msg.transforms if tf.child_frame_id == child),
                            None)
                if mine is None and not stamps:
                    continue            # an empty /tf: its stamp is unknown
                stamp = msgs.ns_from_time(mine.header.stamp) if mine is not None else stamps[0]
                self._est[stamp] = None if mine is None else _pose_from_transform(mine)
                self._tf_stamp_ns = max(self._tf_stamp_ns, stamp)
            _keep_newest(self._est, 50)
        for rec in self._health_r.take():
            stamp = msgs.ns_from_time(rec.msg.header.stamp)
            if stamp < self._health_stamp_ns:
                continue
            team, _ = health_fields(rec.msg)
            self._health_stamp_ns = stamp
            self._team_failed = bool(team.get("error"))
            self._request = {x for x in team.get("request", "").split(",") if x}

    def _move(self, now: int, dt: float) -> None:
        """Move by the newest fresh command with the simulator's dynamics and controller
        (``SimRobots.command``): the setpoint's velocity and the team's estimate of this
        robot of the command's stamp, the robot's own VIO.  A MAV without a fresh command
        holds on its VIO; a UGV stands."""
        if self.role == "anchor" or self._vio_now is None:
            return
        cmd: MavCommand | UgvCommand | None = None
        stamp = -1
        if self._cmd is not None and now - self._cmd[0] <= self.cfg.command_timeout_s * 1e9:
            cmd, stamp = self._cmd[1], self._cmd_stamp_ns
        if cmd is None:
            if self.role != "mav":
                return
            cmd = MavCommand(MavMode.HOLD)
        if isinstance(cmd, MavCommand) and cmd.mode is MavMode.TRACK:
            cmd = replace(cmd, velocity_xyz=self._vel.get(stamp))
        if self.lockstep or stamp in self._est:
            est = self._est.get(stamp)          # lock-step: that epoch's (None: no estimate)
        else:
            est = self._est[max(self._est)] if self._est else None
        self._dyn.command(self.id, cmd, dt, self._drv, self._vio_now, est)

    # -- lock-step on /clock (covis.runtime.lockstep) -------------------------------------
    def _await_team(self, t_prev_ns: int) -> None:
        """Wait (at most ``wait_s`` wall) for the team's command and health of the previous
        epoch (nothing to wait for: an anchor, or a team that failed and sends none)."""
        deadline = time.monotonic() + self.cfg.wait_s
        while True:
            self._take_commands()
            if self._cmd_r is None or (self._health_stamp_ns >= t_prev_ns and (
                    self._team_failed or (
                        self._cmd_stamp_ns >= t_prev_ns
                        and (self._vel_r is None or self._vel_stamp_ns >= t_prev_ns)
                        # the estimate, where the command steers by it (an empty /tf of an
                        # epoch without estimates carries no stamp to wait for)
                        and (not _steers_by_estimate(self._cmd)
                             or self._tf_stamp_ns >= t_prev_ns)))):
                return
            left = deadline - time.monotonic()
            if left <= 0:
                return
            self._team_waiter.wait(min(left, 0.05))

    def _state(self) -> SimState:
        """This robot's true base / body pose (what ``/sim/truth/{id}`` carries)."""
        return SimState(self.position_xyz.copy(), self.yaw_rad)

    def _peers_alive(self) -> set[str]:
        """Peers whose beacon or step marker arrived within ``wait_s`` (wall)."""
        from covis.runtime.lockstep import step_fields

        now = time.monotonic()
        for r, reader in self._beacon_r.items():
            for rec in reader.take():
                if step_fields(rec.msg) is not None:
                    self._truth_seen[r] = now
        return {r for r, seen in self._truth_seen.items() if now - seen <= self.cfg.wait_s}

    def _gather_truths(self, t_ns: int) -> set[str]:
        """Peers' true states of epoch ``t_ns``: waits for every peer that is alive (every
        peer, for at most ``start_wait_s``, at the first epoch); the peers heard from."""
        assert self.shared is not None
        first = self._first_truths
        self._first_truths = False
        deadline = time.monotonic() + self.cfg.start_wait_s
        while True:
            for r, reader in self._truth_r.items():
                recs = reader.take()
                for rec in recs:
                    stamp = msgs.ns_from_time(rec.msg.header.stamp)
                    if stamp >= self._truth_at.get(r, (-1, None))[0]:
                        self._truth_at[r] = (stamp, _state_from_truth(rec.msg))
            have = {r for r, (st, _) in self._truth_at.items() if st >= t_ns}
            alive = self._peers_alive()
            in_time = time.monotonic() < deadline
            if first and in_time:
                alive = set(self._truth_r)
            if not (alive - have) or not in_time:   # a peer alive but silent: not forever
                return have
            self._truth_waiter.wait(0.05)

    def _beacon(self) -> None:
        """Lock-step: 'alive' at 10 Hz wall, so a busy node is waited for, a dead one not."""
        from covis.runtime.lockstep import ALIVE

        while not self._beacon_stop.wait(0.1):
            try:
                self._step_w.write(step_msg(self.id, self._last_step_ns, ALIVE))
            except Exception:   # the bus closed under us: the node is stopping
                return

    def step_sim(self, t_ns: int) -> None:
        """One lock-stepped epoch at simulation time ``t_ns`` (see covis.runtime.lockstep)."""
        assert self.shared is not None
        t_s = round(t_ns * 1e-9, 9)
        if self._t_prev_ns is not None:
            self._await_team(self._t_prev_ns)
            gap_ns = t_ns - self._t_prev_ns     # one tick: exactly the simulator's dt
            self._move(t_ns, self._drv.dt_s if gap_ns == round(self._drv.dt_s * 1e9)
                       else gap_ns * 1e-9)
        else:
            self._take_commands()
        self._t_prev_ns = t_ns
        me = self._state()
        self._truth_w.write(_pose_msg(me.position_xyz, me.yaw_rad, t_ns))
        present = self._gather_truths(t_ns) | {self.id}
        states = dict(self._init_state)
        states.update({r: st for r, (_, st) in self._truth_at.items()})
        states[self.id] = me
        draw = self.shared.draw(t_s, states, t_ns=t_ns, lidar="lidar" in self._request,
                                depth="depth" in self._request, present=present)
        if self.id in draw.vio:               # what the controller knows next epoch
            p, q = draw.vio[self.id]
            self._vio_now = VioSample(t_s=t_s, position_xyz=p, orientation_wxyz=q)
            if self.id in draw.rangefinder_m:
                self._dyn.reference_heights({self.id: self._vio_now},
                                            {self.id: draw.rangefinder_m[self.id]})
        n = 0
        for m in draw.ranges:
            a, b = sorted((m.a, m.b))
            if a == self.id and b in present and b in self._range_w:
                self._range_w[b].write(range_msg(a, b, m.range_m, t_ns))
                n += 1
        if self._odom_w is not None and self.id in draw.vio:
            p, q = draw.vio[self.id]
            self._odom_w.write(odom_msg(self.id, t_ns, p, q))
            n += 1
        if self._rf_w is not None and self.id in draw.rangefinder_m:
            h = draw.rangefinder_m[self.id]
            self._rf_w.write(msgs.Range(header=msgs.header(t_ns, f"{self.id}/rangefinder"),
                                        radiation_type=1, min_range=0.0,
                                        max_range=float(self.scn.rangefinder.max_range_m),
                                        range=math.nan if h is None else float(h)))
            n += 1
        if self._lidar_w is not None and self.id in draw.lidar_body:
            self._lidar_w.write(cloud_msg(draw.lidar_body[self.id], t_ns, f"{self.id}/base_link"))
            n += 1
        if self._depth_w is not None and self._info_w is not None and self.id in draw.depth_m:
            cam, frame = self.shared.camera, f"{self.id}/camera"
            self._info_w.write(camera_info_msg(cam.fx, cam.fy, cam.cx, cam.cy, cam.width,
                                               cam.height, t_ns, frame))
            self._depth_w.write(depth_image_msg(draw.depth_m[self.id], t_ns, frame))
            n += 2
        self._step_w.write(step_msg(self.id, t_ns, n))
        self._last_step_ns = t_ns
        self.steps += 1

    def spin_sim(self, should_stop: Callable[[], bool]) -> None:
        """Step on every new ``/clock`` tick (a node that lags jumps to the newest)."""
        waiter = Waiter(self.bus, [self._clock_r])
        last = -1
        while not should_stop():
            ticks = [msgs.ns_from_time(rec.msg.clock) for rec in self._clock_r.take()]
            t = max(ticks, default=-1)
            if t <= last:
                waiter.wait(0.05)
                continue
            last = t
            self.step_sim(t)

    def spin(self, should_stop: Callable[[], bool]) -> None:
        if self.lockstep:
            self.spin_sim(should_stop)
            return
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


def epoch_digest(epoch: Any) -> str:
    """A digest of everything a ``MissionEpoch`` holds (exact: floats by their bits), so
    two team instances can tell whether they stepped the same inputs."""
    import hashlib

    h = hashlib.sha1()
    loc = epoch.localization
    h.update(repr((epoch.t_ns, loc.t_ns, [(m.a, m.b, m.range_m, m.sigma_m, m.t_ns)
                                          for m in loc.ranges])).encode())
    for r, v in loc.vio.items():
        h.update(repr((r, v.t_ns)).encode())
        h.update(np.asarray(v.position_xyz, dtype=float).tobytes())
        h.update(np.asarray(v.orientation_wxyz, dtype=float).tobytes())
    h.update(repr(sorted(loc.rangefinder_m.items())).encode())
    for sc in loc.lidar:
        h.update(repr((sc.ugv, sc.t_ns)).encode())
        h.update(np.asarray(sc.points_xyz).tobytes())
    for d in epoch.depth:
        h.update(repr((d.mav, d.t_ns, d.fx, d.fy, d.cx, d.cy)).encode())
        h.update(np.asarray(d.depth_m).tobytes())
    return h.hexdigest()[:16]


def _term_of(team: dict[str, str]) -> int:
    """The ``term`` of a health record (0: none or garbage: an instance of an older covis)."""
    try:
        return max(int(team.get("term", "0") or 0), 0)
    except ValueError:
        return 0


def frame_fields(frames: Mapping[str, Any]) -> dict[str, str]:
    """The health record's frame keys from a mission output's frame offsets:
    ``frame_unknown``, the robots whose odometry frame offset is not known (the team
    publishes no pose for them: before their first motion, or after their odometry
    restarted), and ``odom_restarts``, ``robot=n`` for those whose odometry restarted."""
    return {"frame_unknown": ",".join(r for r, fo in frames.items() if not fo.known),
            "odom_restarts": ",".join(f"{r}={fo.restarts}" for r, fo in frames.items()
                                      if fo.restarts)}


def trace_line(epoch: Any, out: MissionOutput, active: bool) -> str:
    """One epoch of a team instance as JSON: stamp, wall time, whether it was active, the
    phase, the inputs' digest and counts, and the estimated positions (every digit)."""
    import json

    loc = epoch.localization
    est = {r: [float(x) for x in p.position_xyz]
           for r, p in (out.localization.poses or {}).items()}
    return json.dumps({"t_ns": epoch.t_ns, "wall_ns": time.time_ns(), "active": active,
                       "phase": out.phase.value,
                       "inputs": epoch_digest(epoch), "ranges": len(loc.ranges),
                       "vio": sorted(loc.vio), "lidar": len(loc.lidar),
                       "depth": len(epoch.depth), "est": est})


def team_config(scn: Any, seed: int) -> Any:
    """The resolved config a team node's mission is built from (``covis demo --quick``'s)."""
    from covis.sim.demo_config import QUICK_DRIVER, demo_config
    return demo_config(scn, seed=seed, driver=QUICK_DRIVER)


def team_mission(scn: Any, seed: int) -> Any:
    """The mission exactly as ``covis demo --quick`` builds it for ``scn`` and ``seed``
    (mission, localizer and planner configs, the mission's random stream): same seed,
    same mission, whether in process or on the bus."""
    from covis.mission import Mission
    from covis.mission.planner import DmtspnPlanner
    cfg = team_config(scn, seed)
    rng_mission = np.random.default_rng(cfg.seed).spawn(7)[5]    # as run_mission spawns
    planner = DmtspnPlanner(attempts=cfg.planner.attempts, max_drops=cfg.planner.max_drops,
                            options=cfg.planner.options)
    # the team as the operator describes it, with the launch-heading survey of this seed
    return Mission(cfg.derived_team(), config=cfg.mission, rng=rng_mission,
                   planner=planner, localizer_config=cfg.localizer)


def warm_up_team(scn: Any, seed: int, epochs: int = 20) -> float:
    """Step a throw-away copy of the team's mission on ``epochs`` epochs of the in-process
    simulator (small sensors), so the localizer's lazy imports and compiled kernels are
    loaded before the node joins the bus (a cold team node paid them on its first
    localized step: 2.5-13 s of a takeover).  Nothing of it is kept; returns the wall
    seconds it took."""
    from covis.sim.mission_driver import DriverConfig, SimSource, team_for

    t0 = time.perf_counter()
    r = np.random.default_rng(seed).spawn(6)
    driver = DriverConfig(lidar_points=500, depth_width=16, depth_height=12)
    src = SimSource(scn, team_for(scn), rng_uwb=r[0], rng_vio=r[1], rng_rf=r[2],
                    rng_lidar=r[3], rng_cam=r[4], driver=driver)
    mission = team_mission(scn, seed)
    gen = src.epochs()
    for _ in range(epochs):
        epoch = next(gen, None)
        if epoch is None:
            break
        src.act(mission.step(epoch))
    return time.perf_counter() - t0


class TeamNode:
    """The Mission on the bus (primary or hot standby), see the module docstring.

    ``spin`` is ``drive(mission, source)`` with the :class:`BusSource`; the source's
    ``act`` publishes each output (when active).  A heartbeat thread re-sends the last
    health record at ``heartbeat_hz`` while the mission works on an epoch (a long plan
    is not a dead team) and, on a standby, takes over once no other instance's health
    arrived for ``takeover_after_s`` (publishing its latest output at once).
    """

    def __init__(self, bus: Bus, scn: Any, *, name: str = "team", standby: bool = False, config: NodeConfig | None = None,
                 source_config: SourceConfig | None = None,
                 now_ns: Callable[[], int] = time.time_ns, seed: int = 0,
                 trace: Any = None) -> None:
        self.cfg = config if config is not None else NodeConfig()
        self.name = name
        self._trace = trace
        """A text stream: one JSON line per epoch the mission answered, active or not
        (:func:`trace_line`), so a standby's own run can be compared with the primary's."""
        # a primary first listens for an active instance (a restarted primary whose standby
        # took over stands by: the hand-back); a standby waits for the primary to fall silent
        self.active = False
        self._joining = not standby
        self._join_at_ns: int | None = None
        self._other_seen = False
        self._heard_logged = False
        self.term = 0
        """The term this instance took over with (0: never active); in its health record."""
        self._max_term_seen = 0                   # the newest term of another's health
        self._watch_lock = threading.Lock()
        self._watched_ns = 0                      # when the others' health was last read
        self._now_ns = now_ns
        self.layout = team_layout_of(scn)
        self.mission = team_mission(scn, seed)
        # the state hand-over (covis.runtime.handover): a joining instance that finds
        # another active asks for its mission and installs it; the active one answers
        self._digest = config_digest(team_config(scn, seed))
        self._snap_w = bus.writer(SNAPSHOT, msgs.UInt8MultiArray, QosProfile.LATCHED_DEEP)
        self._bus = bus
        self._snap_r: Any = None    # created when it first asks (an active instance would
        # otherwise hold every chunk it sends in a reader of its own: tens of MB each)
        self._req_w = bus.writer(SNAPSHOT_REQUEST, msgs.UInt8MultiArray, QosProfile.RELIABLE)
        self._req_r = bus.reader(SNAPSHOT_REQUEST, msgs.UInt8MultiArray, QosProfile.RELIABLE)
        self._assembler = SnapshotAssembler()
        self._want_snapshot = False
        self._requested_ns = 0
        self._blob: bytes | None = None           # joining: the newest whole snapshot received
        self._last_chunk_ns = 0                   # joining: when a chunk last arrived
        self._snapshot: Snapshot | None = None   # received, not yet installed (drive thread)
        self._snapshot_due = False                # active: a request to answer
        self._snapshot_taken_ns = 0               # active: when it last began a snapshot
        self._snapshot_done_ns = -(1 << 62)       # active: when its last one was out
        self._other_snapshotting = False          # the other's last health: sending one
        self._other_failed = False                # the other's last health: FAILED
        self._sending = threading.Event()         # active: a snapshot's chunks going out
        self._recent: deque[Any] = deque(maxlen=self.cfg.handover_replay_epochs)
        """Joining: the epochs stepped since it asked (replayed on the snapshot's mission)."""
        self._stepped_ns: int | None = None       # the last epoch this instance stepped
        self._own_error: CovisError | None = None
        """Joining: its own mission failed while it waited for the team's state (it started
        mid-run, so e.g. its orientation may time out): raised once it is active unless a
        snapshot replaced that mission by then."""
        self._covered = False                     # the current epoch: nothing stepped
        self.installed_ns: int | None = None
        """The epoch of the snapshot this instance installed (None: none)."""
        if source_config is None:
            source_config = SourceConfig(stamps="sim" if self.cfg.clock == "sim" else "header",
                                         wait_s=self.cfg.wait_s,
                                         start_wait_s=self.cfg.start_wait_s)
        self.lockstep = source_config.stamps == "sim"
        self.source = BusSource(bus, self.layout, source_config, now_ns=now_ns,
                                on_output=self._on_output)
        self._health_w = bus.writer(HEALTH, msgs.DiagnosticArray, QosProfile.RELIABLE)
        self._health_r = bus.reader(HEALTH, msgs.DiagnosticArray, QosProfile.RELIABLE_DEEP)
        # lock-step: every stream reliable (a recorder of the run misses nothing)
        self._tf_w = bus.writer(TF, msgs.TFMessage,
                                QosProfile.RELIABLE_DEEP if self.lockstep else QosProfile.SENSOR)
        self._cmd_w = {r: bus.writer(robot_topic(r, "cmd"), msgs.PoseStamped,
                                     QosProfile.RELIABLE)
                       for r, role in self.layout.roles.items() if role != "anchor"}
        self._vel_w = {r: bus.writer(robot_topic(r, "cmd/velocity"), msgs.TwistStamped,
                                     QosProfile.RELIABLE) for r in self.layout.with_role("mav")}
        self._plan_w = {r: bus.writer(robot_topic(r, "plan"), msgs.Path, QosProfile.LATCHED)
                        for r in self.layout.with_role("mav")}
        self._last_other_health_ns = self._start_ns = self._now_ns()
        self._other_stamp_ns = -1      # the newest stamp of another instance's health
        self._last_out: MissionOutput | None = None
        self._last_plan: Any = None
        self._last_stamp_ns = 0
        self._last_health: msgs.DiagnosticArray | None = None
        self.error: str | None = None
        self.status: TeamStatus | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._beat = threading.Thread(target=self._heartbeat, name="covis-team-heartbeat",
                                      daemon=True)
        self._beat.start()
        bus.on_close(self.close)

    def close(self) -> None:
        self._stop.set()
        if self._beat.is_alive() and threading.current_thread() is not self._beat:
            self._beat.join(timeout=1.0)

    # -- liveness, standby -----------------------------------------------------------------
    def _lost(self, now: int) -> tuple[str, ...]:
        """Robots nothing was heard from or about (own streams, a range it took part in,
        its beacon) for ``lost_after_s``: judged on arrival, not per epoch, so a long
        mission step does not delay it."""
        heard = self.source.heard_ns
        grace = self.cfg.lost_after_s * 1e9
        return tuple(r for r in self.layout.ids
                     if now - heard.get(r, self._start_ns) > grace)

    def _state(self, out: MissionOutput, lost: tuple[str, ...]) -> tuple[str, bool]:
        flying = out.phase in (MissionPhase.FLY,)
        degraded = bool(lost) and (flying or not out.localization.health.infinitesimally_rigid)
        state = ("FAILED" if self.error is not None else
                 "DEGRADED" if degraded else out.localization.state.value)
        return state, degraded

    def _watch_others(self) -> None:
        """Other instances' health; a standby takes over when it stops, an active instance
        whose term is older than another's steps down (heartbeat and drive threads)."""
        with self._watch_lock:
            self._watch_others_locked()

    def _watch_others_locked(self) -> None:
        now = self._now_ns()
        # a stall of this instance itself (not scheduled, stopped) is not the others'
        # silence: the time it could not listen does not count towards a takeover (the
        # records that queued meanwhile may not have been delivered yet when it resumes)
        gap = now - self._watched_ns
        if self._watched_ns and gap > self.cfg.takeover_after_s * 1e9:
            self._last_other_health_ns += gap
        self._watched_ns = now
        for rec in self._health_r.take():
            team, _ = health_fields(rec.msg)
            other = team.get("instance")
            if other == self.name:
                continue
            term = _term_of(team)
            # the silence that makes a takeover is the newest term's: a record of an
            # older term (an instance that stalled and has not yet seen the newer one)
            # does not keep a standby waiting, and that instance steps down on its own
            if term >= max(self._max_term_seen, self.term):
                self._last_other_health_ns = rec.recv_ns
            self._max_term_seen = max(self._max_term_seen, term)
            self._other_seen = True
            self._other_stamp_ns = max(self._other_stamp_ns,
                                       msgs.ns_from_time(rec.msg.header.stamp))
            self._other_snapshotting = team.get("handover") == "snapshot"
            self._other_failed = team.get("state") == "FAILED"
            if self._other_failed and self._want_snapshot:
                # a failed mission is not handed over (it steps no more epochs, so it
                # would never answer): this instance goes on with its own
                self._want_snapshot = False
                log.warning("%s: the active instance's mission failed (%s): no state "
                            "to take over", self.name, team.get("error", ""))
            if self.active and (term, str(other)) > (self.term, self.name):
                with self._lock:      # another took over while this one was silent
                    self.active = False
                    self._want_snapshot = not self._other_failed
                    self._last_other_health_ns = rec.recv_ns
                log.warning("%s: instance %s is active with term %d (this one's: %d): "
                            "stepping down", self.name, other, term, self.term)
        if self._joining:
            if self._other_seen:           # another instance is active: stand by
                self._joining = False
                self._want_snapshot = not self._other_failed
                log.warning("%s: team instance already active: standing by%s", self.name,
                            " (its mission failed: no state to take over)"
                            if self._other_failed else "")
            elif self._join_at_ns is not None and now >= self._join_at_ns:
                self._joining = False
                with self._lock:
                    self._become_active()
            return
        if not self._heard_logged and self._other_seen and not self.active:
            self._heard_logged = True
            log.warning("%s: standing by (an active instance is publishing, term %d)",
                        self.name, self._max_term_seen)

        wait_s = (self.cfg.takeover_after_s if self._other_seen
                  else self.cfg.standby_first_wait_s)
        if self._other_snapshotting:      # it pickles its mission: a silence of a second
            wait_s = max(wait_s, self.cfg.handover_silence_s)
        if (not self.active and self._last_out is not None
                and now - self._last_other_health_ns > wait_s * 1e9):
            log.warning("%s: no team health for %.1f s: taking over with term %d%s",
                        self.name, (now - self._last_other_health_ns) * 1e-9,
                        max(self._max_term_seen, self.term) + 1,
                        " (without the team's state: none arrived)"
                        if self._want_snapshot else "")
            with self._lock:
                self._want_snapshot = False     # nobody left to answer: its own mission
                self._become_active()

    def _become_active(self) -> None:
        """Take over (under ``self._lock``): a term newer than any seen, then the latest
        output at once."""
        self.term = max(self._max_term_seen, self.term) + 1
        self.active = True
        self._publish_on_takeover()

    def _exchange_snapshots(self) -> None:
        """Heartbeat thread: answer requests (active); ask, and take the answer's chunks
        (joining)."""
        now = self._now_ns()
        for rec in self._req_r.take():
            who = request_of(rec.msg)
            # a request that arrived before the last snapshot was taken, or just after it
            # went out (sent while it was on the way), is answered by that one: a joining
            # instance that still has none asks again `handover_retry_s` after the last chunk
            if (who is not None and who != self.name and self.active
                    and not self._sending.is_set() and rec.recv_ns > self._snapshot_taken_ns
                    and rec.recv_ns > self._snapshot_done_ns
                    + self.cfg.handover_retry_s * 0.5e9):
                self._snapshot_due = True        # sent after the next step (drive thread)
        if not self._want_snapshot:
            return
        if self._snap_r is not None:
            for rec in self._snap_r.take():
                self._last_chunk_ns = rec.recv_ns
                try:
                    blob = self._assembler.add(rec.msg)
                except HandoverError as exc:
                    log.warning("%s: refusing the team's snapshot: %s", self.name, exc)
                    continue
                if blob is not None:
                    self._blob = blob            # decoded by the drive thread
        # until answered (a request may go unmatched); not while an answer is arriving or
        # waits to be installed (a standby behind the active instance gets to it later)
        if (self._blob is None and self._snapshot is None and now - max(
                self._requested_ns, self._last_chunk_ns) > self.cfg.handover_retry_s * 1e9):
            if self._snap_r is None:    # before the request: the answer's chunks are kept
                self._snap_r = self._bus.reader(SNAPSHOT, msgs.UInt8MultiArray,
                                                QosProfile.LATCHED_DEEP)
            # the request topic is volatile: written before another instance's reader
            # matched, it is lost (its own reader is always one of the matched ones), so
            # it is written once one matched, tried again at the next beat until then
            if self._req_w.matched() < 2:
                return
            self._req_w.write(request_msg(self.name))
            self._requested_ns = now
            log.warning("%s: asked for the team's mission state", self.name)

    def _receive_snapshots(self) -> None:
        """Drive thread, before a step: decode the newest whole snapshot received."""
        blob, self._blob = self._blob, None
        if blob is None:
            return
        try:
            snap = decode_snapshot(blob, self._digest)
        except HandoverError as exc:
            log.warning("%s: refusing the team's snapshot: %s", self.name, exc)
            return
        if self._snapshot is None or snap.t_ns > self._snapshot.t_ns:
            self._snapshot = snap

    def step(self, epoch: Any) -> MissionOutput:
        """The mission's step (``drive`` steps the node).  Joining: a received snapshot is
        installed at once; the epochs it already holds are not stepped again (``_covered``:
        the last output answers them, nothing is traced), the ones stepped since it are
        replayed on it.  Until then this instance's own mission steps every epoch; if it
        fails meanwhile (it began mid-run), the node keeps waiting for the snapshot."""
        t_ns = int(epoch.t_ns) if epoch.t_ns is not None else 0
        self._covered = False
        if self._own_error is not None and not self._want_snapshot:
            raise self._own_error      # active (or nobody answers) with a failed mission
        if self._want_snapshot:
            self._receive_snapshots()
            if self._snapshot is not None:
                self._install(t_ns)
        if (self.installed_ns is not None and t_ns <= self.installed_ns
                and self._last_out is not None):
            self._covered = True         # the installed mission stepped it already
            return self._last_out
        if not self._want_snapshot:
            self._recent.clear()
            out: MissionOutput = self.mission.step(epoch)
            self._stepped_ns = t_ns
            return out
        self._recent.append(epoch)
        if self._own_error is None:
            try:
                out = self.mission.step(epoch)
                self._stepped_ns = t_ns
                return out
            except CovisError as exc:
                if self._last_out is None:
                    raise
                self._own_error = exc
                log.warning("%s: its own mission failed while waiting for the team's "
                            "state (%s): waits on", self.name, exc)
        assert self._last_out is not None
        self._covered = True
        return self._last_out

    def _install(self, t_ns: int) -> None:
        """Drive thread, before stepping the epoch ``t_ns``: install the received snapshot
        (replaying the epochs stepped since its own), or ask again if those are not all
        kept."""
        snap = self._snapshot
        assert snap is not None
        if t_ns <= snap.t_ns:
            if self._last_out is None:   # nothing to answer the covered epochs with yet
                return
            recent: list[Any] = []
        else:
            recent = [e for e in self._recent if int(e.t_ns or 0) > snap.t_ns]
            # every epoch after the snapshot's is here: it stepped none after it, or the
            # epochs it kept (every one since it asked) begin at most one epoch after it
            # (a joining instance whose first epoch is the one after the snapshot's: it
            # joined while the active one was in a long step)
            next_ns = snap.t_ns + round(self.source.config.epoch_s * 1e9) + 1_000_000
            last_ns = max(self._stepped_ns or 0, int(self._recent[-1].t_ns or 0)
                          if self._recent else 0)
            whole = (last_ns <= snap.t_ns
                     or (self._recent and int(self._recent[0].t_ns or 0) <= next_ns))
            if not whole:  # older than what it holds (a stale latched one): ask again
                log.warning("%s: the team's mission state of epoch %.3f s is older than "
                            "the epochs it kept (from %.3f s): asking again", self.name,
                            snap.t_ns * 1e-9, int(self._recent[0].t_ns or 0) * 1e-9
                            if self._recent else float("nan"))
                self._snapshot = None
                self._requested_ns = 0
                return
        self._snapshot = None
        for e in recent:
            snap.mission.step(e)
        self.mission = snap.mission
        self._want_snapshot = False
        self._own_error = None
        self._recent.clear()
        self.installed_ns = snap.t_ns
        log.warning("%s: installed the team's mission state of epoch %.3f s "
                    "at epoch %.3f s (phase %s; %d later epochs replayed)",
                    self.name, snap.t_ns * 1e-9, t_ns * 1e-9,
                    snap.mission.phase.value, len(recent))

    def _send_snapshot(self, epoch: Any) -> None:
        """Drive thread, right after the step of ``epoch``: the mission as it is now
        (pickled here, so the state is that of one epoch; written on a thread of its own,
        so the mission goes on while the chunks go out).

        The writer thread waits for every matched reader's acknowledgement after each
        chunk (``wait_acked``, a call that releases the interpreter lock) before it
        writes the next one: cyclonedds' ``write`` holds the interpreter lock for as long
        as DDS takes, so a write that had to wait for a slow reader would stop every
        other thread of the process (epochs, health, heartbeat) meanwhile."""
        t_ns = int(epoch.t_ns) if epoch.t_ns is not None else 0
        t0 = time.perf_counter()
        self._snapshot_taken_ns = self._now_ns()
        try:
            blob = encode_snapshot(self.mission, t_ns, self._digest)
        except Exception as exc:         # the team goes on; the joining instance without
            log.error("%s: cannot snapshot the mission: %s: %s", self.name,
                      type(exc).__name__, exc)
            self._sending.clear()
            return
        pickled_s = time.perf_counter() - t0
        acked_s = self.cfg.handover_ack_s

        def write() -> None:
            t1 = time.perf_counter()
            unacked = 0
            try:
                for chunk in snapshot_chunks(blob, f"{self.name}-{t_ns}"):
                    self._snap_w.write(chunk)
                    if not self._snap_w.wait_acked(acked_s):
                        unacked += 1     # a reader that does not keep up: go on anyway
                    if self._stop.is_set():
                        return
            except Exception as exc:     # a full or closed writer: the team goes on
                log.error("%s: could not send the mission state: %s: %s", self.name,
                          type(exc).__name__, exc)
                return
            finally:
                self._snapshot_done_ns = self._now_ns()
                self._sending.clear()
            log.warning("%s: sent the mission state of epoch %.3f s (%d bytes; pickled in "
                        "%.2f s, written in %.2f s%s)", self.name, t_ns * 1e-9, len(blob),
                        pickled_s, time.perf_counter() - t1,
                        f"; {unacked} chunks not acknowledged within {acked_s:g} s"
                        if unacked else "")

        threading.Thread(target=write, name="covis-team-snapshot", daemon=True).start()

    def _publish_on_takeover(self) -> None:
        """The latest output at once (under ``self._lock``)."""
        if self._last_out is not None and self.status is not None:
            self._answer(self._last_out, self._last_stamp_ns, self.status.lost,
                         self.status.state)

    def _answer(self, out: MissionOutput, stamp: int, lost: tuple[str, ...],
                state: str) -> None:
        """Publish an output (active, under ``self._lock``).  Lock-step: for an epoch
        another instance already answered (a standby that took over, or was behind), only
        the health record (it says who is active now): the epoch keeps that one answer on
        ``/tf`` and to the robots (a standby's own run may differ; a second estimate at the
        same stamp would make the recorded ``/tf`` disagree with the recorded run)."""
        if self.lockstep and stamp <= self._other_stamp_ns:
            self._last_health = self._health(out, stamp, lost, state)
            self._health_w.write(self._last_health)
            return
        self._publish(out, stamp, lost, state, commands=self.error is None)

    def _heartbeat(self) -> None:
        period = 1.0 / self.cfg.heartbeat_hz
        while not self._stop.wait(period):
            try:
                self._watch_others()
                self._exchange_snapshots()
                with self._lock:
                    if not self.active or self._last_out is None or self.status is None:
                        continue
                    lost = self._lost(self._now_ns())
                    if lost != self.status.lost:     # news between epochs: say it now
                        state, degraded = self._state(self._last_out, lost)
                        self.status = replace(self.status, lost=lost, state=state,
                                              degraded=degraded)
                        self._last_health = self._health(self._last_out, self._last_stamp_ns,
                                                         lost, state)
                    if self._last_health is not None:
                        self._health_w.write(self._last_health)
            except Exception:   # the bus closed under us: the node is stopping
                if self._stop.is_set():
                    return
                raise

    # -- one epoch's answer (BusSource.act) -------------------------------------------------
    def _on_output(self, epoch: Any, out: MissionOutput) -> None:
        if self._covered:     # nothing stepped (see `step`): the status only, no trace
            self._status(epoch, None)
            return
        snapshot = self._snapshot_due and self.active and not self._sending.is_set()
        if snapshot:
            self._snapshot_due = False
            self._sending.set()     # until its writer thread is done; the health record
            # says so (`handover`): the pickling holds the interpreter lock for up to a
            # second or so, no heartbeat goes out meanwhile, and a standby that heard it
            # waits `handover_silence_s` before it takes over
        self._status(epoch, out)
        if snapshot:
            self._send_snapshot(epoch)
        if self._trace is not None:
            self._trace.write(trace_line(epoch, out, self.active) + "\n")
            self._trace.flush()

    def _status(self, epoch: Any, out: MissionOutput | None) -> TeamStatus | None:
        self._watch_others()    # a newer term that arrived since the last beat: stand down
        now = self._now_ns()
        stamp = epoch.t_ns if self.lockstep and epoch.t_ns is not None else now
        lost = self._lost(now)
        with self._lock:
            if out is not None:
                if self._last_out is None:       # the primary's first answer is due now
                    self._last_other_health_ns = max(self._last_other_health_ns, now)
                    if self._joining:
                        self._join_at_ns = now + round(self.cfg.join_listen_s * 1e9)
                self._last_out = out
            out = self._last_out
            if out is None:
                return None
            state, degraded = self._state(out, lost)
            self.status = TeamStatus(stamp, out.phase.value, state, lost, degraded, self.active)
            self._last_stamp_ns = stamp
            if self.active:
                self._answer(out, stamp, lost, state)
            return self.status

    def _health(self, out: MissionOutput, now: int, lost: tuple[str, ...],
                state: str) -> msgs.DiagnosticArray:
        h = out.localization.health
        summary = {"instance": self.name, "phase": out.phase.value, "state": state,
                   "n_nodes": h.n_nodes, "n_edges": h.n_edges, "connected": h.connected,
                   "rigid": h.infinitesimally_rigid,
                   # "" while none is computed (no layout yet), as rigidity.csv
                   "rigidity_eigenvalue": rigidity_eigenvalue_text(
                       h, out.localization.positions_xy),
                   "crlb_rmse_m": "" if h.crlb_rmse_m is None else f"{h.crlb_rmse_m:.4g}",
                   "lost": ",".join(lost), "error": self.error or "",
                   "request": ",".join(k for k, on in (("lidar", out.request.lidar),
                                                        ("depth", out.request.depth)) if on),
                   "dropped": ",".join(f"{k}={v}" for k, v in
                                       sorted(self.source.dropped().items())),
                   "skipped_epochs": str(self.source.stats.skipped),
                   "term": str(self.term),
                   "handover": "snapshot" if self._sending.is_set() else "",
                   **frame_fields(out.frames)}
        robots = {r: ((2, "LOST") if r in lost else (0, "OK")) for r in self.layout.ids}
        level = 2 if state in ("DEGRADED", "FAILED") else (1 if lost else 0)
        return health_msg(now, summary, robots, level=level, message=state)

    def _publish(self, out: MissionOutput, now: int, lost: tuple[str, ...], state: str,
                 commands: bool = True) -> None:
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
        if out.plan is not None and out.plan is not self._last_plan:
            self._last_plan = out.plan
            self._publish_plan(out.plan)
        if commands:                                 # no commands: the MAVs hold
            for rid, mcmd in out.mav_commands.items():
                if rid in self._cmd_w:
                    self._vel_w[rid].write(velocity_msg(mcmd, now))
                    self._cmd_w[rid].write(command_msg(mcmd, now))
            for rid, ucmd in out.ugv_commands.items():
                if rid in self._cmd_w:
                    self._cmd_w[rid].write(command_msg(ucmd, now))
        # health last: under lock-step it releases the next tick
        self._last_health = self._health(out, now, lost, state)
        self._health_w.write(self._last_health)

    def _publish_plan(self, plan: Any) -> None:
        """Each MAV's planned path (latched), sampled every 0.5 s of plan time and at its
        end (the makespan)."""
        ours = plan.ours
        span = float(ours.makespan_s)
        for m, w in self._plan_w.items():
            ts = np.append(np.arange(0.0, span, 0.5), span)
            rows = [(t, *self.mission.planner.mav_state(ours, m, float(t))) for t in ts]
            t0_ns = (plan.t_start_ns if plan.t_start_ns is not None
                     else round(plan.t_start_s * 1e9))
            w.write(path_msg(np.array(rows), t0_ns, t0_ns=t0_ns))

    def spin(self, should_stop: Callable[[], bool],
             on_status: Callable[[TeamStatus], None] | None = None) -> None:
        """``drive(mission, source)`` until ``should_stop()``; a failed mission keeps
        publishing its health (state FAILED) and no commands."""
        from covis.mission import drive

        def watch() -> None:
            while not should_stop() and not self._stop.is_set():
                time.sleep(0.05)
            self.source.stop()

        threading.Thread(target=watch, name="covis-team-stop", daemon=True).start()
        try:
            for _ in drive(self, self.source):
                if on_status is not None and self.status is not None:
                    on_status(self.status)
        except CovisError as exc:   # the mission cannot go on: say so, keep publishing
            self.error = str(exc)
            log.error("%s: mission failed: %s", self.name, exc)
            for epoch in self.source.epochs():
                st = self._status(epoch, None)
                if on_status is not None and st is not None:
                    on_status(st)
