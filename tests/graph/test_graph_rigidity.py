"""Rigidity matrix, rank test and rigidity eigenvalue against independent truth."""

from __future__ import annotations

import numpy as np
import pytest

from covis.errors import GraphError
from covis.graph import (
    expected_rank,
    generically_rigid,
    is_infinitesimally_rigid,
    pebble_game,
    rigidity_eigenvalue,
    rigidity_matrix,
    rigidity_rank,
    trivial_motions,
)


def test_eigen_path_follows_the_loaded_modules(monkeypatch: pytest.MonkeyPatch) -> None:
    """The NumPy path serves processes without scipy.sparse up to EIGEN_MAX_NODES nodes."""
    import sys
    import types

    from covis.graph._tridiag import EIGEN_MAX_NODES, numpy_path

    monkeypatch.delitem(sys.modules, "scipy.sparse", raising=False)
    assert numpy_path(1000) and numpy_path(EIGEN_MAX_NODES)
    assert not numpy_path(EIGEN_MAX_NODES + 1)
    monkeypatch.setitem(sys.modules, "scipy.sparse", types.ModuleType("scipy.sparse"))
    assert not numpy_path(1000)


def henneberg_laman(n: int, rng: np.random.Generator) -> np.ndarray:
    """A random Laman graph on n >= 3 nodes by random type-I and type-II extensions."""
    edges = {(0, 1), (0, 2), (1, 2)}
    for v in range(3, n):
        if rng.random() < 0.5 or v < 4:
            a, b = rng.choice(v, size=2, replace=False)
            edges |= {(int(a), v), (int(b), v)}
        else:
            pool = sorted(edges)
            a, b = pool[int(rng.integers(len(pool)))]
            c = int(rng.choice([x for x in range(v) if x not in (a, b)]))
            edges.remove((a, b))
            edges |= {(a, v), (b, v), (c, v)}
    return np.array(sorted(edges), dtype=np.int64)


def henneberg_3d(n: int, rng: np.random.Generator) -> np.ndarray:
    """Type-I 3D Henneberg graph (tetrahedron + vertices joined to 3 earlier ones)."""
    edges = {(i, j) for i in range(4) for j in range(i + 1, 4)}
    for v in range(4, n):
        for a in rng.choice(v, size=3, replace=False):
            edges.add((int(a), v))
    return np.array(sorted(edges), dtype=np.int64)


def dense_rigidity_matrix(p: np.ndarray, edges: np.ndarray, unit: bool = False) -> np.ndarray:
    """Reference built row by row from the definition (Jacobian of |p_i - p_j|^2 / 2)."""
    n, d = p.shape
    r = np.zeros((len(edges), d * n))
    for k, (i, j) in enumerate(edges):
        diff = p[i] - p[j]
        if unit:
            diff = diff / np.linalg.norm(diff)
        r[k, d * i : d * i + d] = diff
        r[k, d * j : d * j + d] = -diff
    return r


@pytest.mark.parametrize("dim", [2, 3])
def test_rigidity_matrix_is_jacobian_of_half_squared_lengths(dim: int) -> None:
    rng = np.random.default_rng(3)
    p = rng.normal(size=(7, dim))
    edges = np.array([[0, 1], [1, 2], [2, 5], [3, 6], [0, 6], [4, 5]])
    r = rigidity_matrix(p, edges).toarray()

    def f(x: np.ndarray) -> np.ndarray:
        q = x.reshape(-1, dim)
        return 0.5 * np.sum((q[edges[:, 0]] - q[edges[:, 1]]) ** 2, axis=1)

    h = 1e-6
    jac = np.stack(
        [(f(p.reshape(-1) + h * ev) - f(p.reshape(-1) - h * ev)) / (2 * h) for ev in np.eye(7 * dim)],
        axis=1,
    )
    np.testing.assert_allclose(r, jac, atol=1e-7)
    ru = rigidity_matrix(p, edges, unit=True).toarray()
    lengths = np.linalg.norm(p[edges[:, 0]] - p[edges[:, 1]], axis=1)
    np.testing.assert_allclose(ru, jac / lengths[:, None], atol=1e-7)
    np.testing.assert_allclose(ru, dense_rigidity_matrix(p, edges, unit=True), atol=1e-14)


