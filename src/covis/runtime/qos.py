"""QoS profiles that ROS 2 nodes match (rclcpp's named profiles, as rmw_cyclonedds maps them).

=================  ============  ===============  ==============  ===============================
profile            reliability   durability       history         ROS 2 equivalent
=================  ============  ===============  ==============  ===============================
``SENSOR``         best effort   volatile         keep last 5     ``rclcpp::SensorDataQoS``
``RELIABLE``       reliable      volatile         keep last 10    ``rclcpp::QoS(10)`` (default)
``RELIABLE_DEEP``  reliable      volatile         keep last 1000  ``rclcpp::QoS(1000)``
``LATCHED``        reliable      transient local  keep last 1     ``QoS(1).transient_local()``
``LATCHED_DEEP``   reliable      transient local  keep last 256   ``QoS(256).transient_local()``
``CLOCK``          best effort   volatile         keep last 1     ``rclcpp::ClockQoS``
``RECORD``         best effort   volatile         keep last 1000  (readers of record / echo)
=================  ============  ===============  ==============  ===============================

A reliable reader matches a reliable writer only; a best-effort reader matches both, so
``covis echo`` / ``covis record`` subscribe best effort unless told otherwise (as
``ros2 topic echo`` does for sensor data).  Every profile pins the data representation to
XCDR1 (plain CDR), the only one ROS 2 Humble speaks.  Under ``covis team up`` (lock-step on
simulation time) the sensor streams and ``/clock`` use ``RELIABLE_DEEP`` so no message of a
simulated epoch is lost.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Any

__all__ = ["QosProfile", "qos_for"]


class QosProfile(StrEnum):
    SENSOR = "sensor"
    RELIABLE = "reliable"
    RELIABLE_DEEP = "reliable_deep"
    LATCHED = "latched"
    LATCHED_DEEP = "latched_deep"
    CLOCK = "clock"
    RECORD = "record"


def qos_for(profile: QosProfile) -> Any:
    """The ``cyclonedds.qos.Qos`` of a reader or writer with this profile."""
    from cyclonedds.qos import Policy, Qos
    from cyclonedds.util import duration

    reliable = Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100))
    table: dict[QosProfile, tuple[Any, Any, Any]] = {
        QosProfile.SENSOR: (Policy.Reliability.BestEffort, Policy.Durability.Volatile,
                            Policy.History.KeepLast(5)),
        QosProfile.RELIABLE: (reliable, Policy.Durability.Volatile, Policy.History.KeepLast(10)),
        QosProfile.RELIABLE_DEEP: (reliable, Policy.Durability.Volatile,
                                   Policy.History.KeepLast(1000)),
        QosProfile.LATCHED: (reliable, Policy.Durability.TransientLocal,
                             Policy.History.KeepLast(1)),
        QosProfile.LATCHED_DEEP: (reliable, Policy.Durability.TransientLocal,
                                  Policy.History.KeepLast(256)),
        QosProfile.CLOCK: (Policy.Reliability.BestEffort, Policy.Durability.Volatile,
                           Policy.History.KeepLast(1)),
        QosProfile.RECORD: (Policy.Reliability.BestEffort, Policy.Durability.Volatile,
                            Policy.History.KeepLast(1000)),
    }
    rel, dur, hist = table[QosProfile(profile)]
    extra: list[Any] = []
    if profile == QosProfile.LATCHED_DEEP:
        # Cyclone keeps transient-local samples for late readers by the durability
        # service's history (default: keep last 1), not by the writer's history
        extra.append(Policy.DurabilityService(cleanup_delay=0, history=hist,
                                              max_samples=-1, max_instances=-1,
                                              max_samples_per_instance=-1))
    return Qos(rel, dur, hist, *extra,
               Policy.DataRepresentation(use_cdrv0_representation=True))
