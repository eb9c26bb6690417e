"""Compiled (numba) kernels of the tracker's local (Schmidt) update.

The update of a chunk of m ranges (:meth:`covis.localization.tracker.RangeTracker._update`)
needs H P and H P H^T for a measurement matrix H with K entries per row (two nodes'
positions and velocities, a bias), and after the row downdate of the touched states the
columns of P restored from those rows.  Done with numpy, H P is either K fancy row
gathers of P or a dense (m x w) BLAS product, which costs 2 w / K times the K m n
multiply-adds of the sparse product (w: the touched states, about 240 for 128 ranges of a
200-node team); the column write of a row band is an unblocked transposed copy whose
strided reads miss the cache on every element.  The kernels below do the sparse products
row by row (contiguous inner loops) and the transposed copy in tiles.  Imported lazily
(numba takes a few hundred milliseconds to import); compiled on first use and cached next
to this file.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: rows per tile of the transposed copy (its written cache lines stay in L1)
_TILE = 64


@njit(cache=True, nogil=True, error_model="numpy")
def sparse_rows_product(hc: np.ndarray, hv: np.ndarray, P: np.ndarray) -> np.ndarray:
    """H P (m, n) for H given as ``hv[i, k]`` at column ``hc[i, k]`` (zeros skipped)."""
    m, kk = hc.shape
    n = P.shape[1]
    out = np.zeros((m, n))
    for i in range(m):
        for k in range(kk):
            v = hv[i, k]
            if v != 0.0:
                r = hc[i, k]
                for j in range(n):
                    out[i, j] += v * P[r, j]
    return out


@njit(cache=True, nogil=True, error_model="numpy")
def sparse_gram(HP: np.ndarray, hc: np.ndarray, hv: np.ndarray) -> np.ndarray:
    """H P H^T (m, m), symmetrized, from H P and the sparse H."""
    m, kk = hc.shape
    S = np.zeros((m, m))
    for i in range(m):
        for j in range(m):
            s = 0.0
            for k in range(kk):
                s += hv[j, k] * HP[i, hc[j, k]]
            S[i, j] = s
    for i in range(m):
        for j in range(i):
            s = 0.5 * (S[i, j] + S[j, i])
            S[i, j] = s
            S[j, i] = s
    return S


@njit(cache=True, nogil=True, error_model="numpy")
def rows_to_columns(P: np.ndarray, a: int, b: int) -> None:
    """Make P symmetric again after its rows a:b changed: the block (a:b, a:b) becomes
    its symmetric part, the columns a:b outside it the transpose of the rows."""
    n = P.shape[0]
    for i in range(a, b):
        for j in range(a, i):
            s = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = s
            P[j, i] = s
    for lo, hi in ((0, a), (b, n)):
        for r0 in range(lo, hi, _TILE):
            r1 = min(r0 + _TILE, hi)
            for c in range(a, b):
                for r in range(r0, r1):
                    P[r, c] = P[c, r]


def warm_up() -> None:
    """Load (or compile) every kernel for the array layouts the tracker passes (the whole
    covariance and a leading block of it), so that the first update does not pay it."""
    P = np.eye(4)
    hc = np.zeros((1, 1), dtype=np.int64)
    hv = np.ones((1, 1))
    for Pa in (P, P[:3, :3]):
        sparse_gram(sparse_rows_product(hc, hv, Pa), hc, hv)
        rows_to_columns(Pa, 0, 1)
