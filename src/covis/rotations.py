"""Rotations shared by every package: unit quaternions in (w, x, y, z) order, yaw about +z.

One implementation for the estimators, the simulator, the mission and the writers.
"""

from __future__ import annotations

import math
from typing import overload

import numpy as np

__all__ = ["quat_mul_wxyz", "wrap_angle", "wxyz_to_matrix", "wxyz_to_yaw", "yaw_to_wxyz"]


def yaw_to_wxyz(yaw_rad: float) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation by ``yaw_rad`` about +z."""
    return np.array([math.cos(yaw_rad / 2.0), 0.0, 0.0, math.sin(yaw_rad / 2.0)])


def quat_mul_wxyz(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of two quaternions (w, x, y, z)."""
    w1, x1, y1, z1 = np.asarray(a, dtype=np.float64).reshape(4)
    w2, x2, y2, z2 = np.asarray(b, dtype=np.float64).reshape(4)
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                     w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                     w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def wxyz_to_matrix(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrix of a (not necessarily unit) quaternion (w, x, y, z)."""
    q = np.asarray(q_wxyz, dtype=np.float64).reshape(4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def wxyz_to_yaw(q_wxyz: np.ndarray) -> float:
    """Heading of the rotated body x axis about world +z, rad (scale-free in q)."""
    R = wxyz_to_matrix(q_wxyz)
    return math.atan2(R[1, 0], R[0, 0])


@overload
def wrap_angle(a: float) -> float: ...
@overload
def wrap_angle(a: np.ndarray) -> np.ndarray: ...
def wrap_angle(a: float | np.ndarray) -> float | np.ndarray:
    """Angle(s) wrapped to ``[-pi, pi)``: ``(a + pi) mod 2 pi - pi`` (a float stays a float)."""
    if isinstance(a, np.ndarray):
        return np.asarray((a.astype(np.float64) + np.pi) % (2.0 * np.pi) - np.pi)
    return (float(a) + math.pi) % (2.0 * math.pi) - math.pi
