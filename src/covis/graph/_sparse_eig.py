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

import numpy as np
import numpy.typing as npt
import scipy.linalg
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


def smallest_nontrivial_eigenvalue(matrix: sp.csr_array, null_basis: FloatArray) -> float:
    """Smallest eigenvalue of PSD ``matrix`` restricted to the complement of ``null_basis``.

    ``null_basis`` (n, k) must have orthonormal columns with ``matrix @ null_basis == 0``.
    """
    n = matrix.shape[0]
    k = null_basis.shape[1]
    m = n - k
    if m <= 0:
        raise ValueError("no non-trivial eigenvalue: null space fills the space")
    # Pin k coordinates where the trivial motions are best conditioned.
    _, _, piv = scipy.linalg.qr(null_basis.T, mode="economic", pivoting=True)
    pinned = np.sort(piv[:k])
    free = np.setdiff1d(np.arange(n), pinned, assume_unique=True)
    csc = sp.csc_matrix(matrix)
    block = csc[:, free][free, :]
    try:
        # Symmetric mode (minimum degree on A + A^T, diagonal pivots): the block is SPD
        # when the smallest non-trivial eigenvalue is positive.
        lu = spla.splu(block, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                       options={"SymmetricMode": True})
    except RuntimeError:  # exactly singular: a non-trivial zero mode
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
        ncv = min(n - 1, 24)
        # Largest *magnitude*: a numerically singular block can have a tiny negative pivot,
        # which shows up as a huge negative eigenvalue of the inverse.
        vals = spla.eigsh(op, k=1, which="LM", ncv=ncv, tol=1e-10, return_eigenvectors=False,
                          v0=project(np.random.default_rng(0).standard_normal(n)))
        mu = float(vals[0])
    if not np.isfinite(mu) or mu <= 0:  # singular (zero mode): the eigenvalue is zero
        return 0.0
    return max(1.0 / mu, 0.0)
