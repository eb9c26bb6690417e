"""Fisher information of range-only localization and the Cramer-Rao bounds."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from covis.errors import GraphError
from covis.graph._sparse_eig import (
    grounded_inverse_diagonal,
    largest_eigenvalue,
    orthonormal_basis,
    pinned_coordinates,
    pinv_diagonal,
    smallest_nontrivial_eigenvalue,
)
from covis.graph._validate import (
    FloatArray,
    check_edges,
    check_positions,
    check_sigmas,
    dense_gram,
)
from covis.graph.rigidity import (
    _edge_vectors,
    expected_rank,
    laplacian_bound,
    rigidity_gram,
    trivial_motions,
)

if TYPE_CHECKING:
    import scipy.sparse as sp

__all__ = ["crlb_anchor_free", "crlb_gauge_fixed", "fisher_information", "gauge_frame"]

_RANK_RTOL = 1e-12
"""Fisher information is singular when its first non-trivial eigenvalue is below this
fraction of its largest (the bound is then reported as ``inf``)."""

DENSE_MAX_NODES = 150
"""Frameworks up to this many nodes use dense eigen-decompositions; larger ones sparse LU."""


def _check_method(method: str) -> None:
    if method not in ("auto", "dense", "sparse"):
        raise ValueError(f"method must be auto, dense or sparse, got {method!r}")


def _sparse_fim(p: FloatArray, edges: npt.ArrayLike, sigmas_m: npt.ArrayLike) -> sp.csr_array:
    e = check_edges(p.shape[0], edges)
    s = check_sigmas(sigmas_m, e.shape[0])
    return rigidity_gram(p, e, weights=1.0 / s**2, unit=True)


def _sparse_observable(fim: sp.csr_array, p: FloatArray) -> FloatArray | None:
    """Orthonormal trivial motions if the information is positive definite beyond them."""
    n, d = p.shape
    basis = orthonormal_basis(trivial_motions(p))
    if basis.shape[1] < d * n - expected_rank(n, d):
        return None
    lam = smallest_nontrivial_eigenvalue(fim, basis)
    # lambda_max(F) <= max(w) lambda_max(R_u^T R_u) <= max(w) * laplacian_bound: a ratio
    # above the threshold against the bound passes without the largest eigenvalue.
    bound = _weight_bound(fim)
    if lam > _RANK_RTOL * bound:
        return basis
    if lam <= _RANK_RTOL * largest_eigenvalue(fim):
        return None
    return basis


def _weight_bound(fim: sp.csr_array) -> float:
    """Upper bound on lambda_max(F): Gershgorin on the (sparse) Fisher information."""
    return float(np.abs(fim).sum(axis=1).max())


def _pinv_diagonal(fim: sp.csr_array | None, p: FloatArray, edges: npt.ArrayLike,
                   basis: FloatArray, sigmas_m: FloatArray) -> FloatArray | None:
    """Diagonal of ``pinv(F)`` by an exact block-tridiagonal Cholesky of the grounded ``F``
    (:mod:`covis.graph._tridiag`; breadth-first levels of the edge set), a
    domain-decomposed one when a pivot block fails.

    With ``G`` the grounded inverse and ``P = I - T T^T`` the pseudo-inverse is ``P G P``,
    whose diagonal needs ``diag(G)``, ``G T`` and ``T^T G T``. None if ``F`` is singular.
    ``fim``: the sparse ``F`` when already built (else built for the fallback only).
    """
    from covis.graph._tridiag import grounded_factor, pinv_diagonal_from

    n, d = p.shape
    e = check_edges(n, edges)
    pinned = pinned_coordinates(basis)
    tri = grounded_factor(p, e, 1.0 / sigmas_m**2, True, pinned)
    if tri is not None and tri.ok:
        return pinv_diagonal_from(tri, basis)
    from covis.graph._blocksolve import DomainCholesky, coordinate_partition

    if fim is None:
        fim = rigidity_gram(p, e, weights=1.0 / sigmas_m**2, unit=True)
    factor = DomainCholesky(fim, coordinate_partition(p, e, d, pinned))
    if not factor.ok:
        return pinv_diagonal(fim, basis)
    diag_g = factor.inverse_diagonal(d * n)
    gt = factor.solve(basis)
    st = basis.T @ gt
    out: FloatArray = (diag_g - 2.0 * np.sum(basis * gt, axis=1)
                       + np.einsum("aj,jl,al->a", basis, st, basis))
    return out


def _certified_observable(p: FloatArray, e: npt.NDArray[np.int64], w: FloatArray,
                          gram_lambda4: float) -> bool:
    """Does the rigidity eigenvalue (W = I, rows p_i - p_j) certify that the information
    is positive definite beyond the trivial motions?

    ``lambda_min(F) >= w_min lambda_4 / max_len^2`` on the complement of the trivial
    motions and ``lambda_max(F) <= w_max laplacian_bound``: a ratio above the rank
    tolerance means the eigenvalue test of :func:`_sparse_observable` passes too.
    """
    if e.shape[0] == 0 or not gram_lambda4 > 0.0:
        return False
    length = np.linalg.norm(p[e[:, 0]] - p[e[:, 1]], axis=1)
    if length.min() == 0.0:
        return False
    ratio = (float(w.min()) * gram_lambda4 / float(length.max()) ** 2
             / (float(w.max()) * laplacian_bound(p.shape[0], e)))
    return ratio > _RANK_RTOL


def crlb_anchor_free_sparse(p: FloatArray, edges: npt.ArrayLike, sigmas_m: npt.ArrayLike,
                            gram_lambda4: float | None = None) -> FloatArray:
    """The sparse path of :func:`crlb_anchor_free` (``n > d + 1``). ``gram_lambda4``: the
    rigidity eigenvalue at ``p`` when already known (W = I, rows p_i - p_j); a clearly
    positive one certifies observability without an eigen-solve of ``F``."""
    n, d = p.shape
    e = check_edges(n, edges)
    s = check_sigmas(sigmas_m, e.shape[0])
    fim_s: sp.csr_array | None = None
    basis: FloatArray | None
    if gram_lambda4 is not None and _certified_observable(p, e, 1.0 / s**2, gram_lambda4):
        basis = orthonormal_basis(trivial_motions(p))
        if basis.shape[1] < d * n - expected_rank(n, d):
            basis = None
    else:
        fim_s = rigidity_gram(p, e, weights=1.0 / s**2, unit=True)
        basis = _sparse_observable(fim_s, p)
    diag = None if basis is None else _pinv_diagonal(fim_s, p, e, basis, s)
    if diag is None:
        return np.full(n, np.inf)
    out: FloatArray = np.sqrt(np.maximum(diag.reshape(n, d).sum(axis=1), 0.0))
    return out


def fisher_information(
    positions: npt.ArrayLike, edges: npt.ArrayLike, sigmas_m: npt.ArrayLike
) -> FloatArray:
    """Dense (d*N, d*N) Fisher information ``R_u^T diag(1/sigma^2) R_u`` (unit rows).

    For ranges ``r_k = |p_i - p_j| + n_k`` with independent Gaussian ``n_k ~ N(0, sigma_k^2)``.
    ``sigmas_m`` is (E,) or a scalar.
    """
    p = check_positions(positions)
    e = check_edges(p.shape[0], edges)
    s = check_sigmas(sigmas_m, e.shape[0])
    _edge_vectors(p, e, True)  # raises on coincident positions
    return dense_gram(p, e, 1.0 / s**2, unit=True)


def _per_node_rmse(cov: FloatArray, n: int, d: int) -> FloatArray:
    var = np.diagonal(cov).reshape(n, d).sum(axis=1)
    out: FloatArray = np.sqrt(np.maximum(var, 0.0))
    return out


def crlb_anchor_free(
    positions: npt.ArrayLike,
    edges: npt.ArrayLike,
    sigmas_m: npt.ArrayLike,
    *,
    method: str = "auto",
) -> FloatArray:
    """(N,) per-node RMSE bound (m) of anchor-free localization: blocks of ``pinv(F)``.

    The bound holds for the error left after the best rigid alignment to the truth;
    ``sum(result**2)`` is ``trace(pinv(F))``. All entries are ``inf`` when the framework is
    not infinitesimally rigid (some non-trivial motion is unobservable). ``method``: "dense"
    (eigendecomposition), "sparse" (grounded sparse LU, only the diagonal of the
    pseudo-inverse is formed) or "auto" (by size).
    """
    _check_method(method)
    p = check_positions(positions)
    n, d = p.shape
    n_trivial = d * n - expected_rank(n, d)
    if method == "sparse" or (method == "auto" and n > DENSE_MAX_NODES):
        if n > d + 1:
            return crlb_anchor_free_sparse(p, edges, sigmas_m)
    fim = fisher_information(p, edges, sigmas_m)
    vals, vecs = np.linalg.eigh(fim)
    if vals.size == 0:
        return np.zeros(n)
    top = max(float(vals[-1]), 0.0)
    if n_trivial >= vals.size or vals[n_trivial] <= _RANK_RTOL * top:
        return np.full(n, np.inf)
    v = vecs[:, n_trivial:]
    cov: FloatArray = (v / vals[n_trivial:]) @ v.T
    return _per_node_rmse(cov, n, d)


def gauge_frame(positions: npt.ArrayLike, origin: int, axis: int) -> FloatArray:
    """Positions moved so node ``origin`` is at (0, 0) and node ``axis`` on the +x axis (2D)."""
    p = check_positions(positions)
    n, d = p.shape
    if d != 2:
        raise GraphError(f"the gauge (origin, +x axis) is defined in the plane, got dim {d}")
    for name, idx in (("origin", origin), ("axis", axis)):
        if not 0 <= idx < n:
            raise GraphError(f"{name} node index {idx} outside 0..{n - 1}")
    if origin == axis:
        raise GraphError("origin and axis nodes must differ")
    q = p - p[origin]
    ang = np.arctan2(q[axis, 1], q[axis, 0])
    if np.hypot(q[axis, 0], q[axis, 1]) == 0.0:
        raise GraphError("origin and axis nodes coincide: the +x axis is undefined")
    c, s = np.cos(-ang), np.sin(-ang)
    rot = np.array([[c, -s], [s, c]])
    out: FloatArray = q @ rot.T
    return out


def crlb_gauge_fixed(
    positions: npt.ArrayLike,
    edges: npt.ArrayLike,
    sigmas_m: npt.ArrayLike,
    origin: int,
    axis: int,
    *,
    method: str = "auto",
) -> FloatArray:
    """(N,) per-node RMSE bound (m) in the gauge frame: ``origin`` at (0,0), ``axis`` on +x.

    The gauge fixes x and y of ``origin`` and y of ``axis``; those columns of the Fisher
    information (evaluated in the gauge frame) are removed and the rest is inverted. The
    ``origin`` node's bound is 0 and the ``axis`` node's is its x-error bound. ``inf`` when
    the reduced information is singular (not infinitesimally rigid). ``method`` as in
    :func:`crlb_anchor_free`.
    """
    _check_method(method)
    q = gauge_frame(positions, origin, axis)
    n = q.shape[0]
    fixed = np.array([2 * origin, 2 * origin + 1, 2 * axis + 1])
    if (method == "sparse" or (method == "auto" and n > DENSE_MAX_NODES)) and n > 3:
        fim_s = _sparse_fim(q, edges, sigmas_m)
        diag = None
        if _sparse_observable(fim_s, q) is not None:
            diag = grounded_inverse_diagonal(fim_s, fixed.astype(np.intp))
        if diag is None:
            return np.full(n, np.inf)
        out: FloatArray = np.sqrt(np.maximum(diag.reshape(n, 2).sum(axis=1), 0.0))
        return out
    fim = fisher_information(q, edges, sigmas_m)
    free = np.setdiff1d(np.arange(2 * n), fixed)
    sub = fim[np.ix_(free, free)]
    vals = np.linalg.eigvalsh(sub) if sub.size else np.zeros(0)
    if vals.size and vals[0] <= _RANK_RTOL * max(float(vals[-1]), 0.0):
        return np.full(n, np.inf)
    cov = np.zeros((2 * n, 2 * n))
    if sub.size:
        cov[np.ix_(free, free)] = np.linalg.inv(sub)
    return _per_node_rmse(cov, n, 2)
