"""Compiled (numba) kernel of :func:`covis.sim.raycast.raycast_hits`.

The same slab test, ground test and sphere test as the vectorized numpy code in
:mod:`covis.sim.raycast`, in the same floating-point order, one ray at a time, so the
hits are identical: boxes first (nearest, first index on ties), then the ground if
strictly nearer, then spheres if strictly nearer. Imported lazily (numba is slow to
import); compiled on first import and cached next to this file.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_TINY = 1e-12


@njit(cache=True, nogil=True)
def hits_kernel(o: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                ground_z: float, include_ground: bool, centers: np.ndarray,
                radii_sq: np.ndarray, max_range_m: float, dist: np.ndarray,
                kind: np.ndarray, index: np.ndarray) -> None:  # pragma: no cover - compiled
    """Fill ``dist``, ``kind`` (-1 none, 0 ground, 1 box, 2 sphere) and ``index`` per ray.

    ``o`` is ``(n, 3)`` or ``(1, 3)`` (one origin for all rays), ``d`` is ``(n, 3)``.
    """
    n_boxes = lo.shape[0]
    n_spheres = centers.shape[0]
    so = 1 if o.shape[0] > 1 else 0
    rel_lo = np.empty((n_boxes, 3))   # box corners relative to the ray origin
    rel_hi = np.empty((n_boxes, 3))
    for r in range(d.shape[0]):
        ox = o[r * so, 0]
        oy = o[r * so, 1]
        oz = o[r * so, 2]
        if r == 0 or so == 1:   # one origin for all rays: once
            for j in range(n_boxes):
                rel_lo[j, 0] = lo[j, 0] - ox
                rel_lo[j, 1] = lo[j, 1] - oy
                rel_lo[j, 2] = lo[j, 2] - oz
                rel_hi[j, 0] = hi[j, 0] - ox
                rel_hi[j, 1] = hi[j, 1] - oy
                rel_hi[j, 2] = hi[j, 2] - oz
        dx = d[r, 0]
        dy = d[r, 1]
        dz = d[r, 2]
        # 1/d with zero components replaced by a huge same-signed value
        ix = 1.0 / (dx if abs(dx) >= _TINY else (-_TINY if dx < 0 else _TINY))
        iy = 1.0 / (dy if abs(dy) >= _TINY else (-_TINY if dy < 0 else _TINY))
        iz = 1.0 / (dz if abs(dz) >= _TINY else (-_TINY if dz < 0 else _TINY))
        best = math.inf
        bkind = -1
        bidx = -1
        for j in range(n_boxes):
            t1 = rel_lo[j, 0] * ix
            t2 = rel_hi[j, 0] * ix
            t_near = min(t1, t2)
            t_far = max(t1, t2)
            t1 = rel_lo[j, 1] * iy
            t2 = rel_hi[j, 1] * iy
            t_near = max(t_near, min(t1, t2))
            t_far = min(t_far, max(t1, t2))
            if t_near >= best or t_far <= 0.0 or t_near > t_far:
                continue   # cannot be nearer (the ties keep the first box anyway)
            t1 = rel_lo[j, 2] * iz
            t2 = rel_hi[j, 2] * iz
            t_near = max(t_near, min(t1, t2))
            t_far = min(t_far, max(t1, t2))
            if t_near <= t_far and t_far > 0.0:
                tb = max(t_near, 0.0)
                if tb < best:
                    best = tb
                    bkind = 1
                    bidx = j
        if include_ground:
            h = oz - ground_z
            if h < 0.0:
                tg = 0.0
            elif dz < 0.0:
                tg = h / -dz
            else:
                tg = math.inf
            if tg < best:
                best = tg
                bkind = 0
                bidx = -1
        s_best = math.inf
        s_idx = -1
        for k in range(n_spheres):
            cx = ox - centers[k, 0]
            cy = oy - centers[k, 1]
            cz = oz - centers[k, 2]
            # summation order of numpy.einsum("ij,ij->i") on rows of three
            b = (cx * dx + cz * dz) + cy * dy
            c = ((cx * cx + cz * cz) + cy * cy) - radii_sq[k]
            disc = b * b - c
            if disc >= 0.0:
                t = 0.0 if c < 0.0 else -b - math.sqrt(disc)
                if (c < 0.0 or t >= 0.0) and t < s_best:
                    s_best = t
                    s_idx = k
        if s_best < best:
            best = s_best
            bkind = 2
            bidx = s_idx
        if best > max_range_m:
            dist[r] = math.inf
            kind[r] = -1
            index[r] = -1
        else:
            dist[r] = best
            kind[r] = bkind
            index[r] = bidx
