"""Obstacles on an elevation map: small obstacles closed to their footprint, the region
the team can reach through free space, and a cover of the obstacle cells by boxes.

A lidar at one side of a box sees its front and side faces, never its back or its
inside: the occupied cells of a box form an open outline. ``fill_small_obstacles``
closes every small connected obstacle to its bounding box (the box's footprint), which
is what both the blind-spot search (a box interior is not a blind spot) and the planner
(the boxes it must avoid) need.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from covis.errors import ReconstructionError
from covis.reconstruction.elevation import ElevationMap

__all__ = ["ObstacleBox", "fill_small_obstacles", "obstacles_from_map", "reachable_region"]


@dataclass(frozen=True)
class ObstacleBox:
    """An axis-aligned obstacle box (the planning scenario's ``{min, max}``)."""

    min_xyz: tuple[float, float, float]
    max_xyz: tuple[float, float, float]

    def to_contract(self) -> dict[str, list[float]]:
        return {"min": list(self.min_xyz), "max": list(self.max_xyz)}


def fill_small_obstacles(
    emap: ElevationMap, *, max_extent_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Obstacle footprint: occupied cells plus the bounding box of each small obstacle.

    Obstacles are the 8-connected components of occupied cells; only those that fit in
    a ``max_extent_m`` square are closed to their bounding box (a box, not the room's
    walls), except the cells of that box whose ground was observed (free, seen: e.g.
    the inside of an L-shaped obstacle). Returns (footprint mask, height map with each
    filled cell at its component's highest point).
    """
    if not max_extent_m > 0:
        raise ReconstructionError(f"max_extent_m must be positive, got {max_extent_m}")
    occ = np.asarray(emap.occupied, dtype=bool)
    height = np.where(occ, np.nan_to_num(emap.height_m, nan=emap.ground_z), emap.ground_z)
    labels, _n = ndimage.label(occ, structure=np.ones((3, 3), dtype=bool))
    fillable = occ | ~np.asarray(emap.ground_observed, dtype=bool)
    out = occ.copy()
    for k, sl in enumerate(ndimage.find_objects(labels), start=1):
        if sl is None:
            continue
        ext = max(sl[0].stop - sl[0].start, sl[1].stop - sl[1].start) * emap.cell_m
        if ext <= max_extent_m:
            top = float(np.max(height[sl][labels[sl] == k]))
            fill = fillable[sl]
            out[sl] |= fill
            height[sl] = np.where(fill, np.maximum(height[sl], top), height[sl])
    return out, height


def reachable_region(
    emap: ElevationMap, seeds_xy: list[np.ndarray] | np.ndarray, *, wall_gap_cells: int = 2
) -> np.ndarray:
    """Cells connected to the robots through free space (the room the team is in).

    The occupied cells, dilated by ``wall_gap_cells`` to close the gaps of sparsely
    sampled far walls, are barriers; the region is flood-filled from the seed cells.
    Cells behind a closed wall (outside the room) are not reachable.
    """
    barrier = np.asarray(emap.occupied, dtype=bool)
    if wall_gap_cells > 0:
        barrier = ndimage.binary_dilation(barrier, iterations=wall_gap_cells)
    labels, _ = ndimage.label(~barrier)
    ix, iy, inside = emap.cell_index(np.asarray(seeds_xy, dtype=np.float64).reshape(-1, 2))
    keep = {int(labels[i, j]) for i, j, ok in zip(ix, iy, inside, strict=True) if ok}
    keep.discard(0)
    region = np.isin(labels, list(keep))
    # Give back the cells the dilation took next to obstacles (still on the free side).
    if wall_gap_cells > 0:
        grown = ndimage.binary_dilation(region, iterations=wall_gap_cells)
        region = grown & ~np.asarray(emap.occupied, dtype=bool)
    return np.asarray(region, dtype=bool)


def obstacles_from_map(
    emap: ElevationMap,
    *,
    min_cells: int = 2,
    occupied: np.ndarray | None = None,
    height_m: np.ndarray | None = None,
) -> list[ObstacleBox]:
    """Cover the occupied cells of an elevation map with few axis-aligned boxes.

    Greedy rectangle cover: each row's runs of occupied cells are extended over the
    following rows while the same run stays fully occupied. Every occupied cell ends in
    exactly one box (isolated specks of fewer than ``min_cells`` cells are dropped as
    noise); a box reaches from the ground to the highest point of its cells.
    ``occupied`` / ``height_m`` override the map's own (e.g. closed footprints).
    """
    occ = np.asarray(emap.occupied if occupied is None else occupied, dtype=bool).copy()
    height = np.nan_to_num(
        np.asarray(emap.height_m if height_m is None else height_m, dtype=np.float64),
        nan=emap.ground_z,
    )
    nx, _ny = occ.shape
    used = np.zeros_like(occ)
    boxes: list[ObstacleBox] = []
    x0, y0 = (float(v) for v in emap.origin_xy)
    c = emap.cell_m
    for ix in range(nx):
        row = occ[ix] & ~used[ix]
        if not row.any():
            continue
        # Runs [a, b) of free-to-take occupied cells in this row.
        padded = np.concatenate(([False], row, [False]))
        edges = np.flatnonzero(padded[1:] != padded[:-1])
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            jx = ix + 1
            while jx < nx and np.all(occ[jx, a:b] & ~used[jx, a:b]):
                jx += 1
            used[ix:jx, a:b] = True
            if (jx - ix) * (b - a) < min_cells:
                continue
            top = float(np.max(height[ix:jx, a:b]))
            boxes.append(
                ObstacleBox(
                    min_xyz=(x0 + ix * c, y0 + a * c, float(emap.ground_z)),
                    max_xyz=(x0 + jx * c, y0 + b * c, top),
                )
            )
    return boxes
