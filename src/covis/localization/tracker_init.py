"""First positions of the range tracker, from the ranges collected so far.

- With three or more non-collinear anchors: each free node that has ranges to at least
  three placed nodes is multilaterated (linearized least squares, then Gauss-Newton),
  repeated until no node can be added; nodes placed this way join the reference set.
- Otherwise: classical MDS + Huber least squares (:func:`covis.localization.realize`) on
  the pairs measured, then, with one or two anchors, the rigid motion (reflection allowed)
  that puts the realization's anchors on their surveys.

Ranges are horizontal (the caller removes the known height differences).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from covis.errors import LocalizationError
from covis.graph import is_connected
from covis.localization.realization import realize
from covis.localization.rigid_alignment import weighted_kabsch_2d

__all__ = ["initial_positions", "multilaterate"]


def multilaterate(ref_xy: np.ndarray, ranges_m: np.ndarray, iterations: int = 10
                  ) -> np.ndarray | None:
    """Planar position from ranges to >= 3 reference points (None if degenerate)."""
    ref = np.asarray(ref_xy, dtype=float)
    r = np.asarray(ranges_m, dtype=float)
    if len(ref) < 3:
        return None
    a = 2.0 * (ref[1:] - ref[0])
    b = (r[0] ** 2 - r[1:] ** 2) + np.sum(ref[1:] ** 2, axis=1) - np.sum(ref[0] ** 2)
    if np.linalg.matrix_rank(a, tol=1e-6 * max(1.0, float(np.abs(a).max()))) < 2:
        return None
    p = np.linalg.lstsq(a, b, rcond=None)[0]
    for _ in range(iterations):   # Gauss-Newton on the range residuals
        d = np.linalg.norm(p - ref, axis=1)
        d = np.maximum(d, 1e-9)
        j = (p - ref) / d[:, None]
        step = np.linalg.lstsq(j, r - d, rcond=None)[0]
        p = p + step
        if float(np.abs(step).max()) < 1e-6:
            break
    return np.asarray(p)


def _collinear(xy: np.ndarray) -> bool:
    if len(xy) < 3:
        return True
    c = xy - xy.mean(axis=0)
    s = np.linalg.svd(c, compute_uv=False)
    return bool(s[1] < 1e-3 * max(s[0], 1e-9) or s[1] < 0.05)


def initial_positions(n_nodes: int, pairs: np.ndarray, ranges_m: np.ndarray,
                      anchors_xy: Mapping[int, np.ndarray], huber_m: float = 0.2
                      ) -> dict[int, np.ndarray]:
    """Positions of the nodes that can be placed (all of them when the graph allows)."""
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    r = np.asarray(ranges_m, dtype=float)
    placed = {int(k): np.asarray(v, dtype=float)[:2] for k, v in anchors_xy.items()}
    if len(placed) >= 3 and not _collinear(np.stack(list(placed.values()))):
        nbr: dict[int, dict[int, float]] = {i: {} for i in range(n_nodes)}
        for (i, j), d in zip(pairs, r, strict=True):
            nbr[int(i)][int(j)] = float(d)
            nbr[int(j)][int(i)] = float(d)
        progress = True
        while progress:
            progress = False
            for i in range(n_nodes):
                if i in placed:
                    continue
                known = [j for j in nbr[i] if j in placed]
                if len(known) >= 3:
                    p = multilaterate(np.stack([placed[j] for j in known]),
                                      np.array([nbr[i][j] for j in known]))
                    if p is not None:
                        placed[i] = p
                        progress = True
        return placed
    if not is_connected(n_nodes, pairs):
        raise LocalizationError("the ranges collected so far do not connect every node")
    real = realize(n_nodes, pairs, r, None, 0, 1 if n_nodes > 1 else 0, huber_m=huber_m,
                   max_iterations=100)
    xy = real.positions_xy
    if not placed:
        return {i: xy[i] for i in range(n_nodes)}
    idx = sorted(placed)
    src = xy[idx]
    dst = np.stack([placed[i] for i in idx])
    if len(idx) == 1:
        t = dst[0] - src[0]
        return {i: (dst[0] if i == idx[0] else xy[i] + t) for i in range(n_nodes)}
    # reflection allowed: a realization comes with an arbitrary mirror
    fit = weighted_kabsch_2d(src, dst, allow_reflection=True)
    moved = fit.apply(xy)
    out = {i: moved[i] for i in range(n_nodes)}
    out.update(placed)
    return out
