"""Small geometric helpers of the mission: poses to matrices, obstacles from the map."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from covis.reconstruction.elevation import ElevationMap
from covis.rotations import wxyz_to_matrix as quat_wxyz_to_R
from covis.rotations import wxyz_to_yaw as yaw_from_wxyz
from covis.rotations import yaw_to_wxyz

__all__ = [
    "ObstacleBox",
    "T_from_pose",
    "T_from_xy_yaw",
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


@dataclass(frozen=True)
class ObstacleBox:
    """An axis-aligned obstacle box (the planning scenario's ``{min, max}``)."""

    min_xyz: tuple[float, float, float]
    max_xyz: tuple[float, float, float]

    def to_contract(self) -> dict[str, list[float]]:
        return {"min": list(self.min_xyz), "max": list(self.max_xyz)}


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


def reachable_region(
    emap: ElevationMap, seeds_xy: list[np.ndarray], *, wall_gap_cells: int = 2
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


def fill_small_obstacles(
    emap: ElevationMap, *, max_extent_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Obstacle footprint: occupied cells plus the bounding box of each small obstacle.

    A lidar at one side of a box sees its front and side faces, never its back or its
    inside; the bounding box of the faces seen is the box's footprint. Only components
    that fit in a ``max_extent_m`` square are closed this way (a box, not the room's
    walls). Returns (footprint mask, height map with each filled cell at its
    component's highest point).
    """
    occ = np.asarray(emap.occupied, dtype=bool)
    height = np.where(occ, np.nan_to_num(emap.height_m, nan=emap.ground_z), emap.ground_z)
    labels, _n = ndimage.label(occ, structure=np.ones((3, 3), dtype=bool))
    out = occ.copy()
    for k, sl in enumerate(ndimage.find_objects(labels), start=1):
        if sl is None:
            continue
        ext = max(sl[0].stop - sl[0].start, sl[1].stop - sl[1].start) * emap.cell_m
        if ext <= max_extent_m:
            top = float(np.max(height[sl][labels[sl] == k]))
            out[sl] = True
            height[sl] = np.maximum(height[sl], top)
    return out, height


def constrained_translation(
    source: np.ndarray,
    target: np.ndarray,
    t_xyz: np.ndarray,
    *,
    max_pair_m: float,
    k: int = 10,
    min_pairs: float = 50.0,
    significance: float = 25.0,
) -> np.ndarray | None:
    """The part of a translation correction the target's surfaces actually constrain.

    A registration onto a ground plane and one wall can slide freely along them; the
    slide is noise, not a correction. With the target's surface normals at the closest
    pairs, the directions of ``sum n n^T`` with less than ``min_pairs`` (effective pairs)
    are removed from ``t_xyz`` (degeneracy-aware correction). The result is kept only if
    it lowers the point-to-plane cost of those pairs significantly: by at least
    ``significance`` times the residual variance per kept direction (a likelihood-ratio
    test; else None: the estimate is already as good as the data can tell).
    """
    src = np.asarray(source, dtype=np.float64).reshape(-1, 3)
    tgt = np.asarray(target, dtype=np.float64).reshape(-1, 3)
    if src.shape[0] < 30 or tgt.shape[0] < k:
        return None
    tree = cKDTree(tgt)
    d, j = tree.query(src, k=1, distance_upper_bound=max_pair_m)
    ok = np.isfinite(d)
    if int(ok.sum()) < 30:
        return None
    p, q = src[ok], tgt[j[ok]]
    _, nb = tree.query(q, k=k)
    C = tgt[nb] - tgt[nb].mean(axis=1, keepdims=True)
    _, vecs = np.linalg.eigh(np.einsum("mki,mkj->mij", C, C))
    n = vecs[:, :, 0]  # normal: direction of least spread
    ew, ev = np.linalg.eigh(n.T @ n)
    basis = ev[:, ew >= min_pairs]
    if basis.shape[1] == 0:
        return None
    t = basis @ (basis.T @ np.asarray(t_xyz, dtype=np.float64).reshape(3))
    r0 = np.einsum("mi,mi->m", n, p - q)
    r1 = np.einsum("mi,mi->m", n, p + t - q)
    sigma = 1.4826 * float(np.median(np.abs(r1 - np.median(r1)))) + 1e-4
    gain = (float(np.sum(r0**2)) - float(np.sum(r1**2))) / sigma**2
    if gain < significance * basis.shape[1]:
        return None
    return np.asarray(t, dtype=np.float64)
