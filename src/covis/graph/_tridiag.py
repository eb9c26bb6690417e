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
last block back. Everything is dense LAPACK on blocks of a few dozen coordinates: exact (the
same numbers as a dense Cholesky up to rounding) and linear in the number of blocks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.linalg.lapack as lapack
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.intp]

MIN_BLOCK_NODES = 30
"""Consecutive BFS levels are merged until a block holds at least this many nodes."""


def bfs_blocks(n: int, edges: npt.NDArray[np.int64],
               min_block_nodes: int = MIN_BLOCK_NODES) -> tuple[IndexArray, ...] | None:
    """Node blocks (merged BFS levels) of a connected graph; None if it is not connected."""
    if n == 0:
        return None
    adj = sp.csr_array((np.ones(2 * edges.shape[0]),
                        (np.concatenate([edges[:, 0], edges[:, 1]]),
                         np.concatenate([edges[:, 1], edges[:, 0]]))), shape=(n, n))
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


def _levels(adj: sp.csr_array, root: int) -> FloatArray:
    """Hop distance of every node from ``root`` (inf when unreachable)."""
    out: FloatArray = csgraph.shortest_path(adj, directed=False, unweighted=True, indices=root)
    return out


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


def block_pattern(n: int, d: int, edges: npt.NDArray[np.int64],
                  node_blocks: tuple[IndexArray, ...], pinned: IndexArray) -> BlockPattern:
    """The :class:`BlockPattern` of ``edges`` on ``node_blocks`` with ``pinned`` removed."""
    nc = d * n
    free = np.ones(nc, dtype=bool)
    free[pinned] = False
    block_of = np.full(nc, -1, dtype=np.intp)
    local = np.full(nc, -1, dtype=np.intp)
    coords = []
    a = np.arange(d)
    for b, nodes in enumerate(node_blocks):
        c = (d * nodes[:, None] + a).reshape(-1)
        c = c[free[c]]
        block_of[c] = b
        local[c] = np.arange(c.size)
        coords.append(c.astype(np.intp))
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
                        target[keep], keep)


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
    a pivot block is not numerically positive definite (a non-trivial zero mode).
    """

    def __init__(self, pattern: BlockPattern, buffer: FloatArray) -> None:
        self.pattern = pattern
        self.ok = True
        self._w: list[FloatArray] = []  # L_b^-1
        self._c: list[FloatArray] = []
        sizes = [c.size for c in pattern.coords]
        c_prev: FloatArray | None = None
        for b, s in enumerate(sizes):
            o = pattern.diag_offset[b]
            s_mat = buffer[o:o + s * s].reshape(s, s)
            if c_prev is not None:
                s_mat = s_mat - c_prev @ c_prev.T
            low, info = lapack.dpotrf(s_mat, lower=True, clean=True)
            if info != 0:
                self.ok = False
                return
            w, info = lapack.dtrtri(low, lower=True)
            if info != 0:
                self.ok = False
                return
            self._w.append(w)
            if b + 1 < len(sizes):
                oo = pattern.off_offset[b]
                bmat = buffer[oo:oo + sizes[b + 1] * s].reshape(sizes[b + 1], s)
                c_prev = bmat @ w.T  # C_b = B_b L_b^-T
                self._c.append(c_prev)

    def solve(self, rhs_full: FloatArray) -> FloatArray:
        """``x`` with ``A x[free] = rhs[free]``, zero at pinned coordinates; (n,) or (n, k)."""
        one = rhs_full.ndim == 1
        rhs = rhs_full[:, None] if one else rhs_full
        out = np.zeros((self.pattern.n_coords, rhs.shape[1]))
        ys: list[FloatArray] = []
        y: FloatArray | None = None
        for b, coords in enumerate(self.pattern.coords):
            r = rhs[coords]
            y = self._w[b] @ (r if y is None else r - self._c[b - 1] @ y)
            ys.append(y)
        x: FloatArray | None = None
        for b in range(len(ys) - 1, -1, -1):
            y = ys[b]
            x = self._w[b].T @ (y if x is None else y - self._c[b].T @ x)
            out[self.pattern.coords[b]] = x
        return out[:, 0] if one else out

    def inverse_diagonal(self, n: int) -> FloatArray:
        """(n,) diagonal of the inverse of the grounded matrix; 0 at pinned coordinates."""
        out = np.zeros(n)
        z_next: FloatArray | None = None
        for b in range(len(self._w) - 1, -1, -1):
            w = self._w[b]
            z = w.T @ w
            if z_next is not None:  # Z_b = W^T W + (C_b W)^T Z_(b+1) (C_b W), W = L_b^-1
                g = self._c[b] @ w
                z += g.T @ (z_next @ g)
            out[self.pattern.coords[b]] = np.diagonal(z)
            z_next = z
        return out
