"""Cloud merging, rigid registration refinement, and alignment / coverage metrics.

The registration uses small_gicp (koide3's GICP library) when it is importable and a
point-to-plane ICP on a scipy k-d tree otherwise; both return ``T_target_source``,
which maps source points into the target frame.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from covis.errors import ReconstructionError
from covis.reconstruction.blindspots import Neighborhood
from covis.reconstruction.geometry import (
    as_points,
    as_transform,
    transform_points,
    voxel_downsample,
)

__all__ = [
    "RegistrationResult",
    "alignment_error",
    "alignment_rmse",
    "blind_spot_coverage",
    "merge_clouds",
    "nearest_neighbor_distances",
    "refine_alignment",
    "register",
]

log = logging.getLogger(__name__)

Method = Literal["auto", "small_gicp", "icp"]


@dataclass(frozen=True, eq=False)
class RegistrationResult:
    """Outcome of one registration: the transform and how it was obtained."""

    T_target_source: np.ndarray
    method: str                 # "small_gicp" or "icp"
    converged: bool
    iterations: int
    n_inliers: int
    inlier_rmse_m: float        # NN RMSE of inliers, both clouds voxel-downsampled at voxel_m


def merge_clouds(
    clouds: Sequence[tuple[np.ndarray, np.ndarray]], voxel_m: float | None = None
) -> np.ndarray:
    """Move each ``(points_sensor (n, 3), T_world_sensor (4, 4))`` to the world and merge.

    With ``voxel_m`` the merged cloud is voxel-downsampled (one centroid per voxel).
    """
    parts = [transform_points(T, pts) for pts, T in clouds]
    merged = np.concatenate(parts, axis=0) if parts else np.zeros((0, 3))
    return voxel_downsample(merged, voxel_m) if voxel_m is not None else merged


def nearest_neighbor_distances(query: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Distance from every query point to its nearest reference point (n,)."""
    q = as_points(query, "query")
    ref = as_points(reference, "reference")
    if ref.shape[0] == 0:
        raise ReconstructionError("reference cloud is empty")
    d, _ = cKDTree(ref).query(q, k=1)
    return np.asarray(d, dtype=np.float64)


def alignment_rmse(points_est: np.ndarray, points_true: np.ndarray, *, paired: bool = True) -> float:
    """RMSE between an estimated cloud and the truth.

    ``paired=True``: row i of both clouds is the same physical point (pointwise RMSE).
    ``paired=False``: symmetric nearest-neighbour RMSE over both clouds.
    """
    est = as_points(points_est, "points_est")
    true = as_points(points_true, "points_true")
    if est.shape[0] == 0 or true.shape[0] == 0:
        raise ReconstructionError("alignment_rmse needs non-empty clouds")
    if paired:
        if est.shape != true.shape:
            raise ReconstructionError(f"paired clouds differ in size: {est.shape} vs {true.shape}")
        return float(np.sqrt(np.mean(np.sum((est - true) ** 2, axis=1))))
    d_ab = nearest_neighbor_distances(est, true)
    d_ba = nearest_neighbor_distances(true, est)
    return float(np.sqrt((np.sum(d_ab**2) + np.sum(d_ba**2)) / (d_ab.size + d_ba.size)))


def alignment_error(
    points_sensor: np.ndarray, T_world_sensor_est: np.ndarray, T_world_sensor_true: np.ndarray
) -> float:
    """RMSE (m) of sensor points placed with an estimated pose against the true pose."""
    return alignment_rmse(
        transform_points(T_world_sensor_est, points_sensor),
        transform_points(T_world_sensor_true, points_sensor),
    )


def _normals(points: np.ndarray, tree: cKDTree, k: int = 10) -> np.ndarray:
    """Unit normals by PCA of the k nearest neighbours (smallest-eigenvalue direction)."""
    k = min(k, points.shape[0])
    _, idx = tree.query(points, k=k)
    nb = points[idx] - points[idx].mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb)
    _, vecs = np.linalg.eigh(cov)
    return np.asarray(vecs[:, :, 0])


def _inliers(T: np.ndarray, source: np.ndarray, tree: cKDTree, gate_m: float) -> tuple[int, float]:
    """Number and point-to-point RMSE of source points within ``gate_m`` of the target."""
    d, _ = tree.query(transform_points(T, source), k=1, distance_upper_bound=gate_m)
    ok = np.isfinite(d)
    return int(np.count_nonzero(ok)), (float(np.sqrt(np.mean(d[ok] ** 2))) if np.any(ok)
                                       else float("nan"))


def _icp_point_to_plane(
    source: np.ndarray,
    target: np.ndarray,
    T_init: np.ndarray,
    max_correspondence_m: float,
    max_iterations: int,
) -> RegistrationResult:
    """Gauss-Newton point-to-plane ICP (left-multiplied small-angle updates)."""
    tree = cKDTree(target)
    normals = _normals(target, tree)
    T = T_init.copy()
    converged = False
    it = 0
    while it < max_iterations:
        it += 1
        # Correspondences: nearest target point within the gate.
        p = transform_points(T, source)
        d, j = tree.query(p, k=1, distance_upper_bound=max_correspondence_m)
        ok = np.isfinite(d)
        if np.count_nonzero(ok) < 6:
            raise ReconstructionError("ICP found fewer than 6 correspondences; check the initial pose")
        p, q, n = p[ok], target[j[ok]], normals[j[ok]]
        # Linearized residual n.(p + w x p + t - q): Jacobian [p x n, n].
        r = np.einsum("ij,ij->i", n, p - q)
        J = np.hstack((np.cross(p, n), n))
        delta = np.linalg.lstsq(J, -r, rcond=None)[0]
        dT = np.eye(4)
        dT[:3, :3] = Rotation.from_rotvec(delta[:3]).as_matrix()
        dT[:3, 3] = delta[3:]
        T = dT @ T
        if np.linalg.norm(delta[:3]) < 1e-6 and np.linalg.norm(delta[3:]) < 1e-5:
            converged = True
            break
    n_in, rmse = _inliers(T, source, tree, max_correspondence_m)
    return RegistrationResult(T, "icp", converged, it, n_in, rmse)


