"""Compiled (numba) evaluation of order moves by prefix and suffix DP tables.

A tour is a sequence of layers of candidate configurations (``Q (N, M, 3)``, ``cnt
(N,)`` of them per layer; a fixed start is a layer of one). For a fixed sequence the
best choice of one candidate per layer is a min-plus product of the arc matrices; the
forward table ``F[k, b, j]`` is the shortest path from the first layer (row ``b``: a
closed tour without a fixed start fixes its first layer's candidate ``b``, returns to
it and so has one row per candidate, else one row) to candidate ``j`` of layer ``k``,
the backward table ``B[k, b, i]`` the shortest path from candidate ``i`` of layer
``k`` to the end (back to row ``b``'s candidate). A move changes a few legs, so it is
evaluated exactly, over every layer's candidates, by joining ``F`` before the change,
the changed span and ``B`` after it, instead of re-running the whole-tour DP:

- or-opt (one region to another slot): the tables of the tour without it, then per
  slot ``min F[k] + arc(., region) + arc(region, .) + B[k + 1]``;
- 2-opt (reverse layers ``i..j``, headings flipped): the span of the reversed layers
  is extended one layer at a time (``m^3``); a reversed arc ``flip(b) -> flip(a)`` is
  as long as ``a -> b`` (the reversed path), so the span reuses the tour's arcs.

Imported lazily (numba is slow to import), compiled on first use and cached.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from covis.planning.dtspn._dp_jit import dubins_one


@njit(cache=True)
def _arcs_between(a: np.ndarray, na: int, b: np.ndarray, nb: int, rho: float,
                  out: np.ndarray) -> None:
    """``out[i, j]``: Dubins length from ``a[i]`` to ``b[j]`` (``i < na``, ``j < nb``)."""
    for i in range(na):
        for j in range(nb):
            out[i, j] = dubins_one(a[i, 0], a[i, 1], a[i, 2], b[j, 0], b[j, 1], b[j, 2], rho)[0]


@njit(cache=True)
def _chords_between(a: np.ndarray, na: int, b: np.ndarray, nb: int, out: np.ndarray) -> None:
    """``out[i, j]``: distance from ``a[i]`` to ``b[j]`` (a lower bound of the arc)."""
    for i in range(na):
        for j in range(nb):
            out[i, j] = math.hypot(b[j, 0] - a[i, 0], b[j, 1] - a[i, 1])


@njit(cache=True)
def consecutive_arcs(q: np.ndarray, cnt: np.ndarray, cyclic: bool, rho: float) -> np.ndarray:
    """``A[k]``: arcs from layer ``k`` to layer ``k + 1`` (``A[N - 1]``: back to layer 0
    when ``cyclic``)."""
    n = q.shape[0]
    m = q.shape[1]
    arcs = np.full((n, m, m), math.inf)
    for k in range(n if cyclic else n - 1):
        nxt = (k + 1) % n
        _arcs_between(q[k], cnt[k], q[nxt], cnt[nxt], rho, arcs[k])
    return arcs


@njit(cache=True)
def _fill_arcs(q: np.ndarray, cnt: np.ndarray, arcs: np.ndarray, idx: np.ndarray, length: int,
               cyclic: bool, rho: float, buf: np.ndarray) -> None:
    """``buf[k]``: arcs from ``idx[k]`` to ``idx[k + 1]`` (and back to ``idx[0]`` when
    ``cyclic``), copied from ``arcs`` where the two layers are consecutive."""
    n = q.shape[0]
    for k in range(length if cyclic else length - 1):
        u = idx[k]
        v = idx[(k + 1) % length]
        if v == (u + 1) % n and (cyclic or u + 1 < n):
            for i in range(cnt[u]):
                for j in range(cnt[v]):
                    buf[k, i, j] = arcs[u, i, j]
        else:
            _arcs_between(q[u], cnt[u], q[v], cnt[v], rho, buf[k])


@njit(cache=True)
def _tables(cnt: np.ndarray, idx: np.ndarray, length: int, cyclic: bool, buf: np.ndarray,
            fwd: np.ndarray, bwd: np.ndarray) -> int:
    """Forward and backward tables of the sequence ``idx[:length]`` (arcs in ``buf``);
    returns the number of rows."""
    inf = math.inf
    rows = cnt[idx[0]] if cyclic else 1
    first = idx[0]
    for b in range(rows):
        for j in range(cnt[first]):
            fwd[0, b, j] = 0.0 if (j == b or not cyclic) else inf
    for k in range(1, length):
        u = idx[k - 1]
        v = idx[k]
        for b in range(rows):
            for j in range(cnt[v]):
                best = inf
                for i in range(cnt[u]):
                    val = fwd[k - 1, b, i] + buf[k - 1, i, j]
                    if val < best:
                        best = val
                fwd[k, b, j] = best
    last = idx[length - 1]
    for b in range(rows):
        for i in range(cnt[last]):
            bwd[length - 1, b, i] = buf[length - 1, i, b] if cyclic else 0.0
    for k in range(length - 2, -1, -1):
        u = idx[k]
        v = idx[k + 1]
        for b in range(rows):
            for i in range(cnt[u]):
                best = inf
                for j in range(cnt[v]):
                    val = buf[k, i, j] + bwd[k + 1, b, j]
                    if val < best:
                        best = val
                bwd[k, b, i] = best
    return rows


@njit(cache=True)
def _arcs_of(q: np.ndarray, cnt: np.ndarray, arcs: np.ndarray, n_base: int, u: int, v: int,
             rho: float, out: np.ndarray) -> None:
    """Arcs from layer ``u`` to layer ``v`` into ``out``: copied from ``arcs`` when both
    are among the first ``n_base`` layers and ``v`` follows ``u`` there (``arcs[n_base -
    1]``: the wrap-around, infinite when there is none), else computed."""
    if u < n_base and v < n_base and v == (u + 1) % n_base and arcs[u, 0, 0] < math.inf:
        for i in range(cnt[u]):
            for j in range(cnt[v]):
                out[i, j] = arcs[u, i, j]
    else:
        _arcs_between(q[u], cnt[u], q[v], cnt[v], rho, out)


@njit(cache=True)
def tour_value(q: np.ndarray, cnt: np.ndarray, arcs: np.ndarray, n_base: int, idx: np.ndarray,
               cyclic: bool, rho: float, choice: np.ndarray) -> float:
    """Best choice of one candidate per layer of the sequence ``idx`` (exact DP; arcs
    between consecutive layers of the first ``n_base`` reused from ``arcs``, the others
    computed here). Fills ``choice`` (candidate per entry of ``idx``), returns the
    length."""
    length = idx.shape[0]
    m = q.shape[1]
    inf = math.inf
    rows = cnt[idx[0]] if cyclic else 1
    val = np.full((length, rows, m), inf)
    pred = np.zeros((length, rows, m), dtype=np.int64)
    arc = np.empty((m, m))
    for b in range(rows):
        for j in range(cnt[idx[0]]):
            val[0, b, j] = 0.0 if (j == b or not cyclic) else inf
    for k in range(1, length):
        u = idx[k - 1]
        v = idx[k]
        _arcs_of(q, cnt, arcs, n_base, u, v, rho, arc)
        for b in range(rows):
            for j in range(cnt[v]):
                for i in range(cnt[u]):
                    x = val[k - 1, b, i] + arc[i, j]
                    if x < val[k, b, j]:
                        val[k, b, j] = x
                        pred[k, b, j] = i
    last = idx[length - 1]
    if cyclic:
        _arcs_of(q, cnt, arcs, n_base, last, idx[0], rho, arc)
    best = inf
    row = 0
    j = 0
    for b in range(rows):
        for jj in range(cnt[last]):
            x = val[length - 1, b, jj] + (arc[jj, b] if cyclic else 0.0)
            if x < best:
                best = x
                row = b
                j = jj
    for k in range(length - 1, -1, -1):
        choice[k] = j
        j = pred[k, row, j]
    return best


@njit(cache=True)
def _slot_value(fwd: np.ndarray, bwd: np.ndarray, k: int, rows: int, has_in: bool, u: int,
                v: int, mode: int, cnt: np.ndarray, arc_in: np.ndarray, arc_out: np.ndarray,
                c: int) -> float:
    """The best tour length with candidate ``c`` of the moved region placed after table
    position ``k``, given its legs in (``arc_in[a, c]``) and out (``arc_out[c, d]``): chord
    bounds or exact arcs. ``mode`` 0: back into position ``k + 1``; 1: back to row ``b``'s
    candidate of the first entry; 2: the open end."""
    inf = math.inf
    out = inf
    for b in range(rows):
        gi = 0.0
        if has_in:
            gi = inf
            for a in range(cnt[u]):
                y = fwd[k, b, a] + arc_in[a, c]
                if y < gi:
                    gi = y
        ho = 0.0
        if mode == 0:
            ho = inf
            for d in range(cnt[v]):
                y = arc_out[c, d] + bwd[k + 1, b, d]
                if y < ho:
                    ho = y
        elif mode == 1:
            ho = arc_out[c, b]
        if gi + ho < out:
            out = gi + ho
    return out


@njit(cache=True)
def oropt_scan(q: np.ndarray, cnt: np.ndarray, arcs: np.ndarray, p: int, cand: np.ndarray,
               centre_x: float, centre_y: float, cyclic: bool, allow_front: bool,
               allow_end: bool, max_slots: int, bound: float, rho: float) -> tuple[float, int]:
    """Best slot for layer ``p`` moved elsewhere, its configuration one of ``cand (mc,
    3)``, every other layer over its candidates.

    The slots are those of the sequence without ``p`` (for a closed tour without a
    fixed start that sequence starts after ``p``, and its last slot, back to its first
    layer, is where ``p`` was); only the ``max_slots`` with the smallest Euclidean
    detour through ``(centre_x, centre_y)`` (candidate 0 of each layer) are evaluated
    (0: all). Only tours shorter than ``bound`` are looked for: a candidate whose
    lower bound (the chords instead of the arcs into and out of it) is not is skipped.
    Returns the length and the slot (``inf`` and ``-2`` if none is shorter than
    ``bound``): ``k`` inserts after entry ``k`` of that sequence, ``-1`` in front of it.
    """
    n = q.shape[0]
    m = q.shape[1]
    mc = cand.shape[0]
    inf = math.inf
    length = n - 1
    idx = np.empty(length, dtype=np.int64)
    if cyclic:
        for k in range(length):
            idx[k] = (p + 1 + k) % n
    else:
        t = 0
        for k in range(n):
            if k != p:
                idx[t] = k
                t += 1
    buf = np.full((length, m, m), inf)
    _fill_arcs(q, cnt, arcs, idx, length, cyclic, rho, buf)
    fwd = np.full((length, m, m), inf)
    bwd = np.full((length, m, m), inf)
    rows = _tables(cnt, idx, length, cyclic, buf, fwd, bwd)
    # slots: after entry k (k = length - 1: the wrap slot or the end), -1 the front
    n_slots = length + 1
    slots = np.empty(n_slots, dtype=np.int64)
    detour = np.empty(n_slots)
    ns = 0
    for k in range(-1, length):
        if k == -1 and not allow_front:
            continue
        if k == length - 1 and not (cyclic or allow_end):
            continue
        d = 0.0
        ax = ay = 0.0
        if k >= 0:
            ax, ay = q[idx[k], 0, 0], q[idx[k], 0, 1]
            d += math.hypot(ax - centre_x, ay - centre_y)
        if k + 1 < length or cyclic:
            bx, by = q[idx[(k + 1) % length], 0, 0], q[idx[(k + 1) % length], 0, 1]
            d += math.hypot(bx - centre_x, by - centre_y)
            if k >= 0:
                d -= math.hypot(ax - bx, ay - by)
        slots[ns] = k
        detour[ns] = d
        ns += 1
    keep = np.argsort(detour[:ns])
    if max_slots > 0 and ns > max_slots:
        keep = keep[:max_slots]
    chord_in = np.empty((m, mc))
    chord_out = np.empty((mc, m))
    best = bound
    best_k = -2
    for t in range(keep.shape[0]):
        k = slots[keep[t]]
        has_in = k >= 0
        if k + 1 < length:
            v = idx[k + 1]
            mode = 0  # into the next entry, then its suffix
        elif cyclic:
            v = idx[0]
            mode = 1  # back to row b's candidate of the first entry
        else:
            v = -1
            mode = 2  # the open end
        u = idx[k] if has_in else -1
        # lower bounds (chords) first: a candidate c is evaluated exactly only if its
        # bound beats both ``bound`` and the best slot so far
        if has_in:
            _chords_between(q[u], cnt[u], cand, mc, chord_in)
        if mode < 2:
            _chords_between(cand, mc, q[v], cnt[v], chord_out)
        for c in range(mc):
            lb = _slot_value(fwd, bwd, k, rows, has_in, u, v, mode, cnt, chord_in, chord_out, c)
            if lb >= best:
                continue
            # exact: the arcs into and out of candidate c
            cx, cy, cth = cand[c, 0], cand[c, 1], cand[c, 2]
            if has_in:
                for a in range(cnt[u]):
                    chord_in[a, c] = dubins_one(q[u, a, 0], q[u, a, 1], q[u, a, 2],
                                                cx, cy, cth, rho)[0]
            if mode < 2:
                for d in range(cnt[v]):
                    chord_out[c, d] = dubins_one(cx, cy, cth, q[v, d, 0], q[v, d, 1],
                                                 q[v, d, 2], rho)[0]
            total = _slot_value(fwd, bwd, k, rows, has_in, u, v, mode, cnt, chord_in,
                                chord_out, c)
            if total < best:
                best = total
                best_k = k
    if best_k == -2:
        return inf, -2
    return best, best_k


@njit(cache=True)
def _join(fwd: np.ndarray, bwd: np.ndarray, cnt: np.ndarray, span: np.ndarray,
          left: np.ndarray, right: np.ndarray, g: np.ndarray, h: np.ndarray, i: int, j: int,
          n: int, ci: int, cj: int, rows: int, cyclic: bool) -> float:
    """Length of the tour with layers ``i..j`` reversed: prefix to ``i - 1``, ``left``
    (into flipped ``j``), ``span``, ``right`` (out of flipped ``i``), suffix from
    ``j + 1``."""
    inf = math.inf
    if i == 0:
        for b in range(rows):
            for x in range(cj):
                g[b, x] = 0.0
    else:
        u = i - 1
        for b in range(rows):
            for x in range(cj):
                val = inf
                for a in range(cnt[u]):
                    z = fwd[u, b, a] + left[a, x]
                    if z < val:
                        val = z
                g[b, x] = val
    for b in range(rows):
        for y in range(ci):
            val = inf
            for x in range(cj):
                z = g[b, x] + span[x, y]
                if z < val:
                    val = z
            h[b, y] = val
    total = inf
    if j + 1 < n:
        v = j + 1
        for b in range(rows):
            for y in range(ci):
                if h[b, y] >= total:
                    continue
                for c in range(cnt[v]):
                    z = h[b, y] + right[y, c] + bwd[v, b, c]
                    if z < total:
                        total = z
    elif cyclic:
        for b in range(rows):
            for y in range(ci):
                z = h[b, y] + right[y, b]
                if z < total:
                    total = z
    else:
        for b in range(rows):
            for y in range(ci):
                if h[b, y] < total:
                    total = h[b, y]
    return total


@njit(cache=True)
def two_opt_scan(q: np.ndarray, qf: np.ndarray, cnt: np.ndarray, arcs: np.ndarray, lo: int,
                 hi: int, cyclic: bool, bound: float, rho: float) -> tuple[float, int, int]:
    """Best reversal of layers ``i..j`` (``lo <= i <= j <= hi``), their candidates'
    headings flipped (``qf``), every layer over its candidates. A closed tour without
    a fixed start keeps layer 0 outside (``lo >= 1``): reversing a span that holds it
    is reversing the rest, then traversing the tour backwards, which has the same
    length. Only reversals shorter than ``bound`` are looked for (a chord bound on the two
    new legs skips the others). Returns the length and ``(i, j)`` (``inf``, ``-1``, ``-1``
    if none)."""
    n = q.shape[0]
    m = q.shape[1]
    inf = math.inf
    idx = np.arange(n)
    fwd = np.full((n, m, m), inf)
    bwd = np.full((n, m, m), inf)
    rows = _tables(cnt, idx, n, cyclic, arcs, fwd, bwd)
    span = np.empty((m, m))
    nxt_span = np.empty((m, m))
    left = np.empty((m, m))
    right = np.empty((m, m))
    g = np.empty((rows, m))
    h = np.empty((rows, m))
    best = bound
    bi = -1
    bj = -1
    for i in range(lo, hi + 1):
        ci = cnt[i]
        for j in range(i, hi + 1):
            cj = cnt[j]
            # span[x, y]: from flipped candidate x of layer j back to flipped y of layer i
            if j == i:
                for x in range(ci):
                    for y in range(ci):
                        span[x, y] = 0.0 if x == y else inf
            else:
                cp = cnt[j - 1]
                for x in range(cj):
                    for y in range(ci):
                        best_z = inf
                        for z in range(cp):
                            val = arcs[j - 1, z, x] + span[z, y]
                            if val < best_z:
                                best_z = val
                        nxt_span[x, y] = best_z
                for x in range(cj):
                    for y in range(ci):
                        span[x, y] = nxt_span[x, y]
            # lower bound first (chords for the two new legs), exact only if it can win
            if i > 0:
                _chords_between(q[i - 1], cnt[i - 1], qf[j], cj, left)
            if j + 1 < n:
                _chords_between(qf[i], ci, q[j + 1], cnt[j + 1], right)
            elif cyclic:
                _chords_between(qf[i], ci, q[0], cnt[0], right)
            lb = _join(fwd, bwd, cnt, span, left, right, g, h, i, j, n, ci, cj, rows, cyclic)
            if lb >= best:
                continue
            if i > 0:
                _arcs_between(q[i - 1], cnt[i - 1], qf[j], cj, rho, left)
            if j + 1 < n:
                _arcs_between(qf[i], ci, q[j + 1], cnt[j + 1], rho, right)
            elif cyclic:
                _arcs_between(qf[i], ci, q[0], cnt[0], rho, right)
            total = _join(fwd, bwd, cnt, span, left, right, g, h, i, j, n, ci, cj, rows, cyclic)
            if total < best:
                best = total
                bi = i
                bj = j
    if bi < 0:
        return inf, -1, -1
    return best, bi, bj
