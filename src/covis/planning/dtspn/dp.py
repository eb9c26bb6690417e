"""Step 2: best sample per region for a fixed order (layered-graph dynamic programming)."""

from __future__ import annotations

import numpy as np

from covis.planning.dtspn.problem import _Problem
from covis.planning.dubins import dubins_lengths


def _dp(prob: _Problem, order: np.ndarray, cand_phi: np.ndarray,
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
    closing = dubins_lengths(np.repeat(q[-1], m, axis=0), np.tile(q[0], (m, 1)), rho)[0]
    closing = closing.reshape(m, m)  # [j, s]: last layer j -> first layer s
    big_v = inner[0]  # (s, j)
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
    choice[0] = s0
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
