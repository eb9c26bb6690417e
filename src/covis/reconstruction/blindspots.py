"""Blind spots: ground cells the UGV lidars cannot observe, grouped into neighbourhoods.

A cell is blind when it is inside the region of interest, not an obstacle, got no
lidar point, is not explained away as merely sparse sampling (it is *not* expected
visible: outside every sensor's FoV sweep or shadowed by an obstacle), and lies beyond
the exclusion disc around each sensor (the UGV's own near field, which the planner
cannot target). Connected blind cells form clusters; clusters smaller than
``min_area_m2`` are dropped and larger ones are split so every neighbourhood's disc
(radius <= ``max_radius_m``) can be covered by one MAV camera footprint.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage
from scipy.spatial import ConvexHull, QhullError, cKDTree

from covis.errors import ReconstructionError
from covis.reconstruction.elevation import ElevationMap
from covis.reconstruction.obstacles import fill_small_obstacles
from covis.reconstruction.visibility import SensorView, expected_visibility

__all__ = ["Neighborhood", "blind_spot_mask", "find_blind_spots", "neighborhoods_from_mask"]


@dataclass(frozen=True, eq=False)
class Neighborhood:
    """A planning target: disc (x, y, radius) covering a blind-spot cluster (world frame)."""

    x: float
    y: float
    radius: float
    area_m2: float
    n_cells: int
    cells_xy: np.ndarray = field(repr=False)  # (n_cells, 2) centres of the blind cells
    cell_m: float = 0.0

    def to_contract(self) -> dict[str, float]:
        """The ``{x, y, radius}`` form used by planning scenarios."""
        return {"x": self.x, "y": self.y, "radius": self.radius}


def _as_sensors(sensors: Sequence[SensorView] | np.ndarray) -> list[SensorView]:
    if isinstance(sensors, np.ndarray):
        origins = np.asarray(sensors, dtype=np.float64).reshape(-1, 3)
        return [SensorView(origin_xyz=o) for o in origins]
    out = list(sensors)
    if not all(isinstance(s, SensorView) for s in out):
        raise ReconstructionError("sensors must be SensorView objects or an (k, 3) origin array")
    return out


def _observed_hull_mask(emap: ElevationMap) -> np.ndarray:
    """Cells inside the convex hull of the ground-observed cells (the surveyed area)."""
    X, Y = emap.cell_centers()
    seen = np.column_stack((X[emap.ground_observed], Y[emap.ground_observed]))
    if seen.shape[0] < 3:
        return np.zeros(emap.shape, dtype=bool)
    try:
        hull = ConvexHull(seen)
    except QhullError:       # collinear observations: no area
        return np.zeros(emap.shape, dtype=bool)
    centres = np.column_stack((X.ravel(), Y.ravel()))
    side = centres @ hull.equations[:, :2].T + hull.equations[:, 2]
    return np.asarray(np.all(side <= 0.5 * emap.cell_m, axis=1).reshape(emap.shape), dtype=bool)


def blind_spot_mask(
    emap: ElevationMap,
    sensors: Sequence[SensorView] | np.ndarray,
    *,
    exclude_radius_m: float | None = None,
    region_mask: np.ndarray | None = None,
    within_observed_hull: bool = True,
    fill_obstacles: bool = True,
    max_fill_extent_m: float = 3.0,
) -> np.ndarray:
    """Boolean map of blind ground cells (see the module docstring).

    ``exclude_radius_m``: radius of the disc around each sensor that is never blind;
    None = the sensor's vertical-FoV near-field hole plus 0.5 m, at least 1 m.
    ``region_mask``: optional area of interest (bool, map shape).
    ``within_observed_hull``: only cells inside the convex hull of the observed ground
    count (drops the space behind the room walls and behind the UGVs' sweep).
    ``fill_obstacles``: every obstacle that fits in a ``max_fill_extent_m`` square is
    closed to its bounding box (:func:`~covis.reconstruction.obstacles.fill_small_obstacles`:
    the unseen back and inside of a box count as obstacle, not as blind).
    """
    views = _as_sensors(sensors)
    if not views:
        raise ReconstructionError("at least one sensor is needed to find blind spots")
    obstacle = (fill_small_obstacles(emap, max_extent_m=max_fill_extent_m)[0]
                if fill_obstacles else emap.occupied)
    blind = ~obstacle & ~emap.observed & ~expected_visibility(emap, views)
    if region_mask is not None:
        region = np.asarray(region_mask, dtype=bool)
        if region.shape != emap.shape:
            raise ReconstructionError(f"region_mask shape {region.shape} != map {emap.shape}")
        blind &= region
    if within_observed_hull:
        blind &= _observed_hull_mask(emap)
    X, Y = emap.cell_centers()
    for view in views:
        r = exclude_radius_m
        if r is None:
            r = max(1.0, view.near_blind_radius_m(emap.ground_z) + 0.5)
        blind &= np.hypot(X - view.origin_xyz[0], Y - view.origin_xyz[1]) > r
    return np.asarray(blind, dtype=bool)


def _disc(cells_xy: np.ndarray, cell_m: float) -> tuple[np.ndarray, float]:
    """Centroid and radius covering every cell (centre distance + half diagonal)."""
    c = cells_xy.mean(axis=0)
    r = float(np.max(np.linalg.norm(cells_xy - c, axis=1)) + cell_m * np.sqrt(0.5))
    return c, r


def _kmeans(cells_xy: np.ndarray, k: int, n_iter: int = 30) -> np.ndarray:
    """Deterministic k-means labels (farthest-point initialisation, Lloyd iterations)."""
    first = int(np.argmax(np.linalg.norm(cells_xy - cells_xy.mean(axis=0), axis=1)))
    chosen = [first]
    d = np.linalg.norm(cells_xy - cells_xy[first], axis=1)
    for _ in range(1, k):
        chosen.append(int(np.argmax(d)))
        d = np.minimum(d, np.linalg.norm(cells_xy - cells_xy[chosen[-1]], axis=1))
    C = cells_xy[chosen].copy()
    labels = np.full(cells_xy.shape[0], -1, dtype=np.int64)
    for _ in range(n_iter):
        _, new = cKDTree(C).query(cells_xy, k=1)
        if np.array_equal(new, labels):
            break
        labels = np.asarray(new, dtype=np.int64)
        counts = np.bincount(labels, minlength=k)
        filled = counts > 0
        for axis in range(2):
            sums = np.bincount(labels, weights=cells_xy[:, axis], minlength=k)
            C[filled, axis] = sums[filled] / counts[filled]
    return labels


def _split(cells_xy: np.ndarray, cell_m: float, max_radius_m: float) -> list[np.ndarray]:
    """Split a cluster into parts whose covering disc has radius <= max_radius_m."""
    _, r = _disc(cells_xy, cell_m)
    if r <= max_radius_m or cells_xy.shape[0] == 1:
        return [cells_xy]
    area = cells_xy.shape[0] * cell_m**2
    k = max(2, int(np.ceil(area / (np.pi * max_radius_m**2))))
    while k <= cells_xy.shape[0]:
        labels = _kmeans(cells_xy, k)
        parts = [cells_xy[labels == j] for j in range(k) if np.any(labels == j)]
        if all(_disc(p, cell_m)[1] <= max_radius_m for p in parts):
            return parts
        k += max(1, k // 8)
    return [cells_xy[i : i + 1] for i in range(cells_xy.shape[0])]


def neighborhoods_from_mask(
    emap: ElevationMap,
    mask: np.ndarray,
    *,
    min_area_m2: float = 0.25,
    max_radius_m: float | None = 1.0,
) -> list[Neighborhood]:
    """Cluster a boolean cell mask (8-connected) into neighbourhoods, largest first."""
    if max_radius_m is not None and not max_radius_m > emap.cell_m:
        raise ReconstructionError(
            f"max_radius_m ({max_radius_m}) must exceed the cell size ({emap.cell_m})"
        )
    labels, n = ndimage.label(np.asarray(mask, dtype=bool), structure=np.ones((3, 3)))
    X, Y = emap.cell_centers()
    cell_area = emap.cell_m**2
    out: list[Neighborhood] = []
    for lab in range(1, n + 1):
        sel = labels == lab
        cells_xy = np.column_stack((X[sel], Y[sel]))
        if cells_xy.shape[0] * cell_area < min_area_m2:
            continue
        parts = [cells_xy] if max_radius_m is None else _split(cells_xy, emap.cell_m, max_radius_m)
        for part in parts:
            c, r = _disc(part, emap.cell_m)
            out.append(Neighborhood(
                x=float(c[0]), y=float(c[1]), radius=r, area_m2=part.shape[0] * cell_area,
                n_cells=int(part.shape[0]), cells_xy=part, cell_m=emap.cell_m,
            ))
    out.sort(key=lambda nb: (-nb.n_cells, nb.x, nb.y))
    return out


def find_blind_spots(
    emap: ElevationMap,
    sensors: Sequence[SensorView] | np.ndarray,
    *,
    min_area_m2: float = 0.25,
    max_radius_m: float | None = 1.0,
    exclude_radius_m: float | None = None,
    region_mask: np.ndarray | None = None,
    within_observed_hull: bool = True,
    fill_obstacles: bool = True,
    max_fill_extent_m: float = 3.0,
) -> list[Neighborhood]:
    """Blind spots of the lidar(s) on ``emap`` as neighbourhoods (largest first).

    ``sensors``: the lidar poses with their swept FoV (``SensorView``), or an (k, 3)
    array of origins for omnidirectional sensors (shadows only). The other keywords are
    those of :func:`blind_spot_mask` and :func:`neighborhoods_from_mask`.
    """
    mask = blind_spot_mask(
        emap, sensors, exclude_radius_m=exclude_radius_m, region_mask=region_mask,
        within_observed_hull=within_observed_hull, fill_obstacles=fill_obstacles,
        max_fill_extent_m=max_fill_extent_m,
    )
    return neighborhoods_from_mask(emap, mask, min_area_m2=min_area_m2, max_radius_m=max_radius_m)
