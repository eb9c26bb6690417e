"""(2,3) pebble game, rigid components, redundant and global rigidity vs brute force."""

from __future__ import annotations

import itertools

import networkx as nx
import numpy as np
import pytest

from covis.graph import (
    generically_rigid,
    globally_rigid,
    is_three_connected,
    pebble_game,
    redundantly_rigid,
    rigid_components,
    rigidity_rank,
)


def complete(n: int, offset: int = 0) -> list[tuple[int, int]]:
    return [(i + offset, j + offset) for i in range(n) for j in range(i + 1, n)]


def generic_rank(n: int, edges: np.ndarray, rng: np.random.Generator) -> int:
    """Brute-force generic rank: numerical rank at random positions (max of two draws)."""
    if len(edges) == 0:
        return 0
    return max(rigidity_rank(rng.normal(size=(n, 2)), edges) for _ in range(2))


def random_graph(n: int, p: float, rng: np.random.Generator) -> np.ndarray:
    e = [(i, j) for i in range(n) for j in range(i + 1, n) if rng.random() < p]
    return np.array(e, dtype=np.int64).reshape(-1, 2)


@pytest.mark.parametrize("seed", range(25))
def test_rank_and_redundancy_match_brute_force(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(4, 11))
    edges = random_graph(n, float(rng.uniform(0.3, 0.8)), rng)
    res = pebble_game(n, edges)
    truth = generic_rank(n, edges, rng)
    assert res.rank == truth
    assert res.generically_rigid == (truth == 2 * n - 3)
    # in_circuit: removing the edge keeps the generic rank
    for k in range(len(edges)):
        assert res.in_circuit[k] == (generic_rank(n, np.delete(edges, k, 0), rng) == truth)
    brute_redundant = truth == 2 * n - 3 and all(
        generic_rank(n, np.delete(edges, k, 0), rng) == 2 * n - 3 for k in range(len(edges))
    )
    assert redundantly_rigid(n, edges) == brute_redundant


def _brute_components(n: int, edges: np.ndarray, rng: np.random.Generator) -> set[frozenset[int]]:
    """Maximal vertex sets whose induced subgraph is rigid (by numerical rank), size >= 2."""
    p = rng.normal(size=(n, 2))
    rigid_sets = []
    for size in range(n, 1, -1):
        for s in itertools.combinations(range(n), size):
            ss = set(s)
            sub = np.array([e for e in edges.tolist() if e[0] in ss and e[1] in ss]).reshape(-1, 2)
            if len(sub) < 2 * size - 3:
                continue
            idx = {v: i for i, v in enumerate(s)}
            local = np.array([[idx[a], idx[b]] for a, b in sub.tolist()]).reshape(-1, 2)
            if rigidity_rank(p[list(s)], local) == 2 * size - 3 and not any(
                ss < r for r in rigid_sets
            ):
                rigid_sets.append(frozenset(ss))
    return set(rigid_sets)


