"""Lock-step on simulation time: the simulated team under ``covis team up``.

On real robots every node runs on its own wall clock.  A simulated team instead runs
lock-stepped on simulation time so that a run over the bus is comparable, epoch for epoch,
with the in-process simulator (``covis.sim.mission_driver``):

1. the clock node publishes ``/clock`` (``rosgraph_msgs/Clock``) at ``t_k = k * dt``;
2. each robot node, on tick ``t_k``, applies the team's command of epoch ``k-1`` (stamped
   ``t_{k-1}``), publishes its new true pose on ``/sim/truth/{id}`` (stamped ``t_k``),
   waits for its peers' truths of ``t_k``, measures its sensors at ``t_k``, publishes them
   (stamped ``t_k``, reliable) and then its step marker ``/sim/step/{id}``: how many
   sensor messages it published for ``t_k``;
3. the team's bus source emits epoch ``k`` once every live robot's marker and the
   messages it announces have arrived; the team steps the mission and publishes the
   commands, ``/tf`` and ``/team/health`` stamped ``t_k``;
4. the clock ticks ``t_{k+1}`` once the health of ``t_k`` arrived.

Every robot process also sends a beacon on its marker topic at 10 Hz of wall time.  An
epoch waits, however long it takes, for every robot whose beacon or marker arrived
within ``wait_s`` (a busy or starved robot is waited for; a killed one is not, after
``wait_s``), and each robot waits the same way for its peers' truths: the run is the same
whatever the load.  While no team health arrives at all for ``free_run_after_s`` (once
the team answered its first tick: before that the clock waits, so no robot slow to its
first step skips tick 0), the clock ticks on by itself (the robots hold: no fresh
command).  It re-sends the current
tick while stalled, so a robot that (re)joins picks it up.

Noise streams.  :class:`SharedSensors` draws the simulated sensor noise from the same
seeded streams, in the same order, as the in-process simulator: each robot node replays
the team-wide draws of the sensor kinds it publishes (every UWB pair, every robot's VIO,
every MAV's range finder, every UGV's scan, every MAV's depth frame) from the shared true
state and publishes only its own.  Same seed, same noise as ``covis demo``: this is what
makes "same seed, same plan" testable.  It costs each robot the whole team's sensor
simulation of its kinds (cheap for ranging, VIO and range finders; the lidar and depth
renders scale with the number of UGVs and MAVs).  Simulation only: real robots measure.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from covis.graph import RangeMeasurement
from covis.runtime import msgs

__all__ = [
    "ALIVE",
    "STEP_PREFIX",
    "ClockConfig",
    "ClockResult",
    "SensorDraw",
    "SharedSensors",
    "SimClock",
    "SimState",
    "place_robots",
    "step_fields",
    "step_msg",
    "step_topic",
]

STEP_PREFIX = "/sim/step"


def step_topic(robot: str) -> str:
    """The simulator-only topic of a robot's step markers."""
    return f"{STEP_PREFIX}/{robot}"


ALIVE = -1
"""``n_messages`` of a beacon: the robot process is alive (sent at 10 Hz wall)."""


def step_msg(robot: str, t_ns: int, n_messages: int) -> msgs.DiagnosticArray:
    """Robot ``robot`` finished simulated epoch ``t_ns`` after publishing ``n_messages``
    (``ALIVE``: a beacon, ``t_ns`` its last finished epoch)."""
    st = msgs.DiagnosticStatus(level=0, name=f"covis/sim/{robot}",
                               message="alive" if n_messages == ALIVE else "step",
                               hardware_id=robot,
                               values=[msgs.KeyValue(key="messages", value=str(n_messages))])
    return msgs.DiagnosticArray(header=msgs.header(max(t_ns, 0), "sim"), status=[st])


def step_fields(msg: Any) -> tuple[str, int, int] | None:
    """(robot, t_ns, n_messages) of a step marker or beacon; None for anything else."""
    try:
        st = msg.status[0]
        robot = str(st.hardware_id)
        n = int(next(kv.value for kv in st.values if kv.key == "messages"))
        t_ns = msgs.ns_from_time(msg.header.stamp)
    except (AttributeError, IndexError, StopIteration, TypeError, ValueError):
        return None
    if not st.name == f"covis/sim/{robot}" or n < ALIVE or t_ns < 0:
        return None
    return robot, t_ns, n


