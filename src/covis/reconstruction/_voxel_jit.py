"""Compiled (numba) kernels of :func:`covis.reconstruction.geometry.voxel_downsample`.

The same voxels (``floor(p / voxel_m)``), the same per-voxel sums accumulated in input
order and the same output order (increasing voxel index, lexicographic) as the numpy
``bincount`` code, so the output is bit-identical; two passes over the points instead
of a dozen temporaries. Imported lazily (numba is slow to import); compiled on first
import and cached next to this file.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def key_bounds(pts: np.ndarray, voxel_m: float) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
    """Smallest and largest voxel index per axis, (3,) int64 each."""
    lo = np.empty(3, dtype=np.int64)
    hi = np.empty(3, dtype=np.int64)
    for a in range(3):
        k = math.floor(pts[0, a] / voxel_m)
        lo[a] = k
        hi[a] = k
    for i in range(1, pts.shape[0]):
        for a in range(3):
            k = math.floor(pts[i, a] / voxel_m)
            if k < lo[a]:
                lo[a] = k
            elif k > hi[a]:
                hi[a] = k
    return lo, hi


@njit(cache=True, nogil=True)
def dense_centroids(pts: np.ndarray, voxel_m: float, lo: np.ndarray,
                    span: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """Centroid per occupied voxel on a table of all ``prod(span)`` cells of the grid."""
    n_cells = span[0] * span[1] * span[2]
    sums = np.zeros((n_cells, 3))
    counts = np.zeros(n_cells, dtype=np.int64)
    for i in range(pts.shape[0]):
        x = pts[i, 0]
        y = pts[i, 1]
        z = pts[i, 2]
        kx = math.floor(x / voxel_m) - lo[0]
        ky = math.floor(y / voxel_m) - lo[1]
        kz = math.floor(z / voxel_m) - lo[2]
        c = (kx * span[1] + ky) * span[2] + kz
        sums[c, 0] += x
        sums[c, 1] += y
        sums[c, 2] += z
        counts[c] += 1
    n_out = 0
    for c in range(n_cells):
        if counts[c] > 0:
            n_out += 1
    out = np.empty((n_out, 3))
    j = 0
    for c in range(n_cells):
        m = counts[c]
        if m > 0:
            out[j, 0] = sums[c, 0] / m
            out[j, 1] = sums[c, 1] / m
            out[j, 2] = sums[c, 2] / m
            j += 1
    return out
