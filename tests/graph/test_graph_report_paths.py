"""The certified fast paths of analyze_framework agree with the pebble game and dense SVD."""

from __future__ import annotations

import numpy as np
import pytest

from covis.graph import analyze_framework, pebble_game, random_disk_framework, rigidity_matrix
from covis.graph.rigidity import certified_by_eigenvalue, certified_redundant, rigidity_eigenvalue


def _svd_rank(p: np.ndarray, e: np.ndarray) -> int:
    s = np.linalg.svd(rigidity_matrix(p, e, unit=True).toarray(), compute_uv=False)
    return int(np.sum(s > s[0] * max(e.shape[0], 2 * len(p)) * np.finfo(float).eps))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_certificates_agree_with_pebble_game_and_svd(seed: int) -> None:
    rng = np.random.default_rng(seed)
    p, e = random_disk_framework(rng, 60, degree=6)
    game = pebble_game(60, e)
    lam4 = rigidity_eigenvalue(p, e)
    assert certified_by_eigenvalue(p, e, lam4) and _svd_rank(p, e) == 2 * 60 - 3
    assert certified_redundant(p, e) == game.redundantly_rigid
    rep = analyze_framework(p, e)
    assert rep.redundantly_rigid == game.redundantly_rigid
    assert rep.rigid_components == tuple(tuple(c) for c in (game.components or []))


def test_laman_graph_is_never_certified_redundant() -> None:
    # a triangle strip: 2N - 3 edges, every edge a coloop
    n = 12
    e = np.array([(i, i + 1) for i in range(n - 1)] + [(i, i + 2) for i in range(n - 2)])
    p = np.stack([np.arange(n) * 1.0, np.where(np.arange(n) % 2 == 0, 0.0, 1.0)], axis=1)
    p = p + np.random.default_rng(0).normal(0.0, 0.05, p.shape)
    assert pebble_game(n, e).generically_rigid and not pebble_game(n, e).redundantly_rigid
    assert not certified_redundant(p, e)
    rep = analyze_framework(p, e)
    assert rep.generically_rigid and rep.redundantly_rigid is False and not rep.globally_rigid


def test_flexible_framework_keeps_the_pebble_game_answer() -> None:
    rng = np.random.default_rng(7)
    p, e = random_disk_framework(rng, 40, degree=5)
    cut = e[~(e == 0).any(axis=1)]  # node 0 isolated
    rep = analyze_framework(p, cut)
    game = pebble_game(40, cut)
    assert rep.rank == _svd_rank(p, cut) == game.rank
    assert not rep.generically_rigid and [0] in [list(c) for c in rep.rigid_components or ()]
