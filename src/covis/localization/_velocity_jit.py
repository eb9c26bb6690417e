"""Compiled (numba) kernel of the tracker's motion-switch velocity fits.

:meth:`covis.localization.tracker.RangeTracker._velocity_fit` re-solves each tested
node's position and velocity from its own recent ranges (the other ends held at their
estimates): a 4-parameter Huber Gauss-Newton fit per node, for every parked node every
0.2 s.  With numpy each step is a few dozen passes over the ranges plus batched 4x4
LAPACK calls; here it is one pass accumulating each node's normal equations, then each
node's 4x4 system solved by a hand-written Cholesky factorization (a LAPACK call per 4x4
system costs more than the system).  Imported lazily (numba takes a few hundred
milliseconds to import); compiled on first use and cached next to this file.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: a fit whose regularized normal matrix has a condition number above this is not valid
MAX_CONDITION = 1e12
#: the regularization added to the normal matrices' diagonal
RIDGE = 1e-9


@njit(cache=True, nogil=True, error_model="numpy")
def _factor(a: np.ndarray, L: np.ndarray) -> bool:
    """Cholesky factor ``L`` of the symmetric 4x4 ``a``; is ``a`` positive definite with
    a condition number below :data:`MAX_CONDITION`?  Cheap sufficient test first: with
    the factorization succeeding, lambda_min >= det / (trace / 3)^3 and lambda_max <=
    trace; the eigenvalues only when that bound is inconclusive."""
    det = 1.0
    for i in range(4):
        for j in range(i + 1):
            s = a[i, j]
            for p in range(j):
                s -= L[i, p] * L[j, p]
            if i == j:
                if not s > 0.0:
                    return False
                det *= s
                L[i, i] = np.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    tr = a[0, 0] + a[1, 1] + a[2, 2] + a[3, 3]
    if tr * (tr / 3.0) ** 3 < MAX_CONDITION * det:
        return True
    ev = np.linalg.eigvalsh(a)
    return bool(ev[0] > 0.0 and ev[3] < MAX_CONDITION * ev[0])


@njit(cache=True, nogil=True, error_model="numpy")
def _solve(L: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """out = (L L^T)^-1 b for a lower-triangular 4x4 Cholesky factor ``L``."""
    y = np.zeros(4)
    for i in range(4):
        s = b[i]
        for p in range(i):
            s -= L[i, p] * y[p]
        y[i] = s / L[i, i]
    for i in range(3, -1, -1):
        s = y[i]
        for p in range(i + 1, 4):
            s -= L[p, i] * out[p]
        out[i] = s / L[i, i]


@njit(cache=True, nogil=True, error_model="numpy")
def velocity_fit(row: np.ndarray, tau: np.ndarray, qx: np.ndarray, qy: np.ndarray,
                 dz2: np.ndarray, r: np.ndarray, theta: np.ndarray, sigma: float,
                 steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Huber Gauss-Newton fits of theta[k] = (px, py, vx, vy) (updated in place) to the
    ranges ``r`` of node ``row`` to the points (qx, qy) (vertical offsets^2 ``dz2``) at
    times ``tau``: model |p + v tau - q|, Huber threshold 2 sigma, weights 1 / sigma^2.

    Returns the velocity block of the inverse of the last step's normal matrix + RIDGE I
    (k, 2, 2) and which fits stayed valid (every step's normal matrix + RIDGE I regular:
    :func:`_factor`; an invalid fit stops moving)."""
    k = theta.shape[0]
    m = row.shape[0]
    live = np.ones(k, dtype=np.bool_)
    A = np.zeros((k, 4, 4))
    g = np.zeros((k, 4))
    step = np.zeros(4)
    areg = np.zeros((4, 4))
    L = np.zeros((k, 4, 4))
    inv_s2 = 1.0 / sigma**2
    for _ in range(steps):
        A[:] = 0.0
        g[:] = 0.0
        for i in range(m):
            n = row[i]
            t = tau[i]
            dx = theta[n, 0] + theta[n, 2] * t - qx[i]
            dy = theta[n, 1] + theta[n, 3] * t - qy[i]
            d = max(np.sqrt(dx * dx + dy * dy + dz2[i]), 1e-6)
            res = r[i] - d
            w = min(1.0, 2.0 * sigma / max(abs(res), 1e-12)) * inv_s2
            ux = dx / d
            uy = dy / d
            # J = (ux, uy, ux t, uy t): the upper triangle of w J^T J and w J^T res
            wxx = w * ux * ux
            wxy = w * ux * uy
            wyy = w * uy * uy
            An = A[n]
            An[0, 0] += wxx
            An[0, 1] += wxy
            An[1, 1] += wyy
            An[0, 2] += wxx * t
            An[0, 3] += wxy * t
            An[1, 2] += wxy * t
            An[1, 3] += wyy * t
            An[2, 2] += wxx * t * t
            An[2, 3] += wxy * t * t
            An[3, 3] += wyy * t * t
            gx = w * ux * res
            gy = w * uy * res
            g[n, 0] += gx
            g[n, 1] += gy
            g[n, 2] += gx * t
            g[n, 3] += gy * t
        for n in range(k):
            if not live[n]:
                continue
            for a in range(4):
                for b in range(4):
                    areg[a, b] = A[n, min(a, b), max(a, b)]
                areg[a, a] += RIDGE
            if not _factor(areg, L[n]):
                live[n] = False
                continue
            _solve(L[n], g[n], step)
            theta[n] += step
    cov = np.zeros((k, 2, 2))
    unit = np.zeros(4)
    col = np.zeros(4)
    for n in range(k):
        if not live[n]:
            continue
        for c in range(2):
            unit[:] = 0.0
            unit[2 + c] = 1.0
            _solve(L[n], unit, col)
            cov[n, 0, c] = col[2]
            cov[n, 1, c] = col[3]
    return cov, live


def warm_up() -> None:
    """Load (or compile) the kernel, so that the first fit does not pay it."""
    velocity_fit(np.zeros(6, dtype=np.int64), np.linspace(-1.0, 0.0, 6), np.ones(6),
                 np.arange(6.0), np.zeros(6), np.ones(6), np.zeros((1, 4)), 0.1, 1)
