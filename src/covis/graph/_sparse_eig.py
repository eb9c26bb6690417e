"""Smallest non-trivial eigenvalue of a sparse PSD matrix with a known null space.

For a symmetric positive semi-definite ``M`` whose null space contains the orthonormal
columns of ``T`` (graph Laplacian: constants; rigidity matrix: translations and rotations),
the smallest eigenvalue of ``M`` on the complement of ``T`` is ``1 / mu`` where ``mu`` is the
largest eigenvalue of the pseudo-inverse on that complement. The pseudo-inverse is applied
exactly, without a shift: pin ``k = rank(T)`` coordinates chosen so that ``T`` restricted to
them is invertible (pivoted QR), solve the remaining positive-definite block with a sparse
LU, and project onto the complement of ``T``. If the block is singular (the smallest
non-trivial eigenvalue is zero) the factorisation fails or ``mu`` is huge, giving ~0.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

FloatArray = npt.NDArray[np.float64]


def orthonormal_basis(vectors: FloatArray, rel_tol: float = 1e-10) -> FloatArray:
    """Orthonormal basis of the column span of ``vectors`` (drops dependent columns)."""
    u, s, _ = np.linalg.svd(vectors, full_matrices=False)
    if s.size == 0 or s[0] == 0.0:
        return np.zeros((vectors.shape[0], 0))
    keep = s > rel_tol * s[0]
    return np.ascontiguousarray(u[:, keep])


def pinned_coordinates(null_basis: FloatArray) -> npt.NDArray[np.intp]:
    """``k`` coordinates on which the (n, k) orthonormal ``null_basis`` is best conditioned."""
    import scipy.linalg

    k = null_basis.shape[1]
    if k == 0:
        return np.zeros(0, dtype=np.intp)
    _, _, piv = scipy.linalg.qr(null_basis.T, mode="economic", pivoting=True)
    return np.sort(piv[:k]).astype(np.intp)


def factor_block(matrix: sp.csr_array, free: npt.NDArray[np.intp]) -> spla.SuperLU | None:
    """Sparse LU of the principal block ``matrix[free][:, free]``; None if exactly singular."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    block = sp.csc_matrix(matrix)[:, free][free, :]
    try:
        # Symmetric mode (minimum degree on A + A^T, diagonal pivots): the block is SPD
        # whenever the matrix is positive definite on the complement of the pinned motions.
        return spla.splu(block, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                         options={"SymmetricMode": True})
    except RuntimeError:
        return None


DENSE_FACTOR_MAX = 700
"""Principal blocks up to this size are factored densely (LAPACK Cholesky), larger ones
with SuperLU: below it the dense factorisation and its triangular solves are faster."""


class BlockSolver:
    """Solves with the principal block ``matrix[free][:, free]`` of a PSD matrix.

    Dense Cholesky (``potrf``) for small blocks, sparse LU (symmetric mode) for large ones.
    ``ok`` is False when the block is not numerically positive definite (dense) or is
    exactly singular (sparse); ``solve`` must not be called then.
    """

    def __init__(self, matrix: sp.csr_array | FloatArray, free: npt.NDArray[np.intp]) -> None:
        import scipy.linalg.lapack
        import scipy.sparse as sp

        self.free = free
        self.size = int(free.size)
        self._chol: FloatArray | None = None
        self._lu: spla.SuperLU | None = None
        if self.size <= DENSE_FACTOR_MAX:
            dense = np.asarray(matrix) if isinstance(matrix, np.ndarray) else matrix.toarray()
            block = np.array(dense[np.ix_(free, free)], dtype=np.float64, order="F")
            chol, info = scipy.linalg.lapack.dpotrf(block, lower=False, clean=False,
                                                    overwrite_a=True)
            self.ok = info == 0
            self._chol = chol if self.ok else None
        else:
            self._lu = factor_block(sp.csr_array(matrix), free)
            self.ok = self._lu is not None

    def solve(self, rhs: FloatArray) -> FloatArray:
        """``block^{-1} rhs`` for (m,) or (m, k) ``rhs``."""
        import scipy.linalg.lapack

        if self._chol is not None:
            out, info = scipy.linalg.lapack.dpotrs(self._chol, rhs, lower=False)
            assert info == 0
            result: FloatArray = out
            return result
        assert self._lu is not None
        solved: FloatArray = self._lu.solve(np.asarray(rhs, dtype=np.float64))
        return solved

    def inverse_diagonal(self) -> FloatArray:
        """Diagonal of the inverse of the block."""
        import scipy.linalg.lapack

        if self._chol is not None:
            inv_u, info = scipy.linalg.lapack.dtrtri(self._chol, lower=False)
            assert info == 0
            # block = U^T U, so block^{-1} = U^{-1} U^{-T}: row norms of U^{-1}.
            diag: FloatArray = np.einsum("ij,ij->i", inv_u, inv_u)
            return diag
        assert self._lu is not None
        return _inverse_diagonal(self._lu, self.size)