@dataclass(frozen=True)
class SimState:
    """One robot's true state as the simulator keeps it: base position and yaw."""

    position_xyz: np.ndarray
    yaw_rad: float


@dataclass(frozen=True, eq=False)
class SensorDraw:
    """One epoch of the team-wide sensor draws (truth stays with the robot nodes)."""

    ranges: tuple[RangeMeasurement, ...]
    vio: Mapping[str, tuple[np.ndarray, np.ndarray]]
    """robot -> (odom position, odom orientation wxyz)"""
    rangefinder_m: Mapping[str, float | None]
    lidar_body: Mapping[str, np.ndarray]
    """UGV -> scan in its body frame (only when the lidar was requested)"""
    depth_m: Mapping[str, np.ndarray]
    """MAV -> depth image (only on a depth epoch)"""


def place_robots(robots: Any, states: Mapping[str, SimState]) -> Any:
    """Put the robots of a ``covis.sim.mission_driver.SimRobots`` at ``states`` (base
    position and yaw of each UGV, body position and yaw of each MAV; others untouched)."""
    for u, ugv in robots.ugvs.items():
        if u in states:
            p = states[u].position_xyz
            robots.ugvs[u] = ugv.moved_to(float(p[0]), float(p[1]), float(states[u].yaw_rad))
    for m in robots.mav_xyz:
        if m in states:
            robots.mav_xyz[m] = np.asarray(states[m].position_xyz, dtype=np.float64).copy()
            robots.mav_yaw[m] = float(states[m].yaw_rad)
    return robots


