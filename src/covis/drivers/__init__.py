"""Drivers for real hardware: UWB modules over a serial port, PX4 over uXRCE-DDS, and the
topic/extrinsics map of existing ROS 2 sensor drivers (lidar, depth camera, VIO, range finder).

- :mod:`covis.drivers.uwb`    DWM1001 shell (``lec``), DWM1001 TLV (``dwm_loc_get``) and
  configurable line-pattern firmwares -> :class:`RangeReading` -> sinks (MCAP, bus)
- :mod:`covis.drivers.px4`    px4_msgs (PX4 v1.16) over Cyclone DDS: offboard setpoints,
  mode switch and (only when allowed) arming, odometry out
- :mod:`covis.drivers.config` the hardware team config (``configs/hardware/``)

pyserial (``hardware`` extra) and cyclonedds (``dds`` extra) are imported lazily, inside the
adapter that needs them.
"""

from __future__ import annotations

from covis.drivers.errors import DriverError, Px4Error, UwbError, UwbNoDataError

__all__ = ["DriverError", "Px4Error", "UwbError", "UwbNoDataError"]
