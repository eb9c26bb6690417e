"""PX4 offboard control over uXRCE-DDS: the team's setpoints in, the MAV's odometry out.

Sequence (PX4 user guide, "Offboard mode" and "ROS 2 offboard control example"):

1. stream ``OffboardControlMode`` at ``setpoint_rate_hz`` (> 2 Hz; PX4 leaves offboard and
   runs its own failsafe, ``COM_OF_LOSS_T`` / ``COM_OBL_RC_ACT``, when the stream stops),
2. wait for odometry, refuse to engage outside the geofence, hold the current position,
3. after ``pre_offboard_s`` (>= 1 s) of stream: ``VehicleCommand`` DO_SET_MODE (176,
   param1 = 1 custom mode, param2 = 6 offboard), confirmed by ``VehicleStatus.nav_state == 14``,
4. only with ``allow_arm``: ``VehicleCommand`` COMPONENT_ARM_DISARM (400, param1 = 1),
   confirmed by ``arming_state == 2``; without it the pilot arms (RC / ground station).

Every setpoint goes through :func:`covis.drivers.px4.frames.clip_setpoint` (geofence, speed
and yaw-rate limits) in the team ENU frame, then into PX4's NED frame.  Stopping does not
disarm: it stops the stream and PX4's offboard-loss failsafe takes over.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from covis.drivers.config import Px4Config
from covis.drivers.errors import Px4Error
from covis.drivers.px4.frames import LocalFrame, SetpointLimits, TeamSetpoint, clip_setpoint

__all__ = ["Px4Odometry", "Px4Offboard", "Px4Stats"]

log = logging.getLogger(__name__)

_NAN3 = [math.nan] * 3


@dataclass(frozen=True)
class Px4Odometry:
    """The MAV's state from PX4, in the team ENU frame (FLU body)."""

    t_receive_ns: int   # wall clock (UNIX integer ns) when the message was taken
    position_m: np.ndarray
    orientation_wxyz: np.ndarray
    velocity_mps: np.ndarray
    source: str


@dataclass
class Px4Stats:
    offboard_modes_sent: int = 0
    setpoints_sent: int = 0
    commands_sent: list[tuple[float, int, float]] = field(default_factory=list)
    odometry_received: int = 0
    status_received: int = 0


def _msgs() -> Any:
    """The px4_msgs module, untyped for mypy (its IDL annotations are runtime-only)."""
    import importlib

    return importlib.import_module("covis.drivers.px4.msgs")


def _now_us() -> int:
    return time.time_ns() // 1000   # from integer ns (float seconds step 0.24 us at 1.7e9 s)