@pytest.mark.parametrize("dim", [2, 3])
def test_trivial_motions_are_in_the_null_space(dim: int) -> None:
    rng = np.random.default_rng(4)
    p = rng.normal(size=(9, dim))
    edges = np.array([(i, j) for i in range(9) for j in range(i + 1, 9) if rng.random() < 0.6])
    r = rigidity_matrix(p, edges).toarray()
    t = trivial_motions(p)
    assert t.shape == (9 * dim, dim * (dim + 1) // 2)
    np.testing.assert_allclose(r @ t, 0.0, atol=1e-12)
    assert np.linalg.matrix_rank(t) == dim * (dim + 1) // 2


def test_expected_rank_small_and_large() -> None:
    assert [expected_rank(n, 2) for n in range(6)] == [0, 0, 1, 3, 5, 7]
    assert [expected_rank(n, 3) for n in range(7)] == [0, 0, 1, 3, 6, 9, 12]
    with pytest.raises(GraphError):
        expected_rank(4, 4)


@pytest.mark.parametrize("seed", range(6))
def test_henneberg_laman_graphs_are_minimally_rigid(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(5, 25))
    edges = henneberg_laman(n, rng)
    assert len(edges) == 2 * n - 3
    p = rng.uniform(-10, 10, size=(n, 2))
    assert rigidity_rank(p, edges) == 2 * n - 3
    assert is_infinitesimally_rigid(p, edges)
    assert generically_rigid(n, edges)
    assert rigidity_eigenvalue(p, edges) > 1e-8
    for k in range(len(edges)):
        reduced = np.delete(edges, k, axis=0)
        assert rigidity_rank(p, reduced) == 2 * n - 4, f"edge {k}"
        assert not is_infinitesimally_rigid(p, reduced)
        assert not generically_rigid(n, reduced), f"edge {k}"
        assert pebble_game(n, reduced).rank == 2 * n - 4


def test_henneberg_3d_rank() -> None:
    rng = np.random.default_rng(11)
    n = 15
    edges = henneberg_3d(n, rng)
    p = rng.normal(size=(n, 3))
    assert rigidity_rank(p, edges) == 3 * n - 6
    assert is_infinitesimally_rigid(p, edges)
    assert rigidity_eigenvalue(p, edges) > 1e-8
    assert not is_infinitesimally_rigid(p, edges[1:])
    assert rigidity_eigenvalue(p, edges[1:]) < 1e-12


def test_collinear_positions_generically_rigid_but_not_infinitesimally() -> None:
    # Triangle and a Laman graph with all nodes on one line.
    rng = np.random.default_rng(5)
    edges = henneberg_laman(8, rng)
    t = rng.uniform(-3, 3, size=8)
    line = np.stack([t, 0.5 * t + 1.0], axis=1)
    assert generically_rigid(8, edges)
    assert rigidity_rank(line, edges) < 2 * 8 - 3
    assert not is_infinitesimally_rigid(line, edges)
    assert rigidity_eigenvalue(line, edges) < 1e-12
    generic = rng.normal(size=(8, 2))
    assert is_infinitesimally_rigid(generic, edges)
    tri = np.array([[0, 1], [0, 2], [1, 2]])
    assert not is_infinitesimally_rigid(np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0]]), tri)
    assert is_infinitesimally_rigid(np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.1]]), tri)


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e3])
def test_rank_test_independent_of_scale(scale: float) -> None:
    rng = np.random.default_rng(6)
    edges = henneberg_laman(30, rng)
    p = rng.uniform(0, 1, size=(30, 2)) + 5.0
    collinear = np.stack([p[:, 0], 2.0 * p[:, 0]], axis=1)
    assert rigidity_rank(scale * p, edges) == 57
    assert rigidity_rank(scale * p, edges[:-1]) == 56
    assert rigidity_rank(scale * collinear, edges) == rigidity_rank(collinear, edges) == 29


def test_small_frameworks() -> None:
    bar = np.array([[0, 1]])
    assert is_infinitesimally_rigid(np.array([[0.0, 0.0], [2.0, 0.0]]), bar)
    # lambda of a bar (2D): eigenvalues of R^T R are 0, 0, 0, 2 |d|^2
    assert rigidity_eigenvalue(np.array([[0.0, 0.0], [2.0, 0.0]]), bar) == pytest.approx(8.0)
    assert rigidity_eigenvalue(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 3.0]]), bar) == pytest.approx(
        18.0
    )
    tri3 = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 1]])
    tri_edges = np.array([[0, 1], [0, 2], [1, 2]])
    assert is_infinitesimally_rigid(tri3, tri_edges)
    assert not is_infinitesimally_rigid(tri3, tri_edges[:2])
    assert is_infinitesimally_rigid(np.zeros((1, 2)), np.zeros((0, 2), dtype=np.int64))
    with pytest.raises(GraphError):
        rigidity_eigenvalue(np.zeros((1, 2)), np.zeros((0, 2), dtype=np.int64))


