"""Cloud merging, rigid registration refinement, and alignment / coverage metrics.

The registration uses small_gicp (koide3's GICP library) when it is importable and a
point-to-plane ICP on a scipy k-d tree otherwise; both return ``T_target_source``,
which maps source points into the target frame.
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal, NamedTuple

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from covis.errors import ReconstructionError
from covis.reconstruction.blindspots import Neighborhood
from covis.reconstruction.geometry import (
    as_points,
    as_transform,
    invert_transform,
    rotation_angle_rad,
    transform_points,
    voxel_downsample,
)

__all__ = [
    "ChainFit",
    "Refinement",
    "RegistrationResult",
    "RegistrationTarget",
    "alignment_error",
    "alignment_rmse",
    "blind_spot_coverage",
    "chain_translations",
    "constrained_translation",
    "merge_clouds",
    "nearest_neighbor_distances",
    "refine",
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
    translation_condition: float  # min/max eigenvalue of the translation block of the
                                  # Gauss-Newton Hessian; ~0 = a direction unconstrained
    n_source_points: int = 0      # source points registered (after its downsampling)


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


def _condition(block: np.ndarray) -> float:
    """Smallest over largest eigenvalue of a symmetric PSD block (0 when degenerate)."""
    ev = np.linalg.eigvalsh(0.5 * (block + block.T))
    return float(max(ev[0], 0.0) / ev[-1]) if ev[-1] > 0 else 0.0


def _inliers(T: np.ndarray, source: np.ndarray, tree: cKDTree, gate_m: float) -> tuple[int, float]:
    """Number and point-to-point RMSE of source points within ``gate_m`` of the target."""
    d, _ = tree.query(transform_points(T, source), k=1, distance_upper_bound=gate_m)
    ok = np.isfinite(d)
    return int(np.count_nonzero(ok)), (float(np.sqrt(np.mean(d[ok] ** 2))) if np.any(ok)
                                       else float("nan"))


class RegistrationTarget:
    """A target cloud prepared once for many registrations.

    Holds the cloud voxel-downsampled at ``voxel_m`` and its k-d tree; the normals (ICP
    fallback) and small_gicp's covariances and tree are built on first use and reused,
    so registering many frames against one map pays the preprocessing once.
    """

    def __init__(self, points: np.ndarray, voxel_m: float = 0.05) -> None:
        pts = as_points(points, "target")
        if pts.shape[0] < 6:
            raise ReconstructionError("registration needs at least 6 target points")
        self.voxel_m = float(voxel_m)
        self.points = voxel_downsample(pts, self.voxel_m)
        self.tree = cKDTree(self.points)
        self._normals: np.ndarray | None = None
        self._gicp: tuple[Any, Any] | None = None

    @property
    def normals(self) -> np.ndarray:
        if self._normals is None:
            self._normals = _normals(self.points, self.tree)
        return self._normals

    def gicp(self) -> tuple[Any, Any]:
        """(small_gicp.PointCloud with covariances, small_gicp.KdTree)."""
        if self._gicp is None:
            import small_gicp  # optional dependency, imported only when used

            self._gicp = small_gicp.preprocess_points(
                self.points, downsampling_resolution=self.voxel_m)
        return self._gicp


def _icp_point_to_plane(
    source: np.ndarray,
    target: RegistrationTarget,
    T_init: np.ndarray,
    max_correspondence_m: float,
    max_iterations: int,
) -> RegistrationResult:
    """Gauss-Newton point-to-plane ICP (left-multiplied small-angle updates)."""
    tree, normals, tgt = target.tree, target.normals, target.points
    T = T_init.copy()
    converged = False
    it = 0
    JtJ = np.zeros((6, 6))
    while it < max_iterations:
        it += 1
        # Correspondences: nearest target point within the gate.
        p = transform_points(T, source)
        d, j = tree.query(p, k=1, distance_upper_bound=max_correspondence_m)
        ok = np.isfinite(d)
        if np.count_nonzero(ok) < 6:
            raise ReconstructionError("ICP found fewer than 6 correspondences; check the initial pose")
        p, q, n = p[ok], tgt[j[ok]], normals[j[ok]]
        # Linearized residual n.(p + w x p + t - q): Jacobian [p x n, n].
        r = np.einsum("ij,ij->i", n, p - q)
        J = np.hstack((np.cross(p, n), n))
        JtJ = J.T @ J
        # Normal equations with a tiny damping so a degenerate direction stays put.
        damping = 1e-9 * np.trace(JtJ) * np.eye(6)
        delta = np.linalg.solve(JtJ + damping, -(J.T @ r))
        dT = np.eye(4)
        dT[:3, :3] = Rotation.from_rotvec(delta[:3]).as_matrix()
        dT[:3, 3] = delta[3:]
        T = dT @ T
        if np.linalg.norm(delta[:3]) < 1e-6 and np.linalg.norm(delta[3:]) < 1e-5:
            converged = True
            break
    n_in, rmse = _inliers(T, source, tree, max_correspondence_m)
    return RegistrationResult(T, "icp", converged, it, n_in, rmse, _condition(JtJ[3:, 3:]))


def _small_gicp(
    source: np.ndarray,
    target: RegistrationTarget,
    T_init: np.ndarray,
    max_correspondence_m: float,
    max_iterations: int,
    source_voxel_m: float,
) -> RegistrationResult:
    import small_gicp  # optional dependency, imported only when used

    target_pc, target_tree = target.gicp()
    source_pc, _ = small_gicp.preprocess_points(source, downsampling_resolution=source_voxel_m)
    res = small_gicp.align(
        target_pc, source_pc, target_tree, init_T_target_source=T_init,
        registration_type="GICP", max_correspondence_distance=max_correspondence_m,
        max_iterations=max_iterations,
    )
    T = np.asarray(res.T_target_source, dtype=np.float64)
    _, rmse = _inliers(T, voxel_downsample(source, source_voxel_m), target.tree,
                       max_correspondence_m)
    H = np.asarray(res.H, dtype=np.float64)     # small_gicp order: rotation, translation
    return RegistrationResult(T, "small_gicp", bool(res.converged), int(res.iterations),
                              int(res.num_inliers), rmse, _condition(H[3:, 3:]),
                              int(source_pc.size()))


def register(
    source: np.ndarray,
    target: np.ndarray | RegistrationTarget,
    *,
    init_T_target_source: np.ndarray | None = None,
    method: Method = "auto",
    voxel_m: float = 0.05,
    max_correspondence_m: float = 0.2,
    max_iterations: int = 50,
    source_voxel_m: float | None = None,
) -> RegistrationResult:
    """Rigidly align ``source`` onto ``target`` starting from ``init_T_target_source``.

    ``method="auto"`` uses small_gicp (GICP) when importable, else point-to-plane ICP;
    both work on clouds voxel-downsampled at ``voxel_m``. ``target`` may be a
    :class:`RegistrationTarget` prepared once (its own ``voxel_m`` is then used).
    ``source_voxel_m`` (default: the target's) sets the source downsampling; a coarser
    source (e.g. 2x) makes each registration several times faster.
    """
    src = as_points(source, "source")
    if src.shape[0] < 6:
        raise ReconstructionError("registration needs at least 6 points in each cloud")
    if method not in ("auto", "small_gicp", "icp"):
        raise ReconstructionError(f"unknown registration method {method!r}")
    tgt = target if isinstance(target, RegistrationTarget) else RegistrationTarget(target, voxel_m)
    T0 = np.eye(4) if init_T_target_source is None else as_transform(init_T_target_source)
    src_voxel = tgt.voxel_m if source_voxel_m is None else float(source_voxel_m)
    if not src_voxel > 0:
        raise ReconstructionError(f"source_voxel_m must be positive, got {source_voxel_m}")
    if method in ("auto", "small_gicp"):
        try:
            return _small_gicp(src, tgt, T0, max_correspondence_m, max_iterations, src_voxel)
        except ImportError:
            if method == "small_gicp":
                raise ReconstructionError("small_gicp is not installed (pip install small-gicp)") from None
            log.info("small_gicp not importable; using the point-to-plane ICP fallback")
    src_ds = voxel_downsample(src, src_voxel)
    res = _icp_point_to_plane(src_ds, tgt, T0, max_correspondence_m, max_iterations)
    return replace(res, n_source_points=int(src_ds.shape[0]))


@dataclass(frozen=True, eq=False)
class Refinement:
    """Outcome of :func:`refine`: the transform to use and whether the registration's
    correction was accepted (else ``T_target_source`` is the initial transform)."""

    T_target_source: np.ndarray
    accepted: bool
    reason: str                      # "" when accepted, else why the correction was refused
    registration: RegistrationResult


def refine(
    source: np.ndarray,
    target: np.ndarray | RegistrationTarget,
    *,
    init_T_target_source: np.ndarray | None = None,
    method: Method = "auto",
    voxel_m: float = 0.05,
    max_correspondence_m: float = 0.2,
    max_iterations: int = 50,
    source_voxel_m: float | None = None,
    accept_unconverged: bool = False,
    max_correction_m: float = np.inf,
    max_correction_rad: float = np.inf,
    min_inlier_fraction: float = 0.0,
    translation_only: bool = False,
) -> Refinement:
    """Refine ``T_target_source`` by :func:`register` and accept the correction only
    when it can be trusted.

    The correction ``dT`` (refined after initial) is refused, keeping the initial
    transform, when the registration does not converge (unless
    ``accept_unconverged``), when fewer than ``min_inlier_fraction`` of the source points
    are inliers, or when it moves the source's centroid by more than
    ``max_correction_m`` or rotates it by more than ``max_correction_rad`` (more than a
    localization error explains). ``translation_only``: the rotation is dropped and the
    centroid's translation is reduced to the part the target's surfaces constrain and
    kept only if it lowers the point-to-plane cost significantly
    (:func:`constrained_translation`, with ``max_correspondence_m`` as pair gate).
    Errors of :func:`register` (too few points or correspondences) propagate.
    """
    T0 = np.eye(4) if init_T_target_source is None else as_transform(init_T_target_source)
    src = as_points(source, "source")
    res = register(
        src, target, init_T_target_source=T0, method=method, voxel_m=voxel_m,
        max_correspondence_m=max_correspondence_m, max_iterations=max_iterations,
        source_voxel_m=source_voxel_m,
    )
    dT = np.asarray(res.T_target_source, dtype=np.float64) @ invert_transform(T0)
    if not (res.converged or accept_unconverged):
        return Refinement(T0, False, f"no convergence in {res.iterations} iterations", res)
    if not bool(np.all(np.isfinite(dT))):
        return Refinement(T0, False, "non-finite correction", res)
    n_src = res.n_source_points or src.shape[0]   # the points the registration used
    if res.n_inliers < min_inlier_fraction * n_src:
        return Refinement(T0, False, f"{res.n_inliers} inliers of {n_src} points", res)
    placed = transform_points(T0, src)
    c = placed.mean(axis=0)
    t_local = dT[:3, :3] @ c + dT[:3, 3] - c          # how the source's centroid moves
    if float(np.linalg.norm(t_local)) > max_correction_m:
        return Refinement(T0, False, "translation beyond max_correction_m", res)
    if rotation_angle_rad(dT[:3, :3]) > max_correction_rad:
        return Refinement(T0, False, "rotation beyond max_correction_rad", res)
    if not translation_only:
        return Refinement(np.asarray(res.T_target_source, dtype=np.float64), True, "", res)
    if isinstance(target, RegistrationTarget):
        t = constrained_translation(placed, target.points, t_local,
                                    max_pair_m=max_correspondence_m, tree=target.tree)
    else:
        t = constrained_translation(placed, as_points(target, "target"), t_local,
                                    max_pair_m=max_correspondence_m)
    if t is None:
        return Refinement(T0, False, "constrained translation not significant", res)
    shift = np.eye(4)
    shift[:3, 3] = t
    return Refinement(shift @ T0, True, "", res)


def refine_alignment(
    source: np.ndarray,
    target: np.ndarray | RegistrationTarget,
    *,
    init_T_target_source: np.ndarray | None = None,
    method: Method = "auto",
    voxel_m: float = 0.05,
    max_correspondence_m: float = 0.2,
    max_iterations: int = 50,
    source_voxel_m: float | None = None,
    accept_unconverged: bool = False,
) -> np.ndarray:
    """``T_target_source`` (4x4) of :func:`refine` with its default gates.

    A registration that did not converge within ``max_iterations`` is not trusted: the
    initial transform (identity by default) is returned unless ``accept_unconverged``.
    The 0.2 m gate keeps frames that barely overlap the target from sliding away.
    """
    out = refine(
        source, target, init_T_target_source=init_T_target_source, method=method,
        voxel_m=voxel_m, max_correspondence_m=max_correspondence_m, max_iterations=max_iterations,
        source_voxel_m=source_voxel_m, accept_unconverged=accept_unconverged,
    )
    if not out.accepted:
        log.debug("refinement kept the initial pose: %s", out.reason)
    return out.T_target_source


def constrained_translation(
    source: np.ndarray,
    target: np.ndarray,
    t_xyz: np.ndarray,
    *,
    max_pair_m: float,
    k: int = 10,
    min_pairs: float = 50.0,
    significance: float = 25.0,
    tree: cKDTree | None = None,
) -> np.ndarray | None:
    """The part of a translation correction the target's surfaces actually constrain.

    A registration onto a ground plane and one wall can slide freely along them; the
    slide is noise, not a correction. With the target's surface normals at the closest
    pairs, the directions of ``sum n n^T`` with less than ``min_pairs`` (effective pairs)
    are removed from ``t_xyz`` (degeneracy-aware correction). The result is kept only if
    it lowers the point-to-plane cost of those pairs significantly: by at least
    ``significance`` times the residual variance per kept direction (a likelihood-ratio
    test; else None: the estimate is already as good as the data can tell). ``tree``: a
    k-d tree of ``target`` built once for many calls.
    """
    src = np.asarray(source, dtype=np.float64).reshape(-1, 3)
    tgt = np.asarray(target, dtype=np.float64).reshape(-1, 3)
    if src.shape[0] < 30 or tgt.shape[0] < k:
        return None
    if tree is None:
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


class ChainFit(NamedTuple):
    """What :func:`chain_translations` found: each source's translation and the common yaw."""

    shifts: np.ndarray
    """(n, 3): each source's translation correction, the common yaw's part included."""
    yaw_rad: float
    """The common yaw about the vertical through the target frame's origin (0 without
    ``yaw_sigma_rad``)."""


def chain_translations(
    sources: Sequence[np.ndarray | None],
    t_s: np.ndarray,
    target: RegistrationTarget,
    *,
    prior_sigma_m: float,
    drift_sigma_m: float,
    bias_sigma_m: float | None = None,
    groups: Sequence[int] | None = None,
    yaw_sigma_rad: float | None = None,
    centres_xyz: np.ndarray | None = None,
    gates_m: Sequence[float] = (0.3, 0.2, 0.1),
    pairs_per_sample: float = 10.0,
    residual_floor_m: float = 0.01,
    huber_sigmas: float = 1.5,
    min_pairs: int = 30,
    min_direction_pairs: float = 50.0,
) -> ChainFit:
    """Translation corrections of time series of point clouds (windows of frames placed
    with a sensor's estimated poses; one series per sensor, ``groups``), registered onto
    ``target`` jointly.

    Each source's correction is ``s_i = c_i + psi (e_z x centre_i)``: its own ``c_i`` and,
    with ``yaw_sigma_rad``, the translation at its centre (``centres_xyz``, e.g. the
    window's mean camera position) of a yaw ``psi`` common to every source about the
    vertical through the target frame's origin: the frame the sources were placed in
    turned against the target's (a common frame whose orientation is off by ``psi``
    moves a window at distance r by ``psi r`` across its bearing; each source's own
    rotation about its centre is left to the caller). The unknowns minimise, together:

    - the point-to-plane cost of every source's points against the target's surfaces
      (``sum (n.(p + s_i - q))^2 / s^2``: nearest target point within the gate, its
      PCA normal, Huber weights at ``huber_sigmas`` robust residual sigmas ``s``,
      at least ``residual_floor_m``), divided by ``pairs_per_sample`` (neighbouring
      points' errors are not independent), in the directions with at least
      ``min_direction_pairs`` effective pairs (``sum w n n^T``; along a surface the
      noise of its normals gives a few, which only hold the window where it is);
    - a prior of sigma ``prior_sigma_m`` on each ``c_i`` about zero, or, with
      ``bias_sigma_m``, about a common offset ``b_g`` of the sources of its group
      (itself of prior sigma ``bias_sigma_m`` about zero): a pose error that is mostly
      a slowly varying bias is then found in a direction one window leaves free from
      the windows that constrain it;
    - a random walk between consecutive sources of a group, ``c_{i+1} - c_i`` of sigma
      ``drift_sigma_m * sqrt(dt / 1 s)`` (how fast the pose error changes);
    - a prior of sigma ``yaw_sigma_rad`` on ``psi`` about zero. The data fix ``psi``
      only through windows that constrain the direction across their bearing; where
      none does, the prior holds it at zero (and ``b_g`` takes what a common offset
      explains as well).

    A window constrains only the directions its surfaces do (a ground plane and one wall
    leave the slide along them to the prior and the neighbours), and a window with too
    little structure (``None``, or fewer than ``min_pairs`` pairs) is held by its
    neighbours. The cost is quadratic once the pairs are chosen: it is solved exactly,
    the pairs are found again at the new placement, once per gate of ``gates_m``
    (shrinking gates drop the far pairs of the first guess). ``t_s``: each source's
    time (s), increasing within each group (``groups``: one integer label per source;
    None: one group).
    """
    n = len(sources)
    t = np.asarray(t_s, dtype=np.float64).reshape(-1)
    if t.shape[0] != n:
        raise ReconstructionError(f"{n} sources but {t.shape[0]} times")
    grp = np.zeros(n, dtype=np.int64) if groups is None else np.asarray(groups).reshape(-1)
    if grp.shape[0] != n:
        raise ReconstructionError(f"{n} sources but {grp.shape[0]} group labels")
    labels, gi = np.unique(grp, return_inverse=True)
    order = [np.flatnonzero(gi == k) for k in range(labels.shape[0])]
    if any(not bool(np.all(np.diff(t[ix]) >= 0.0)) for ix in order):
        raise ReconstructionError("chain_translations needs each group's sources in time order")
    if not (prior_sigma_m > 0 and drift_sigma_m > 0 and pairs_per_sample > 0):
        raise ReconstructionError("chain_translations needs positive sigmas and pair weight")
    if bias_sigma_m is not None and not bias_sigma_m > 0:
        raise ReconstructionError("chain_translations needs a positive bias_sigma_m")
    if yaw_sigma_rad is not None and not yaw_sigma_rad > 0:
        raise ReconstructionError("chain_translations needs a positive yaw_sigma_rad")
    J = np.zeros((n, 3))        # d s_i / d psi
    if yaw_sigma_rad is not None:
        if centres_xyz is None or np.shape(centres_xyz) != (n, 3):
            raise ReconstructionError("chain_translations needs one centre per source "
                                      "with yaw_sigma_rad")
        C = np.asarray(centres_xyz, dtype=np.float64)
        J[:, 0], J[:, 1] = -C[:, 1], C[:, 0]
    if n == 0:
        return ChainFit(np.zeros((0, 3)), 0.0)
    # The unknowns: c_i (3n), then the groups' b (3 each), then psi; the fixed part of
    # the cost (priors, random walks) stored dense.
    n_b = labels.shape[0] if bias_sigma_m is not None else 0
    i_psi = 3 * (n + n_b)
    m = i_psi + (yaw_sigma_rad is not None)
    x = np.zeros(m)
    H0 = np.zeros((m, m))
    eye = np.eye(3)
    wp = 1.0 / prior_sigma_m**2
    for i in range(n):
        a = slice(3 * i, 3 * i + 3)
        H0[a, a] += wp * eye
        if bias_sigma_m is not None:     # the prior on c_i - b_g
            b = slice(3 * (n + gi[i]), 3 * (n + gi[i]) + 3)
            H0[a, b] -= wp * eye
            H0[b, a] -= wp * eye
            H0[b, b] += wp * eye
    wb = 0.0 if bias_sigma_m is None else 1.0 / bias_sigma_m**2
    for k in range(n_b):
        b = slice(3 * (n + k), 3 * (n + k) + 3)
        H0[b, b] += wb * eye
    for ix in order:
        for i, j in itertools.pairwise(ix.tolist()):
            w = 1.0 / (drift_sigma_m**2 * max(float(t[j] - t[i]), 1e-3))
            a, b = slice(3 * i, 3 * i + 3), slice(3 * j, 3 * j + 3)
            H0[a, a] += w * eye
            H0[b, b] += w * eye
            H0[a, b] -= w * eye
            H0[b, a] -= w * eye
    if yaw_sigma_rad is not None:
        H0[i_psi, i_psi] += 1.0 / yaw_sigma_rad**2
    pts = [None if s is None else as_points(s, "source") for s in sources]

    def shifts() -> np.ndarray:
        s = x[: 3 * n].reshape(n, 3).copy()
        return s + J * x[i_psi] if yaw_sigma_rad is not None else s

    for gate in gates_m:
        H, g = H0.copy(), np.zeros(m)
        s_now = shifts()
        for i, P in enumerate(pts):
            if P is None:
                continue
            A, rhs = _point_to_plane_normal_equations(P + s_now[i], target, gate, huber_sigmas,
                                                      residual_floor_m, min_pairs,
                                                      min_direction_pairs)
            A, r = A / pairs_per_sample, (A @ s_now[i] - rhs) / pairs_per_sample
            a = slice(3 * i, 3 * i + 3)
            H[a, a] += A
            g[a] += r
            if yaw_sigma_rad is not None:   # s_i = c_i + psi J_i
                AJ = A @ J[i]
                H[a, i_psi] += AJ
                H[i_psi, a] += AJ
                H[i_psi, i_psi] += J[i] @ AJ
                g[i_psi] += J[i] @ r
        x = np.asarray(np.linalg.solve(H, g), dtype=np.float64)
    return ChainFit(shifts(), float(x[i_psi]) if yaw_sigma_rad is not None else 0.0)


def _point_to_plane_normal_equations(
    points: np.ndarray, target: RegistrationTarget, gate_m: float, huber_sigmas: float,
    residual_floor_m: float, min_pairs: int, min_direction_pairs: float,
) -> tuple[np.ndarray, np.ndarray]:
    """``(A, b)`` of the translation-only point-to-plane cost at ``points``: the cost of
    a shift ``d`` is ``d^T A d + 2 b^T d + const``, restricted to the directions with at
    least ``min_direction_pairs`` effective pairs (zeros with fewer than ``min_pairs``
    pairs within ``gate_m``)."""
    d, j = target.tree.query(points, k=1, distance_upper_bound=gate_m)
    ok = np.isfinite(d)
    if int(np.count_nonzero(ok)) < min_pairs:
        return np.zeros((3, 3)), np.zeros(3)
    n = target.normals[j[ok]]
    r = np.einsum("ij,ij->i", n, points[ok] - target.points[j[ok]])
    s = max(1.4826 * float(np.median(np.abs(r - np.median(r)))), residual_floor_m)
    a = np.abs(r) / s
    w = np.where(a <= huber_sigmas, 1.0, huber_sigmas / np.maximum(a, 1e-12))
    # Directions with fewer than min_direction_pairs effective pairs are dropped: what
    # the noise of the normals gives there says only "stay", not where the surface is.
    ew, ev = np.linalg.eigh((n * w[:, None]).T @ n)
    P = ev[:, ew >= min_direction_pairs]
    P = P @ P.T
    w = w / s**2
    return P @ ((n * w[:, None]).T @ n) @ P, P @ (n * (w * r)[:, None]).sum(axis=0)
