"""Elevation occupancy map: a 2.5D grid built from world-frame points (z up).

Grid convention: arrays are indexed ``[ix, iy]``; cell ``(ix, iy)`` covers
``[x0 + ix*cell_m, x0 + (ix+1)*cell_m) x [y0 + iy*cell_m, y0 + (iy+1)*cell_m)`` with
``(x0, y0) = origin_xy``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from covis.errors import ReconstructionError
from covis.reconstruction.geometry import as_points

__all__ = ["ElevationMap", "elevation_map"]


@dataclass(frozen=True, eq=False)
class ElevationMap:
    """Per-cell statistics of a point cloud on a regular xy grid.

    ``height_m``: highest point per cell (nan = no point). ``count``: points per cell.
    ``ground_observed``: a return within ``ground_tol_m`` of the ground plane fell in it.
    ``occupied``: the highest point is more than ``obstacle_height_m`` above the ground,
    unless the cell is ``floating``: its ground was observed and nothing lies in the band
    between ``ground_tol_m`` and ``overhang_clearance_m`` above it (a hovering MAV seen
    by the lidar, a branch): the ground under it is visible, so it blocks nothing below.
    """

    origin_xy: np.ndarray
    cell_m: float
    shape: tuple[int, int]
    height_m: np.ndarray = field(repr=False)
    count: np.ndarray = field(repr=False)
    ground_observed: np.ndarray = field(repr=False)
    occupied: np.ndarray = field(repr=False)
    ground_z: float = 0.0
    obstacle_height_m: float = 0.3
    ground_tol_m: float = 0.1
    floating: np.ndarray | None = field(default=None, repr=False)

    @property
    def observed(self) -> np.ndarray:
        """Cells with at least one point (bool, ``shape``)."""
        return self.count > 0

    @property
    def bounds_xy(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the grid."""
        x0, y0 = (float(v) for v in self.origin_xy)
        return x0, y0, x0 + self.shape[0] * self.cell_m, y0 + self.shape[1] * self.cell_m

    def cell_centers(self) -> tuple[np.ndarray, np.ndarray]:
        """(X, Y) arrays of shape ``shape`` with the centre of every cell."""
        xs = self.origin_xy[0] + (np.arange(self.shape[0]) + 0.5) * self.cell_m
        ys = self.origin_xy[1] + (np.arange(self.shape[1]) + 0.5) * self.cell_m
        X, Y = np.meshgrid(xs, ys, indexing="ij")
        return X, Y

    def cell_index(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ix, iy, inside) for points ``xy`` (n, 2); ix/iy are clipped where outside."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        ij = np.floor((xy - self.origin_xy) / self.cell_m).astype(np.int64)
        inside = (
            (ij[:, 0] >= 0) & (ij[:, 0] < self.shape[0]) & (ij[:, 1] >= 0) & (ij[:, 1] < self.shape[1])
        )
        ix = np.clip(ij[:, 0], 0, self.shape[0] - 1)
        iy = np.clip(ij[:, 1], 0, self.shape[1] - 1)
        return ix, iy, inside


def _parse_bounds(bounds_xy: Sequence[float] | np.ndarray) -> tuple[float, float, float, float]:
    b = np.asarray(bounds_xy, dtype=np.float64).reshape(-1)
    if b.size != 4 or not np.all(np.isfinite(b)) or b[2] <= b[0] or b[3] <= b[1]:
        raise ReconstructionError(
            f"bounds_xy must be (xmin, ymin, xmax, ymax) with max > min, got {list(b)}"
        )
    return float(b[0]), float(b[1]), float(b[2]), float(b[3])


def elevation_map(
    points_world: np.ndarray,
    *,
    cell_m: float,
    bounds_xy: Sequence[float] | np.ndarray,
    ground_z: float = 0.0,
    obstacle_height_m: float = 0.3,
    ground_tol_m: float = 0.1,
    overhang_clearance_m: float | None = 0.5,
) -> ElevationMap:
    """Bin world points (z up) into an elevation occupancy grid over ``bounds_xy``.

    ``bounds_xy = (xmin, ymin, xmax, ymax)``; points outside are ignored. The grid has
    ``ceil(extent / cell_m)`` cells per axis starting at (xmin, ymin).
    ``overhang_clearance_m=None`` disables the floating-cell rule (see ElevationMap).
    """
    if not cell_m > 0:
        raise ReconstructionError(f"cell_m must be positive, got {cell_m}")
    xmin, ymin, xmax, ymax = _parse_bounds(bounds_xy)
    pts = as_points(points_world, "points_world")
    shape = (int(np.ceil((xmax - xmin) / cell_m - 1e-9)), int(np.ceil((ymax - ymin) / cell_m - 1e-9)))
    origin = np.array([xmin, ymin])
    # Which cell each point falls in (points outside the bounds are dropped).
    ij = np.floor((pts[:, :2] - origin) / cell_m).astype(np.int64)
    inside = (ij[:, 0] >= 0) & (ij[:, 0] < shape[0]) & (ij[:, 1] >= 0) & (ij[:, 1] < shape[1])
    flat = ij[inside, 0] * shape[1] + ij[inside, 1]
    z = pts[inside, 2]
    n_cells = shape[0] * shape[1]
    # Per-cell count and maximum height.
    count = np.bincount(flat, minlength=n_cells)
    height = np.full(n_cells, -np.inf)
    np.maximum.at(height, flat, z)
    height[count == 0] = np.nan
    # Ground returns and obstacles.
    ground = np.zeros(n_cells, dtype=bool)
    ground[flat[np.abs(z - ground_z) <= ground_tol_m]] = True
    occupied = np.zeros(n_cells, dtype=bool)
    occupied[count > 0] = height[count > 0] > ground_z + obstacle_height_m
    floating = np.zeros(n_cells, dtype=bool)
    if overhang_clearance_m is not None:
        low = np.zeros(n_cells, dtype=bool)
        dz = z - ground_z
        low[flat[(dz > ground_tol_m) & (dz <= overhang_clearance_m)]] = True
        floating = occupied & ground & ~low
        occupied &= ~floating
    return ElevationMap(
        origin_xy=origin,
        cell_m=float(cell_m),
        shape=shape,
        height_m=height.reshape(shape),
        count=count.reshape(shape),
        ground_observed=ground.reshape(shape),
        occupied=occupied.reshape(shape),
        ground_z=float(ground_z),
        obstacle_height_m=float(obstacle_height_m),
        ground_tol_m=float(ground_tol_m),
        floating=floating.reshape(shape),
    )