def _small_gicp(
    source: np.ndarray,
    target: np.ndarray,
    T_init: np.ndarray,
    voxel_m: float,
    max_correspondence_m: float,
    max_iterations: int,
) -> RegistrationResult:
    import small_gicp  # optional dependency, imported only when used

    res = small_gicp.align(
        target, source, init_T_target_source=T_init, registration_type="GICP",
        downsampling_resolution=voxel_m, max_correspondence_distance=max_correspondence_m,
        max_iterations=max_iterations,
    )
    T = np.asarray(res.T_target_source, dtype=np.float64)
    _, rmse = _inliers(T, voxel_downsample(source, voxel_m),
                       cKDTree(voxel_downsample(target, voxel_m)), max_correspondence_m)
    return RegistrationResult(T, "small_gicp", bool(res.converged), int(res.iterations),
                              int(res.num_inliers), rmse)


def register(
    source: np.ndarray,
    target: np.ndarray,
    *,
    init_T_target_source: np.ndarray | None = None,
    method: Method = "auto",
    voxel_m: float = 0.05,
    max_correspondence_m: float = 0.5,
    max_iterations: int = 50,
) -> RegistrationResult:
    """Rigidly align ``source`` onto ``target`` starting from ``init_T_target_source``.

    ``method="auto"`` uses small_gicp (GICP) when importable, else point-to-plane ICP on
    clouds voxel-downsampled at ``voxel_m``.
    """
    src = as_points(source, "source")
    tgt = as_points(target, "target")
    if src.shape[0] < 6 or tgt.shape[0] < 6:
        raise ReconstructionError("registration needs at least 6 points in each cloud")
    T0 = np.eye(4) if init_T_target_source is None else as_transform(init_T_target_source)
    if method not in ("auto", "small_gicp", "icp"):
        raise ReconstructionError(f"unknown registration method {method!r}")
    if method in ("auto", "small_gicp"):
        try:
            return _small_gicp(src, tgt, T0, voxel_m, max_correspondence_m, max_iterations)
        except ImportError:
            if method == "small_gicp":
                raise ReconstructionError("small_gicp is not installed (pip install small-gicp)") from None
            log.info("small_gicp not importable; using the point-to-plane ICP fallback")
    return _icp_point_to_plane(
        voxel_downsample(src, voxel_m), voxel_downsample(tgt, voxel_m), T0,
        max_correspondence_m, max_iterations,
    )


def refine_alignment(
    source: np.ndarray,
    target: np.ndarray,
    *,
    init_T_target_source: np.ndarray | None = None,
    method: Method = "auto",
    voxel_m: float = 0.05,
    max_correspondence_m: float = 0.5,
    max_iterations: int = 50,
) -> np.ndarray:
    """``T_target_source`` (4x4) refined by :func:`register` (same arguments)."""
    return register(
        source, target, init_T_target_source=init_T_target_source, method=method,
        voxel_m=voxel_m, max_correspondence_m=max_correspondence_m, max_iterations=max_iterations,
    ).T_target_source


def _disc_cells(nb: Neighborhood, cell_m: float) -> np.ndarray:
    """Cell centres of a square grid (size cell_m) inside a neighbourhood's disc."""
    n = int(np.ceil(nb.radius / cell_m))
    g = (np.arange(-n, n) + 0.5) * cell_m
    X, Y = np.meshgrid(nb.x + g, nb.y + g, indexing="ij")
    inside = np.hypot(X - nb.x, Y - nb.y) <= nb.radius
    return np.column_stack((X[inside], Y[inside]))


def blind_spot_coverage(
    neighborhoods: Sequence[Neighborhood],
    observed_points_world: np.ndarray,
    *,
    cell_m: float | None = None,
    min_points: int = 1,
) -> float:
    """Fraction of blind-spot cells with at least ``min_points`` observed points (xy).

    The cells are the neighbourhoods' own blind cells (``cells_xy``); a neighbourhood
    without cells contributes the grid cells inside its disc. ``cell_m`` defaults to
    the neighbourhoods' cell size. Returns 1.0 when there is no blind spot.
    """
    if not neighborhoods:
        return 1.0
    size = cell_m if cell_m is not None else max(nb.cell_m for nb in neighborhoods)
    if not size > 0:
        raise ReconstructionError("blind_spot_coverage needs cell_m > 0")
    cells = np.concatenate([
        nb.cells_xy if nb.cells_xy.shape[0] else _disc_cells(nb, size) for nb in neighborhoods
    ])
    pts = as_points(observed_points_world, "observed_points_world")
    if pts.shape[0] == 0:
        return 0.0
    # Each point counts for the cell whose square (Chebyshev radius cell/2) contains it.
    d, j = cKDTree(cells).query(pts[:, :2], k=1, p=np.inf, distance_upper_bound=size / 2.0)
    hits = np.bincount(j[np.isfinite(d)], minlength=cells.shape[0])
    return float(np.mean(hits >= min_points))
