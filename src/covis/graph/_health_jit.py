"""Compiled (numba) kernels of :class:`covis.graph.health.HealthAnalyzer`'s warm paths.

At N = 200 the arithmetic of one epoch is small (a few hundred thousand flops for the
eigenvalue, a few million for the CRLB); what the Python versions spent was the cost of
about a hundred NumPy / LAPACK calls of 20-80 us each. Here each path is one call:

- :func:`warm_eigen`: the preconditioned subspace iteration of the rigidity eigenvalue
  (Rayleigh-Ritz, residual, preconditioner, CGS2 orthogonalisation) with the basis stored
  as rows (every slice of the first ``m`` vectors is contiguous) and the operator
  ``R^T R x`` applied from the edge list (no matrix).
- :func:`crlb_pinv_diagonal`: assembly of the grounded Fisher information into the
  block-tridiagonal buffer, the block Cholesky factorisation, the Takahashi inverse
  diagonal and the projection onto the complement of the trivial motions (the same
  recurrences as :class:`covis.graph._tridiag.BlockTridiagonalCholesky`), with the block
  Cholesky and triangular inverse written out (no LAPACK error path to cross).

Imported lazily (numba takes a few hundred milliseconds to import); compiled on first use
and cached next to this file.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# status codes of warm_eigen
CONVERGED = 0
STALE = 1
BREAKDOWN = 2
EXHAUSTED = 3


@njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def gram_apply(ei: np.ndarray, ej: np.ndarray, diff: np.ndarray, x: np.ndarray,
               out: np.ndarray) -> None:
    """``out = R^T R x`` for the rigidity matrix with rows ``p_i - p_j`` (``diff``)."""
    d = diff.shape[1]
    out[:] = 0.0
    for k in range(ei.shape[0]):
        i = d * ei[k]
        j = d * ej[k]
        y = 0.0
        for a in range(d):
            y += diff[k, a] * (x[i + a] - x[j + a])
        for a in range(d):
            v = diff[k, a] * y
            out[i + a] += v
            out[j + a] -= v


@njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def _project_out(v: np.ndarray, rows: np.ndarray, m: int) -> None:
    """``v -= rows[:m]^T (rows[:m] v)`` (rows orthonormal)."""
    for c in range(m):
        s = 0.0
        for a in range(v.shape[0]):
            s += rows[c, a] * v[a]
        for a in range(v.shape[0]):
            v[a] -= s * rows[c, a]


@njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def _orth_rows(x: np.ndarray) -> np.ndarray:
    """Orthonormal rows spanning the rows of ``x`` (SVQB twice, directions below 1e-10 of
    the largest singular value dropped); (0, n) when ``x`` is zero."""
    for _ in range(2):
        w, v = np.linalg.eigh(x @ x.T)
        if w.size == 0 or w[-1] <= 0.0:
            return np.zeros((0, x.shape[1]))
        keep = np.flatnonzero(w > 1e-20 * w[-1])
        vk = np.ascontiguousarray(v[:, keep]) / np.sqrt(w[keep])
        x = np.ascontiguousarray(vk.T) @ x
    return x


@njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def warm_eigen(ei: np.ndarray, ej: np.ndarray, diff: np.ndarray, t_rows: np.ndarray,
               pinv: np.ndarray, start: np.ndarray, max_iterations: int, stale_at: int,
               keep_max: int, rtol: float, gap_rtol: float, eig_rtol: float,
               work: np.ndarray) -> tuple[float, int, int, np.ndarray]:
    """Smallest eigenvalue of ``R^T R`` on the complement of the rows of ``t_rows``.

    ``start``: (m0, n) start vectors (rows); ``pinv``: the dense preconditioner. Returns
    ``work``: a reusable (at least m0 + max_iterations, n) buffer for the basis. Returns
    ``(theta, status, iterations, basis_rows)``: status :data:`CONVERGED`, :data:`STALE`
    (iteration ``stale_at`` reached: refactor and call again with ``basis_rows``),
    :data:`BREAKDOWN` or :data:`EXHAUSTED` (the caller decides otherwise).
    """
    n = start.shape[1]
    s = start.copy()
    for c in range(s.shape[0]):
        row = s[c].copy()
        _project_out(row, t_rows, t_rows.shape[0])
        s[c] = row
    x0 = _orth_rows(s)
    m = x0.shape[0]
    if m == 0:
        return 0.0, BREAKDOWN, 0, x0
    total = m + max_iterations
    x = work[:total]
    gx = np.empty((m, n))
    x[:m] = x0
    for c in range(m):
        gram_apply(ei, ej, diff, x[c], gx[c])
    theta = 0.0
    resid = np.empty(n)
    g_new = np.empty(n)
    # Rayleigh quotient matrix of the basis: after each Rayleigh-Ritz step it is the
    # diagonal of the kept Ritz values; a new vector adds one row and column (G is
    # symmetric: x_c^T G x_new), so G X is never stored or rotated
    hfull = np.zeros((total, total))
    h0 = x[:m] @ gx.T
    hfull[:m, :m] = 0.5 * (h0 + h0.T)
    for it in range(1, max_iterations + 1):
        w, v = np.linalg.eigh(np.ascontiguousarray(hfull[:m, :m]))
        keep = min(keep_max, m)
        vt = np.ascontiguousarray(v[:, :keep].T)
        xn = vt @ x[:m]
        x[:keep] = xn
        m = keep
        hfull[:m, :m] = 0.0
        for c in range(m):
            hfull[c, c] = w[c]
        theta = w[0]
        gram_apply(ei, ej, diff, x[0], g_new)
        rr = 0.0
        for a in range(n):
            resid[a] = g_new[a] - theta * x[0, a]
            rr += resid[a] * resid[a]
        rn = math.sqrt(rr)
        if rn <= rtol * max(theta, 0.0):
            return theta, CONVERGED, it, x[:m].copy()
        new = pinv @ resid
        if keep > 1 and rn <= gap_rtol * theta:
            gap = w[1] - theta
            if gap > 0.0 and theta > 0.0:
                err = 2.0 * w[1] / gap * abs(np.dot(resid, new)) / theta
                if err <= eig_rtol:
                    return theta, CONVERGED, it, x[:m].copy()
        if it == stale_at:
            return theta, STALE, it, x[:m].copy()
        _project_out(new, t_rows, t_rows.shape[0])
        _project_out(new, x, m)
        norm = math.sqrt(np.dot(new, new))
        if not norm > 1e-10:
            return theta, BREAKDOWN, it, x[:m].copy()
        new /= norm
        _project_out(new, x, m)
        new /= math.sqrt(np.dot(new, new))
        x[m] = new
        gram_apply(ei, ej, diff, x[m], g_new)
        row = x[:m + 1] @ g_new
        for c in range(m + 1):
            hfull[m, c] = row[c]
            hfull[c, m] = row[c]
        m += 1
    return theta, EXHAUSTED, max_iterations, x[:m].copy()


@njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def _cholesky_lower(a: np.ndarray) -> bool:
    """In-place lower Cholesky factor of the symmetric ``a`` (lower triangle read, upper
    zeroed); False when a pivot is not positive (as LAPACK dpotrf's info > 0)."""
    s = a.shape[0]
    for j in range(s):
        v = a[j, j]
        for k in range(j):
            v -= a[j, k] * a[j, k]
        if not v > 0.0:
            return False
        v = math.sqrt(v)
        a[j, j] = v
        for i in range(j + 1, s):
            acc = a[i, j]
            for k in range(j):
                acc -= a[i, k] * a[j, k]
            a[i, j] = acc / v
    for i in range(s):
        for j in range(i + 1, s):
            a[i, j] = 0.0
    return True


@njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def _lower_inverse(low: np.ndarray) -> np.ndarray:
    """Inverse of a lower triangular matrix (lower triangular), row by row."""
    s = low.shape[0]
    w = np.zeros((s, s))
    for i in range(s):
        for k in range(i):
            lik = low[i, k]
            if lik != 0.0:
                for j in range(k + 1):
                    w[i, j] -= lik * w[k, j]
        inv_d = 1.0 / low[i, i]
        for j in range(i):
            w[i, j] *= inv_d
        w[i, i] = inv_d
    return w


@njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def crlb_pinv_diagonal(ei: np.ndarray, ej: np.ndarray, diff: np.ndarray, length: np.ndarray,
                       weight: np.ndarray, target: np.ndarray, size: int, sizes: np.ndarray,
                       diag_offset: np.ndarray, off_offset: np.ndarray, tail: np.ndarray,
                       coords: np.ndarray, coords_ptr: np.ndarray, rows: np.ndarray,
                       rows_ptr: np.ndarray, t: np.ndarray,
                       buf: np.ndarray) -> tuple[bool, np.ndarray]:
    """Diagonal of the pseudo-inverse of the Fisher information ``sum_k w_k (e_i - e_j)
    (e_i - e_j)^T (x) u_k u_k^T`` (``u_k = diff_k / length_k``) whose null space is spanned
    by the orthonormal columns of ``t`` (n_coords, k).

    ``target``: (4 E d^2,) position in the block buffer of every contribution
    ``[+o_ii, +o_jj, -o_ij, -o_ji]`` (-1: not stored); the other arrays are the
    :class:`~covis.graph._tridiag.BlockPattern` flattened (``coords`` and ``rows`` with
    start pointers); ``buf``: a reusable (size,) buffer for the blocks. Returns ``(ok, diagonal)``; ok is False when a pivot block is not
    positive definite.
    """
    n_edges, d = diff.shape
    dd = d * d
    stride = n_edges * dd
    buf[:size] = 0.0
    for k in range(n_edges):
        wk = weight[k] / (length[k] * length[k])
        for a in range(d):
            for b in range(d):
                o = wk * diff[k, a] * diff[k, b]
                q = k * dd + a * d + b
                for part in range(4):
                    tq = target[part * stride + q]
                    if tq >= 0:
                        buf[tq] += o if part < 2 else -o
    nb = sizes.shape[0]
    nc = t.shape[0]
    out = np.zeros(nc)
    if nb == 0:
        return True, out
    # factorisation: L_b (kept as W_b = L_b^-1) and C_b = B_b[R, Q] W_b[Q, Q]^T
    inv_list = []
    c_list = []
    c_prev = np.zeros((0, 0))
    for b in range(nb):
        s = sizes[b]
        o = diag_offset[b]
        smat = buf[o:o + s * s].copy().reshape(s, s)
        if b > 0:
            cc = c_prev @ c_prev.T
            r0 = rows_ptr[b - 1]
            nr = rows_ptr[b] - r0
            for u in range(nr):
                ru = rows[r0 + u]
                for v in range(nr):
                    smat[ru, rows[r0 + v]] -= cc[u, v]
        if not _cholesky_lower(smat):
            return False, out
        w = _lower_inverse(smat)
        inv_list.append(w)
        if b + 1 < nb:
            s1 = sizes[b + 1]
            oo = off_offset[b]
            bmat = buf[oo:oo + s1 * s].reshape(s1, s)
            q0 = s - tail[b]
            r0 = rows_ptr[b]
            nr = rows_ptr[b + 1] - r0
            brq = np.empty((nr, s - q0))
            for u in range(nr):
                brq[u] = bmat[rows[r0 + u], q0:]
            c_prev = brq @ np.ascontiguousarray(w[q0:, q0:].T)
            c_list.append(c_prev)
    # inverse diagonal (Takahashi), from the last block back
    z_next = np.zeros((0, 0))
    for b in range(nb - 1, -1, -1):
        w = inv_list[b]
        s = sizes[b]
        diag = np.zeros(s)
        for i in range(s):
            for j in range(i + 1):
                diag[j] += w[i, j] * w[i, j]
        # G = C_b W[Q]: G^T Z G = W[Q]^T M W[Q] with M = C_b^T Z C_b (|Q| x |Q|)
        wq = np.zeros((0, s))
        mwq = np.zeros((0, s))
        if b + 1 < nb:
            q0 = s - tail[b]
            cb = c_list[b]
            mm = np.ascontiguousarray(cb.T) @ (z_next @ cb)
            wq = np.ascontiguousarray(w[q0:])
            mwq = mm @ wq
            for i in range(wq.shape[0]):
                for j in range(s):
                    diag[j] += wq[i, j] * mwq[i, j]
        c0 = coords_ptr[b]
        for i in range(s):
            out[coords[c0 + i]] = diag[i]
        if b > 0:  # Z_b[R, R] for the next step: W[:, R]^T W[:, R] + W[Q, R]^T (M W[Q])[:, R]
            r0 = rows_ptr[b - 1]
            nr = rows_ptr[b] - r0
            wr = np.empty((nr, s))
            for u in range(nr):
                wr[u] = w[:, rows[r0 + u]]
            z_next = wr @ np.ascontiguousarray(wr.T)
            if wq.shape[0] > 0:
                gr = np.empty((nr, wq.shape[0]))
                zgr = np.empty((wq.shape[0], nr))
                for u in range(nr):
                    gr[u] = wq[:, rows[r0 + u]]
                    zgr[:, u] = mwq[:, rows[r0 + u]]
                z_next += gr @ zgr
    # G T (grounded solve of the trivial motions): forward then backward sweep
    kt = t.shape[1]
    ys = []
    y = np.zeros((0, kt))
    for b in range(nb):
        s = sizes[b]
        c0 = coords_ptr[b]
        r = np.empty((s, kt))
        for i in range(s):
            r[i] = t[coords[c0 + i]]
        if b > 0:
            q0 = y.shape[0] - tail[b - 1]
            cy = c_list[b - 1] @ np.ascontiguousarray(y[q0:])
            r0 = rows_ptr[b - 1]
            for u in range(rows_ptr[b] - r0):
                r[rows[r0 + u]] -= cy[u]
        y = inv_list[b] @ r
        ys.append(y)
    gt = np.zeros((nc, kt))
    x = np.zeros((0, kt))
    for b in range(nb - 1, -1, -1):
        y = ys[b]
        if b + 1 < nb:
            q0 = y.shape[0] - tail[b]
            r0 = rows_ptr[b]
            nr = rows_ptr[b + 1] - r0
            xr = np.empty((nr, kt))
            for u in range(nr):
                xr[u] = x[rows[r0 + u]]
            y[q0:] -= np.ascontiguousarray(c_list[b].T) @ xr
        x = np.ascontiguousarray(inv_list[b].T) @ y
        c0 = coords_ptr[b]
        for i in range(sizes[b]):
            gt[coords[c0 + i]] = x[i]
    # diag(P G P) = diag(G) - 2 diag(T (G T)^T) + diag(T (T^T G T) T^T)
    st = t.T @ gt
    for a in range(nc):
        cross = 0.0
        quad = 0.0
        for j in range(kt):
            cross += t[a, j] * gt[a, j]
            for m in range(kt):
                quad += t[a, j] * st[j, m] * t[a, m]
        out[a] += quad - 2.0 * cross
    return True, out


@njit(cache=True, nogil=True)
def plane_epoch(p: np.ndarray, ei: np.ndarray, ej: np.ndarray, pinned: np.ndarray,
                diff: np.ndarray, length: np.ndarray, basis: np.ndarray,
                basis_rows: np.ndarray) -> float:
    """Everything of one plane epoch that depends on the positions ``p`` (n, 2) alone.

    Fills ``diff`` (E, 2) with ``p_i - p_j``, ``length`` (E,) with their norms, and the
    orthonormal trivial motions in closed form (unit translations, the normalised rotation
    about the centroid) as ``basis`` (2n, 3) and ``basis_rows`` (its transpose, contiguous).
    Returns the ratio of the smallest to the largest singular value of ``basis[pinned]``
    when ``pinned`` holds 3 coordinates (0.0 otherwise), or -1.0 when the rotation is too
    small for the closed form (the caller takes the SVD).
    """
    n = p.shape[0]
    for k in range(ei.shape[0]):
        dx = p[ei[k], 0] - p[ej[k], 0]
        dy = p[ei[k], 1] - p[ej[k], 1]
        diff[k, 0] = dx
        diff[k, 1] = dy
        length[k] = math.sqrt(dx * dx + dy * dy)
    cx = 0.0
    cy = 0.0
    amax = 0.0
    for i in range(n):
        cx += p[i, 0]
        cy += p[i, 1]
        amax = max(amax, abs(p[i, 0]), abs(p[i, 1]))
    cx /= n
    cy /= n
    norm2 = 0.0
    for i in range(n):
        norm2 += (p[i, 0] - cx) ** 2 + (p[i, 1] - cy) ** 2
    norm = math.sqrt(norm2)
    if not norm > 1e-8 * math.sqrt(n) * max(amax, 1e-300):
        return -1.0
    inv = 1.0 / math.sqrt(n)
    for i in range(n):
        basis[2 * i, 0] = inv
        basis[2 * i, 1] = 0.0
        basis[2 * i, 2] = -(p[i, 1] - cy) / norm
        basis[2 * i + 1, 0] = 0.0
        basis[2 * i + 1, 1] = inv
        basis[2 * i + 1, 2] = (p[i, 0] - cx) / norm
    for a in range(2 * n):
        for c in range(3):
            basis_rows[c, a] = basis[a, c]
    if pinned.shape[0] != 3:
        return 0.0
    # singular values of basis[pinned]: square roots of the eigenvalues of its 3x3 Gram
    # matrix, in closed form (trigonometric; no LAPACK call to load)
    g = np.zeros((3, 3))
    for r in range(3):
        for a in range(3):
            for b in range(3):
                g[a, b] += basis[pinned[r], a] * basis[pinned[r], b]
    q = (g[0, 0] + g[1, 1] + g[2, 2]) / 3.0
    off = g[0, 1] ** 2 + g[0, 2] ** 2 + g[1, 2] ** 2
    spread = math.sqrt(((g[0, 0] - q) ** 2 + (g[1, 1] - q) ** 2 + (g[2, 2] - q) ** 2
                        + 2.0 * off) / 6.0)
    if not spread > 1e-15 * q:
        return 1.0 if q > 0.0 else 0.0
    for a in range(3):
        g[a, a] -= q
    det = (g[0, 0] * (g[1, 1] * g[2, 2] - g[1, 2] * g[2, 1])
           - g[0, 1] * (g[1, 0] * g[2, 2] - g[1, 2] * g[2, 0])
           + g[0, 2] * (g[1, 0] * g[2, 1] - g[1, 1] * g[2, 0])) / spread**3
    phi = math.acos(min(max(0.5 * det, -1.0), 1.0)) / 3.0
    lam_max = q + 2.0 * spread * math.cos(phi)
    lam_min = q + 2.0 * spread * math.cos(phi + 2.0 * math.pi / 3.0)
    if not lam_max > 0.0:
        return 0.0
    return math.sqrt(max(lam_min, 0.0) / lam_max)
