"""Which ground cells a lidar can see: FoV sweep and 2.5D shadows on an elevation map.

A ground cell is *expected visible* from a sensor when it lies inside the sensor's swept
field of view (horizontal sector, vertical FoV near-field cut, maximum range) and the
straight ray from the sensor to the cell's ground point passes above every occupied
cell in between (the obstacle heights are the map's per-cell maxima).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from covis.errors import ReconstructionError
from covis.reconstruction.elevation import ElevationMap

__all__ = ["SensorView", "expected_visibility", "fov_mask", "points_in_fov", "shadow_mask"]


@dataclass(frozen=True)
class SensorView:
    """A lidar pose with the yaw range it swept during the scan (level mount, z up).

    The horizontal sector seen is ``[yaw_min_rad - fov_h_rad/2, yaw_max_rad + fov_h_rad/2]``;
    the defaults describe an omnidirectional sensor with unlimited range.
    """

    origin_xyz: np.ndarray
    yaw_min_rad: float = 0.0
    yaw_max_rad: float = 0.0
    fov_h_rad: float = 2.0 * np.pi
    fov_v_rad: float = np.pi
    max_range_m: float = np.inf

    def __post_init__(self) -> None:
        origin = np.asarray(self.origin_xyz, dtype=np.float64).reshape(-1)
        if origin.size != 3 or not np.all(np.isfinite(origin)):
            raise ReconstructionError(f"sensor origin_xyz must be 3 finite values, got {origin}")
        if self.yaw_max_rad < self.yaw_min_rad:
            raise ReconstructionError(
                f"yaw_max_rad ({self.yaw_max_rad}) < yaw_min_rad ({self.yaw_min_rad})"
            )
        if not (self.fov_h_rad > 0 and 0 < self.fov_v_rad <= np.pi and self.max_range_m > 0):
            raise ReconstructionError("sensor fov_h_rad, fov_v_rad, max_range_m must be positive")
        object.__setattr__(self, "origin_xyz", origin)

    def near_blind_radius_m(self, ground_z: float = 0.0) -> float:
        """Ground distance below which the level sensor's vertical FoV misses the ground."""
        h = self.origin_xyz[2] - ground_z
        half_v = self.fov_v_rad / 2.0
        if h <= 0 or half_v >= np.pi / 2:
            return 0.0
        return float(h / np.tan(half_v))


def points_in_fov(points_sensor_xyz: np.ndarray, fov_h_rad: float, fov_v_rad: float
                  ) -> np.ndarray:
    """(n,) bool: points inside a rectangular azimuth / elevation field of view.

    Sensor frame: x forward, y left, z up. A point is inside when its azimuth
    ``atan2(y, x)`` is within ``fov_h_rad / 2`` of 0 and its elevation
    ``atan2(z, hypot(x, y))`` within ``fov_v_rad / 2`` (``fov_h_rad >= 2 pi``: all
    azimuths). The sensor's origin itself is outside.
    """
    p = np.atleast_2d(np.asarray(points_sensor_xyz, dtype=np.float64))
    az = np.arctan2(p[:, 1], p[:, 0])
    el = np.arctan2(p[:, 2], np.hypot(p[:, 0], p[:, 1]))
    return np.asarray((np.abs(az) <= fov_h_rad / 2) & (np.abs(el) <= fov_v_rad / 2)
                      & np.any(p != 0.0, axis=1))


