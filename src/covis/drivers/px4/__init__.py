"""PX4 over uXRCE-DDS (px4_msgs of PX4 v1.16 on Cyclone DDS): offboard setpoints in, odometry out.

``frames`` (ENU/NED, limits) and ``setpoints`` are pure; ``msgs``, ``dds`` and ``offboard``
need the ``dds`` extra (cyclonedds), imported when used.
"""

from __future__ import annotations

from covis.drivers.px4.frames import LocalFrame, SetpointLimits, TeamSetpoint, clip_setpoint

__all__ = ["LocalFrame", "SetpointLimits", "TeamSetpoint", "clip_setpoint"]
