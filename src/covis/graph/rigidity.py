"""Rigidity matrix, infinitesimal rigidity (rank test) and the rigidity eigenvalue."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from covis.errors import GraphError
from covis.graph._sparse_eig import (
    factor_block,
    orthonormal_basis,
    pinned_coordinates,
    smallest_nontrivial_eigenvalue,
    start_vector,
)
from covis.graph._validate import (
    FloatArray,
    check_edges,
    check_positions,
    check_weights,
    dense_gram,
)
from covis.graph.pebble import pebble_game

if TYPE_CHECKING:
    import scipy.sparse as sp

__all__ = [
    "DENSE_MAX_NODES",
    "expected_rank",
    "is_infinitesimally_rigid",
    "rigidity_eigenvalue",
    "rigidity_gram",
    "rigidity_matrix",
    "rigidity_rank",
    "trivial_motions",
]

DENSE_MAX_NODES = 130
"""Frameworks up to this many nodes use dense ``eigvalsh``; larger ones the sparse solver."""


def _edge_vectors(p: FloatArray, e: npt.NDArray[np.int64], unit: bool) -> FloatArray:
    diff: FloatArray = p[e[:, 0]] - p[e[:, 1]]
    if unit:
        length = np.linalg.norm(diff, axis=1)
        zero = length == 0.0
        if zero.any():
            k = int(np.flatnonzero(zero)[0])
            raise GraphError(
                f"edge {k} ({e[k, 0]}, {e[k, 1]}) joins coincident positions: "
                "its unit row is undefined"
            )
        diff = diff / length[:, None]
    return diff


def rigidity_matrix(
    positions: npt.ArrayLike, edges: npt.ArrayLike, *, unit: bool = False
) -> sp.csr_array:
    """(E, d*N) rigidity matrix: row k has p_i - p_j on node i's columns, p_j - p_i on j's.

    With ``unit=True`` each row is divided by the edge length (direction cosines), which is
    the Jacobian of the ranges ``|p_i - p_j|``; the default rows are half the Jacobian of
    the squared ranges.
    """
    import scipy.sparse as sp

    p = check_positions(positions)
    n, d = p.shape
    e = check_edges(n, edges)
    diff = _edge_vectors(p, e, unit)
    n_e = e.shape[0]
    rows = np.repeat(np.arange(n_e), 2 * d)
    dims = np.arange(d)
    cols = np.concatenate([d * e[:, :1] + dims, d * e[:, 1:] + dims], axis=1).reshape(-1)
    vals = np.concatenate([diff, -diff], axis=1).reshape(-1)
    return sp.csr_array((vals, (rows, cols)), shape=(n_e, d * n))


def rigidity_gram(
    positions: npt.ArrayLike,
    edges: npt.ArrayLike,
    *,
    weights: npt.ArrayLike | None = None,
    unit: bool = False,
) -> sp.csr_array:
    """The symmetric (d*N, d*N) matrix ``R^T W R`` with ``W = diag(weights)`` (I by default)."""
    import scipy.sparse as sp

    p = check_positions(positions)
    e = check_edges(p.shape[0], edges)
    w = check_weights(weights, e.shape[0])
    r = rigidity_matrix(p, e, unit=unit)
    gram = r.T @ (r * w[:, None])
    return sp.csr_array(gram)


def expected_rank(n_nodes: int, dim: int) -> int:
    """Rank of the rigidity matrix of an infinitesimally rigid framework of N nodes in R^d.

    ``d*N - d(d+1)/2`` when N >= d + 1; for N <= d the complete graph on points in general
    position has rank N(N-1)/2 (all its edges are independent).
    """
    if dim not in (2, 3):
        raise GraphError(f"dim must be 2 or 3, got {dim}")
    if n_nodes < 0:
        raise GraphError(f"n_nodes must be >= 0, got {n_nodes}")
    if n_nodes >= dim + 1:
        return dim * n_nodes - dim * (dim + 1) // 2
    return n_nodes * (n_nodes - 1) // 2


def rigidity_rank(positions: npt.ArrayLike, edges: npt.ArrayLike) -> int:
    """Numerical rank of the rigidity matrix, with a tolerance independent of the scale of p.

    Rows are normalised to unit length (scaling a row keeps the rank, and unit rows do not
    change when p is scaled or moved); the rank counts singular values above
    ``s_max * max(E, d*N) * eps``. Zero-length edges give zero rows. Large frameworks first
    try a sparse certificate (plane: the pebble-game basis rows are well independent at p;
    rigid or 3D: full rank, first non-trivial eigenvalue of the unit-row Gram matrix > 1e-8
    of a bound on its largest) and fall back to the dense SVD when it does not apply
    (positions where the rank is numerically ambiguous, or non-rigid 3D frameworks).
    """
    p = check_positions(positions)
    n, d = p.shape
    e = check_edges(n, edges)
    if e.shape[0] == 0 or n == 0:
        return 0
    diff = p[e[:, 0]] - p[e[:, 1]]
    length = np.linalg.norm(diff, axis=1)
    keep = length > 0.0
    if not keep.any():
        return 0
    if n > DENSE_MAX_NODES and keep.all():
        certified = _certified_generic_rank(p, e) if d == 2 else _certified_full_rank(p, e)
        if certified is not None:
            return certified
    unit_diff = diff[keep] / length[keep, None]
    ek = e[keep]
    dense = np.zeros((ek.shape[0], d * n))
    rows = np.arange(ek.shape[0])
    for c in range(d):
        dense[rows, d * ek[:, 0] + c] = unit_diff[:, c]
        dense[rows, d * ek[:, 1] + c] = -unit_diff[:, c]
    s = np.linalg.svd(dense, compute_uv=False)
    tol = s[0] * max(dense.shape) * np.finfo(np.float64).eps
    return int(np.count_nonzero(s > tol))


_CERTIFY_RTOL = 1e-8


def laplacian_bound(n: int, e: npt.NDArray[np.int64]) -> float:
    """Upper bound on the largest eigenvalue of the unit-row Gram ``R_u^T R_u``.

    ``R_u^T R_u = sum_k (e_i - e_j)(e_i - e_j)^T (x) u_k u_k^T <= L (x) I`` (``u_k u_k^T <=
    I``), and ``lambda_max(L) <= max over edges ij of deg_i + deg_j``.
    """
    if e.shape[0] == 0:
        return 0.0
    degree = np.bincount(e.reshape(-1), minlength=n)
    return float((degree[e[:, 0]] + degree[e[:, 1]]).max())


def certified_by_eigenvalue(p: FloatArray, e: npt.NDArray[np.int64], lam4: float) -> bool:
    """Does the rigidity eigenvalue (W = I, rows p_i - p_j) certify the full rank?

    ``lambda_min(R_u^T R_u) >= lambda_4 / max_len^2`` (the unit rows are the rows divided
    by lengths of at most max_len), so a ratio ``lambda_4 / max_len^2 / laplacian_bound``
    above 1e-8 means ``sigma_min / sigma_max > 1e-4`` for the unit-row matrix, far above
    the SVD tolerance ``max(E, dN) eps``: the dense SVD would count the expected rank.
    """
    if e.shape[0] == 0 or lam4 <= 0.0:
        return False
    length = np.linalg.norm(p[e[:, 0]] - p[e[:, 1]], axis=1)
    if length.min() == 0.0:
        return False
    bound = laplacian_bound(p.shape[0], e)
    return lam4 / float(length.max()) ** 2 / bound > _CERTIFY_RTOL


def certified_redundant(p: FloatArray, e: npt.NDArray[np.int64]) -> bool:
    """True when every edge provably lies on a circuit (an infinitesimally rigid ``p``).

    A self-stress ``w`` (``R^T w = 0``) with ``w_k != 0`` shows that row k is spanned by the
    others, so removing edge k keeps the rank at p, hence generic rigidity: k lies on a
    circuit of the rigidity matroid. One random self-stress, ``w = z - R_u G^+ R_u^T z``
    (``G = R_u^T R_u`` grounded; its block-tridiagonal Cholesky, NumPy only, up to
    :data:`covis.graph._tridiag.EIGEN_MAX_NODES` nodes, else or when that fails a sparse
    LU), is non-zero on every circuit edge with probability one; the test accepts when every ``|w_k|`` exceeds 1e-6 of ``|z|/sqrt(E)`` (far above the
    solve's error) and the residual ``|R_u^T w|`` is below 1e-9 of ``|R_u^T z|``. False
    means "not certified" (the pebble game decides), never "no".
    """
    from covis.graph._tridiag import EIGEN_MAX_NODES, grounded_factor

    n, d = p.shape
    if e.shape[0] == 0:
        return False
    if n > EIGEN_MAX_NODES:
        return _certified_redundant_lu(p, e)
    basis = orthonormal_basis(trivial_motions(p))
    if basis.shape[1] < d * n - expected_rank(n, d):
        return False
    diff = _edge_vectors(p, e, True)
    factor = grounded_factor(p, e, np.ones(e.shape[0]), True, pinned_coordinates(basis))
    if factor is None or not factor.ok:
        return _certified_redundant_lu(p, e)
    z = start_vector(e.shape[0])

    def r_t(y: FloatArray) -> FloatArray:  # R_u^T y
        out = np.zeros((n, d))
        for c in range(d):
            yc = y * diff[:, c]
            out[:, c] = (np.bincount(e[:, 0], weights=yc, minlength=n)
                         - np.bincount(e[:, 1], weights=yc, minlength=n))
        return out.reshape(-1)

    b = r_t(z)
    x = factor.solve(b).reshape(n, d)
    w: FloatArray = z - np.einsum("kc,kc->k", diff, x[e[:, 0]] - x[e[:, 1]])
    if float(np.linalg.norm(r_t(w))) > 1e-9 * float(np.linalg.norm(b)):
        return False
    return bool(np.abs(w).min() > 1e-6 * float(np.linalg.norm(z)) / np.sqrt(e.shape[0]))


def _certified_redundant_lu(p: FloatArray, e: npt.NDArray[np.int64]) -> bool:
    """:func:`certified_redundant` with the grounded Gram factored by a sparse LU.

    A self-stress ``w`` (``R^T w = 0``) with ``w_k != 0`` shows that row k is spanned by the
    others, so removing edge k keeps the rank at p, hence generic rigidity: k lies on a
    circuit of the rigidity matroid. One random self-stress, ``w = z - R_u G^+ R_u^T z``
    (``G = R_u^T R_u`` grounded, sparse LU), is non-zero on every circuit edge with
    probability one; the test accepts when every ``|w_k|`` exceeds 1e-6 of ``|z|/sqrt(E)``
    (far above the solve's error) and the residual ``|R_u^T w|`` is below 1e-9 of
    ``|R_u^T z|``. False means "not certified" (the pebble game decides), never "no".
    """
    n, d = p.shape
    if e.shape[0] == 0:
        return False
    basis = orthonormal_basis(trivial_motions(p))
    if basis.shape[1] < d * n - expected_rank(n, d):
        return False
    r = rigidity_matrix(p, e, unit=True)
    gram = rigidity_gram(p, e, unit=True)
    free = np.setdiff1d(np.arange(d * n), pinned_coordinates(basis), assume_unique=True)
    lu = factor_block(gram, free)
    if lu is None:
        return False
    z = np.random.default_rng(0).standard_normal(e.shape[0])
    b = r.T @ z
    x = np.zeros(d * n)
    x[free] = lu.solve(b[free])
    w = z - r @ x
    if float(np.linalg.norm(r.T @ w)) > 1e-9 * float(np.linalg.norm(b)):
        return False
    # |w_k| ~ sqrt(1 - leverage_k) |N(0, 1)| on a circuit edge, rounding (~1e-12) on a
    # coloop: the threshold is relative to z, never to w (w = 0 when there is no stress).
    return bool(np.abs(w).min() > 1e-6 * float(np.linalg.norm(z)) / np.sqrt(e.shape[0]))


def _certified_full_rank(p: FloatArray, e: npt.NDArray[np.int64]) -> int | None:
    """Fast sufficient test for rank = expected rank on large frameworks (any dim).

    With unit rows, ``sigma_min^2 / sigma_max^2`` of the non-trivial part is the ratio of
    the first non-trivial to the largest eigenvalue of ``R_u^T R_u``; the largest is
    bounded by :func:`laplacian_bound`. A ratio above 1e-8 is far above the SVD tolerance
    (~(max(E, dN) eps)^2) and the solver's error, so the dense SVD would count the full
    rank. Otherwise: None.
    """
    n, d = p.shape
    basis = orthonormal_basis(trivial_motions(p))
    if basis.shape[1] < d * n - expected_rank(n, d):
        return None
    gram = rigidity_gram(p, e, unit=True)
    lam = smallest_nontrivial_eigenvalue(gram, basis)
    if lam > _CERTIFY_RTOL * laplacian_bound(n, e):
        return expected_rank(n, d)
    return None


def _certified_generic_rank(p: FloatArray, e: npt.NDArray[np.int64]) -> int | None:
    """Fast sufficient rank test in the plane: the pebble-game rank, if p realises it.

    The rank at any p is at most the generic rank r (pebble game), and at least the rank
    of the r rows of a pebble-game basis; those rows are independent iff their (sparse,
    r x r) row Gram matrix is positive definite, certified when its smallest eigenvalue
    exceeds 1e-8 of the bound on its largest (:func:`laplacian_bound` of the basis edges;
    the row Gram has the non-zero eigenvalues of the column Gram). A generically rigid
    graph is certified on the column Gram instead (:func:`_certified_full_rank`).
    """
    n = p.shape[0]
    game = pebble_game(n, e, components=False)
    if game.rank == 0:
        return 0
    if game.generically_rigid:
        return _certified_full_rank(p, e)
    import scipy.sparse as sp

    basis_edges = e[game.independent]
    rows = rigidity_matrix(p, basis_edges, unit=True)
    row_gram = sp.csr_array(rows @ rows.T)
    lam = smallest_nontrivial_eigenvalue(row_gram, np.zeros((game.rank, 0)))
    if lam > _CERTIFY_RTOL * laplacian_bound(n, basis_edges):
        return game.rank
    return None


def is_infinitesimally_rigid(positions: npt.ArrayLike, edges: npt.ArrayLike) -> bool:
    """True iff rank R(p) equals :func:`expected_rank` (a single node is rigid)."""
    p = check_positions(positions)
    n, d = p.shape
    if n <= 1:
        return True
    return rigidity_rank(p, edges) == expected_rank(n, d)


def trivial_motions(positions: npt.ArrayLike) -> FloatArray:
    """(d*N, d(d+1)/2) translations and infinitesimal rotations about the centroid.

    They lie in the null space of ``R(p)`` for every framework; columns are not normalised
    and may be dependent for degenerate (e.g. collinear) positions.
    """
    p = check_positions(positions)
    n, d = p.shape
    c = p - p.mean(axis=0)
    cols: list[FloatArray] = []
    for axis in range(d):
        t = np.zeros((n, d))
        t[:, axis] = 1.0
        cols.append(t.reshape(-1))
    if d == 2:
        cols.append(np.stack([-c[:, 1], c[:, 0]], axis=1).reshape(-1))
    else:
        for axis in range(3):
            omega = np.zeros(3)
            omega[axis] = 1.0
            cols.append(np.cross(omega, c).reshape(-1))
    return np.stack(cols, axis=1)


def rigidity_eigenvalue(
    positions: npt.ArrayLike,
    edges: npt.ArrayLike,
    *,
    weights: npt.ArrayLike | None = None,
    unit: bool = False,
    method: str = "auto",
) -> float:
    """The (d(d+1)/2 + 1)-th smallest eigenvalue of ``R^T W R`` (lambda_4 in the plane).

    It is > 0 iff the framework is infinitesimally rigid. For N <= d (fewer nodes than a
    simplex) the trivial motions number d*N - N(N-1)/2 and the eigenvalue after them is
    returned. ``weights`` is the diagonal of W (e.g. 1/sigma^2), ``unit`` selects unit rows.
    ``method`` "dense" uses ``numpy.linalg.eigvalsh``; "sparse" deflates the trivial motions
    and runs Lanczos on the exact pseudo-inverse: the block-tridiagonal Cholesky of
    :mod:`covis.graph._tridiag`, NumPy only, while scipy is not imported (see
    :func:`covis.graph._tridiag.numpy_path`), else (and when the graph is not connected or the
    matrix is numerically singular) a sparse LU and ARPACK; "auto" picks by size.
    """
    if method not in ("auto", "dense", "sparse"):
        raise ValueError(f"method must be auto, dense or sparse, got {method!r}")
    p = check_positions(positions)
    n, d = p.shape
    if n < 2:
        raise GraphError(f"the rigidity eigenvalue needs at least 2 nodes, got {n}")
    e = check_edges(n, edges)
    w = check_weights(weights, e.shape[0])
    n_trivial = d * n - expected_rank(n, d)
    use_dense = method == "dense" or (method == "auto" and n <= DENSE_MAX_NODES)
    if use_dense or n <= d + 1:
        if unit:
            _edge_vectors(p, e, unit)  # raises on coincident positions, as the sparse path
        vals = np.linalg.eigvalsh(dense_gram(p, e, w, unit))
        return max(float(vals[n_trivial]), 0.0)
    if unit:
        _edge_vectors(p, e, unit)  # raises on coincident positions
    basis = orthonormal_basis(trivial_motions(p))
    if basis.shape[1] < n_trivial:
        # Positions do not span R^d (e.g. collinear in the plane): with N >= d + 1 such a
        # framework is never infinitesimally rigid, so the eigenvalue is exactly zero.
        return 0.0
    from covis.graph._tridiag import edge_outer, numpy_path
    from covis.graph._tridiag import smallest_nontrivial_eigenvalue as tridiag_eigenvalue

    if numpy_path(n):
        value = tridiag_eigenvalue(n, d, e, edge_outer(p, e, w, unit), basis)
        if value is not None:
            return value
    # disconnected, (nearly) singular or not converged: the sparse LU and ARPACK decide
    return smallest_nontrivial_eigenvalue(rigidity_gram(p, e, weights=w, unit=unit), basis)
