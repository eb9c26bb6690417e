"""Graph Laplacian and algebraic connectivity (Fiedler value)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from covis.graph._sparse_eig import smallest_nontrivial_eigenvalue
from covis.graph._validate import check_edges, check_weights

if TYPE_CHECKING:
    import scipy.sparse as sp

__all__ = ["DENSE_MAX_NODES", "algebraic_connectivity", "is_connected", "laplacian"]

DENSE_MAX_NODES = 250
"""Graphs up to this many nodes use dense ``eigvalsh``; larger ones the sparse solver."""


def laplacian(
    n_nodes: int, edges: npt.ArrayLike, weights: npt.ArrayLike | None = None
) -> sp.csr_array:
    """Weighted graph Laplacian ``L = D - A`` as an (N, N) CSR array (unit weights by default)."""
    import scipy.sparse as sp

    e = check_edges(n_nodes, edges)
    w = check_weights(weights, e.shape[0])
    rows = np.concatenate([e[:, 0], e[:, 1], e[:, 0], e[:, 1]])
    cols = np.concatenate([e[:, 1], e[:, 0], e[:, 0], e[:, 1]])
    vals = np.concatenate([-w, -w, w, w])
    return sp.csr_array(sp.coo_array((vals, (rows, cols)), shape=(n_nodes, n_nodes)))


def is_connected(n_nodes: int, edges: npt.ArrayLike) -> bool:
    """Combinatorial connectivity (exact; a graph with 0 or 1 node is connected)."""
    e = check_edges(n_nodes, edges)
    if n_nodes <= 1:
        return True
    if e.shape[0] < n_nodes - 1:
        return False
    # union-find with path halving: linear in practice, no scipy import for small graphs
    root = list(range(n_nodes))
    groups = n_nodes
    for a, b in e.tolist():
        while root[a] != a:
            root[a] = root[root[a]]
            a = root[a]
        while root[b] != b:
            root[b] = root[root[b]]
            b = root[b]
        if a != b:
            root[a] = b
            groups -= 1
            if groups == 1:
                return True
    return groups == 1


def algebraic_connectivity(
    n_nodes: int, edges: npt.ArrayLike, *, method: str = "auto"
) -> float:
    """Second-smallest Laplacian eigenvalue lambda_2 (0 for disconnected or N <= 1 graphs).

    Connectivity is decided combinatorially, so a connected graph always reads > 0 and a
    disconnected one exactly 0. The value comes from dense ``eigvalsh`` for small graphs and
    from the exact pseudo-inverse Lanczos solver (grounded Laplacian; block-tridiagonal
    Cholesky over BFS levels, NumPy only, up to 3000 nodes while scipy.sparse is not
    imported, else or if that fails a sparse
    LU) for large ones;
    ``method`` is "auto", "dense" or "sparse".
    """
    e = check_edges(n_nodes, edges)
    if method not in ("auto", "dense", "sparse"):
        raise ValueError(f"method must be auto, dense or sparse, got {method!r}")
    if n_nodes <= 1 or not is_connected(n_nodes, e):
        return 0.0
    use_dense = method == "dense" or (method == "auto" and n_nodes <= DENSE_MAX_NODES)
    if use_dense or n_nodes <= 2:
        dense = np.zeros((n_nodes, n_nodes))
        np.add.at(dense, (e[:, 0], e[:, 1]), -1.0)
        np.add.at(dense, (e[:, 1], e[:, 0]), -1.0)
        dense[np.diag_indices(n_nodes)] = -dense.sum(axis=1)
        vals = np.linalg.eigvalsh(dense)
        value = float(vals[1])
    else:
        from covis.graph._tridiag import numpy_path
        from covis.graph._tridiag import smallest_nontrivial_eigenvalue as tridiag_eigenvalue

        ones = np.full((n_nodes, 1), 1.0 / np.sqrt(n_nodes))
        found = (tridiag_eigenvalue(n_nodes, 1, e, np.ones((e.shape[0], 1, 1)), ones)
                 if numpy_path(n_nodes) else None)
        value = (found if found is not None
                 else smallest_nontrivial_eigenvalue(laplacian(n_nodes, e), ones))
    if value <= 0.0:
        # Connected graphs have lambda_2 > 0; rounding below that resolves to the tiniest
        # positive value rather than a wrong "disconnected" reading.
        return float(np.finfo(np.float64).tiny)
    return value
