"""Compiled (numba) kernel of the layered-graph DP with pass-through arcs.

One loop nest over preallocated arrays instead of the per-layer numpy products of
``(rows, m, m)`` tensors: the value tables, the predecessor tables and a memo of the
coverage tests are filled in place. A pass-through arc (one that skips layers) is
tested for coverage lazily, only where it would improve the value it competes for,
and each arc at most once (the memo), which is exact: an arc that is not covered
never enters a value. Imported lazily (numba is slow to import), compiled on first
use and cached next to this file.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from covis.planning._dubins_jit import _ccc, _csc, _feasible_ccc, _sincos
from covis.planning.dtspn._cover_jit import ends_allow, segment_crosses


@njit(cache=True)
def dubins_one(ax: float, ay: float, ath: float, bx: float, by: float, bth: float,
               rho: float) -> tuple[float, int]:
    """Shortest Dubins length (metres) and word index of one pair: the closed forms of
    the vectorized kernel (``covis.planning._dubins_jit``, polynomial sin/cos/atan2),
    scalar."""
    best, word, a_lsl, a_rsr, c_rlr, c_lrl = _csc(ax, ay, ath, bx, by, bth, 1.0 / rho)
    if _feasible_ccc(c_rlr, c_lrl):
        best, word = _ccc(best, word, a_lsl, a_rsr, c_rlr, c_lrl, ath - bth)
    return best * rho, word


@njit(cache=True)
def straight_segment(ax: float, ay: float, ath: float, bx: float, by: float, bth: float,
                     word: int, rho: float) -> tuple[bool, float, float, float, float, float]:
    """The straight middle segment of the CSC path ``word`` (0 LSL, 1 RSR, 2 LSR, 3 RSL)
    from a to b: (exists, start x, start y, unit direction x, y, length), from the
    tangent between the two turning circles; none for a CCC word or a zero length."""
    if word >= 4:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0
    sa, ca = _sincos(ath)
    sb, cb = _sincos(bth)
    left_a = word == 0 or word == 2
    left_b = word == 0 or word == 3
    # turning centres: left of the heading (-sin, cos), right (sin, -cos)
    sign_a = 1.0 if left_a else -1.0
    sign_b = 1.0 if left_b else -1.0
    c1x, c1y = ax - sign_a * rho * sa, ay + sign_a * rho * ca
    c2x, c2y = bx - sign_b * rho * sb, by + sign_b * rho * cb
    dx, dy = c2x - c1x, c2y - c1y
    dist = math.sqrt(dx * dx + dy * dy)
    if word <= 1:  # outer tangent: parallel to the centre line
        if dist <= 0.0:
            return False, 0.0, 0.0, 0.0, 0.0, 0.0
        ux, uy = dx / dist, dy / dist
        seg = dist
    else:  # inner tangent: c2 - c1 = seg u -/+ 2 rho left(u)
        seg_sq = dist * dist - 4.0 * rho * rho
        if seg_sq <= 0.0:
            return False, 0.0, 0.0, 0.0, 0.0, 0.0
        seg = math.sqrt(seg_sq)
        vx, vy = dx / dist, dy / dist
        cos_b, sin_b = seg / dist, 2.0 * rho / dist
        if word == 2:  # LSR: u = v rotated by +beta
            sin_b = sin_b
        else:  # RSL: u = v rotated by -beta
            sin_b = -sin_b
        ux, uy = vx * cos_b - vy * sin_b, vx * sin_b + vy * cos_b
    # the segment starts where the vehicle leaves the first circle: centre minus
    # sign_a * rho * left(u), left(u) = (-uy, ux)
    x0 = c1x + sign_a * rho * uy
    y0 = c1y - sign_a * rho * ux
    if seg <= 0.0:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0
    return True, x0, y0, ux, uy, seg


@njit(cache=True)
def skip_covers(ax: float, ay: float, ath: float, bx: float, by: float, bth: float,
                word: int, rho: float, length: float, disks: np.ndarray, centers: np.ndarray,
                radii: np.ndarray) -> bool:
    """Whether the straight middle segment of the shortest path from a to b (``word``,
    ``length`` metres) crosses the boundary circle of every disk in ``disks``: it comes
    within the radius of the centre and one of its ends lies outside the disk."""
    if not ends_allow(ax, ay, bx, by, length, disks, centers, radii):
        return False
    has, x0, y0, ux, uy, seg = straight_segment(ax, ay, ath, bx, by, bth, word, rho)
    if not has:
        return False
    return segment_crosses(x0, y0, ux, uy, seg, disks, centers, radii)


@njit(cache=True)
def layered_dp(arcs: np.ndarray, v0: np.ndarray, close: np.ndarray, q: np.ndarray,
               order: np.ndarray, centers: np.ndarray, radii: np.ndarray, rho: float,
               max_skip: int, choice: np.ndarray) -> tuple[float, int]:
    """Best path through layers ``0..n-1`` choosing one candidate per kept layer.

    ``arcs[k, i, j]``: length of the arc from candidate ``i`` of layer ``k`` to
    candidate ``j`` of layer ``k + 1``; ``q (n, m, 3)`` the candidates, ``order (n,)``
    the region of each layer. An arc from layer ``k`` to ``k + s + 1`` (``1 <= s <=
    max_skip``) skips ``s`` layers if its shortest path crosses their disks; its length
    and that test are computed here, only where its chord could improve a value. ``v0 (B, m)``: value of each first
    layer candidate for each of ``B`` rows (a fixed start candidate per row for a
    closed tour, else one row); ``close (B, m)``: cost added at the last layer. The
    first and the last layer are never skipped. Fills ``choice (n,)`` (``-1``: skipped)
    and returns the length and the best row.
    """
    n = q.shape[0]
    m = q.shape[1]
    rows = v0.shape[0]
    inf = math.inf
    values = np.empty((n, rows, m))
    pred_s = np.zeros((n, rows, m), dtype=np.int64)
    pred_i = np.zeros((n, rows, m), dtype=np.int64)
    # pass-through arcs, evaluated lazily: length (metres) and 1 covered / 2 not
    skip_len = np.empty((max(max_skip, 1), max(n - 1, 1), m, m))
    memo = np.zeros((max(max_skip, 1), max(n - 1, 1), m, m), dtype=np.int8)
    values[0] = v0
    best_b = np.empty(rows)
    for k in range(1, n):
        top = min(max_skip, k - 1)
        for j in range(m):
            for b in range(rows):
                best_b[b] = inf
                pred_s[k, b, j] = 0
                pred_i[k, b, j] = 0
            for i in range(m):
                arc = arcs[k - 1, i, j]
                for b in range(rows):
                    val = values[k - 1, b, i] + arc
                    if val < best_b[b]:
                        best_b[b] = val
                        pred_i[k, b, j] = i
            for s in range(1, top + 1):
                src = k - s - 1
                for i in range(m):
                    # the chord bounds the Dubins length from below
                    chord = math.hypot(q[k, j, 0] - q[src, i, 0], q[k, j, 1] - q[src, i, 1])
                    for b in range(rows):
                        base = values[src, b, i]
                        if base + chord >= best_b[b]:
                            continue
                        flag = memo[s - 1, src, i, j]
                        if flag == 0:
                            length, w = dubins_one(q[src, i, 0], q[src, i, 1], q[src, i, 2],
                                                   q[k, j, 0], q[k, j, 1], q[k, j, 2], rho)
                            skip_len[s - 1, src, i, j] = length
                            good = skip_covers(q[src, i, 0], q[src, i, 1], q[src, i, 2],
                                               q[k, j, 0], q[k, j, 1], q[k, j, 2], w, rho,
                                               length, order[src + 1:k], centers, radii)
                            flag = 1 if good else 2
                            memo[s - 1, src, i, j] = flag
                        if flag == 2:
                            break  # the same arc for every row
                        val = base + skip_len[s - 1, src, i, j]
                        if val < best_b[b]:
                            best_b[b] = val
                            pred_s[k, b, j] = s
                            pred_i[k, b, j] = i
            for b in range(rows):
                values[k, b, j] = best_b[b]
    best = inf
    row = 0
    j = 0
    for b in range(rows):
        for jj in range(m):
            val = values[n - 1, b, jj] + close[b, jj]
            if val < best:
                best = val
                row = b
                j = jj
    for k in range(n):
        choice[k] = -1
    k = n - 1
    while k > 0:
        choice[k] = j
        s = pred_s[k, row, j]
        j = pred_i[k, row, j]
        k -= s + 1
    choice[0] = j
    return best, row


@njit(cache=True)
def place_skipped(q: np.ndarray, order: np.ndarray, kept: np.ndarray, centers: np.ndarray,
                  radii: np.ndarray, rho: float, out: np.ndarray) -> bool:
    """Visit configurations of the skipped positions of a pass-through DP choice.

    ``q (n, 3)``: configurations (those of the kept positions are used); a skipped
    position between kept ``i`` and ``j`` is visited where the straight middle segment
    of the shortest path ``q[i] -> q[j]`` meets its circle (the entry if the segment
    starts outside, else the exit), the skipped positions in their order along it.
    Fills ``out (n, 3)`` (kept rows copied; skipped rows reordered along the path, their
    region ids permuted alike in ``order``). Returns False if a crossing does not exist.
    """
    n = q.shape[0]
    along = np.zeros(n)
    last = -1
    for k in range(n):
        out[k, 0] = q[k, 0]
        out[k, 1] = q[k, 1]
        out[k, 2] = q[k, 2]
        if not kept[k]:
            continue
        if last >= 0 and k > last + 1:
            ax, ay, ath = q[last, 0], q[last, 1], q[last, 2]
            bx, by, bth = q[k, 0], q[k, 1], q[k, 2]
            _, word = dubins_one(ax, ay, ath, bx, by, bth, rho)
            has, x0, y0, ux, uy, seg = straight_segment(ax, ay, ath, bx, by, bth, word, rho)
            if not has:
                return False
            th = math.atan2(uy, ux)
            for t in range(last + 1, k):
                r = order[t]
                fx, fy = x0 - centers[r, 0], y0 - centers[r, 1]
                half_b = fx * ux + fy * uy
                rad = radii[r]
                disc = half_b * half_b - (fx * fx + fy * fy - rad * rad)
                if disc < 0.0:
                    return False
                root = math.sqrt(disc)
                u = -half_b - root if fx * fx + fy * fy > rad * rad else -half_b + root
                if not 0.0 <= u <= seg:
                    return False
                out[t, 0] = x0 + u * ux
                out[t, 1] = y0 + u * uy
                out[t, 2] = th
                along[t] = u
            # insertion sort of the skipped run by the position along the segment
            for t in range(last + 2, k):
                key_u = along[t]
                key_r = order[t]
                kx, ky, kth = out[t, 0], out[t, 1], out[t, 2]
                v = t - 1
                while v > last and along[v] > key_u:
                    along[v + 1] = along[v]
                    order[v + 1] = order[v]
                    out[v + 1, 0] = out[v, 0]
                    out[v + 1, 1] = out[v, 1]
                    out[v + 1, 2] = out[v, 2]
                    v -= 1
                along[v + 1] = key_u
                order[v + 1] = key_r
                out[v + 1, 0] = kx
                out[v + 1, 1] = ky
                out[v + 1, 2] = kth
        last = k
    return True
