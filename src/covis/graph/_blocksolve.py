"""Exact solves and inverse diagonals of a grounded PSD matrix by geometric domain decomposition.

The nodes are split by recursive median bisection of their positions into parts of at most
``leaf_nodes`` nodes; every edge between two parts puts its end in the lower-numbered part
into the separator, so removing the separator disconnects the parts. With the coordinates
ordered (part 1, ..., part k, separator) the matrix is block arrow-shaped::

    [A_1         B_1^T]
    [     ...     ... ]        Schur complement  S = C - sum_i B_i A_i^{-1} B_i^T
    [B_1  ...    C    ]

Each ``A_i`` and ``S`` get a dense Cholesky factor; a solve is a forward pass through the
parts, a separator solve and a back substitution, and the inverse diagonal is
``diag(A_i^{-1}) + diag(X_i S^{-1} X_i^T)`` on part i (``X_i = A_i^{-1} B_i^T``) and
``diag(S^{-1})`` on the separator. This is exact (same numbers as a dense Cholesky up to
rounding) at a fraction of the dense O(n^3) cost for planar, sparse ranging graphs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.linalg.lapack as lapack
import scipy.sparse as sp

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.intp]

LEAF_NODES = 64
"""Largest part of the geometric bisection (nodes)."""


def node_parts(positions: FloatArray, leaf_nodes: int = LEAF_NODES) -> npt.NDArray[np.intp]:
    """Part label per node: recursive median bisection along the wider axis."""
    n = positions.shape[0]
    label = np.zeros(n, dtype=np.intp)
    stack = [np.arange(n)]
    next_label = 0
    while stack:
        idx = stack.pop()
        if idx.size <= leaf_nodes:
            label[idx] = next_label
            next_label += 1
            continue
        pts = positions[idx]
        axis = int(np.argmax(pts.max(axis=0) - pts.min(axis=0)))
        order = idx[np.argsort(pts[:, axis], kind="stable")]
        half = order.size // 2
        stack.append(order[half:])
        stack.append(order[:half])
    return label


@dataclass(frozen=True, eq=False)
class Partition:
    """Coordinates (after pinning) of each part and of the separator."""

    parts: tuple[IndexArray, ...]
    separator: IndexArray


def coordinate_partition(
    positions: FloatArray,
    edges: npt.NDArray[np.int64],
    dim: int,
    pinned: IndexArray,
    leaf_nodes: int = LEAF_NODES,
    *,
    labels: npt.NDArray[np.intp] | None = None,
) -> Partition:
    """Split the ``dim * N`` coordinates, minus ``pinned``, into parts and a separator.

    ``labels``: node parts from an earlier :func:`node_parts` call (any labelling gives an
    exact factorisation; the bisection keeps the separator small).
    """
    n = positions.shape[0]
    label = node_parts(positions, leaf_nodes) if labels is None else labels
    in_sep = np.zeros(n, dtype=bool)
    if edges.size:
        la, lb = label[edges[:, 0]], label[edges[:, 1]]
        cross = la != lb
        lower = np.where(la[cross] < lb[cross], edges[cross, 0], edges[cross, 1])
        in_sep[lower] = True
    keep = np.ones(dim * n, dtype=bool)
    keep[pinned] = False
    coord_node = np.repeat(np.arange(n), dim)
    coord_label = np.where(in_sep[coord_node], -1, label[coord_node])
    parts = []
    for lab in range(int(label.max()) + 1 if n else 0):
        idx = np.flatnonzero(keep & (coord_label == lab))
        if idx.size:
            parts.append(idx.astype(np.intp))
    separator = np.flatnonzero(keep & (coord_label == -1)).astype(np.intp)
    return Partition(parts=tuple(parts), separator=separator)


def _block(matrix: FloatArray | sp.csr_array, rows: IndexArray, cols: IndexArray) -> FloatArray:
    if isinstance(matrix, np.ndarray):
        out: FloatArray = np.array(matrix[np.ix_(rows, cols)], dtype=np.float64)
        return out
    sub: FloatArray = matrix[rows][:, cols].toarray()
    return sub


class DomainCholesky:
    """Exact factorisation of ``matrix[free][:, free]`` (dense or CSR) on a :class:`Partition`.

    ``ok`` is False when a block or the Schur complement is not numerically positive
    definite (the grounded matrix is singular: a non-trivial zero mode).
    """

    def __init__(self, matrix: FloatArray | sp.csr_array, partition: Partition) -> None:
        self.partition = partition
        sep = partition.separator
        self.ok = True
        self._u: list[FloatArray] = []
        self._cols: list[IndexArray] = []
        self._bt: list[FloatArray] = []
        self._x: list[FloatArray] = []
        if not isinstance(matrix, np.ndarray):
            matrix = sp.csr_array(matrix)
        schur = _block(matrix, sep, sep)
        for part in partition.parts:
            u, info = lapack.dpotrf(_block(matrix, part, part), lower=False, clean=True)
            if info != 0:
                self.ok = False
                return
            bt_full = _block(matrix, part, sep)
            cols = np.flatnonzero(np.any(bt_full != 0.0, axis=0)).astype(np.intp)
            bt = np.ascontiguousarray(bt_full[:, cols])
            x = lapack.dpotrs(u, bt, lower=False)[0] if cols.size else bt
            if cols.size:
                schur[np.ix_(cols, cols)] -= bt.T @ x
            self._u.append(u)
            self._cols.append(cols)
            self._bt.append(bt)
            self._x.append(x)
        self._us: FloatArray | None = None
        if sep.size:
            us, info = lapack.dpotrf(schur, lower=False, clean=True)
            if info != 0:
                self.ok = False
                return
            self._us = us

    @property
    def free(self) -> IndexArray:
        """The free coordinates in the order the solver uses them."""
        return np.concatenate([*self.partition.parts, self.partition.separator])

    def solve(self, rhs_full: FloatArray) -> FloatArray:
        """``x`` with ``matrix[free][:, free] x[free] = rhs[free]``, zero on pinned rows.

        ``rhs_full`` is (n,) or (n, k) over all coordinates (pinned rows are ignored).
        """
        one = rhs_full.ndim == 1
        rhs = rhs_full[:, None] if one else rhs_full
        out = np.zeros_like(rhs, dtype=np.float64)
        sep = self.partition.separator
        r_sep = np.array(rhs[sep], dtype=np.float64)
        ys = []
        for part, u, cols, bt in zip(self.partition.parts, self._u, self._cols, self._bt,
                                     strict=True):
            y = lapack.dpotrs(u, rhs[part], lower=False)[0]
            ys.append(y)
            if cols.size:
                r_sep[cols] -= bt.T @ y
        x_sep = r_sep
        if self._us is not None:
            x_sep = lapack.dpotrs(self._us, r_sep, lower=False)[0]
            out[sep] = x_sep
        for part, cols, x, y in zip(self.partition.parts, self._cols, self._x, ys, strict=True):
            out[part] = y - x @ x_sep[cols] if cols.size else y
        return out[:, 0] if one else out

    def inverse_diagonal(self, n: int) -> FloatArray:
        """(n,) diagonal of the inverse of the grounded block; 0 at pinned coordinates."""
        out = np.zeros(n)
        sep = self.partition.separator
        z_sep = np.zeros((0, 0))
        if self._us is not None:
            inv_u, info = lapack.dtrtri(self._us, lower=False)
            assert info == 0
            z_sep = inv_u @ inv_u.T  # S^{-1} = U^{-1} U^{-T}
            out[sep] = np.diagonal(z_sep)
        for part, u, cols, x in zip(self.partition.parts, self._u, self._cols, self._x,
                                    strict=True):
            inv_u, info = lapack.dtrtri(u, lower=False)
            assert info == 0
            diag = np.einsum("ij,ij->i", inv_u, inv_u)
            if cols.size:
                diag = diag + np.einsum("ij,ij->i", x @ z_sep[np.ix_(cols, cols)], x)
            out[part] = diag
        return out
