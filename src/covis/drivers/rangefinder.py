"""The range finder's mount applied: a downward range reading -> the height of the base.

``sensor_msgs/Range`` measures along the x axis of its frame (the radiation's direction),
so a range finder looking straight down from the base origin has ``T_base_sensor`` =
pitch +pi/2 (:data:`STRAIGHT_DOWN`, the config's default).  With the sensor at ``t``
(base frame), its beam along ``d`` = the sensor's x axis, the base attitude ``R_wb``
(gravity-aligned world frame, z up) and a return from a horizontal surface, the reading
``r`` puts the surface ``-(R_wb (t + r d))_z`` below the base origin: that is the height
:func:`base_height_m` returns (a level MAV with a straight-down sensor: ``h = r``; a
sensor 5 cm below the base: ``h = r + 0.05``; a beam tilted by ``a``: ``h = r cos a``).
"""

from __future__ import annotations

import math

import numpy as np

from covis.rotations import wxyz_to_matrix

__all__ = ["MAX_BEAM_TILT_RAD", "STRAIGHT_DOWN_RPY_RAD", "base_height_m", "beam_tilt_rad",
           "is_straight_down"]

STRAIGHT_DOWN_RPY_RAD = (0.0, math.pi / 2, 0.0)
"""Roll, pitch, yaw of a range finder whose beam (its x axis) points straight down."""

MAX_BEAM_TILT_RAD = math.radians(60.0)
"""A downward range finder's beam may point at most this far from straight down."""


def beam_tilt_rad(T_base_sensor: np.ndarray) -> float:
    """Angle between the beam (the sensor frame's x axis) and the base's -z axis."""
    d = np.asarray(T_base_sensor, dtype=np.float64)[:3, 0]
    return math.acos(float(np.clip(-d[2] / np.linalg.norm(d), -1.0, 1.0)))


def is_straight_down(T_base_sensor: np.ndarray, *, tol: float = 1e-4) -> bool:
    """The sensor sits at the base origin and its beam points straight down (the reading
    already is the base's height)."""
    T = np.asarray(T_base_sensor, dtype=np.float64)
    return bool(np.all(np.abs(T[:3, 3]) <= tol) and beam_tilt_rad(T) <= tol)


def base_height_m(range_m: float, T_base_sensor: np.ndarray,
                  orientation_wxyz: np.ndarray | None = None) -> float:
    """Height of the base origin above the (horizontal) surface the beam hit.

    ``orientation_wxyz``: the base's attitude in a gravity-aligned world frame (its
    odometry); None: level.  Only roll and pitch matter (yaw does not change a height).
    """
    T = np.asarray(T_base_sensor, dtype=np.float64)
    p_base = T[:3, 3] + float(range_m) * T[:3, 0]      # the return, in the base frame
    R_wb = (np.eye(3) if orientation_wxyz is None
            else wxyz_to_matrix(np.asarray(orientation_wxyz, dtype=np.float64)))
    return float(-(R_wb @ p_base)[2])
