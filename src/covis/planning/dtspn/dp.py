"""Step 2: best sample per region for a fixed order (layered-graph dynamic programming)."""

from __future__ import annotations

from typing import Any

import numpy as np

from covis.planning.dtspn.problem import _Problem
from covis.planning.dubins import dubins_lengths

# at most this many first-layer candidates are kept as rows of the closed-tour DP
_MAX_ROWS = 24


def _kernel() -> Any:
    """The compiled DP (imported on first use: numba is slow to import)."""
    from covis.planning.dtspn._dp_jit import layered_dp

    return layered_dp


def _arcs(q: np.ndarray, rho: float) -> np.ndarray:
    """``(n - 1, m, m)`` arc lengths from each layer to the next (one vectorized call)."""
    n, m = q.shape[:2]
    if n < 2:
        return np.zeros((1, m, m))
    a = np.repeat(q[:-1], m, axis=1).reshape(-1, 3)
    b = np.tile(q[1:], (1, m, 1)).reshape(-1, 3)
    return dubins_lengths(a, b, rho)[0].reshape(n - 1, m, m)


def _ends(prob: _Problem, q: np.ndarray, rows: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """First-layer values ``v0 (B, m)`` and last-layer costs ``close (B, m)`` of the DP:
    a closed tour without a fixed start has one row per first-layer candidate in
    ``rows`` (the tour returns to it), else one row."""
    m = q.shape[1]
    rho = prob.rho
    if prob.start is not None:
        v0 = dubins_lengths(np.broadcast_to(prob.start, (m, 3)), q[0], rho)[0][None, :]
        if prob.closed:
            close = dubins_lengths(q[-1], np.broadcast_to(prob.start, (m, 3)), rho)[0][None, :]
        else:
            close = np.zeros((1, m))
        return v0, close
    if not prob.closed or rows is None:
        return np.zeros((1, m)), np.zeros((1, m))
    v0 = np.full((rows.size, m), np.inf)
    v0[np.arange(rows.size), rows] = 0.0
    # close[b, j]: last layer j back to first-layer candidate rows[b]
    close = dubins_lengths(np.tile(q[-1], (rows.size, 1)), np.repeat(q[0, rows], m, axis=0),
                           rho)[0].reshape(rows.size, m)
    return v0, close


def _dp(prob: _Problem, order: np.ndarray, cand_phi: np.ndarray,
        cand_theta: np.ndarray) -> tuple[float, np.ndarray]:
    """Exact best choice of one candidate per layer; candidates are ``(n, m)`` arrays.

    Returns the length and the chosen candidate index per layer ``(n,)``. A closed tour
    without a fixed start keeps its first layer's candidate as a row of the DP: all of
    them up to ``_MAX_ROWS``, else an even subset (the DP costs rows * m^2 per layer).
    """
    n, m = cand_phi.shape
    cyclic = prob.closed and prob.start is None
    if cyclic and n == 1:
        return 0.0, np.zeros(1, dtype=np.int64)
    q = prob.configs(order[:, None], cand_phi, cand_theta)  # (n, m, 3)
    rows = None
    if cyclic:
        rows = np.arange(m) if m <= _MAX_ROWS else np.unique(
            np.linspace(0, m - 1, _MAX_ROWS).astype(np.int64))
    v0, close = _ends(prob, q, rows)
    choice = np.empty(n, dtype=np.int64)
    best, _ = _kernel()(_arcs(q, prob.rho), v0, close, q, order, prob.centers, prob.radii,
                        prob.rho, 0, choice)
    return float(best), choice


def _dp_chain(prob: _Problem, layers: list[np.ndarray], src: np.ndarray | None,
              sink: np.ndarray | None) -> tuple[float, list[int]]:
    """Exact layered shortest path through layers of configurations ``(m_k, 3)``.

    ``src`` / ``sink`` are fixed configurations before the first / after the last
    layer (``None``: free end). One vectorized Dubins call for all the arcs.
    """
    n = len(layers)
    sizes = [q.shape[0] for q in layers]
    a_parts = [np.repeat(layers[k], sizes[k + 1], axis=0) for k in range(n - 1)]
    b_parts = [np.tile(layers[k + 1], (sizes[k], 1)) for k in range(n - 1)]
    if src is not None:
        a_parts.insert(0, np.broadcast_to(src, (sizes[0], 3)))
        b_parts.insert(0, layers[0])
    if sink is not None:
        a_parts.append(layers[-1])
        b_parts.append(np.broadcast_to(sink, (sizes[-1], 3)))
    if a_parts:
        costs = dubins_lengths(np.vstack(a_parts), np.vstack(b_parts), prob.rho)[0]
    else:
        costs = np.zeros(0)
    pos = 0
    if src is not None:
        v = costs[:sizes[0]]
        pos = sizes[0]
    else:
        v = np.zeros(sizes[0])
    args: list[np.ndarray] = []
    for k in range(n - 1):
        c = costs[pos:pos + sizes[k] * sizes[k + 1]].reshape(sizes[k], sizes[k + 1])
        pos += sizes[k] * sizes[k + 1]
        tot = v[:, None] + c
        arg = np.argmin(tot, axis=0)
        v = tot[arg, np.arange(sizes[k + 1])]
        args.append(arg)
    if sink is not None:
        v = v + costs[pos:pos + sizes[-1]]
    j = int(np.argmin(v))
    best = float(v[j])
    choice = [0] * n
    choice[n - 1] = j
    for k in range(n - 2, -1, -1):
        j = int(args[k][j])
        choice[k] = j
    return best, choice


def _runs(mask: np.ndarray, cyclic: bool) -> list[list[int]]:
    """Maximal runs of True positions (wrapping around when ``cyclic``)."""
    n = mask.shape[0]
    if not mask.any():
        return []
    if cyclic and mask.all():
        return [list(range(n))]
    first = 0
    if cyclic:
        first = int(np.flatnonzero(~mask)[0])  # start scanning at a fixed position
    runs: list[list[int]] = []
    cur: list[int] = []
    for off in range(n):
        k = (first + off) % n
        if mask[k]:
            cur.append(k)
        elif cur:
            runs.append(cur)
            cur = []
    if cur:
        runs.append(cur)
    return runs


def _dp_skip(prob: _Problem, order: np.ndarray, cand_phi: np.ndarray, cand_theta: np.ndarray,
             max_skip: int) -> tuple[float, np.ndarray]:
    """:func:`_dp` where a leg may also pass through up to ``max_skip`` regions.

    Besides the arcs between consecutive layers, an arc from layer ``k`` to layer
    ``k + s + 1`` (``s <= max_skip``) skips the ``s`` layers in between when its shortest
    Dubins path crosses each of their disks (those regions are then visited on that
    path, for free). The first and the last layer are never skipped (rotate the order
    to move them). Exact over the samples and the skips (a closed tour without a fixed
    start keeps every first-layer candidate as a row). Returns the length and the
    chosen candidate per layer, ``-1`` for a skipped layer.
    """
    n, m = cand_phi.shape
    q = prob.configs(order[:, None], cand_phi, cand_theta)  # (n, m, 3)
    v0, close = _ends(prob, q, np.arange(m))
    choice = np.empty(n, dtype=np.int64)
    best, _ = _kernel()(_arcs(q, prob.rho), v0, close, q, order, prob.centers,
                        prob.radii, prob.rho, max_skip, choice)
    return float(best), choice
