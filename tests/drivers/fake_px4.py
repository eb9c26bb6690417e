"""A fake PX4 on loopback DDS (test helper): what the uXRCE-DDS agent exposes of a vehicle.

It subscribes ``fmu/in/{offboard_control_mode, trajectory_setpoint, vehicle_command}`` (best
effort, volatile, as PX4's bridge does) and records every sample with its arrival time; it
publishes ``fmu/out/vehicle_odometry`` (50 Hz), ``fmu/out/vehicle_local_position`` and
``fmu/out/vehicle_status_v1`` (best effort, transient local).  Like PX4 it accepts the switch to
offboard only while ``OffboardControlMode`` has arrived at more than 2 Hz over the last second,
and arms on COMPONENT_ARM_DISARM.  The vehicle itself is a point that moves toward the position
setpoint at 1 m/s (NED).
"""

from __future__ import annotations

import math
import re
import threading
import time

import numpy as np
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

from covis.drivers.px4 import msgs
from covis.drivers.px4.dds import participant, px4_in_reader_qos, px4_out_writer_qos


def _zeros(cls: type) -> dict[str, object]:
    """Every field of an IDL struct at zero (False, 0, 0.0, zero-filled arrays)."""
    out: dict[str, object] = {}
    for name, f in cls.__dataclass_fields__.items():  # type: ignore[attr-defined]
        t = str(f.type)
        if f.type is bool:
            out[name] = False
        elif "array[" in t:
            out[name] = [0.0] * int(re.search(r"array\[\w+, (\d+)\]", t).group(1))  # type: ignore[union-attr]
        elif "float" in t:
            out[name] = 0.0
        else:
            out[name] = 0
    return out


def _status(nav_state: int, arming_state: int) -> msgs.VehicleStatus:
    fields = _zeros(msgs.VehicleStatus)
    fields.update(timestamp=int(time.time() * 1e6), nav_state=nav_state,
                  arming_state=arming_state, nav_state_user_intention=nav_state,
                  system_id=1, component_id=1, pre_flight_checks_pass=True)
    return msgs.VehicleStatus(**fields)


class FakePx4:
    def __init__(self, namespace: str, domain_id: int, dds_config: str,
                 start_ned: tuple[float, float, float] = (0.0, 0.0, -1.0),
                 heading_ned_rad: float = 0.0) -> None:
        self.ns = namespace
        dp = participant(domain_id, dds_config)
        self._dp = dp

        def reader(name: str, typ: type) -> DataReader:
            return DataReader(dp, Topic(dp, msgs.px4_topic(namespace, "in", name), typ),
                              qos=px4_in_reader_qos())

        def writer(name: str, typ: type) -> DataWriter:
            return DataWriter(dp, Topic(dp, msgs.px4_topic(namespace, "out", name), typ),
                              qos=px4_out_writer_qos())

        self._r_ocm = reader("offboard_control_mode", msgs.OffboardControlMode)
        self._r_sp = reader("trajectory_setpoint", msgs.TrajectorySetpoint)
        self._r_cmd = reader("vehicle_command", msgs.VehicleCommand)
        self._w_odom = writer("vehicle_odometry", msgs.VehicleOdometry)
        self._w_lpos = writer("vehicle_local_position", msgs.VehicleLocalPosition)
        self._w_status = writer("vehicle_status", msgs.VehicleStatus)
        self.ocm: list[tuple[float, msgs.OffboardControlMode]] = []
        self.setpoints: list[tuple[float, msgs.TrajectorySetpoint]] = []
        self.commands: list[tuple[float, msgs.VehicleCommand]] = []
        self.events: list[tuple[float, str]] = []
        self.nav_state = msgs.NAVIGATION_STATE_POSCTL
        self.arming_state = msgs.ARMING_STATE_DISARMED
        self.pos_ned = np.array(start_ned, dtype=float)
        self.heading = heading_ned_rad
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def start(self) -> FakePx4:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def _stream_ok(self, now: float) -> bool:
        return sum(1 for t, _ in self.ocm if now - t <= 1.0) > 2

    def _loop(self) -> None:
        last = time.monotonic()
        next_status = last
        while not self._stop.is_set():
            now = time.monotonic()
            self.ocm += [(now, m) for m in self._r_ocm.take(N=100)
                         if isinstance(m, msgs.OffboardControlMode)]
            self.setpoints += [(now, m) for m in self._r_sp.take(N=100)
                               if isinstance(m, msgs.TrajectorySetpoint)]
            for cmd in self._r_cmd.take(N=10):
                if not isinstance(cmd, msgs.VehicleCommand):
                    continue
                self.commands.append((now, cmd))
                self._handle(now, cmd)
            if self.nav_state == msgs.NAVIGATION_STATE_OFFBOARD and not self._stream_ok(now):
                self.nav_state = msgs.NAVIGATION_STATE_AUTO_LOITER     # offboard loss failsafe
                self.events.append((now, "offboard lost"))
            self._move(now - last)
            last = now
            self._publish_odometry()
            if now >= next_status:
                self._w_status.write(_status(self.nav_state, self.arming_state))
                next_status = now + 0.1
            self._stop.wait(0.02)

    def _handle(self, now: float, cmd: msgs.VehicleCommand) -> None:
        if cmd.command == msgs.VEHICLE_CMD_DO_SET_MODE and cmd.param2 == 6.0:
            if self._stream_ok(now):
                self.nav_state = msgs.NAVIGATION_STATE_OFFBOARD
                self.events.append((now, "offboard"))
            else:
                self.events.append((now, "offboard rejected"))
        elif cmd.command == msgs.VEHICLE_CMD_COMPONENT_ARM_DISARM and cmd.param1 == 1.0:
            self.arming_state = msgs.ARMING_STATE_ARMED
            self.events.append((now, "armed"))
        self._w_status.write(_status(self.nav_state, self.arming_state))

    def _move(self, dt: float) -> None:
        if self.nav_state != msgs.NAVIGATION_STATE_OFFBOARD or not self.setpoints:
            return
        target = np.asarray(self.setpoints[-1][1].position, dtype=float)
        if not np.all(np.isfinite(target)):
            return
        d = target - self.pos_ned
        n = float(np.linalg.norm(d))
        step = min(n, 1.0 * dt)
        if n > 0:
            self.pos_ned = self.pos_ned + d / n * step

    def _publish_odometry(self) -> None:
        t = int(time.time() * 1e6)
        q = [math.cos(self.heading / 2), 0.0, 0.0, math.sin(self.heading / 2)]
        p = [float(x) for x in self.pos_ned]
        self._w_odom.write(msgs.VehicleOdometry(
            timestamp=t, timestamp_sample=t, pose_frame=msgs.POSE_FRAME_NED, position=p, q=q,
            velocity_frame=msgs.VELOCITY_FRAME_NED, velocity=[0.0, 0.0, 0.0],
            angular_velocity=[0.0, 0.0, 0.0], position_variance=[0.01] * 3,
            orientation_variance=[0.01] * 3, velocity_variance=[0.01] * 3, reset_counter=0,
            quality=0))
        fields = _zeros(msgs.VehicleLocalPosition)
        fields.update(timestamp=t, timestamp_sample=t, xy_valid=True, z_valid=True,
                      v_xy_valid=True, v_z_valid=True, x=p[0], y=p[1], z=p[2],
                      heading=self.heading)
        self._w_lpos.write(msgs.VehicleLocalPosition(**fields))
