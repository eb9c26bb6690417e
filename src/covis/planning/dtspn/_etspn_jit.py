"""Compiled (numba) kernel: visit points of the Euclidean TSP with neighbourhoods for a
fixed order (:func:`covis.planning.dtspn.starts._etspn_points`), by block coordinate
descent. Imported lazily (numba is slow to import), compiled on first use and cached.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _best_point(cx: float, cy: float, r: float, ax: float, ay: float, bx: float, by: float,
                ring: np.ndarray) -> tuple[float, float]:
    """The point of disk (c, r) for the neighbours a and b: the foot of the perpendicular
    from c on the chord a-b (clipped to the chord) where that lies in the disk, else
    the boundary sample with the shortest |p - a| + |p - b|."""
    ux, uy = bx - ax, by - ay
    t = ((cx - ax) * ux + (cy - ay) * uy) / max(ux * ux + uy * uy, 1e-18)
    t = min(max(t, 0.0), 1.0)
    fx, fy = ax + t * ux, ay + t * uy
    if math.hypot(fx - cx, fy - cy) <= r:
        return fx, fy
    best, px, py = math.inf, cx, cy
    for k in range(ring.shape[0]):
        qx, qy = cx + r * ring[k, 0], cy + r * ring[k, 1]
        cost = math.hypot(qx - ax, qy - ay) + math.hypot(qx - bx, qy - by)
        if cost < best:
            best, px, py = cost, qx, qy
    return px, py


@njit(cache=True)
def etspn_points(cc: np.ndarray, rr: np.ndarray, cyclic: bool, sweeps: int, ring: np.ndarray,
                 p: np.ndarray) -> None:
    """``sweeps`` passes over the points ``p (n, 2)`` (start: the centres ``cc``), every
    other point moved at once given its neighbours (even positions, then odd, then the
    last of an odd cycle; ``cyclic``: the first and last are neighbours, else an end's
    only neighbour counts twice). Points of a group are never adjacent, so updating
    them one after the other is the same as at once."""
    n = cc.shape[0]
    for _ in range(sweeps):
        for parity in range(3 if cyclic and n % 2 == 1 else 2):
            for i in range(n):
                if parity == 2:
                    if i != n - 1:
                        continue
                elif i % 2 != parity or (cyclic and n % 2 == 1 and i == n - 1):
                    continue
                if cyclic:
                    a, b = (i - 1) % n, (i + 1) % n
                else:
                    a = i - 1 if i > 0 else i + 1
                    b = i + 1 if i < n - 1 else i - 1
                p[i, 0], p[i, 1] = _best_point(cc[i, 0], cc[i, 1], rr[i], p[a, 0], p[a, 1],
                                               p[b, 0], p[b, 1], ring)


@njit(cache=True)
def _closed_length(p: np.ndarray) -> float:
    n = p.shape[0]
    total = 0.0
    for i in range(n):
        j = (i + 1) % n
        total += math.hypot(p[j, 0] - p[i, 0], p[j, 1] - p[i, 1])
    return total


@njit(cache=True)
def _dist(p: np.ndarray, i: int, j: int) -> float:
    return math.hypot(p[j, 0] - p[i, 0], p[j, 1] - p[i, 1])


@njit(cache=True)
def etspn_local_search(centers: np.ndarray, radii: np.ndarray, order: np.ndarray,
                       p: np.ndarray, ring: np.ndarray, sweeps: int, max_rounds: int) -> float:
    """Local search for the closed Euclidean TSP with neighbourhoods, in place on
    ``order (n,)`` (region ids) and its visit points ``p (n, 2)``; returns the length.

    Each round places the points for the order (``sweeps`` passes of
    :func:`etspn_points` from the current points), then applies every improving 2-opt
    reversal (exact for the fixed points) and every improving move of one region to
    another edge, its point re-placed for its new neighbours (:func:`_best_point`; the
    gain of removing it is measured with the other points fixed). Ends when a round
    finds no move (or after ``max_rounds``). Every accepted move shortens the tour
    through the points and every placement is a coordinate descent step, so the
    length never grows.
    """
    n = order.shape[0]
    cc = np.empty((n, 2))
    rr = np.empty(n)
    tmp_o = np.empty(n, dtype=order.dtype)
    tmp_p = np.empty((n, 2))
    eps = 1e-10
    for _ in range(max_rounds):
        for i in range(n):
            cc[i, 0] = centers[order[i], 0]
            cc[i, 1] = centers[order[i], 1]
            rr[i] = radii[order[i]]
        if n < 4:
            etspn_points(cc, rr, n > 2, sweeps, ring, p)
            return _closed_length(p)
        etspn_points(cc, rr, True, sweeps, ring, p)
        moved = False
        # 2-opt: reverse positions i + 1 .. j
        for i in range(n - 1):
            for j in range(i + 2, n):
                if i == 0 and j == n - 1:
                    continue
                j1 = (j + 1) % n
                delta = (_dist(p, i, j) + _dist(p, i + 1, j1)
                         - _dist(p, i, i + 1) - _dist(p, j, j1))
                if delta < -eps:
                    lo, hi = i + 1, j
                    while lo < hi:
                        order[lo], order[hi] = order[hi], order[lo]
                        for d in range(2):
                            p[lo, d], p[hi, d] = p[hi, d], p[lo, d]
                        lo += 1
                        hi -= 1
                    moved = True
        # move one region (position s) to the edge j -> j + 1
        s = 0
        while s < n:
            a, b = (s - 1) % n, (s + 1) % n
            gain = _dist(p, a, s) + _dist(p, s, b) - _dist(p, a, b)
            if gain <= eps:
                s += 1
                continue
            reg = order[s]
            best, best_j, bx, by = gain - eps, -1, 0.0, 0.0
            for j in range(n):
                j1 = (j + 1) % n
                if j == s or j1 == s:
                    continue
                # a point of the disk is at least |c - a| - r from a: a lower bound
                base = _dist(p, j, j1)
                low = (math.hypot(centers[reg, 0] - p[j, 0], centers[reg, 1] - p[j, 1])
                       + math.hypot(centers[reg, 0] - p[j1, 0], centers[reg, 1] - p[j1, 1])
                       - 2.0 * radii[reg] - base)
                if low >= best:
                    continue
                x, y = _best_point(centers[reg, 0], centers[reg, 1], radii[reg], p[j, 0],
                                   p[j, 1], p[j1, 0], p[j1, 1], ring)
                cost = (math.hypot(x - p[j, 0], y - p[j, 1]) + math.hypot(x - p[j1, 0], y - p[j1, 1])
                        - base)
                if cost < best:
                    best, best_j, bx, by = cost, j, x, y
            if best_j < 0:
                s += 1
                continue
            # rebuild: the tour without s, with reg inserted after best_j
            k = 0
            for t in range(n):
                if t == s:
                    continue
                tmp_o[k] = order[t]
                tmp_p[k, 0], tmp_p[k, 1] = p[t, 0], p[t, 1]
                k += 1
                if t == best_j:
                    tmp_o[k] = reg
                    tmp_p[k, 0], tmp_p[k, 1] = bx, by
                    k += 1
            order[:] = tmp_o
            p[:, :] = tmp_p
            moved = True
            s += 1
        if not moved:
            break
    return _closed_length(p)