@dataclass(frozen=True, eq=False)
class EigResult:
    """Smallest non-trivial eigenvalue, its Ritz block (warm start) and the iterations."""

    value: float
    vectors: FloatArray
    iterations: int


_BLOCK = 4
_RTOL = 1e-9
_MAX_ITER = 200


def _orth(x: FloatArray) -> FloatArray:
    u, s, _ = np.linalg.svd(x, full_matrices=False)
    keep = s > 1e-10 * s[0] if s.size and s[0] > 0 else np.zeros(0, dtype=bool)
    return np.ascontiguousarray(u[:, keep])


def pinv_subspace_iteration(
    solve: Callable[[FloatArray], FloatArray],
    null_basis: FloatArray,
    *,
    x0: FloatArray | None = None,
    block: int = _BLOCK,
    rtol: float = _RTOL,
) -> EigResult:
    """Smallest non-trivial eigenvalue from exact solves with the grounded matrix.

    ``solve(x)`` returns ``G x`` for (n, k) ``x``: the inverse of the matrix with ``k``
    pinned coordinates removed, zero on those rows. The pseudo-inverse ``A = P G P``
    (``P = I - T T^T``, ``T = null_basis``) is the inverse of the matrix on the complement
    of ``T``; block subspace iteration with Rayleigh-Ritz on ``span[X, A X]`` finds its
    largest eigenvalue ``mu = 1 / lambda``. It stops when the residual
    ``|A x - mu x| <= rtol * mu`` (eigenvalue error about ``rtol^2 mu / gap``). ``x0``
    (n, b): start block, e.g. the previous call's ``vectors``; one seeded random column is
    always added so that a new smallest mode is not missed (a seeded random block without
    ``x0``).
    """
    n, k = null_basis.shape
    t = null_basis
    b = max(1, min(block, n - k))

    def project(x: FloatArray) -> FloatArray:
        if k == 0:
            return x
        out: FloatArray = x - t @ (t.T @ x)
        return out

    def apply(x: FloatArray) -> FloatArray:
        return project(solve(project(x)))

    rng = np.random.default_rng(0)
    if x0 is not None and x0.ndim == 2 and x0.shape[0] == n and x0.shape[1] > 0:
        start = np.concatenate([x0[:, :b], rng.standard_normal((n, 1))], axis=1)
    else:
        start = rng.standard_normal((n, b))
    x = _orth(project(start))
    if x.shape[1] == 0:
        return EigResult(0.0, np.zeros((n, 0)), 0)
    ax = apply(x)
    mu = 0.0
    it = 0
    for it in range(1, _MAX_ITER + 1):
        q = _orth(np.concatenate([x, ax], axis=1))
        aq = apply(q)
        h = q.T @ aq
        w, v = np.linalg.eigh(0.5 * (h + h.T))
        # Largest *magnitude*: a numerically singular block can have a tiny negative
        # pivot, which shows up as a huge negative eigenvalue of the inverse.
        order = np.argsort(np.abs(w))[::-1][: min(b, w.size)]
        x, ax = q @ v[:, order], aq @ v[:, order]
        mu = float(w[order[0]])
        if not np.isfinite(mu) or mu <= 0.0:
            return EigResult(0.0, x, it)
        if float(np.linalg.norm(ax[:, 0] - mu * x[:, 0])) <= rtol * mu:
            break
    return EigResult(max(1.0 / mu, 0.0), x, it)