def fov_mask(emap: ElevationMap, sensor: SensorView) -> np.ndarray:
    """Cells whose ground point lies inside the sensor's swept FoV and range (bool).

    The yaw sweep ``[yaw_min_rad, yaw_max_rad]`` of a level sensor covers one field of
    view ``fov_h_rad + yaw_max_rad - yaw_min_rad`` wide about the middle heading:
    :func:`points_in_fov` of the ground points in that frame.
    """
    X, Y = emap.cell_centers()
    dx = X - sensor.origin_xyz[0]
    dy = Y - sensor.origin_xyz[1]
    h = sensor.origin_xyz[2] - emap.ground_z
    in_range = np.hypot(np.hypot(dx, dy), h) <= sensor.max_range_m
    yaw_mid = 0.5 * (sensor.yaw_min_rad + sensor.yaw_max_rad)
    c, s = np.cos(yaw_mid), np.sin(yaw_mid)
    ground_sensor = np.column_stack(((c * dx + s * dy).ravel(), (c * dy - s * dx).ravel(),
                                     np.full(dx.size, -h)))
    span = sensor.yaw_max_rad - sensor.yaw_min_rad + sensor.fov_h_rad
    in_fov = points_in_fov(ground_sensor, span, sensor.fov_v_rad).reshape(emap.shape)
    return np.asarray(in_range & in_fov, dtype=bool)


def shadow_mask(
    emap: ElevationMap,
    origin_xyz: np.ndarray,
    *,
    where: np.ndarray | None = None,
    step_cells: float = 0.5,
    chunk_samples: int = 2_000_000,
) -> np.ndarray:
    """Cells whose ground point is hidden from ``origin_xyz`` by an occupied cell (bool).

    For every cell, the segment from the sensor to the cell centre at ground height is
    sampled every ``step_cells`` cells; the cell is shadowed when a sample lies in an
    occupied cell (other than the target) whose height is at or above the ray there.
    ``where`` (bool, map shape) restricts the test to those cells (others stay False).
    """
    origin = np.asarray(origin_xyz, dtype=np.float64).reshape(3)
    blocker = np.where(emap.occupied, emap.height_m, -np.inf).ravel()
    shadow = np.zeros(emap.shape, dtype=bool).ravel()
    if not np.any(emap.occupied):
        return shadow.reshape(emap.shape)
    X, Y = emap.cell_centers()
    targets = np.column_stack((X.ravel(), Y.ravel()))
    dist = np.hypot(targets[:, 0] - origin[0], targets[:, 1] - origin[1])
    step = step_cells * emap.cell_m
    todo = ~emap.occupied.ravel() & (dist > emap.cell_m)
    if where is not None:
        todo &= np.asarray(where, dtype=bool).ravel()
    cand = np.flatnonzero(todo)
    if cand.size == 0:
        return shadow.reshape(emap.shape)
    n_steps = int(np.ceil(dist[cand].max() / step))
    sample_d = (np.arange(n_steps) + 0.5) * step
    chunk = max(1, chunk_samples // max(n_steps, 1))
    g = emap.ground_z
    for s in range(0, cand.size, chunk):
        idx = cand[s : s + chunk]
        D = dist[idx][:, None]
        f = sample_d[None, :] / D                        # fraction along the ray
        valid = sample_d[None, :] < D - 0.5 * emap.cell_m  # stop before the target cell
        px = origin[0] + f * (targets[idx, 0:1] - origin[0])
        py = origin[1] + f * (targets[idx, 1:2] - origin[1])
        ix = np.floor((px - emap.origin_xy[0]) / emap.cell_m).astype(np.int64)
        iy = np.floor((py - emap.origin_xy[1]) / emap.cell_m).astype(np.int64)
        valid &= (ix >= 0) & (ix < emap.shape[0]) & (iy >= 0) & (iy < emap.shape[1])
        flat = np.where(valid, ix * emap.shape[1] + iy, 0)
        ray_z = origin[2] + f * (g - origin[2])          # height of the ray above that sample
        blocked = valid & (blocker[flat] >= ray_z)
        shadow[idx] = blocked.any(axis=1)
    return shadow.reshape(emap.shape)


def expected_visibility(emap: ElevationMap, sensors: Sequence[SensorView]) -> np.ndarray:
    """Cells expected visible from at least one sensor: in its FoV and not shadowed."""
    visible = np.zeros(emap.shape, dtype=bool)
    for sensor in sensors:
        in_fov = fov_mask(emap, sensor)
        if np.any(in_fov):
            visible |= in_fov & ~shadow_mask(emap, sensor.origin_xyz, where=in_fov)
    return visible