def _dense_reference(p: np.ndarray, edges: np.ndarray, w: np.ndarray, unit: bool) -> float:
    r = dense_rigidity_matrix(p, edges, unit=unit)
    d = p.shape[1]
    vals = np.linalg.eigvalsh(r.T @ (w[:, None] * r))
    return float(vals[d * (d + 1) // 2])


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("unit", [False, True])
def test_eigenvalue_dense_and_sparse_match_numpy(dim: int, unit: bool, eigen_path: str) -> None:
    rng = np.random.default_rng(7 + dim)
    n = 180
    p = rng.uniform(0, 10, size=(n, dim))
    dist = np.linalg.norm(p[:, None] - p[None], axis=2)
    np.fill_diagonal(dist, np.inf)
    k = 5 if dim == 2 else 8
    nn = np.argsort(dist, axis=1)[:, :k]
    edges = np.array(sorted({(min(i, int(j)), max(i, int(j))) for i in range(n) for j in nn[i]}))
    sigmas = rng.uniform(0.05, 0.3, size=len(edges))
    w = 1.0 / sigmas**2
    ref = _dense_reference(p, edges, w, unit)
    assert ref > 0
    for method in ("dense", "sparse"):
        got = rigidity_eigenvalue(p, edges, weights=w, unit=unit, method=method)
        assert got == pytest.approx(ref, rel=1e-9, abs=1e-12), method
    # A flexible framework (one node on a single edge) reads zero on both paths.
    flex = np.vstack([edges, [[0, n]]])
    pf = np.vstack([p, p[0] + 1.0])
    for method in ("dense", "sparse"):
        assert rigidity_eigenvalue(pf, flex, method=method) < 1e-9


def test_sparse_collinear_is_zero() -> None:
    n = 150
    t = np.linspace(0, 1, n) ** 1.3
    p = np.stack([t, t], axis=1)
    edges = np.array([(i, j) for i in range(n) for j in range(i + 1, min(n, i + 4))])
    assert rigidity_eigenvalue(p, edges, method="sparse") == 0.0
    assert rigidity_eigenvalue(p, edges, method="dense") < 1e-12


def test_invalid_positions_and_edges() -> None:
    p = np.zeros((3, 2))
    with pytest.raises(GraphError, match="not finite"):
        rigidity_matrix(np.array([[0.0, np.nan], [1, 1]]), np.array([[0, 1]]))
    with pytest.raises(GraphError, match="shape"):
        rigidity_matrix(np.zeros((3, 4)), np.array([[0, 1]]))
    with pytest.raises(GraphError, match="self-loop"):
        rigidity_matrix(p, np.array([[1, 1]]))
    with pytest.raises(GraphError, match="duplicates"):
        rigidity_matrix(p, np.array([[0, 1], [1, 0]]))
    with pytest.raises(GraphError, match="outside"):
        rigidity_matrix(p, np.array([[0, 3]]))
    with pytest.raises(GraphError, match="coincident"):
        rigidity_matrix(p, np.array([[0, 1]]), unit=True)


@pytest.mark.parametrize("k", [4, 5])
def test_sparse_eigenvalue_agrees_with_dense_and_pebble_game_on_knn_graphs(
        k: int, eigen_path: str) -> None:
    """Random k-NN graphs: rigid ones and ones with one or a few flexes (regression: a
    numerically singular block with a negative tiny pivot must still read zero)."""
    n = 200
    seen_rigid = seen_single_flex = False
    for seed in range(10 if k == 5 else 5):
        rng = np.random.default_rng(seed)
        p = rng.uniform(0, np.sqrt(n), size=(n, 2))
        d = np.linalg.norm(p[:, None] - p[None], axis=2)
        np.fill_diagonal(d, np.inf)
        nn = np.argsort(d, axis=1)[:, :k]
        edges = np.array(sorted({(min(i, int(j)), max(i, int(j))) for i in range(n) for j in nn[i]}))
        deficit = 2 * n - 3 - pebble_game(n, edges, components=False).rank
        sparse = rigidity_eigenvalue(p, edges, method="sparse")
        dense = rigidity_eigenvalue(p, edges, method="dense")
        assert sparse == pytest.approx(dense, rel=1e-9, abs=1e-12)
        assert (sparse > 1e-10) == (deficit == 0)
        seen_rigid |= deficit == 0
        seen_single_flex |= deficit == 1
    if k == 5:
        assert seen_rigid and seen_single_flex


def test_sparse_solver_is_deterministic(eigen_path: str) -> None:
    rng = np.random.default_rng(21)
    n = 200
    edges = henneberg_laman(n, rng)
    extra = np.array([(i, i + 2) for i in range(0, n - 2, 3)])
    edges = np.unique(np.vstack([edges, extra]), axis=0)
    p = rng.normal(size=(n, 2))
    first = rigidity_eigenvalue(p, edges, method="sparse")
    assert first > 0
    assert all(rigidity_eigenvalue(p, edges, method="sparse") == first for _ in range(3))


def test_large_framework_rank_certificate_and_fallback() -> None:
    rng = np.random.default_rng(31)
    n = 160  # above the dense limit: the sparse full-rank certificate is tried first
    edges = henneberg_laman(n, rng)
    edges = np.unique(np.vstack([edges, [(i, i + 1) for i in range(0, n - 1, 2)]]), axis=0)
    p = rng.uniform(-5, 5, size=(n, 2))
    for scale in (1e-3, 1.0, 1e3):
        assert rigidity_rank(scale * p, edges) == 2 * n - 3
    # Laman minus one edge: the pebble-game certificate (or the SVD) gives 2N - 4.
    lam = henneberg_laman(n, rng)
    assert rigidity_rank(p, lam[1:]) == 2 * n - 4
    assert not is_infinitesimally_rigid(p, lam[1:])
    t = rng.uniform(0, 1, n)
    assert rigidity_rank(np.stack([t, 3 * t], axis=1), edges) == n - 1
