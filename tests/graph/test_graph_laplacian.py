"""Laplacian and algebraic connectivity against closed forms and dense references."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest

from covis.graph import algebraic_connectivity, is_connected, laplacian


def path(n: int) -> np.ndarray:
    return np.array([(i, i + 1) for i in range(n - 1)], dtype=np.int64)


def cycle(n: int) -> np.ndarray:
    return np.vstack([path(n), [[0, n - 1]]])


def complete(n: int) -> np.ndarray:
    return np.array([(i, j) for i in range(n) for j in range(i + 1, n)], dtype=np.int64)


@pytest.mark.parametrize("method", ["dense", "sparse"])
@pytest.mark.parametrize("n", [5, 17, 150])
def test_closed_forms(method: str, n: int) -> None:
    assert algebraic_connectivity(n, path(n), method=method) == pytest.approx(
        2 - 2 * np.cos(np.pi / n), rel=1e-8
    )
    assert algebraic_connectivity(n, cycle(n), method=method) == pytest.approx(
        2 - 2 * np.cos(2 * np.pi / n), rel=1e-8
    )
    if n <= 17:
        assert algebraic_connectivity(n, complete(n), method=method) == pytest.approx(n, rel=1e-10)
    star = np.array([(0, i) for i in range(1, n)])
    assert algebraic_connectivity(n, star, method=method) == pytest.approx(1.0, rel=1e-8)


def test_long_path_tiny_lambda2_is_positive_and_accurate() -> None:
    n = 4000
    exact = 2 - 2 * np.cos(np.pi / n)  # ~6e-7
    got = algebraic_connectivity(n, path(n))
    assert got > 0
    assert got == pytest.approx(exact, rel=1e-6)
    assert is_connected(n, path(n))


def test_disconnected_is_exactly_zero() -> None:
    e = np.vstack([path(300), path(300) + 300])
    assert not is_connected(600, e)
    assert algebraic_connectivity(600, e) == 0.0
    assert algebraic_connectivity(10, path(9)) == 0.0  # node 9 isolated
    assert algebraic_connectivity(1, np.zeros((0, 2), dtype=np.int64)) == 0.0
    assert is_connected(1, np.zeros((0, 2), dtype=np.int64))
    assert algebraic_connectivity(2, np.array([[0, 1]])) == pytest.approx(2.0)


def test_laplacian_matches_networkx_and_sparse_matches_dense(eigen_path: str) -> None:
    rng = np.random.default_rng(2)
    g = nx.connected_watts_strogatz_graph(400, 6, 0.2, seed=3)
    edges = np.array(list(g.edges()), dtype=np.int64)
    lap = laplacian(400, edges).toarray()
    ref = nx.laplacian_matrix(g, nodelist=range(400)).toarray()
    np.testing.assert_array_equal(lap, ref)
    dense = np.linalg.eigvalsh(ref.astype(float))[1]
    assert algebraic_connectivity(400, edges, method="sparse") == pytest.approx(dense, rel=1e-9)
    assert algebraic_connectivity(400, edges) == pytest.approx(dense, rel=1e-9)
    w = rng.uniform(0.5, 2.0, len(edges))
    lw = laplacian(400, edges, w).toarray()
    np.testing.assert_allclose(lw.sum(axis=1), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.diag(lw), np.bincount(edges.ravel(), np.repeat(w, 2)), rtol=1e-12)
