"""Driver streams on the covis DDS bus (:mod:`covis.runtime`): ranges and odometry out, the
team's setpoints in.

- :class:`BusRangePublisher` (a :class:`~covis.drivers.uwb.driver.RangeSink`): each range as
  ``sensor_msgs/Range`` on ``/uwb/tof/n_{node}/n_{peer}/distance``, stamp = receive time.
- :class:`BusOdometryPublisher`: a MAV's PX4 odometry as ``nav_msgs/Odometry`` on
  ``/{robot}/odom``.
- :class:`BusSetpointSource` (a :class:`~covis.drivers.px4.setpoints.SetpointSource`): the
  latest ``geometry_msgs/PoseStamped`` on ``/{robot}/cmd`` (team frame) as a position + yaw
  setpoint.

Topic names, types and QoS are the runtime's (``docs/runtime.md``); this module only adapts.
"""

from __future__ import annotations

import threading
from typing import Any

from covis.drivers.errors import DriverError
from covis.drivers.px4.frames import TeamSetpoint
from covis.drivers.px4.offboard import Px4Odometry
from covis.drivers.uwb.driver import RangeSample
from covis.rotations import wxyz_to_yaw

__all__ = ["BusOdometryPublisher", "BusRangePublisher", "BusSetpointSource", "open_bus"]


def _runtime() -> Any:
    try:
        import covis.runtime.bus as bus
        import covis.runtime.convert as convert
        import covis.runtime.msgs as msgs
        import covis.runtime.qos as qos
    except ImportError:
        raise DriverError("publishing on the bus needs the covis DDS runtime (covis.runtime) "
                          "and cyclonedds: pip install 'covis[dds]'") from None
    return bus, convert, msgs, qos


def open_bus(network: str = "default", *, domain_id: int | None = None,
             partition: str | None = None) -> Any:
    """A :class:`covis.runtime.bus.Bus` (domain: ``domain_id``, else ``ROS_DOMAIN_ID``)."""
    bus, _, _, _ = _runtime()
    kw: dict[str, Any] = {"network": network, "partition": partition}
    if domain_id is not None:
        kw["domain_id"] = domain_id
    return bus.Bus(bus.BusConfig(**kw))


class BusRangePublisher:
    def __init__(self, bus: Any, *, max_range_m: float = 100.0) -> None:
        _, self._convert, self._msgs, self._qos = _runtime()
        self._bus = bus
        self.max_range_m = max_range_m
        self._writers: dict[str, Any] = {}

    def write_range(self, sample: RangeSample) -> None:
        topic = sample.topic
        w = self._writers.get(topic)
        if w is None:
            w = self._bus.writer(topic, self._msgs.Range, self._qos.QosProfile.SENSOR)
            self._writers[topic] = w
        w.write(self._convert.range_msg(sample.node, sample.peer, sample.distance_m,
                                        sample.t_receive_ns,
                                        max_range_m=self.max_range_m))


class BusOdometryPublisher:
    def __init__(self, bus: Any, robot: str) -> None:
        _, self._convert, self._msgs, self._qos = _runtime()
        self.robot = robot
        self._writer = bus.writer(f"/{robot}/odom", self._msgs.Odometry,
                                  self._qos.QosProfile.SENSOR)

    def __call__(self, odo: Px4Odometry) -> None:
        self._writer.write(self._convert.odom_msg(self.robot, odo.t_receive_ns,
                                                  odo.position_m, odo.orientation_wxyz))


class BusSetpointSource:
    """Latest ``/{robot}/cmd`` pose as a setpoint; ``poll()`` takes what arrived."""

    def __init__(self, bus: Any, robot: str) -> None:
        _, self._convert, self._msgs, self._qos = _runtime()
        self._reader = bus.reader(f"/{robot}/cmd", self._msgs.PoseStamped,
                                  self._qos.QosProfile.RELIABLE)
        self._lock = threading.Lock()
        self._latest: TeamSetpoint | None = None
        self.rejected = 0

    def poll(self) -> None:
        for rec in self._reader.take():
            try:
                p, q = self._convert.pose_from_odom(rec.msg)
            except self._convert.MessageError:
                self.rejected += 1
                continue
            sp = TeamSetpoint(position_m=(float(p[0]), float(p[1]), float(p[2])),
                              yaw_rad=wxyz_to_yaw(q))
            with self._lock:
                self._latest = sp

    def setpoint_at(self, t_s: float) -> TeamSetpoint | None:
        self.poll()
        with self._lock:
            return self._latest
