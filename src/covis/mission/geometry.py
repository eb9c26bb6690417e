"""Small geometric helpers of the mission: poses to matrices.

The obstacle helpers (``ObstacleBox``, ``obstacles_from_map``, ``fill_small_obstacles``,
``reachable_region``) live in :mod:`covis.reconstruction.obstacles` and
``constrained_translation`` in :mod:`covis.reconstruction.merge` (one algorithm per job,
shared with the blind-spot search and the cloud refinement); they are re-exported here.
"""

from __future__ import annotations

import math

import numpy as np

from covis.planning.visibility import segments_blocked
from covis.reconstruction.merge import constrained_translation
from covis.reconstruction.obstacles import (
    ObstacleBox,
    fill_small_obstacles,
    obstacles_from_map,
    reachable_region,
)
from covis.rotations import wxyz_to_matrix as quat_wxyz_to_R
from covis.rotations import wxyz_to_yaw as yaw_from_wxyz
from covis.rotations import yaw_to_wxyz

__all__ = [
    "ObstacleBox",
    "T_from_pose",
    "T_from_xy_yaw",
    "blocked_pairs",
    "constrained_translation",
    "fill_small_obstacles",
    "obstacles_from_map",
    "quat_wxyz_to_R",
    "reachable_region",
    "yaw_from_wxyz",
    "yaw_to_wxyz",
]


def T_from_pose(position_xyz: np.ndarray, orientation_wxyz: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = quat_wxyz_to_R(orientation_wxyz)
    T[:3, 3] = np.asarray(position_xyz, dtype=np.float64).reshape(3)
    return T


def T_from_xy_yaw(x: float, y: float, z: float, yaw_rad: float) -> np.ndarray:
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = (x, y, z)
    return T


def blocked_pairs(pairs: list[tuple[str, str]], positions_xyz: dict[str, np.ndarray],
                  obstacles: tuple[ObstacleBox, ...]) -> np.ndarray:
    """(n,) bool: the straight path between the two nodes of each pair passes through a
    mapped obstacle box (a pair with a node of unknown position: False)."""
    known = [i for i, (a, b) in enumerate(pairs) if a in positions_xyz and b in positions_xyz]
    out = np.zeros(len(pairs), dtype=bool)
    if not known or not obstacles:
        return out
    A = np.array([positions_xyz[pairs[i][0]] for i in known], dtype=np.float64)
    B = np.array([positions_xyz[pairs[i][1]] for i in known], dtype=np.float64)
    lo = np.array([o.min_xyz for o in obstacles], dtype=np.float64)
    hi = np.array([o.max_xyz for o in obstacles], dtype=np.float64)
    out[known] = segments_blocked(A, B, lo, hi)
    return out
