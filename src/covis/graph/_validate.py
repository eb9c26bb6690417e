"""Argument checks shared by the graph modules (edges, positions, weights)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from covis.errors import GraphError

IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]


def check_edges(n_nodes: int, edges: npt.ArrayLike) -> IntArray:
    """Return ``edges`` as an (E, 2) int64 array; GraphError on bad shape, index, loop, duplicate."""
    if n_nodes < 0:
        raise GraphError(f"n_nodes must be >= 0, got {n_nodes}")
    arr = np.asarray(edges)
    if arr.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise GraphError(f"edges must have shape (E, 2), got {arr.shape}")
    if not np.issubdtype(arr.dtype, np.integer):
        raise GraphError(f"edges must be integer node indices, got dtype {arr.dtype}")
    out = arr.astype(np.int64, copy=False)
    bad = (out < 0) | (out >= n_nodes)
    if bad.any():
        row = int(np.flatnonzero(bad.any(axis=1))[0])
        raise GraphError(
            f"edge {row} ({out[row, 0]}, {out[row, 1]}) names a node outside 0..{n_nodes - 1}"
        )
    loops = out[:, 0] == out[:, 1]
    if loops.any():
        row = int(np.flatnonzero(loops)[0])
        raise GraphError(f"edge {row} is a self-loop on node {out[row, 0]}")
    lo = np.minimum(out[:, 0], out[:, 1])
    hi = np.maximum(out[:, 0], out[:, 1])
    key = lo * n_nodes + hi
    order = np.argsort(key, kind="stable")
    dup = np.flatnonzero(key[order][1:] == key[order][:-1])
    if dup.size:
        row = int(order[dup[0] + 1])
        raise GraphError(f"edge {row} duplicates the pair ({lo[row]}, {hi[row]})")
    return out


def check_positions(positions: npt.ArrayLike) -> FloatArray:
    """Return ``positions`` as an (N, d) float64 array with d in {2, 3} and finite entries."""
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise GraphError(f"positions must have shape (N, 2) or (N, 3), got {p.shape}")
    finite = np.isfinite(p)
    if not finite.all():
        row = int(np.flatnonzero(~finite.all(axis=1))[0])
        raise GraphError(f"position of node {row} is not finite: {p[row].tolist()}")
    return p


def check_weights(weights: npt.ArrayLike | None, n_edges: int, name: str = "weights") -> FloatArray:
    """Return per-edge non-negative finite weights (ones when ``weights`` is None)."""
    if weights is None:
        return np.ones(n_edges, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64).reshape(-1)
    if w.shape[0] != n_edges:
        raise GraphError(f"{name} has {w.shape[0]} entries for {n_edges} edges")
    if not np.isfinite(w).all() or (w < 0).any():
        row = int(np.flatnonzero(~np.isfinite(w) | (w < 0))[0])
        raise GraphError(f"{name}[{row}] = {w[row]} is not a finite non-negative number")
    return w


def check_sigmas(sigmas_m: npt.ArrayLike, n_edges: int) -> FloatArray:
    """Return per-edge standard deviations (m); a scalar is broadcast; each must be > 0."""
    s = np.asarray(sigmas_m, dtype=np.float64)
    if s.ndim == 0:
        s = np.full(n_edges, float(s))
    s = s.reshape(-1)
    if s.shape[0] != n_edges:
        raise GraphError(f"sigmas_m has {s.shape[0]} entries for {n_edges} edges")
    bad = ~np.isfinite(s) | (s <= 0)
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise GraphError(f"sigmas_m[{row}] = {s[row]} must be a finite number > 0")
    return s


def dense_gram(p: FloatArray, e: IntArray, w: FloatArray | None = None,
               unit: bool = False) -> FloatArray:
    """Dense ``R^T diag(w) R`` (rows p_i - p_j, or unit rows) without scipy.

    Zero-length edges with ``unit=True`` give zero rows.
    """
    n, d = p.shape
    nd = d * n
    if e.shape[0] == 0:
        return np.zeros((nd, nd))
    diff = p[e[:, 0]] - p[e[:, 1]]
    if unit:
        length = np.linalg.norm(diff, axis=1)
        diff = np.where(length[:, None] > 0, diff / np.where(length > 0, length, 1.0)[:, None],
                        0.0)
    wk = np.ones(e.shape[0]) if w is None else w
    outer = (wk[:, None, None] * diff[:, :, None] * diff[:, None, :]).reshape(-1)
    a = np.arange(d)
    ri = (d * e[:, 0, None, None] + a[None, :, None]) * nd
    rj = (d * e[:, 1, None, None] + a[None, :, None]) * nd
    ci = d * e[:, 0, None, None] + a[None, None, :]
    cj = d * e[:, 1, None, None] + a[None, None, :]
    index = np.concatenate([(ri + ci).reshape(-1), (rj + cj).reshape(-1),
                            (ri + cj).reshape(-1), (rj + ci).reshape(-1)])
    vals = np.concatenate([outer, outer, -outer, -outer])
    flat = np.bincount(index, weights=vals, minlength=nd * nd)
    out: FloatArray = np.asarray(flat, dtype=np.float64).reshape(nd, nd)
    return out
