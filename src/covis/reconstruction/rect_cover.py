"""Cover the cells of a grid mask with few axis-aligned rectangles (greedy set cover).

The cells ``target`` must each lie in at least one rectangle; a rectangle may contain
only ``allowed`` cells (``target`` plus cells where covering does no harm, e.g. outside
the room). Rectangles may overlap. Candidates are the *maximal* rectangles of
``allowed`` (no side can be pushed out one row or column and stay inside ``allowed``):
some minimum cover uses maximal rectangles only (grow each rectangle of any cover to a
maximal one), so nothing is lost by restricting to them. The greedy set cover then picks
the candidate covering the most uncovered targets until none is left; its size is at
most H(s) times the minimum (s the largest candidate's target count, H the harmonic
number; Chvatal 1979). Each pick is finally shrunk to the bounding box of the targets
it holds, and picks whose targets are all held by others are dropped.

Rectangles are ``(i0, i1, j0, j1)``: rows ``i0 <= i < i1``, columns ``j0 <= j < j1``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["maximal_rectangles", "rectangle_cover"]


def maximal_rectangles(allowed: np.ndarray) -> np.ndarray:
    """Every maximal all-True rectangle of ``allowed`` (2D bool): (k, 4) int64 rows of
    ``(i0, i1, j0, j1)``, each once.

    Row by row, ``up[j]`` counts the True cells ending at row i in column j; the widest
    run of columns with ``up >= up[j]`` around j is the tallest rectangle with its
    bottom on row i through column j (blocked above by column j, left and right by the
    lower columns); it is maximal unless row i + 1 is all True under it.
    """
    a = np.asarray(allowed, dtype=bool)
    n, m = a.shape
    up = np.zeros(m, dtype=np.int64)
    out: set[tuple[int, int, int, int]] = set()
    for i in range(n):
        up = np.where(a[i], up + 1, 0)
        if not up.any():
            continue
        left = _extent(up)                  # first column of the run, per j
        right = m - 1 - _extent(up[::-1])[::-1]   # last column of the run, per j
        below = a[i + 1] if i + 1 < n else np.zeros(m, dtype=bool)
        # prefix counts of False cells in the next row: the run under [l, r] is all True
        # when the count of False between l and r is 0
        blocked = np.concatenate(([0], np.cumsum(~below)))
        for j in np.flatnonzero(up > 0):
            lo, hi = int(left[j]), int(right[j])
            if blocked[hi + 1] - blocked[lo] == 0:
                continue                    # can grow down: not maximal
            out.add((i + 1 - int(up[j]), i + 1, lo, hi + 1))
    if not out:
        return np.zeros((0, 4), dtype=np.int64)
    return np.array(sorted(out), dtype=np.int64)


def _extent(h: np.ndarray) -> np.ndarray:
    """Per j, the smallest index l <= j with h[l..j] >= h[j] (a monotone stack)."""
    m = h.shape[0]
    left = np.zeros(m, dtype=np.int64)
    stack: list[int] = []
    for j in range(m):
        hj = h[j]
        while stack and h[stack[-1]] >= hj:
            stack.pop()
        left[j] = stack[-1] + 1 if stack else 0
        stack.append(j)
    return left


def _box_sums(prefix: np.ndarray, rects: np.ndarray) -> np.ndarray:
    i0, i1, j0, j1 = rects.T
    return np.asarray(prefix[i1, j1] - prefix[i0, j1] - prefix[i1, j0] + prefix[i0, j0])


def _prefix(mask: np.ndarray) -> np.ndarray:
    p = np.zeros((mask.shape[0] + 1, mask.shape[1] + 1), dtype=np.int64)
    p[1:, 1:] = np.cumsum(np.cumsum(mask, axis=0), axis=1)
    return p


def rectangle_cover(target: np.ndarray, allowed: np.ndarray | None = None) -> np.ndarray:
    """Few rectangles covering every ``target`` cell, each inside ``allowed`` (which
    must contain ``target``; None: ``target`` itself). (k, 4) int64 ``(i0, i1, j0, j1)``.
    """
    t = np.asarray(target, dtype=bool)
    a = t.copy() if allowed is None else np.asarray(allowed, dtype=bool) | t
    if not t.any():
        return np.zeros((0, 4), dtype=np.int64)
    cands = maximal_rectangles(a)
    cands = cands[_box_sums(_prefix(t), cands) > 0]
    uncovered = t.copy()
    picks: list[np.ndarray] = []
    while uncovered.any():
        gain = _box_sums(_prefix(uncovered), cands)
        k = int(np.argmax(gain))
        r = cands[k]
        picks.append(r)
        uncovered[r[0]:r[1], r[2]:r[3]] = False
    # shrink each pick to the bounding box of its targets (still inside allowed)
    shrunk = []
    for i0, i1, j0, j1 in picks:
        sub = t[i0:i1, j0:j1]
        rows, cols = np.flatnonzero(sub.any(axis=1)), np.flatnonzero(sub.any(axis=0))
        shrunk.append((i0 + rows[0], i0 + rows[-1] + 1, j0 + cols[0], j0 + cols[-1] + 1))
    # drop picks whose targets all lie in other picks (last picked first: the smallest)
    count = np.zeros(t.shape, dtype=np.int64)
    for i0, i1, j0, j1 in shrunk:
        count[i0:i1, j0:j1] += 1
    keep = []
    for i0, i1, j0, j1 in reversed(shrunk):
        sub_t, sub_c = t[i0:i1, j0:j1], count[i0:i1, j0:j1]
        if np.all(sub_c[sub_t] >= 2):
            count[i0:i1, j0:j1] -= 1
            continue
        keep.append((i0, i1, j0, j1))
    return np.array(keep[::-1], dtype=np.int64).reshape(-1, 4)
