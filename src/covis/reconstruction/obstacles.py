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
from covis.reconstruction.rect_cover import rectangle_cover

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
    gap_cells: int = 0,
    may_cover: np.ndarray | None = None,
    height_tol_m: float | None = None,
) -> list[ObstacleBox]:
    """Cover the occupied cells of an elevation map with few axis-aligned boxes.

    Every occupied cell lies in at least one box (boxes may overlap), except isolated
    specks: 8-connected groups of fewer than ``min_cells`` cells, dropped as noise. A box
    reaches from the ground to the highest point of the occupied cells it holds. Besides
    the occupied cells a box may hold the gaps of up to ``2 * gap_cells`` cells between
    occupied cells (a morphological closing: the gaps of a sparsely sampled wall, or of a
    wall seen twice by UGVs whose poses differ by a few centimetres) and the cells of
    ``may_cover`` (e.g. outside the room the team can reach), never other cells.
    With ``height_tol_m`` the cover is height-aware: cells are grouped by height in
    steps of ``height_tol_m`` above the ground, and a box holds the cells of one group
    (it may cross taller ones, which their own boxes cover), so no cell is raised by
    more than ``height_tol_m``; None: one group (a low obstacle next to a wall may be
    raised to the wall's height). The cover is a greedy set cover by maximal rectangles
    (:func:`covis.reconstruction.rect_cover.rectangle_cover`).
    ``occupied`` / ``height_m`` override the map's own (e.g. closed footprints).
    """
    if gap_cells < 0:
        raise ReconstructionError(f"gap_cells must be >= 0, got {gap_cells}")
    if height_tol_m is not None and not height_tol_m > 0:
        raise ReconstructionError(f"height_tol_m must be positive, got {height_tol_m}")
    occ = np.asarray(emap.occupied if occupied is None else occupied, dtype=bool).copy()
    height = np.nan_to_num(
        np.asarray(emap.height_m if height_m is None else height_m, dtype=np.float64),
        nan=emap.ground_z,
    )
    if min_cells > 1:   # isolated specks are noise
        labels, n = ndimage.label(occ, structure=np.ones((3, 3), dtype=bool))
        sizes = np.bincount(labels.ravel(), minlength=n + 1)
        occ &= sizes[labels] >= min_cells
    allowed = occ.copy()
    if gap_cells > 0:
        pad = gap_cells + 1
        closed = ndimage.binary_closing(np.pad(occ, pad), structure=np.ones((3, 3), dtype=bool),
                                        iterations=gap_cells)
        allowed |= closed[pad:-pad, pad:-pad]
    if may_cover is not None:
        allowed |= np.asarray(may_cover, dtype=bool)
    if height_tol_m is None:
        group = np.zeros(occ.shape, dtype=np.int64)
    else:
        group = np.floor((height - emap.ground_z) / height_tol_m).astype(np.int64)
    boxes: list[ObstacleBox] = []
    x0, y0 = (float(v) for v in emap.origin_xy)
    c = emap.cell_m
    for g in np.unique(group[occ])[::-1]:          # the tallest group first
        target = occ & (group == g)
        ok = allowed & ~(occ & (group < g))        # never raise a lower cell
        for i0, i1, j0, j1 in rectangle_cover(target, ok):
            top = float(np.max(height[i0:i1, j0:j1][target[i0:i1, j0:j1]]))
            boxes.append(
                ObstacleBox(
                    min_xyz=(x0 + int(i0) * c, y0 + int(j0) * c, float(emap.ground_z)),
                    max_xyz=(x0 + int(i1) * c, y0 + int(j1) * c, top),
                )
            )
    return boxes
