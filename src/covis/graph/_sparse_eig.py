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


def start_vector(n: int, seed: int = 0) -> FloatArray:
    """(n,) deterministic standard normal deviates (splitmix64 hashes of 0..2n-1 through
    Box-Muller), without importing ``numpy.random`` (with its ``secrets`` and ``hashlib``
    about 50-130 ms of a short process's start-up on this machine)."""
    with np.errstate(over="ignore"):
        z = (np.arange(2 * n, dtype=np.uint64) + np.uint64(2 * n * seed + 1)) * np.uint64(
            0x9E3779B97F4A7C15)
        z ^= z >> np.uint64(30)
        z *= np.uint64(0xBF58476D1CE4E5B9)
        z ^= z >> np.uint64(27)
        z *= np.uint64(0x94D049BB133111EB)
        z ^= z >> np.uint64(31)
    u = ((z >> np.uint64(11)).astype(np.float64) + 0.5) * 2.0**-53  # uniform in (0, 1)
    out: FloatArray = np.sqrt(-2.0 * np.log(u[:n])) * np.cos(2.0 * np.pi * u[n:])
    return out


def pinned_coordinates(null_basis: FloatArray) -> npt.NDArray[np.intp]:
    """``k`` coordinates on which the (n, k) orthonormal ``null_basis`` is best conditioned.

    The first ``k`` pivots of a column-pivoted QR of ``null_basis.T`` (Businger-Golub: at
    each step the coordinate whose row has the largest part orthogonal to the rows already
    chosen; as LAPACK ``dgeqp3``), here by Gram-Schmidt on the k columns (k <= 6).
    """
    k = null_basis.shape[1]
    if k == 0:
        return np.zeros(0, dtype=np.intp)
    rest = np.array(null_basis, dtype=np.float64)  # (n, k): rows are the candidates
    piv = np.zeros(k, dtype=np.intp)
    for step in range(k):
        j = int(np.argmax(np.einsum("ij,ij->i", rest, rest)))
        piv[step] = j
        q = rest[j] / np.linalg.norm(rest[j])
        rest -= np.outer(rest @ q, q)
        rest[j] = 0.0
    return np.sort(piv)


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


def smallest_nontrivial_eigenvalue(matrix: sp.csr_array, null_basis: FloatArray) -> float:
    """Smallest eigenvalue of PSD ``matrix`` restricted to the complement of ``null_basis``.

    ``null_basis`` (n, k) must have orthonormal columns with ``matrix @ null_basis == 0``.
    Lanczos (ARPACK) on the exact pseudo-inverse: measured faster here than block subspace
    iteration and than scipy's shift-invert mode on the same matrices.
    """
    import scipy.sparse.linalg as spla

    n = matrix.shape[0]
    k = null_basis.shape[1]
    m = n - k
    if m <= 0:
        raise ValueError("no non-trivial eigenvalue: null space fills the space")
    pinned = pinned_coordinates(null_basis)
    free = np.setdiff1d(np.arange(n), pinned, assume_unique=True)
    lu = factor_block(matrix, free)
    if lu is None:  # exactly singular: a non-trivial zero mode
        return 0.0

    def project(x: FloatArray) -> FloatArray:
        if k == 0:
            return x
        result: FloatArray = x - null_basis @ (null_basis.T @ x)
        return result

    def apply_pinv(x: FloatArray) -> FloatArray:
        x = project(np.asarray(x, dtype=np.float64).reshape(-1))
        y = np.zeros(n)
        y[free] = lu.solve(x[free])
        return project(y)

    if m == 1:
        v = project(np.ones(n)) if k else np.ones(n)
        mu = float(v @ apply_pinv(v)) / float(v @ v) if float(v @ v) > 0 else 0.0
    else:
        op = spla.LinearOperator((n, n), matvec=apply_pinv, dtype=np.float64)
        ncv = min(n - 1, 12)
        # Largest *magnitude*: a numerically singular block can have a tiny negative pivot,
        # which shows up as a huge negative eigenvalue of the inverse.
        vals = spla.eigsh(op, k=1, which="LM", ncv=ncv, tol=1e-10, return_eigenvectors=False,
                          v0=project(np.random.default_rng(0).standard_normal(n)))
        mu = float(vals[0])
    if not np.isfinite(mu) or mu <= 0:  # singular (zero mode): the eigenvalue is zero
        return 0.0
    return max(1.0 / mu, 0.0)


def lanczos_largest(apply: Callable[[FloatArray], FloatArray], v0: FloatArray, *,
                    tol: float = 1e-10, max_iterations: int = 300) -> float | None:
    """Largest eigenvalue of a symmetric positive semi-definite operator by Lanczos with
    full reorthogonalisation (NumPy only), started from ``v0``.

    Stops when the Ritz residual ``|A x - theta x| = beta_j |s_j|`` is at most ``tol *
    theta`` (ARPACK's criterion for ``eigsh(..., tol=tol)``), or on an invariant subspace.
    None when not converged within ``max_iterations`` (the caller decides otherwise).
    """
    n = v0.shape[0]
    norm0 = float(np.linalg.norm(v0))
    if norm0 == 0.0:
        return None
    m_max = min(max_iterations, n)
    basis = np.zeros((m_max + 1, n))
    basis[0] = v0 / norm0
    alpha = np.zeros(m_max)
    beta = np.zeros(m_max)
    for j in range(m_max):
        w = apply(basis[j])
        alpha[j] = float(basis[j] @ w)
        w -= alpha[j] * basis[j]
        if j:
            w -= beta[j - 1] * basis[j - 1]
        for _ in range(2):  # full reorthogonalisation, twice (CGS2)
            w -= (basis[:j + 1] @ w) @ basis[:j + 1]
        beta[j] = float(np.linalg.norm(w))
        tri = np.diag(alpha[:j + 1]) + np.diag(beta[:j], 1) + np.diag(beta[:j], -1)
        vals, vecs = np.linalg.eigh(tri)
        theta = float(vals[-1])
        if beta[j] * abs(float(vecs[-1, -1])) <= tol * abs(theta) or (
                beta[j] <= 1e-14 * abs(theta)):
            return theta
        if beta[j] == 0.0:
            return None
        basis[j + 1] = w / beta[j]
    return None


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
