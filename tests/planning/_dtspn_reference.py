"""The numpy implementations of the layered-graph DPs that the compiled kernel
(``covis.planning.dtspn._dp_jit``) replaced: the reference its answers are tested
against on fixed orders."""

from __future__ import annotations

from typing import Any

import numpy as np

from covis.planning.dtspn.problem import _Problem
from covis.planning.dubins import dubins_lengths

_MAX_ROWS = 24


def dp_reference(prob: _Problem, order: np.ndarray, cand_phi: np.ndarray,
        cand_theta: np.ndarray) -> tuple[float, np.ndarray]:
    """Exact best choice of one candidate per layer; candidates are ``(n, m)`` arrays.

    Returns the length and the chosen candidate index per layer ``(n,)``.
    """
    n, m = cand_phi.shape
    q = prob.configs(order[:, None], cand_phi, cand_theta)  # (n, m, 3)
    rho = prob.rho
    # all consecutive-layer cost matrices in one vectorized call
    if n > 1:
        a = np.repeat(q[:-1], m, axis=1).reshape(-1, 3)
        b = np.tile(q[1:], (1, m, 1)).reshape(-1, 3)
        inner = dubins_lengths(a, b, rho)[0].reshape(n - 1, m, m)
    else:
        inner = np.zeros((0, m, m))
    if prob.start is not None:
        s = prob.start
        v = dubins_lengths(np.broadcast_to(s, (m, 3)), q[0], rho)[0]
        back = dubins_lengths(q[-1], np.broadcast_to(s, (m, 3)), rho)[0] if prob.closed else None
        return _dp_vector(v, inner, back)
    if not prob.closed:
        return _dp_vector(np.zeros(m), inner, None)
    # closed, free start: min-plus products keep the start candidate as a row index
    if n == 1:
        return 0.0, np.zeros(1, dtype=np.int64)
    # the first layer's candidates are the rows: all of them up to _MAX_ROWS, else an
    # even subset (min-plus products cost rows * m^2 per layer)
    rows = np.arange(m) if m <= _MAX_ROWS else np.unique(np.linspace(0, m - 1, _MAX_ROWS).astype(np.int64))
    closing = dubins_lengths(np.repeat(q[-1], rows.size, axis=0), np.tile(q[0, rows], (m, 1)), rho)[0]
    closing = closing.reshape(m, rows.size)  # [j, s]: last layer j -> first layer rows[s]
    big_v = inner[0][rows]  # (s, j)
    args: list[np.ndarray] = []
    for k in range(1, n - 1):
        tot = big_v[:, :, None] + inner[k][None, :, :]
        arg = np.argmin(tot, axis=1)  # (s, j)
        big_v = np.take_along_axis(tot, arg[:, None, :], axis=1)[:, 0, :]
        args.append(arg)
    final = big_v + closing.T  # [s, j]
    flat = int(np.argmin(final))
    s0, j = divmod(flat, m)
    best = float(final[s0, j])
    choice = np.empty(n, dtype=np.int64)
    choice[0] = rows[s0]
    choice[n - 1] = j
    for k in range(n - 2, 0, -1):
        j = int(args[k - 1][s0, j])
        choice[k] = j
    return best, choice


def _dp_vector(v0: np.ndarray, inner: np.ndarray,
               back: np.ndarray | None) -> tuple[float, np.ndarray]:
    """Layered shortest path from a fixed source (open or closing to it)."""
    v = v0
    args: list[np.ndarray] = []
    for k in range(inner.shape[0]):
        tot = v[:, None] + inner[k]
        arg = np.argmin(tot, axis=0)
        v = tot[arg, np.arange(tot.shape[1])]
        args.append(arg)
    if back is not None:
        v = v + back
    j = int(np.argmin(v))
    best = float(v[j])
    n = inner.shape[0] + 1
    choice = np.empty(n, dtype=np.int64)
    choice[n - 1] = j
    for k in range(n - 2, -1, -1):
        j = int(args[k][j])
        choice[k] = j
    return best, choice


def _cover_kernel() -> Any:
    """The compiled coverage test (imported on first use: numba is slow to import)."""
    from covis.planning.dtspn._cover_jit import cover_ok

    return cover_ok


