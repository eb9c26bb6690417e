"""Linear-time 3-connectivity against brute-force deletion of every node pair."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from covis.graph import is_three_connected


def _connected_without(n: int, edges: list[tuple[int, int]], removed: set[int]) -> bool:
    rest = [v for v in range(n) if v not in removed]
    nbrs: dict[int, list[int]] = {v: [] for v in rest}
    for a, b in edges:
        if a not in removed and b not in removed:
            nbrs[a].append(b)
            nbrs[b].append(a)
    seen = {rest[0]}
    stack = [rest[0]]
    while stack:
        for w in nbrs[stack.pop()]:
            if w not in seen:
                seen.add(w)
                stack.append(w)
    return len(seen) == len(rest)


def brute_three_connected(n: int, edges: list[tuple[int, int]]) -> bool:
    if n < 4:
        return False
    return all(_connected_without(n, edges, {a, b})
               for a, b in itertools.combinations(range(n), 2))


def test_random_graphs_match_brute_force() -> None:
    rng = np.random.default_rng(0)
    positives = 0
    for _ in range(600):
        n = int(rng.integers(4, 10))
        density = rng.uniform(0.3, 0.85)
        edges = [(i, j) for i in range(n) for j in range(i + 1, n) if rng.random() < density]
        if not edges:
            continue
        perm = rng.permutation(n)
        edges = [(int(perm[i]), int(perm[j])) for i, j in edges]
        truth = brute_three_connected(n, edges)
        positives += truth
        assert is_three_connected(n, np.array(edges)) == truth, (n, edges)
    assert 50 < positives < 550  # both answers were exercised


def _wheel(k: int) -> list[tuple[int, int]]:
    return [(i, (i + 1) % k) for i in range(k)] + [(i, k) for i in range(k)]


@pytest.mark.parametrize(("name", "n", "edges", "expected"), [
    ("K4", 4, [(i, j) for i in range(4) for j in range(i + 1, 4)], True),
    ("wheel W8", 9, _wheel(8), True),
    ("K33", 6, [(i, j) for i in range(3) for j in range(3, 6)], True),
    ("prism", 6, [(0, 1), (1, 2), (2, 0), (3, 4), (4, 5), (5, 3), (0, 3), (1, 4), (2, 5)], True),
    ("cycle C6", 6, [(i, (i + 1) % 6) for i in range(6)], False),
    ("two K4 glued on an edge", 6,
     [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3), (0, 4), (0, 5), (1, 4), (1, 5), (4, 5)],
     False),
    ("K5 minus nothing", 5, [(i, j) for i in range(5) for j in range(i + 1, 5)], True),
    ("disconnected", 8, [(i, j) for i in range(4) for j in range(i + 1, 4)]
     + [(i, j) for i in range(4, 8) for j in range(i + 1, 8)], False),
])
def test_known_families(name: str, n: int, edges: list[tuple[int, int]], expected: bool) -> None:
    assert is_three_connected(n, np.array(edges)) is expected, name
    assert brute_three_connected(n, edges) is expected


def test_long_ladder_of_k4s_joined_by_pairs() -> None:
    """A chain of K4s, consecutive ones sharing two nodes: every shared pair separates."""
    edges: set[tuple[int, int]] = set()
    n_blocks = 40
    for b in range(n_blocks):
        nodes = [2 * b, 2 * b + 1, 2 * b + 2, 2 * b + 3]
        edges |= {(u, v) for u, v in itertools.combinations(nodes, 2)}
    n = 2 * n_blocks + 2
    e = np.array(sorted(edges))
    assert not is_three_connected(n, e)
    # closing the chain into a ring: one shared pair no longer separates
    ring = np.vstack([e, [[0, n - 2], [1, n - 1]]])
    assert is_three_connected(n, ring) == brute_three_connected(
        n, [tuple(map(int, r)) for r in ring])
    # a wheel-like hub joined to every node removes all the 2-separations
    hub = np.vstack([e, np.stack([np.arange(n), np.full(n, n)], 1)])
    assert is_three_connected(n + 1, hub) == brute_three_connected(
        n + 1, [tuple(map(int, r)) for r in hub])