class SharedSensors:
    """The in-process simulator's sensor draws, replayed in a robot process.

    ``seed`` and ``driver`` as in ``covis.runs.demo.run_demo`` (``default_rng(seed)``
    spawned into the UWB, VIO, range finder, lidar and camera streams in that order);
    ``kinds`` the sensor kinds this process publishes (``uwb``, ``vio``, ``rangefinder``,
    ``lidar``, ``depth``): only their streams are advanced.  :meth:`draw` must be called
    once per epoch, in time order, with every robot's state at that epoch.
    """

    KINDS = ("uwb", "vio", "rangefinder", "lidar", "depth")

    def __init__(self, scn: Any, driver: Any, seed: int, kinds: set[str]) -> None:
        from covis.sim.mission_driver import SimRobots, team_for

        self.scn, self.drv = scn, driver
        self.kinds = set(kinds)
        rng_uwb, rng_vio, rng_rf, rng_lidar, rng_cam, _ = np.random.default_rng(seed).spawn(6)
        self._rng = {"uwb": rng_uwb, "vio": rng_vio, "rangefinder": rng_rf,
                     "lidar": rng_lidar, "depth": rng_cam}
        self.world = scn.world()
        self.ugvs = {u.id: u.ugv() for u in scn.ugvs}
        self.mav_ids = [m.id for m in scn.mavs]
        self.mav_radius = {m.id: float(m.body_radius_m) for m in scn.mavs}
        self.static_xyz = {s.id: np.asarray(s.position_xyz, dtype=np.float64)
                           for s in scn.static_nodes}
        camera = scn.camera
        if driver.depth_width is not None or driver.depth_height is not None:
            camera = camera.model_copy(update={
                k: v for k, v in (("width", driver.depth_width), ("height", driver.depth_height))
                if v is not None})
        self.camera = camera
        self.T_body_cam = team_for(scn).camera.T_body_cam()
        self._placed = SimRobots(scn)     # the team placed at the given states (antennas)
        self._vio: dict[str, Any] = {}
        if "vio" in self.kinds:
            for u in scn.ugvs:
                self._vio[u.id] = scn.vio.start(0.0, np.array([u.x, u.y, 0.0]), u.yaw_rad,
                                                rng_vio)
            for m in scn.mavs:
                self._vio[m.id] = scn.vio.start(0.0, m.start_xyz.astype(float),
                                                float(m.yaw_rad), rng_vio)
        self._next_depth_ns = 0

    def initial_state(self) -> dict[str, SimState]:
        out = {u.id: SimState(np.array([u.x, u.y, 0.0]), float(u.yaw_rad))
               for u in self.scn.ugvs}
        out.update({m.id: SimState(m.start_xyz.astype(float), float(m.yaw_rad))
                    for m in self.scn.mavs})
        out.update({s: SimState(p.copy(), 0.0) for s, p in self.static_xyz.items()})
        return out

    def uwb_positions(self, states: Mapping[str, SimState]) -> dict[str, np.ndarray]:
        """Every UWB antenna position (what the ranges measure) with the robots at
        ``states`` (base / body poses), by the in-process simulator's own geometry."""
        out: dict[str, np.ndarray] = place_robots(self._placed, states).uwb_positions()
        return out

    def draw(self, t_s: float, states: Mapping[str, SimState], *, t_ns: int, lidar: bool,
             depth: bool, present: set[str] | None = None) -> SensorDraw:
        """Every sensor of the kinds this process publishes at ``t_s`` (stamp ``t_ns``, the
        depth rate's clock: integer ns), in the simulator's order.  ``states`` must hold every robot (a robot that is gone: its last state);
        ``present`` (default: all) are the ones the lidar and cameras can see."""
        from covis.sim.robots import mav_sphere

        scn, world, rng = self.scn, self.world, self._rng
        ranges: tuple[RangeMeasurement, ...] = ()
        if "uwb" in self.kinds:
            positions = self.uwb_positions(states)
            ranges = tuple(scn.uwb.measure(world, positions, t_s, rng["uwb"]))
        vio: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for rid, track in self._vio.items():
            r = track.update(t_s, states[rid].position_xyz, states[rid].yaw_rad, rng["vio"])
            vio[rid] = (np.asarray(r.position_xyz), np.asarray(r.orientation_wxyz))
        rf: dict[str, float | None] = {}
        if "rangefinder" in self.kinds and self.mav_ids:
            heights = scn.rangefinder.measure_many(
                world, np.array([states[m].position_xyz for m in self.mav_ids]).reshape(-1, 3),
                rng["rangefinder"])
            rf = {m: (None if np.isnan(h) else float(h))
                  for m, h in zip(self.mav_ids, heights, strict=True)}
        seen = set(states) if present is None else present
        spheres = [mav_sphere(states[m].position_xyz, self.mav_radius[m], m)
                   for m in self.mav_ids
                   if m in seen and states[m].position_xyz[2] > self.mav_radius[m]]
        scans: dict[str, np.ndarray] = {}
        if "lidar" in self.kinds and lidar:
            for uid, base in self.ugvs.items():
                s = states[uid]
                ugv = base.moved_to(s.position_xyz[0], s.position_xyz[1], s.yaw_rad)
                pts = scn.lidar.scan(world, ugv.T_world_lidar, t_s, self.drv.lidar_points,
                                     rng["lidar"], spheres)
                scans[uid] = pts + np.array([0.0, 0.0, ugv.lidar_height_m])
        frames: dict[str, np.ndarray] = {}
        if "depth" in self.kinds and depth and t_ns >= self._next_depth_ns:
            self._next_depth_ns = t_ns + round(1e9 / self.drv.depth_rate_hz)
            for m in self.mav_ids:
                p, yaw = states[m].position_xyz, states[m].yaw_rad
                T_wb = np.eye(4)
                c, s_ = math.cos(yaw), math.sin(yaw)
                T_wb[:2, :2] = [[c, -s_], [s_, c]]
                T_wb[:3, 3] = p
                others = [sp for sp in spheres if sp.label != m]
                frames[m] = self.camera.capture(world, T_wb @ self.T_body_cam, rng["depth"],
                                                others)
        return SensorDraw(ranges=ranges, vio=vio, rangefinder_m=rf, lidar_body=scans,
                          depth_m=frames)


