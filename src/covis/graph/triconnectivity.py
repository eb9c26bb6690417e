"""Vertex 3-connectivity in O((N + E) log N): separation pairs from one depth-first search.

Let T be a DFS tree of a biconnected graph, vertices named by preorder number (ancestors
are smaller), ``T(v)`` the subtree of v and ``own(x)`` the smallest end of a back edge
leaving x. Every separation pair {a, b} is an ancestor-descendant pair, a < b. Removing
them splits the tree into ``U'`` (everything outside ``T(a)``, plus a's other subtrees,
which reach above a because a is no cut vertex), ``X = T(r) - T(b)`` (r: the child of a
towards b; empty when b is a child of a) and the subtrees ``T(c)`` of b's children. Only
back edges join these pieces: ``T(c)`` reaches ``U'`` iff ``lowpt1(c) < a`` and ``X`` iff it
has a back edge into the path strictly between a and b, i.e. ``hi(c) > a`` with ``hi(c)``
the largest end below b of a back edge from ``T(c)``. So {a, b} separates iff

1. some child c of b reaches only a (and b): ``hi(c) == lowpt1(c) = a``, and some vertex
   lies outside ``T(c)`` and {a, b} (Hopcroft-Tarjan type 1); or
2. a is not the root, b is not a child of a, no back edge leaves ``X`` below a, and no
   child of b reaches both ``U'`` and ``X`` (type 2).

For 2 and a tree edge a -> r, the vertices of ``T(r)`` with ``own(x) < a`` ("escapers")
must all lie in ``T(b)``: b is on the path from r down to m, the lowest common ancestor of
the escapers (the first and last one in preorder). For b strictly above m only the child
c* of b towards m holds escapers, so the test is ``hi(c*) <= a``: a minimum of ``hi`` along
the path. For b = m every child of m with ``lowpt1 < a`` needs ``hi <= a``. All queries are
vectorised with sparse tables (range minimum, binary lifting); the search itself is one
iterative DFS. Checked against brute-force pair deletion in the tests.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from covis.graph._validate import check_edges

__all__ = ["is_three_connected"]

IntArray = npt.NDArray[np.int64]


def _dfs(n: int, e: IntArray) -> tuple[IntArray, IntArray, list[tuple[int, int]]] | None:
    """Preorder DFS from node 0: (order, parent by preorder, back edges); None if disconnected.

    ``order[k]`` is the node with preorder number k; ``parent[k]`` the preorder number of
    its parent (-1 for the root); back edges as (descendant, ancestor) preorder numbers.
    """
    nbrs: list[list[int]] = [[] for _ in range(n)]
    for a, b in e.tolist():
        nbrs[a].append(b)
        nbrs[b].append(a)
    pre = [-1] * n
    parent = [-1] * n
    order: list[int] = []
    back: list[tuple[int, int]] = []
    pre[0] = 0
    order.append(0)
    stack = [(0, iter(nbrs[0]))]
    while stack:
        v, it = stack[-1]
        pv = pre[v]
        for w in it:
            pw = pre[w]
            if pw == -1:
                pre[w] = len(order)
                parent[pre[w]] = pv
                order.append(w)
                stack.append((w, iter(nbrs[w])))
                break
            if pw < pv and pw != parent[pv]:
                back.append((pv, pw))
        else:
            stack.pop()
    if len(order) < n:
        return None
    return np.asarray(order, dtype=np.int64), np.asarray(parent, dtype=np.int64), back


def _sparse_min(values: IntArray, levels: int) -> list[IntArray]:
    """``table[k][i] = min(values[i : i + 2^k])`` (padded with a large value)."""
    big = np.iinfo(np.int64).max
    table = [values]
    for k in range(1, levels):
        prev = table[-1]
        step = 1 << (k - 1)
        shifted = np.concatenate([prev[step:], np.full(step, big, dtype=np.int64)])
        table.append(np.minimum(prev, shifted))
    return table


def _first_below(table: list[IntArray], lo: IntArray, hi: IntArray,
                 threshold: IntArray) -> IntArray:
    """First index in [lo, hi) whose value is < threshold (assumed to exist)."""
    pos = lo.copy()
    for k in range(len(table) - 1, -1, -1):
        cand = pos + (1 << k)
        ok = (cand <= hi) & (table[k][np.minimum(pos, table[k].size - 1)] >= threshold)
        pos = np.where(ok, cand, pos)
    return pos


def is_three_connected(n_nodes: int, edges: npt.ArrayLike) -> bool:
    """Vertex 3-connectivity: N >= 4, and removing no node or pair of nodes disconnects it."""
    e = check_edges(n_nodes, edges)
    n = n_nodes
    if n < 4:
        return False
    degree = np.bincount(e.reshape(-1), minlength=n)
    if degree.min() < 3:
        return False
    found = _dfs(n, e)
    if found is None:
        return False
    _, parent, back = found
    levels = max(1, int(n).bit_length())
    big = np.iinfo(np.int64).max
    idx = np.arange(n, dtype=np.int64)
    depth = np.zeros(n, dtype=np.int64)
    for v in range(1, n):  # preorder: parents first
        depth[v] = depth[parent[v]] + 1
    size = np.ones(n, dtype=np.int64)
    for v in range(n - 1, 0, -1):
        size[parent[v]] += size[v]
    src = np.fromiter((s for s, _ in back), dtype=np.int64, count=len(back))
    dst = np.fromiter((t for _, t in back), dtype=np.int64, count=len(back))
    own = np.full(n, big, dtype=np.int64)
    np.minimum.at(own, src, dst)
    low_table = _sparse_min(own, levels)
    # lowpt1(v) = min(v, own over T(v)) by a range minimum on the preorder interval.
    lowpt1 = np.minimum(idx, _range_min(low_table, idx, idx + size))

    # hi(v): largest end < parent(v) of a back edge from T(v); -1 if none. Back edges in
    # decreasing order of their upper end; each vertex takes the first that reaches it.
    hi = np.full(n, -1, dtype=np.int64)
    jump = list(range(n))
    par = parent.tolist()
    dep = depth.tolist()
    hi_list = hi.tolist()

    def find(v: int) -> int:
        root = v
        while jump[root] != root:
            root = jump[root]
        while jump[v] != root:
            jump[v], v = root, jump[v]
        return root

    for k in np.argsort(-dst, kind="stable").tolist():
        x, y = int(src[k]), int(dst[k])
        v = find(x)
        limit = dep[y] + 2
        while v > 0 and dep[v] >= limit:
            hi_list[v] = y
            jump[v] = par[v]
            v = find(par[v])
    hi = np.asarray(hi_list, dtype=np.int64)

    # Biconnected: the root has one child and every other vertex's subtree reaches above
    # its parent.
    children_of_root = int(np.count_nonzero(parent[1:] == 0))
    if children_of_root != 1 or np.any(hi[idx[parent > 0]] < 0):
        return False

    # Type 1: a child c of b (b not the root) whose back edges below b all end at one a.
    c = idx[parent > 0]
    if np.any((hi[c] == lowpt1[c]) & (n - size[c] - 2 >= 1)):
        return False

    # Type 2 over tree edges a -> r with a not the root.
    r = idx[parent > 0]
    a = parent[r]
    first = _first_below(low_table, r, r + size[r], a)
    rev_table = _sparse_min(own[::-1].copy(), levels)
    last = n - 1 - _first_below(rev_table, n - (r + size[r]), n - r, a)
    up = [np.where(parent >= 0, parent, 0)]
    for _ in range(1, levels):
        up.append(up[-1][up[-1]])
    m = _lca(up, depth, first, last)
    steps = depth[m] - depth[r]
    # b strictly between r and m: min of hi over the path p_3 .. p_k (m upwards).
    hi_up = [np.where(hi >= 0, hi, big)]
    for k in range(1, levels):
        prev = hi_up[-1]
        hi_up.append(np.minimum(prev, prev[up[k - 1]]))
    count = np.maximum(steps - 1, 0)
    path_min = np.full(r.size, big, dtype=np.int64)
    node = m.copy()
    for k in range(levels):
        bit = (count >> k) & 1 == 1
        path_min = np.where(bit, np.minimum(path_min, hi_up[k][node]), path_min)
        node = np.where(bit, up[k][node], node)
    if np.any((steps >= 2) & (path_min <= a)):
        return False
    # b = m: every child of m with lowpt1 < a must have hi <= a.
    kids: list[list[int]] = [[] for _ in range(n)]
    for v in range(1, n):
        kids[par[v]].append(v)
    low_l = lowpt1.tolist()
    for mi, ai in zip(m[steps >= 1].tolist(), a[steps >= 1].tolist(), strict=True):
        if all(not (low_l[ch] < ai < hi_list[ch]) for ch in kids[mi]):
            return False
    return True


def _range_min(table: list[IntArray], lo: IntArray, hi: IntArray) -> IntArray:
    """Minimum over [lo, hi) (non-empty) for arrays of intervals."""
    length = hi - lo
    k = np.floor(np.log2(np.maximum(length, 1))).astype(np.int64)
    out = np.empty(lo.size, dtype=np.int64)
    for level in np.flatnonzero(np.bincount(k)).tolist():  # (np.unique imports numpy.ma)
        sel = k == level
        t = table[level]
        out[sel] = np.minimum(t[lo[sel]], t[hi[sel] - (1 << level)])
    return out


def _lca(up: list[IntArray], depth: IntArray, u: IntArray, v: IntArray) -> IntArray:
    """Lowest common ancestors of arrays of vertex pairs (binary lifting)."""
    u, v = u.copy(), v.copy()
    swap = depth[u] < depth[v]
    u, v = np.where(swap, v, u), np.where(swap, u, v)
    diff = depth[u] - depth[v]
    for k in range(len(up)):
        bit = (diff >> k) & 1 == 1
        u = np.where(bit, up[k][u], u)
    for k in range(len(up) - 1, -1, -1):
        differ = up[k][u] != up[k][v]
        u = np.where(differ, up[k][u], u)
        v = np.where(differ, up[k][v], v)
    return np.where(u == v, u, up[0][u])