def dp_skip_reference(prob: _Problem, order: np.ndarray, cand_phi: np.ndarray, cand_theta: np.ndarray,
             max_skip: int) -> tuple[float, np.ndarray]:
    """:func:`_dp` where a leg may also pass through up to ``max_skip`` regions.

    Besides the arcs between consecutive layers, an arc from layer ``k`` to layer
    ``k + s + 1`` (``s <= max_skip``) skips the ``s`` layers in between when its shortest
    Dubins path crosses each of their disks (those regions are then visited on that
    path, for free). The first and the last layer are never skipped (rotate the order
    to move them). Exact over the samples and the skips. Returns the length and the
    chosen candidate per layer, ``-1`` for a skipped layer.
    """
    n, m = cand_phi.shape
    q = prob.configs(order[:, None], cand_phi, cand_theta)  # (n, m, 3)
    rho = prob.rho
    cyclic = prob.closed and prob.start is None
    # arcs: block (k, s) joins layer k to layer k + s + 1; s = 0 is the plain arc
    blocks = [(k, s) for s in range(max_skip + 1) for k in range(n - s - 1)]
    a = np.concatenate([np.repeat(q[k], m, axis=0) for k, s in blocks])
    b = np.concatenate([np.tile(q[k + s + 1], (m, 1)) for k, s in blocks])
    lengths = dubins_lengths(a, b, rho)[0]
    disks = np.full((len(blocks), max(max_skip, 1)), -1, dtype=np.int64)
    for row, (k, s) in enumerate(blocks):
        disks[row, :s] = order[k + 1:k + s + 1]
    disks = np.repeat(disks, m * m, axis=0)
    # a skip arc matters only where it is shorter than the best path through the layers
    # it skips (min-plus products of the plain arcs): test coverage only there
    plain = lengths[:(n - 1) * m * m].reshape(n - 1, m, m)
    useful = np.zeros(lengths.shape[0], dtype=bool)
    pos = (n - 1) * m * m
    via = plain[:-1]
    for s in range(1, max_skip + 1):
        count = n - s - 1
        if count <= 0:
            break
        via = np.min(via[:count, :, :, None] + plain[s:s + count, None, :, :], axis=2)
        useful[pos:pos + count * m * m] = (lengths[pos:pos + count * m * m].reshape(count, m, m)
                                           < via - 1e-12).reshape(-1)
        pos += count * m * m
    skip_rows = (disks[:, 0] >= 0) & useful
    ok = np.ones(lengths.shape[0], dtype=bool)
    if skip_rows.any():
        sub_ok = np.zeros(int(skip_rows.sum()), dtype=bool)
        _cover_kernel()(a[skip_rows], b[skip_rows], rho, lengths[skip_rows], disks[skip_rows],
                        prob.centers, prob.radii, sub_ok)
        ok[skip_rows] = sub_ok
    cost = np.where(ok, lengths, np.inf).reshape(len(blocks), m, m)
    arc = {blk: cost[row] for row, blk in enumerate(blocks)}
    # value tables V[k] (B, m): B start candidates when cyclic, else one row
    if cyclic:
        v0 = np.full((m, m), np.inf)
        np.fill_diagonal(v0, 0.0)
    elif prob.start is not None:
        v0 = dubins_lengths(np.broadcast_to(prob.start, (m, 3)), q[0], rho)[0][None, :]
    else:
        v0 = np.zeros((1, m))
    values = [v0]
    pred_skip: list[np.ndarray] = [np.zeros(v0.shape, dtype=np.int64)]
    pred_idx: list[np.ndarray] = [np.zeros(v0.shape, dtype=np.int64)]
    for k in range(1, n):
        best_v = np.full(v0.shape, np.inf)
        best_s = np.zeros(v0.shape, dtype=np.int64)
        best_i = np.zeros(v0.shape, dtype=np.int64)
        for s in range(min(max_skip, k - 1) + 1):
            tot = values[k - s - 1][:, :, None] + arc[(k - s - 1, s)][None, :, :]
            arg = np.argmin(tot, axis=1)
            val = np.take_along_axis(tot, arg[:, None, :], axis=1)[:, 0, :]
            better = val < best_v
            best_v = np.where(better, val, best_v)
            best_s = np.where(better, s, best_s)
            best_i = np.where(better, arg, best_i)
        values.append(best_v)
        pred_skip.append(best_s)
        pred_idx.append(best_i)
    final = values[-1]
    if cyclic:
        closing = dubins_lengths(np.repeat(q[-1], m, axis=0), np.tile(q[0], (m, 1)), rho)[0]
        final = final + closing.reshape(m, m).T  # [s, j]: last layer j -> first layer s
    elif prob.start is not None and prob.closed:
        final = final + dubins_lengths(q[-1], np.broadcast_to(prob.start, (m, 3)), rho)[0][None, :]
    flat = int(np.argmin(final))
    row, j = divmod(flat, m)
    best = float(final[row, j])
    choice = np.full(n, -1, dtype=np.int64)
    k = n - 1
    while k > 0:
        choice[k] = j
        s, j = int(pred_skip[k][row, j]), int(pred_idx[k][row, j])
        k -= s + 1
    choice[0] = j
    return best, choice