def smallest_nontrivial_eigenpairs(
    matrix: sp.csr_array | FloatArray,
    null_basis: FloatArray,
    *,
    x0: FloatArray | None = None,
    block: int = _BLOCK,
    rtol: float = _RTOL,
) -> EigResult:
    """Smallest eigenvalue of PSD ``matrix`` on the complement of ``null_basis``, warm-startable.

    ``null_basis`` (n, k) has orthonormal columns with ``matrix @ null_basis == 0``; ``k``
    coordinates are pinned (pivoted QR) and the rest is factored (:class:`BlockSolver`),
    then :func:`pinv_subspace_iteration`. Value 0 when the pinned block is singular.
    """
    n = matrix.shape[0]
    k = null_basis.shape[1]
    if n - k <= 0:
        raise ValueError("no non-trivial eigenvalue: null space fills the space")
    free = np.setdiff1d(np.arange(n), pinned_coordinates(null_basis), assume_unique=True)
    solver = BlockSolver(matrix, free)
    if not solver.ok:
        return EigResult(0.0, np.zeros((n, 0)), 0)

    def solve(x: FloatArray) -> FloatArray:
        y = np.zeros_like(x)
        y[free] = solver.solve(np.ascontiguousarray(x[free]))
        return y

    return pinv_subspace_iteration(solve, null_basis, x0=x0, block=block, rtol=rtol)


def smallest_nontrivial_eigenvalue(matrix: sp.csr_array, null_basis: FloatArray) -> float:
    """Smallest eigenvalue of PSD ``matrix`` restricted to the complement of ``null_basis``.

    ``null_basis`` (n, k) must have orthonormal columns with ``matrix @ null_basis == 0``.
    """
    return smallest_nontrivial_eigenpairs(matrix, null_basis).value


def largest_eigenvalue(matrix: sp.csr_array) -> float:
    """Largest eigenvalue of a symmetric sparse matrix (Lanczos; dense for tiny sizes)."""
    import scipy.sparse.linalg as spla

    n = matrix.shape[0]
    if n <= 3:
        return float(np.linalg.eigvalsh(matrix.toarray())[-1]) if n else 0.0
    vals = spla.eigsh(matrix, k=1, which="LA", tol=1e-8, return_eigenvectors=False,
                      v0=np.random.default_rng(0).standard_normal(n))
    return float(vals[0])


def _inverse_diagonal(lu: spla.SuperLU, m: int, chunk: int = 256) -> FloatArray:
    """Diagonal of the inverse of the factored (m, m) matrix, ``chunk`` columns at a time."""
    diag = np.zeros(m)
    for start in range(0, m, chunk):
        stop = min(start + chunk, m)
        rhs = np.zeros((m, stop - start))
        rhs[np.arange(start, stop), np.arange(stop - start)] = 1.0
        cols = lu.solve(rhs)
        diag[start:stop] = cols[np.arange(start, stop), np.arange(stop - start)]
    return diag


def grounded_inverse_diagonal(
    matrix: sp.csr_array, pinned: npt.NDArray[np.intp]
) -> FloatArray | None:
    """Diagonal of the inverse of ``matrix`` with the ``pinned`` rows/columns removed.

    Entries at pinned coordinates are 0. None if the reduced matrix is exactly singular.
    """
    n = matrix.shape[0]
    free = np.setdiff1d(np.arange(n), pinned, assume_unique=True)
    lu = factor_block(matrix, free)
    if lu is None:
        return None
    out = np.zeros(n)
    out[free] = _inverse_diagonal(lu, free.size)
    return out


def pinv_diagonal(matrix: sp.csr_array, null_basis: FloatArray) -> FloatArray | None:
    """Diagonal of the pseudo-inverse of PSD ``matrix`` whose null space is exactly
    ``span(null_basis)`` (orthonormal columns); None if the grounded block is singular.

    With ``G`` the grounded inverse (pinned coordinates zero) and ``P = I - T T^T``, the
    pseudo-inverse is ``P G P``, whose diagonal needs ``diag(G)``, ``G T`` and ``T^T G T``.
    """
    n = matrix.shape[0]
    t = null_basis
    pinned = pinned_coordinates(t)
    free = np.setdiff1d(np.arange(n), pinned, assume_unique=True)
    lu = factor_block(matrix, free)
    if lu is None:
        return None
    diag_g = np.zeros(n)
    diag_g[free] = _inverse_diagonal(lu, free.size)
    gt = np.zeros_like(t)
    gt[free] = lu.solve(np.ascontiguousarray(t[free]))
    s = t.T @ gt
    out: FloatArray = diag_g - 2.0 * np.sum(t * gt, axis=1) + np.einsum("aj,jl,al->a", t, s, t)
    return out
