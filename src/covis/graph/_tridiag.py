"""Exact block-tridiagonal Cholesky of a grounded rigidity Gram / Fisher matrix, by BFS levels.

The breadth-first levels of a connected graph (from a pseudo-peripheral node) have edges
only inside a level or between consecutive levels; consecutive levels merged into blocks of
at least ``min_block_nodes`` nodes keep that property. With the coordinates ordered block by
block (pinned coordinates removed) any matrix ``sum_(ij in E) w_ij (e_i - e_j)(e_i - e_j)^T
(x) u u^T`` is block tridiagonal::

    A = [D_0  B_0^T            ]      A = L L^T,  L = [L_0            ]
        [B_0  D_1   B_1^T      ]                      [C_0  L_1       ]
        [     B_1   D_2   ...  ]                      [     C_1  L_2  ]

with ``L_i L_i^T = S_i = D_i - C_(i-1) C_(i-1)^T`` and ``C_i = B_i L_i^-T``. Solves are one
forward and one backward sweep. The diagonal blocks of the inverse ``Z = L^-T L^-1`` follow
from the Takahashi recurrence ``Z_ii = L_i^-T (I + C_i^T Z_(i+1,i+1) C_i) L_i^-1`` from the
last block back. Everything is dense LAPACK (through NumPy) on blocks of a few dozen
coordinates: exact (the same numbers as a dense Cholesky up to rounding) and linear in the
number of blocks. The module needs NumPy only (no scipy import on this path).

The coupling ``B_i`` is nonzero only in the rows ``R_(i+1)`` of block i+1 (nodes with an
edge into block i) and the columns ``Q_i`` of block i (nodes with an edge into block i+1).
Each block lists ``Q_i`` last, so ``C_i = B_i[R, Q] L_i[Q, Q]^-T`` is nonzero on ``(R, Q)``
only (``L_i^-T`` is upper triangular), the Schur update touches ``S_(i+1)[R, R]`` only, and
the recurrence needs ``Z_(i+1,i+1)[R, R]`` only: the work is one Cholesky and one triangular
inverse per block plus products of the interface size.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.intp]

MIN_BLOCK_NODES = 30
"""Consecutive BFS levels are merged until a block holds at least this many nodes."""

EIGEN_MAX_NODES = 3000
"""Largest graph whose eigenvalues (:func:`smallest_nontrivial_eigenvalue`) and stress
certificate take this path. The work grows as N w^2 (w: the width of a BFS level, about
sqrt(N) nodes for ranging graphs in the plane), a sparse LU's fill more slowly: measured on
k-NN frameworks, `covis rigidity` breaks even with the sparse LU and ARPACK (scipy import
included) at about 3000 nodes; beyond, they are cheaper."""


def numpy_path(n: int) -> bool:
    """Whether the smallest non-trivial eigenvalues (lambda_4 of the rigidity Gram, lambda_2
    of the Laplacian) of an ``n``-node graph take this NumPy-only path rather than a sparse
    LU and ARPACK.

    Up to :data:`EIGEN_MAX_NODES` nodes, and only while ``scipy.sparse`` is not imported: a
    fresh process (``covis rigidity``) saves scipy's import (about 0.4 s), while a process
    that already holds scipy's sparse module (a library user, a benchmark; the sparse solvers
    then import in about 30 ms) gets the faster compiled sparse LU (at N = 1000 about 0.7x
    the time of this path for lambda_4, 0.6x for lambda_2). Both answers agree to the
    Lanczos tolerance (1e-10 relative). The self-stress certificate and the CRLB stay on
    this path (there the sparse LU is no faster).
    """
    return n <= EIGEN_MAX_NODES and "scipy.sparse" not in sys.modules


def adjacency(n: int, edges: npt.NDArray[np.int64]) -> tuple[IndexArray, IndexArray]:
    """CSR adjacency ``(indptr, indices)`` of the undirected graph (neighbours of node v:
    ``indices[indptr[v]:indptr[v + 1]]``)."""
    src = np.concatenate([edges[:, 0], edges[:, 1]])
    dst = np.concatenate([edges[:, 1], edges[:, 0]])
    order = np.argsort(src, kind="stable")
    indptr = np.zeros(n + 1, dtype=np.intp)
    np.cumsum(np.bincount(src, minlength=n), out=indptr[1:])
    return indptr, dst[order].astype(np.intp)


def bfs_blocks(n: int, edges: npt.NDArray[np.int64],
               min_block_nodes: int = MIN_BLOCK_NODES) -> tuple[IndexArray, ...] | None:
    """Node blocks (merged BFS levels) of a connected graph; None if it is not connected."""
    if n == 0:
        return None
    adj = adjacency(n, edges)
    level = _levels(adj, 0)
    if not np.all(np.isfinite(level)):
        return None
    # pseudo-peripheral root (Gibbs-Poole-Stockmeyer): move to a farthest node while that
    # lengthens the level structure (narrower levels, smaller blocks)
    for _ in range(4):
        far = int(np.argmax(level))
        level_far = _levels(adj, far)
        if level_far.max() <= level.max():
            break
        level = level_far
    level = level.astype(np.int64)
    order = np.argsort(level, kind="stable")
    counts = np.bincount(level)
    blocks: list[IndexArray] = []
    start = 0
    size = 0
    for lev, c in enumerate(counts.tolist()):
        size += c
        if size >= min_block_nodes or lev == counts.size - 1:
            stop = start + size
            blocks.append(np.sort(order[start:stop]).astype(np.intp))
            start, size = stop, 0
    if len(blocks) > 1 and blocks[-1].size < min_block_nodes // 2:
        blocks[-2] = np.sort(np.concatenate([blocks[-2], blocks[-1]])).astype(np.intp)
        blocks.pop()
    return tuple(blocks)


def _levels(adj: tuple[IndexArray, IndexArray], root: int) -> FloatArray:
    """Hop distance of every node from ``root`` (inf when unreachable): one vectorised
    frontier expansion per level."""
    indptr, indices = adj
    n = indptr.size - 1
    level = np.full(n, np.inf)
    level[root] = 0.0
    frontier = np.array([root], dtype=np.intp)
    seen = np.zeros(n, dtype=bool)
    seen[root] = True
    hop = 0.0
    while frontier.size:
        hop += 1.0
        starts = indptr[frontier]
        counts = indptr[frontier + 1] - starts
        total = int(counts.sum())
        if total == 0:
            break
        # the neighbour lists of the frontier, concatenated
        offsets = np.repeat(starts - np.cumsum(counts) + counts, counts)
        nbrs = indices[offsets + np.arange(total)]
        nbrs = nbrs[~seen[nbrs]]
        mark = np.zeros(n, dtype=bool)
        mark[nbrs] = True
        frontier = np.flatnonzero(mark)
        seen[frontier] = True
        level[frontier] = hop
    return level


_INVERSE_LEAF = 8
"""The doubling of :func:`lower_inverse` starts from diagonal blocks of at most this size."""


def lower_inverse(low: FloatArray) -> FloatArray:
    """Inverse of a non-singular lower triangular matrix (lower triangular).

    NumPy has no triangular inverse (LAPACK ``dtrtri``). ``[[A, 0], [C, B]]^-1 = [[A^-1, 0],
    [-B^-1 C A^-1, B^-1]]``, batched: the matrix is padded with the identity to ``2^k``
    diagonal leaves of at most :data:`_INVERSE_LEAF` rows, all leaves are inverted in one
    call, and each of the ``k`` doubling steps joins all pairs of neighbouring blocks in a
    few stacked matrix products (about n^3 / 3 flops in a dozen NumPy calls per step; the
    recursive form with one call per block cost about 1.5x the time on blocks of 100 rows).
    """
    n = low.shape[0]
    if n <= _INVERSE_LEAF:
        out = np.asarray(np.linalg.inv(low), dtype=np.float64)
        out[np.triu_indices(n, 1)] = 0.0
        return out
    n_blocks = 1 << int(np.ceil(np.log2(n / _INVERSE_LEAF)))
    leaf = -(-n // n_blocks)
    m = leaf * n_blocks
    padded = np.eye(m)
    padded[:n, :n] = low
    diag = np.arange(n_blocks)
    cur = np.asarray(np.linalg.inv(padded.reshape(n_blocks, leaf, n_blocks, leaf)[
        diag, :, diag, :]), dtype=np.float64)
    cur *= np.tri(leaf)  # exact zeros above the diagonal
    h = leaf
    while cur.shape[0] > 1:
        k = cur.shape[0] // 2
        j = np.arange(k)
        lower_left = padded.reshape(2 * k, h, 2 * k, h)[2 * j + 1, :, 2 * j, :]
        a_inv, b_inv = cur[0::2], cur[1::2]
        joined = np.zeros((k, 2 * h, 2 * h))
        joined[:, :h, :h] = a_inv
        joined[:, h:, h:] = b_inv
        joined[:, h:, :h] = -(b_inv @ (lower_left @ a_inv))
        cur = joined
        h *= 2
    result: FloatArray = np.ascontiguousarray(cur[0, :n, :n])
    return result


def _factor_block(a: FloatArray) -> tuple[FloatArray, FloatArray] | None:
    """Lower Cholesky factor of the symmetric ``a`` and its (lower triangular) inverse;
    None when ``a`` is not numerically positive definite."""
    try:
        low = np.asarray(np.linalg.cholesky(a), dtype=np.float64)
    except np.linalg.LinAlgError:
        return None
    if not np.all(np.isfinite(low)):
        return None
    return low, lower_inverse(low)


@dataclass(frozen=True, eq=False)
class BlockPattern:
    """Where every edge's ``d x d`` contributions land in the stacked blocks.

    ``coords[i]``: the (unpinned) coordinates of block i in solver order; ``diag_offset`` /
    ``off_offset``: start of each block's ``D_i`` / ``B_i`` in one flat buffer; ``keep`` and
    ``target``: of the (4 E d^2,) contributions ``[+o_ii, +o_jj, -o_ij, -o_ji]`` of the edge
    outer products ``o``, which are stored (lower block triangle, not pinned), and where.
    """

    n_coords: int
    coords: tuple[IndexArray, ...]
    diag_offset: tuple[int, ...]
    off_offset: tuple[int, ...]
    size: int
    target: IndexArray
    keep: npt.NDArray[np.bool_]
    rows_next: tuple[IndexArray, ...] = ()
    """Per block i < last: local rows ``R_(i+1)`` of block i+1 coupled to block i."""
    tail: tuple[int, ...] = ()
    """Per block i < last: ``|Q_i|``, the last coordinates of block i (coupled to block i+1)."""
    rows_prefix: tuple[int, ...] = ()
    """Per block i < last: ``|R_(i+1)|`` when those rows are the first of block i+1 (a
    slice), else -1 (an index array)."""


def block_pattern(n: int, d: int, edges: npt.NDArray[np.int64],
                  node_blocks: tuple[IndexArray, ...], pinned: IndexArray) -> BlockPattern:
    """The :class:`BlockPattern` of ``edges`` on ``node_blocks`` with ``pinned`` removed."""
    nc = d * n
    free = np.ones(nc, dtype=bool)
    free[pinned] = False
    block_of = np.full(nc, -1, dtype=np.intp)
    local = np.full(nc, -1, dtype=np.intp)
    node_block = np.full(n, -1, dtype=np.intp)
    for b, nodes in enumerate(node_blocks):
        node_block[nodes] = b
    # interface nodes: an edge from block b into block b + 1 (either orientation)
    bi, bj = node_block[edges[:, 0]], node_block[edges[:, 1]]
    lo = np.where(bi < bj, edges[:, 0], edges[:, 1])
    hi = np.where(bi < bj, edges[:, 1], edges[:, 0])
    cross = bi != bj
    to_next = np.zeros(n, dtype=bool)
    to_next[lo[cross]] = True
    from_prev = np.zeros(n, dtype=bool)
    from_prev[hi[cross]] = True
    coords = []
    a = np.arange(d)
    tail = []
    for b, nodes in enumerate(node_blocks):
        # R-only nodes first, Q (coupled to the next block) last: R is then a prefix of
        # the block whenever no node is coupled to both neighbours
        first = from_prev[nodes] & ~to_next[nodes]
        middle = ~from_prev[nodes] & ~to_next[nodes]
        ordered = np.concatenate([nodes[first], nodes[middle], nodes[to_next[nodes]]])
        c = (d * ordered[:, None] + a).reshape(-1)
        c = c[free[c]]
        block_of[c] = b
        local[c] = np.arange(c.size)
        coords.append(c.astype(np.intp))
        if b + 1 < len(node_blocks):
            tail.append(int(np.count_nonzero(to_next[c // d])))
    rows_next = tuple(np.flatnonzero(from_prev[c // d]).astype(np.intp) for c in coords[1:])
    prefix = tuple(int(r.size) if r.size == 0 or int(r[-1]) == r.size - 1 else -1
                   for r in rows_next)
    sizes = [c.size for c in coords]
    diag_offset, off_offset = [], []
    pos = 0
    for b, s in enumerate(sizes):
        diag_offset.append(pos)
        pos += s * s
        if b + 1 < len(sizes):
            off_offset.append(pos)
            pos += sizes[b + 1] * s
    ci = d * edges[:, 0, None] + a  # (E, d)
    cj = d * edges[:, 1, None] + a
    rows = np.concatenate([np.repeat(ci, d, axis=1), np.repeat(cj, d, axis=1),
                           np.repeat(ci, d, axis=1), np.repeat(cj, d, axis=1)]).reshape(-1)
    cols = np.concatenate([np.tile(ci, d), np.tile(cj, d), np.tile(cj, d),
                           np.tile(ci, d)]).reshape(-1)
    br, bc = block_of[rows], block_of[cols]
    lr, lc = local[rows], local[cols]
    size_arr = np.asarray(sizes, dtype=np.intp)
    dofs = np.asarray(diag_offset, dtype=np.intp)
    oofs = np.asarray([*off_offset, 0], dtype=np.intp)
    on_diag = (br >= 0) & (bc >= 0) & (br == bc)
    below = (br >= 0) & (bc >= 0) & (br == bc + 1)
    if np.any((br >= 0) & (bc >= 0) & (np.abs(br - bc) > 1)):
        raise ValueError("edges span non-adjacent blocks: not a level structure")
    target = np.zeros(rows.size, dtype=np.intp)
    sc = size_arr[np.maximum(bc, 0)]
    target[on_diag] = dofs[br[on_diag]] + lr[on_diag] * sc[on_diag] + lc[on_diag]
    target[below] = oofs[bc[below]] + lr[below] * sc[below] + lc[below]
    keep = on_diag | below
    return BlockPattern(nc, tuple(coords), tuple(diag_offset), tuple(off_offset), pos,
                        target[keep], keep, rows_next, tuple(tail), prefix)


def assemble(pattern: BlockPattern, outer: FloatArray) -> FloatArray:
    """Flat block buffer of ``sum_k (e_i - e_j)(e_i - e_j)^T (x) outer[k]`` (outer: (E, d, d))."""
    o = outer.reshape(-1)
    vals = np.concatenate([o, o, -o, -o])
    out: FloatArray = np.asarray(
        np.bincount(pattern.target, weights=vals[pattern.keep], minlength=pattern.size),
        dtype=np.float64)
    return out


class BlockTridiagonalCholesky:
    """Exact factorisation of a grounded block-tridiagonal matrix (see the module docstring).

    Same interface as :class:`covis.graph._blocksolve.DomainCholesky`: ``ok`` is False when
    a pivot block is not numerically positive definite (a non-trivial zero mode). The
    diagonal blocks of ``buffer`` receive the Schur updates. Every block keeps ``L_b`` and its
    triangular inverse ``W_b = L_b^-1`` (solves and the inverse diagonal are then matrix
    products), and ``C_b = B_b[R, Q] W_b[Q, Q]^T`` (``W[Q, Q] = L[Q, Q]^-1``: Q is last).
    """

    def __init__(self, pattern: BlockPattern, buffer: FloatArray) -> None:
        self.pattern = pattern
        self.ok = True
        self._low: list[FloatArray] = []  # L_b
        self._inv: list[FloatArray] = []  # W_b = L_b^-1
        self._c: list[FloatArray] = []  # C_b on (R_(b+1), Q_b)
        self._perm: tuple[IndexArray, list[int]] | None = None
        sizes = [c.size for c in pattern.coords]
        c_prev: FloatArray | None = None
        last = len(sizes) - 1
        for b, s in enumerate(sizes):
            o = pattern.diag_offset[b]
            s_mat = buffer[o:o + s * s].reshape(s, s)
            if c_prev is not None:
                head = pattern.rows_prefix[b - 1]
                if head >= 0:
                    s_mat[:head, :head] -= c_prev @ c_prev.T
                else:
                    r = pattern.rows_next[b - 1]
                    s_mat[np.ix_(r, r)] -= c_prev @ c_prev.T
            factored = _factor_block(s_mat)
            if factored is None:
                self.ok = False
                return
            low, inv = factored
            self._low.append(low)
            self._inv.append(inv)
            if b < last:
                oo = pattern.off_offset[b]
                q0 = s - pattern.tail[b]
                bmat = buffer[oo:oo + sizes[b + 1] * s].reshape(sizes[b + 1], s)
                head = pattern.rows_prefix[b]
                b_rq = bmat[:head, q0:] if head >= 0 else bmat[pattern.rows_next[b], q0:]
                c_prev = b_rq @ inv[q0:, q0:].T
                self._c.append(c_prev)

    def _inverses(self) -> list[FloatArray]:
        """``L_b^-1`` of every block."""
        return self._inv

    def solve(self, rhs_full: FloatArray) -> FloatArray:
        """``x`` with ``A x[free] = rhs[free]``, zero at pinned coordinates; (n,) or (n, k).

        The right-hand side is gathered once into block order, so every block is a slice."""
        pat = self.pattern
        inv = self._inv
        perm, start = self._order()
        work = rhs_full[perm]  # a copy, in block order
        ys: list[FloatArray] = []
        y: FloatArray | None = None
        for b in range(len(inv)):
            r = work[start[b]:start[b + 1]]
            if y is not None:
                q0 = y.shape[0] - pat.tail[b - 1]
                head = pat.rows_prefix[b - 1]
                if head >= 0:
                    r[:head] -= self._c[b - 1] @ y[q0:]
                else:
                    r[pat.rows_next[b - 1]] -= self._c[b - 1] @ y[q0:]
            y = inv[b] @ r
            ys.append(y)
        x: FloatArray | None = None
        for b in range(len(ys) - 1, -1, -1):
            y = ys[b]
            if x is not None:
                q0 = y.shape[0] - pat.tail[b]
                head = pat.rows_prefix[b]
                x_r = x[:head] if head >= 0 else x[pat.rows_next[b]]
                y[q0:] -= self._c[b].T @ x_r
            x = inv[b].T @ y
            work[start[b]:start[b + 1]] = x
        out = np.zeros((pat.n_coords, *rhs_full.shape[1:]))
        out[perm] = work
        return out

    def _order(self) -> tuple[IndexArray, list[int]]:
        """Every block's coordinates, concatenated in block order, and each block's start."""
        if self._perm is None:
            coords = self.pattern.coords
            self._perm = (np.concatenate(coords).astype(np.intp),
                          [0, *np.cumsum([c.size for c in coords]).tolist()])
        return self._perm

    def inverse_diagonal(self, n: int) -> FloatArray:
        """(n,) diagonal of the inverse of the grounded matrix; 0 at pinned coordinates."""
        pat = self.pattern
        out = np.zeros(n)
        z_next: FloatArray | None = None  # Z_(b+1,b+1)[R_(b+1), R_(b+1)]
        inv = self._inv
        for b in range(len(inv) - 1, -1, -1):
            w = inv[b]  # W = L_b^-1
            diag = np.einsum("ij,ij->j", w, w)  # diag(W^T W)
            g: FloatArray | None = None
            zg: FloatArray | None = None
            if z_next is not None:  # Z_b = W^T W + G^T Z_(b+1)[R, R] G, G = C_b W (rows R)
                q0 = w.shape[0] - pat.tail[b]
                g = self._c[b] @ w[q0:]
                zg = z_next @ g
                diag += np.einsum("ij,ij->j", g, zg)
            out[pat.coords[b]] = diag
            if b > 0:
                head = pat.rows_prefix[b - 1]
                if head >= 0:
                    wr = w[:, :head]
                    z = wr.T @ wr
                    if g is not None and zg is not None:
                        z += g[:, :head].T @ zg[:, :head]
                else:
                    r = pat.rows_next[b - 1]
                    wr = w[:, r]
                    z = wr.T @ wr
                    if g is not None and zg is not None:
                        z += g[:, r].T @ zg[:, r]
                z_next = z
        return out


def edge_outer(p: FloatArray, edges: npt.NDArray[np.int64], w: FloatArray,
               unit: bool) -> FloatArray:
    """(E, d, d) edge terms ``w_k u_k u_k^T`` (``u`` the unit direction if ``unit``, else
    ``p_i - p_j``): with :func:`assemble` the blocks of ``R^T diag(w) R``."""
    diff = p[edges[:, 0]] - p[edges[:, 1]]
    if unit:
        diff = diff / np.linalg.norm(diff, axis=1)[:, None]
    out: FloatArray = w[:, None, None] * diff[:, :, None] * diff[:, None, :]
    return out


_PATTERNS: dict[tuple[int, int, bytes, bytes], BlockPattern | None] = {}
_PATTERNS_KEPT = 4


def grounded_pattern(n: int, d: int, edges: npt.NDArray[np.int64],
                     pinned: IndexArray) -> BlockPattern | None:
    """:func:`block_pattern` on the :func:`bfs_blocks` of ``edges`` (None when the graph is
    not connected), remembered for the last few edge sets: the rigidity eigenvalue, the
    redundancy certificate and the CRLB of one framework share one pattern, and the
    Laplacian (d = 1) its levels."""
    edge_key = np.ascontiguousarray(edges, dtype=np.int64).tobytes()
    key = (n, d, edge_key, np.asarray(pinned, dtype=np.intp).tobytes())
    if key in _PATTERNS:
        return _PATTERNS[key]
    if (n, edge_key) in _BLOCKS:
        blocks = _BLOCKS[(n, edge_key)]
    else:
        blocks = bfs_blocks(n, edges)
        _remember(_BLOCKS, (n, edge_key), blocks)
    pattern = None if blocks is None else block_pattern(n, d, edges, blocks, pinned)
    _remember(_PATTERNS, key, pattern)
    return pattern


_BLOCKS: dict[tuple[int, bytes], tuple[IndexArray, ...] | None] = {}


def _remember(cache: dict[Any, Any], key: Any, value: Any) -> None:
    while len(cache) >= _PATTERNS_KEPT:
        del cache[next(iter(cache))]
    cache[key] = value


def grounded_factor(p: FloatArray, edges: npt.NDArray[np.int64], w: FloatArray, unit: bool,
                    pinned: IndexArray) -> BlockTridiagonalCholesky | None:
    """Exact block-tridiagonal Cholesky of ``R^T diag(w) R`` with ``pinned`` coordinates
    removed (BFS levels of the edge set); None when the graph is not connected."""
    n, d = p.shape
    pattern = grounded_pattern(n, d, edges, pinned)
    if pattern is None:
        return None
    return BlockTridiagonalCholesky(pattern, assemble(pattern, edge_outer(p, edges, w, unit)))


def pinv_diagonal_from(factor: BlockTridiagonalCholesky, basis: FloatArray) -> FloatArray:
    """Diagonal of the pseudo-inverse ``P G P`` (``G`` the grounded inverse of ``factor``,
    ``P = I - T T^T``, ``T = basis`` orthonormal, spanning the matrix's null space):
    ``diag(G) - 2 diag(T (G T)^T) + diag(T (T^T G T) T^T)``."""
    diag_g = factor.inverse_diagonal(basis.shape[0])
    gt = factor.solve(basis)
    st = basis.T @ gt
    out: FloatArray = (diag_g - 2.0 * np.sum(basis * gt, axis=1)
                       + np.einsum("aj,jl,al->a", basis, st, basis))
    return out


def smallest_nontrivial_eigenvalue(n: int, d: int, edges: npt.NDArray[np.int64],
                                   outer: FloatArray, basis: FloatArray) -> float | None:
    """Smallest eigenvalue of ``A = sum_k (e_i - e_j)(e_i - e_j)^T (x) outer[k]`` on the
    complement of the orthonormal ``basis`` (n d, k) of its known null space, NumPy only.

    Lanczos (:func:`covis.graph._sparse_eig.lanczos_largest`, ARPACK's tolerance 1e-10) on the exact pseudo-inverse ``P G P``, ``G`` applied by the
    block-tridiagonal Cholesky of ``A`` grounded at the pinned coordinates, as
    :func:`covis.graph._sparse_eig.smallest_nontrivial_eigenvalue` does with a sparse LU.
    None when the graph has more than :data:`EIGEN_MAX_NODES` nodes or is not connected,
    a pivot block is not positive definite (the eigenvalue is zero or nearly so) or the
    iteration does not converge: the caller then uses the sparse-LU path.
    """
    from covis.graph._sparse_eig import lanczos_largest, pinned_coordinates, start_vector

    nc = d * n
    if nc - basis.shape[1] < 2 or n > EIGEN_MAX_NODES:
        return None
    pattern = grounded_pattern(n, d, edges, pinned_coordinates(basis))
    if pattern is None:
        return None
    factor = BlockTridiagonalCholesky(pattern, assemble(pattern, outer))
    if not factor.ok:
        return None

    def project(x: FloatArray) -> FloatArray:
        out: FloatArray = x - basis @ (basis.T @ x)
        return out

    def apply_pinv(x: FloatArray) -> FloatArray:
        return project(factor.solve(project(x)))

    v0 = project(start_vector(nc))
    mu = lanczos_largest(apply_pinv, v0, tol=1e-10)
    if mu is None or not np.isfinite(mu) or mu <= 0.0:
        return None
    return max(1.0 / mu, 0.0)