class Px4Offboard:
    """One MAV's offboard link; ``start`` -> ``engage`` -> ``set_setpoint``... -> ``stop``."""

    def __init__(
        self,
        cfg: Px4Config,
        *,
        allow_arm: bool = False,
        domain_id: int = 0,
        dds_config: str | None = None,
        on_odometry: Callable[[Px4Odometry], None] | None = None,
    ) -> None:
        if cfg.geofence is None:
            raise Px4Error("px4.geofence: required (a min/max box in the team frame) before "
                           "any setpoint is sent")
        self.cfg = cfg
        self.allow_arm = allow_arm
        self.domain_id = domain_id
        self.dds_config = dds_config
        self.on_odometry = on_odometry
        self.frame = LocalFrame(origin_m=cfg.local_frame.origin_m,
                                north_yaw_rad=cfg.local_frame.north_yaw_rad)
        self.limits = SetpointLimits(
            fence_min_m=cfg.geofence.min, fence_max_m=cfg.geofence.max,
            max_speed_xy_mps=cfg.limits.max_speed_xy_mps,
            max_speed_z_mps=cfg.limits.max_speed_z_mps,
            max_yawspeed_radps=cfg.limits.max_yawspeed_radps)
        self.stats = Px4Stats()
        self._lock = threading.Lock()
        self._setpoint: TeamSetpoint | None = None
        self._odom: Px4Odometry | None = None
        self._status: Any = None
        self._stream_since: float | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._entities: dict[str, Any] = {}
        self.error: BaseException | None = None

    # -- DDS -----------------------------------------------------------------------------
    def start(self) -> None:
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        from covis.drivers.px4.dds import in_writer_qos, out_reader_qos, participant

        msgs = _msgs()
        ns = self.cfg.namespace
        dp = participant(self.domain_id, self.dds_config)

        def writer(name: str, typ: type) -> Any:
            return DataWriter(dp, Topic(dp, msgs.px4_topic(ns, "in", name), typ),
                              qos=in_writer_qos())

        def reader(name: str, typ: type, tl: bool = False) -> Any:
            return DataReader(dp, Topic(dp, msgs.px4_topic(ns, "out", name), typ),
                              qos=out_reader_qos(tl))

        odom_type = (msgs.VehicleOdometry if self.cfg.odometry == "vehicle_odometry"
                     else msgs.VehicleLocalPosition)
        self._entities = {
            "participant": dp,
            "offboard": writer("offboard_control_mode", msgs.OffboardControlMode),
            "setpoint": writer("trajectory_setpoint", msgs.TrajectorySetpoint),
            "command": writer("vehicle_command", msgs.VehicleCommand),
            "odometry": reader(self.cfg.odometry, odom_type),
            "status": reader("vehicle_status", msgs.VehicleStatus, tl=True),
        }
        self._thread = threading.Thread(target=self._loop, name="px4-offboard", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop streaming (PX4's offboard-loss failsafe takes over); never disarms."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self._entities.clear()

    # -- stream --------------------------------------------------------------------------
    def _loop(self) -> None:
        period = 1.0 / self.cfg.setpoint_rate_hz
        next_t = time.monotonic()
        while not self._stop.is_set():
            try:
                self._poll_readers()
                self._publish_stream()
            except Exception as exc:  # the stream must not die silently
                self.error = exc
                log.error("%s: offboard stream stopped: %s", self.cfg.namespace, exc)
                return
            next_t += period
            delay = next_t - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            else:
                next_t = time.monotonic()

    def _publish_stream(self) -> None:
        msgs = _msgs()
        with self._lock:
            sp = self._setpoint
        use_pos = sp is None or sp.position_m is not None
        self._entities["offboard"].write(msgs.OffboardControlMode(
            timestamp=_now_us(), position=use_pos, velocity=not use_pos, acceleration=False,
            attitude=False, body_rate=False, thrust_and_torque=False, direct_actuator=False))
        self.stats.offboard_modes_sent += 1
        if self._stream_since is None:
            self._stream_since = time.monotonic()
        if sp is None:
            return
        pos = _NAN3 if sp.position_m is None else list(self.frame.to_ned(np.array(sp.position_m)))
        vel = (_NAN3 if sp.velocity_mps is None
               else list(self.frame.vec_to_ned(np.array(sp.velocity_mps))))
        yaw = math.nan if sp.yaw_rad is None else self.frame.yaw_to_ned(sp.yaw_rad)
        rate = math.nan if sp.yawspeed_radps is None else -sp.yawspeed_radps
        self._entities["setpoint"].write(msgs.TrajectorySetpoint(
            timestamp=_now_us(), position=[float(x) for x in pos],
            velocity=[float(x) for x in vel], acceleration=list(_NAN3), jerk=list(_NAN3),
            yaw=float(yaw), yawspeed=float(rate)))
        self.stats.setpoints_sent += 1

    def _poll_readers(self) -> None:
        msgs = _msgs()
        for status in self._entities["status"].take(N=10):
            if isinstance(status, msgs.VehicleStatus):      # not a dispose / unregister notice
                self._status = status
                self.stats.status_received += 1
        for m in self._entities["odometry"].take(N=100):
            if not hasattr(m, "timestamp_sample"):     # InvalidSample (writer gone)
                continue
            odo = self._convert_odometry(m)
            if odo is None:
                continue
            with self._lock:
                self._odom = odo
            self.stats.odometry_received += 1
            if self.on_odometry is not None:
                self.on_odometry(odo)

    def _convert_odometry(self, m: Any) -> Px4Odometry | None:
        t = time.time_ns()
        if self.cfg.odometry == "vehicle_odometry":
            msgs = _msgs()
            if m.pose_frame != msgs.POSE_FRAME_NED or not np.all(np.isfinite(m.position)):
                return None
            q = np.asarray(m.q, dtype=np.float64)
            if not np.all(np.isfinite(q)):
                return None
            vel = (self.frame.vec_to_team(np.asarray(m.velocity, float))
                   if m.velocity_frame == msgs.VELOCITY_FRAME_NED else np.full(3, np.nan))
            return Px4Odometry(t, self.frame.to_team(np.asarray(m.position, float)),
                               self.frame.quat_to_team_flu(q), vel, "vehicle_odometry")
        if not (m.xy_valid and m.z_valid):
            return None
        yaw_ned = float(m.heading)
        q_ned = np.array([math.cos(yaw_ned / 2), 0.0, 0.0, math.sin(yaw_ned / 2)])
        return Px4Odometry(t, self.frame.to_team(np.array([m.x, m.y, m.z], float)),
                           self.frame.quat_to_team_flu(q_ned),
                           self.frame.vec_to_team(np.array([m.vx, m.vy, m.vz], float)),
                           "vehicle_local_position")

    # -- public --------------------------------------------------------------------------
    def check(self) -> None:
        """Raise :class:`Px4Error` if the stream thread has died (PX4 then fails safe)."""
        if self.error is not None:
            raise Px4Error(f"{self.cfg.namespace}: offboard stream stopped: "
                           f"{type(self.error).__name__}: {self.error}")

    @property
    def odometry(self) -> Px4Odometry | None:
        with self._lock:
            return self._odom

    @property
    def nav_state(self) -> int | None:
        return None if self._status is None else int(self._status.nav_state)

    @property
    def arming_state(self) -> int | None:
        return None if self._status is None else int(self._status.arming_state)

    def set_setpoint(self, sp: TeamSetpoint) -> TeamSetpoint:
        """Clip to the limits (team frame) and stream it from the next cycle on."""
        odo = self.odometry
        safe = clip_setpoint(sp, self.limits, None if odo is None else odo.position_m)
        with self._lock:
            self._setpoint = safe
        return safe

    def hold_here(self) -> TeamSetpoint:
        odo = self.odometry
        if odo is None:
            raise Px4Error("no odometry yet: cannot hold position")
        from covis.rotations import wxyz_to_yaw

        return self.set_setpoint(TeamSetpoint(
            position_m=tuple(float(x) for x in odo.position_m),  # type: ignore[arg-type]
            yaw_rad=wxyz_to_yaw(odo.orientation_wxyz)))

    def _command(self, command: int, param1: float = 0.0, param2: float = 0.0) -> None:
        self._entities["command"].write(_msgs().VehicleCommand(
            timestamp=_now_us(), param1=float(param1), param2=float(param2), param3=0.0,
            param4=0.0, param5=0.0, param6=0.0, param7=0.0, command=command,
            target_system=self.cfg.system_id, target_component=self.cfg.component_id,
            source_system=self.cfg.system_id, source_component=self.cfg.component_id,
            confirmation=0, from_external=True))
        self.stats.commands_sent.append((time.monotonic(), command, float(param1)))

    def _wait(self, cond: Callable[[], bool], timeout_s: float, what: str,
              resend: Callable[[], None] | None = None) -> None:
        t_end = time.monotonic() + timeout_s
        next_resend = time.monotonic() + 1.0
        while not cond():
            self.check()
            if self._stop.is_set():
                raise Px4Error(f"{self.cfg.namespace}: stopped while waiting for {what}")
            if time.monotonic() > t_end:
                raise Px4Error(f"{self.cfg.namespace}: no {what} within {timeout_s:g} s")
            if resend is not None and time.monotonic() >= next_resend:
                resend()
                next_resend = time.monotonic() + 1.0
            time.sleep(0.01)

    def engage(self, timeout_s: float = 10.0) -> None:
        """Hold position, switch to offboard after ``pre_offboard_s`` of stream, arm only if
        allowed.  Raises :class:`Px4Error` naming what did not happen in time."""
        msgs = _msgs()
        odo_topic = msgs.px4_topic(self.cfg.namespace, "out", self.cfg.odometry)
        self._wait(lambda: self.odometry is not None, timeout_s,
                   f"odometry on {odo_topic} (is the uXRCE-DDS agent running, "
                   "the namespace and ROS_DOMAIN_ID right?)")
        odo = self.odometry
        assert odo is not None
        tol = self.cfg.engage_tolerance_m        # e.g. a MAV on its pad just below z min
        lo = np.asarray(self.limits.fence_min_m) - tol
        hi = np.asarray(self.limits.fence_max_m) + tol
        if np.any(odo.position_m < lo) or np.any(odo.position_m > hi):
            raise Px4Error(f"{self.cfg.namespace}: vehicle at {np.round(odo.position_m, 2)} "
                           "(team frame) is outside the geofence: not engaging offboard")
        if self._setpoint is None:
            self.hold_here()
        self._wait(lambda: self._stream_since is not None
                   and time.monotonic() - self._stream_since >= self.cfg.pre_offboard_s,
                   timeout_s + self.cfg.pre_offboard_s, "offboard stream")

        def set_offboard() -> None:
            self._command(msgs.VEHICLE_CMD_DO_SET_MODE, msgs.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                          msgs.PX4_CUSTOM_MAIN_MODE_OFFBOARD)

        set_offboard()
        self._wait(lambda: self.nav_state == msgs.NAVIGATION_STATE_OFFBOARD, timeout_s,
                   "switch to offboard (VehicleStatus.nav_state 14)", resend=set_offboard)
        if not self.allow_arm:
            log.warning("%s: offboard engaged; not arming (no --allow-arm): arm from the RC "
                        "or ground station", self.cfg.namespace)
            return

        def arm() -> None:
            self._command(msgs.VEHICLE_CMD_COMPONENT_ARM_DISARM, 1.0)

        arm()
        self._wait(lambda: self.arming_state == msgs.ARMING_STATE_ARMED, timeout_s,
                   "arming (VehicleStatus.arming_state 2)", resend=arm)