@pytest.mark.parametrize("seed", range(12))
def test_rigid_components_match_brute_force(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    n = int(rng.integers(5, 9))
    edges = random_graph(n, float(rng.uniform(0.25, 0.65)), rng)
    got = rigid_components(n, edges)
    truth = _brute_components(n, edges, rng)
    isolated = set(range(n)) - set(edges.ravel().tolist())
    assert {frozenset(c) for c in got if len(c) > 1} == truth
    assert {c[0] for c in got if len(c) == 1} == isolated


def test_rigid_components_of_two_triangles_and_a_bar() -> None:
    edges = np.array([[0, 1], [1, 2], [0, 2], [2, 3], [3, 4], [2, 4], [4, 5]])
    assert rigid_components(7, edges) == [[0, 1, 2], [2, 3, 4], [4, 5], [6]]


def test_result_independent_of_edge_order() -> None:
    rng = np.random.default_rng(9)
    edges = random_graph(40, 0.12, rng)
    ref = pebble_game(40, edges)
    for _ in range(3):
        perm = rng.permutation(len(edges))
        res = pebble_game(40, edges[perm])
        assert res.rank == ref.rank
        assert res.components == ref.components
        np.testing.assert_array_equal(res.in_circuit, ref.in_circuit[perm])


def test_known_graphs() -> None:
    k4 = np.array(complete(4))
    assert generically_rigid(4, k4) and redundantly_rigid(4, k4) and globally_rigid(4, k4)
    k4m = k4[1:]
    assert generically_rigid(4, k4m) and not redundantly_rigid(4, k4m)
    assert not globally_rigid(4, k4m)
    # Triangle, bar and point: globally rigid (complete); path on 3 nodes is not rigid.
    tri = np.array(complete(3))
    assert globally_rigid(3, tri) and not redundantly_rigid(3, tri)
    assert globally_rigid(2, np.array([[0, 1]])) and globally_rigid(1, np.zeros((0, 2), int))
    assert not generically_rigid(3, tri[:2]) and not globally_rigid(3, tri[:2])
    # K_{3,3}: 9 = 2*6 - 3 edges, generically minimally rigid, so not redundantly rigid.
    k33 = np.array([(i, j) for i in range(3) for j in range(3, 6)])
    assert generically_rigid(6, k33) and not redundantly_rigid(6, k33)
    # Wheels are globally rigid in the plane.
    for m in (4, 5, 8):
        rim = [(i, i % m + 1) for i in range(1, m + 1)]
        wheel = np.array(rim + [(0, i) for i in range(1, m + 1)])
        assert redundantly_rigid(m + 1, wheel) and globally_rigid(m + 1, wheel)
    # Two K4 glued along an edge: redundantly rigid but {0, 1} separates it.
    glued = np.array(sorted(set(complete(4)) | {(0, 1), (0, 4), (0, 5), (1, 4), (1, 5), (4, 5)}))
    assert redundantly_rigid(6, glued) and not is_three_connected(6, glued)
    assert not globally_rigid(6, glued)
    # A Laman graph with a 2-vertex cut: two triangles sharing... two K4-minus-edge
    # bodies joined through nodes 0 and 1 plus a bar: rigid, minimally so, not global.
    laman = np.array([[0, 1], [0, 2], [1, 2], [2, 3], [0, 3], [0, 4], [1, 4], [4, 5], [1, 5]])
    assert len(laman) == 2 * 6 - 3 and generically_rigid(6, laman)
    assert not is_three_connected(6, laman) and not globally_rigid(6, laman)


def _min_degree_3_graph(n: int, rng: np.random.Generator) -> nx.Graph:
    g = nx.Graph()
    g.add_nodes_from(range(n))
    g.add_edges_from(random_graph(n, float(rng.uniform(1.0 / n, 4.0 / n)), rng).tolist())
    for v in range(n):  # raise every degree to 3 so the degree shortcut never decides
        while g.degree(v) < 3:
            g.add_edge(v, int(rng.choice([w for w in range(n) if w != v])))
    return g


@pytest.mark.parametrize("seed", range(16))
def test_three_connectivity_matches_networkx(seed: int) -> None:
    rng = np.random.default_rng(200 + seed)
    g = _min_degree_3_graph(int(rng.integers(5, 20)), rng)
    if seed % 2:  # glue a second graph on 1 or 2 shared nodes: a cut vertex or pair
        h = _min_degree_3_graph(int(rng.integers(5, 15)), rng)
        shared = 1 + seed % 4 // 2
        offset = g.number_of_nodes() - shared
        g.add_edges_from((a + offset if a >= shared else a, b + offset if b >= shared else b)
                         for a, b in h.edges())
    n = g.number_of_nodes()
    edges = np.array(sorted(tuple(sorted(e)) for e in g.edges()))
    assert is_three_connected(n, edges) == (nx.node_connectivity(g) >= 3)


def test_three_connectivity_known_graphs() -> None:
    k33 = np.array([(i, j) for i in range(3) for j in range(3, 6)])
    prism = np.array([[0, 1], [1, 2], [0, 2], [3, 4], [4, 5], [3, 5], [0, 3], [1, 4], [2, 5]])
    assert is_three_connected(6, k33) and is_three_connected(6, prism)
    assert is_three_connected(4, np.array(complete(4)))
    assert not is_three_connected(3, np.array(complete(3)))
    # Two K4 sharing one node: min degree 3 but a cut vertex.
    bowtie = np.array(complete(4) + complete(4, offset=3))
    assert not is_three_connected(7, bowtie)
    # A cube is 3-connected; removing one edge leaves degree-2 nodes.
    cube = nx.convert_node_labels_to_integers(nx.hypercube_graph(3))
    cube_edges = np.array(list(cube.edges()))
    assert is_three_connected(8, cube_edges) and not is_three_connected(8, cube_edges[1:])


def _knn_edges(p: np.ndarray, k: int) -> np.ndarray:
    d = np.linalg.norm(p[:, None] - p[None], axis=2)
    np.fill_diagonal(d, np.inf)
    nn = np.argsort(d, axis=1)[:, :k]
    n = len(p)
    return np.array(sorted({(min(i, int(j)), max(i, int(j))) for i in range(n) for j in nn[i]}))


def _dense_numerical_rank(p: np.ndarray, edges: np.ndarray) -> int:
    """Reference: numpy's SVD rank of the dense unit-row rigidity matrix."""
    r = np.zeros((len(edges), 2 * len(p)))
    for k, (i, j) in enumerate(edges):
        u = (p[i] - p[j]) / np.linalg.norm(p[i] - p[j])
        r[k, 2 * i : 2 * i + 2] = u
        r[k, 2 * j : 2 * j + 2] = -u
    return int(np.linalg.matrix_rank(r))


def test_geometric_graph_rank_matches_numerical_rank() -> None:
    rng = np.random.default_rng(12)
    p = rng.uniform(0, 1, size=(250, 2))
    for k in (3, 4, 5):
        edges = _knn_edges(p, k)
        # The generic rank equals the numerical rank at the (generic) random positions;
        # rigidity_rank (sparse certificate above 130 nodes) agrees with a dense SVD.
        truth = _dense_numerical_rank(p, edges)
        assert pebble_game(250, edges, components=False).rank == truth
        assert rigidity_rank(p, edges) == truth
    # Non-generic: 60 of the nodes on one line. The certificate must not claim the
    # generic rank; the result still equals the dense SVD.
    q = p.copy()
    q[:60, 1] = 0.5
    edges = _knn_edges(q, 5)
    assert rigidity_rank(q, edges) == _dense_numerical_rank(q, edges)


def test_large_geometric_graph_components_partition_edges() -> None:
    rng = np.random.default_rng(13)
    n = 1000
    edges = _knn_edges(rng.uniform(0, 1, size=(n, 2)), 4)
    res = pebble_game(n, edges)
    assert res.components is not None
    owner: dict[tuple[int, int], int] = {}
    for c_id, comp in enumerate(res.components):
        for a, b in itertools.combinations(comp, 2):
            assert (a, b) not in owner  # two components share at most one node
            owner[(a, b)] = c_id
    assert all((a, b) in owner for a, b in edges.tolist())
    # Each component spans a rigid subgraph: its induced edges have pebble rank 2|C| - 3.
    edge_set = {tuple(e) for e in edges.tolist()}
    for comp in res.components:
        if len(comp) < 2:
            continue
        idx = {v: i for i, v in enumerate(comp)}
        sub = np.array(
            [(idx[a], idx[b]) for a, b in itertools.combinations(comp, 2) if (a, b) in edge_set]
        )
        assert generically_rigid(len(comp), sub)
