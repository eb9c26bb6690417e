"""LKH wrappers: (generalized) TSP results against brute force on small instances."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from covis.errors import PlanningError
from covis.planning.gtsp import solve_atsp, solve_gtsp, tour_cost


def _brute_force_atsp(cost: np.ndarray) -> float:
    n = cost.shape[0]
    best = np.inf
    for perm in itertools.permutations(range(1, n)):
        tour = [0, *perm]
        best = min(best, tour_cost(cost, tour))
    return best


def _brute_force_gtsp(cost: np.ndarray, clusters: np.ndarray) -> float:
    k = int(clusters.max()) + 1
    members = [np.flatnonzero(clusters == c) for c in range(k)]
    best = np.inf
    for pick in itertools.product(*members):
        sub = cost[np.ix_(pick, pick)]
        best = min(best, _brute_force_atsp(sub))
    return best


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_atsp_matches_brute_force(seed: int) -> None:
    rng = np.random.default_rng(seed)
    cost = rng.uniform(1.0, 10.0, (7, 7))
    tour = solve_atsp(cost, seed=1, time_limit_s=1.0)
    assert sorted(tour) == list(range(7))
    # integer scaling to 10^4 of the largest cost: optimal up to rounding
    assert tour_cost(cost, tour) == pytest.approx(_brute_force_atsp(cost), rel=1e-3)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gtsp_matches_brute_force(seed: int) -> None:
    rng = np.random.default_rng(seed)
    clusters = np.array([0, 0, 1, 1, 1, 2, 2, 3, 3, 4])
    pts = rng.uniform(0, 10, (clusters.size, 2))
    cost = np.hypot(*(pts[:, None] - pts[None, :]).transpose(2, 0, 1))
    cost += rng.uniform(0, 2, cost.shape)  # asymmetric
    np.fill_diagonal(cost, 0.0)
    tour = solve_gtsp(cost, clusters, seed=3, time_limit_s=1.0)
    assert sorted(clusters[tour].tolist()) == list(range(5)), "one node per cluster"
    assert tour_cost(cost, tour) == pytest.approx(_brute_force_gtsp(cost, clusters), rel=1e-3)


def test_bad_costs_raise() -> None:
    with pytest.raises(PlanningError):
        solve_atsp(np.full((5, 5), np.nan), seed=1, time_limit_s=0.1)