class ClockConfig(BaseModel):
    """The simulation clock of a lock-stepped team (see the module docstring)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    dt_s: float = Field(default=0.1, gt=0)
    max_time_s: float | None = Field(default=None, gt=0, description="None: run until DONE")
    readers: int = Field(default=1, ge=0, description="/clock readers to wait for at start")
    teams: int = Field(default=1, ge=0, description="team health writers to wait for")
    settle_s: float = Field(default=1.0, ge=0, description="discovery time after they match")
    start_timeout_s: float = Field(default=60.0, gt=0)
    free_run_after_s: float = Field(default=3.0, gt=0)
    resend_s: float = Field(default=1.0, gt=0)


@dataclass(frozen=True)
class ClockResult:
    ticks: int
    t_end_s: float
    phase: str
    """The team's last phase (``done``: the mission finished)."""
    reason: str
    """``done``, ``max_time``, ``stopped``."""


class SimClock:
    """Publishes ``/clock`` and ticks once the active team answered the current tick."""

    def __init__(self, bus: Any, config: ClockConfig | None = None) -> None:
        from covis.runtime.qos import QosProfile
        from covis.runtime.topics import CLOCK, HEALTH

        self.cfg = config if config is not None else ClockConfig()
        self._bus = bus
        self._clock_w = bus.writer(CLOCK, msgs.Clock, QosProfile.RELIABLE_DEEP)
        self._health_r = bus.reader(HEALTH, msgs.DiagnosticArray, QosProfile.RELIABLE_DEEP)
        self.phase = ""

    def _wait_for_team(self, should_stop: Callable[[], bool]) -> bool:
        from covis.runtime.bus import BusError

        deadline = time.monotonic() + self.cfg.start_timeout_s
        while not should_stop():
            if (self._clock_w.matched() >= self.cfg.readers
                    and self._health_r.matched() >= self.cfg.teams):
                time.sleep(self.cfg.settle_s)
                return True
            if time.monotonic() > deadline:
                raise BusError(
                    f"clock: the team did not come up within {self.cfg.start_timeout_s:.0f} s "
                    f"({self._clock_w.matched()}/{self.cfg.readers} clock readers, "
                    f"{self._health_r.matched()}/{self.cfg.teams} team nodes)")
            time.sleep(0.05)
        return False

    def run(self, should_stop: Callable[[], bool],
            on_tick: Callable[[int], None] | None = None) -> ClockResult:
        from covis.runtime.convert import health_fields

        dt_ns = round(self.cfg.dt_s * 1e9)
        if not self._wait_for_team(should_stop):
            return ClockResult(0, 0.0, self.phase, "stopped")
        from covis.runtime.bus import Waiter

        waiter = Waiter(self._bus, [self._health_r])
        k = 0
        last_health = last_tick = time.monotonic()
        started = False          # no free run before the team's first answer: a robot slow
        # to its first step would see a later tick and skip tick 0 (it steps the newest)
        self._clock_w.write(msgs.Clock(clock=msgs.time_from_ns(0)))
        while not should_stop():
            answered = False
            for rec in self._health_r.take():
                last_health = time.monotonic()
                team, _ = health_fields(rec.msg)
                if msgs.ns_from_time(rec.msg.header.stamp) >= k * dt_ns:
                    answered = started = True
                    self.phase = team.get("phase", self.phase)
            now = time.monotonic()
            if self.phase == "done":
                return ClockResult(k + 1, k * dt_ns * 1e-9, self.phase, "done")
            if answered or (started and now - last_health > self.cfg.free_run_after_s):
                if self.cfg.max_time_s is not None and (k + 1) * self.cfg.dt_s > self.cfg.max_time_s:
                    return ClockResult(k + 1, k * dt_ns * 1e-9, self.phase, "max_time")
                k += 1
                self._clock_w.write(msgs.Clock(clock=msgs.time_from_ns(k * dt_ns)))
                last_tick = now
                if on_tick is not None:
                    on_tick(k * dt_ns)
                if not answered:
                    last_health = now            # free run: one tick per free_run_after_s
            elif now - last_tick > self.cfg.resend_s:
                self._clock_w.write(msgs.Clock(clock=msgs.time_from_ns(k * dt_ns)))
                last_tick = now
            else:
                waiter.wait(0.05)
        return ClockResult(k + 1, k * dt_ns * 1e-9, self.phase, "stopped")
