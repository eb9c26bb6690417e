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
