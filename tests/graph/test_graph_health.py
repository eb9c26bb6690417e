"""HealthAnalyzer and the domain-decomposed Cholesky against dense linear algebra."""

from __future__ import annotations

import numpy as np
import pytest

from covis.graph import HealthAnalyzer, fisher_information, random_disk_framework, rigidity_gram
from covis.graph._blocksolve import DomainCholesky, coordinate_partition
from covis.graph._sparse_eig import orthonormal_basis, pinned_coordinates
from covis.graph._tridiag import (
    BlockTridiagonalCholesky,
    assemble,
    bfs_blocks,
    block_pattern,
    lower_inverse,
)
from covis.graph.rigidity import trivial_motions


def _dense_lambda4(p: np.ndarray, e: np.ndarray) -> float:
    return float(np.linalg.eigvalsh(rigidity_gram(p, e).toarray())[3])


def _dense_crlb(p: np.ndarray, e: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    cov = np.linalg.pinv(fisher_information(p, e, sigma), rcond=1e-12)
    return np.sqrt(np.diagonal(cov).reshape(-1, 2).sum(axis=1))


@pytest.mark.parametrize("n", [1, 7, 8, 9, 33, 100, 257])
def test_lower_inverse_is_the_inverse(n: int) -> None:
    # every padding and doubling case: sizes at, below and above the leaf, odd and 2^k + 1
    rng = np.random.default_rng(n)
    a = rng.standard_normal((n, n))
    low = np.linalg.cholesky(a @ a.T + n * np.eye(n))
    inv = lower_inverse(low)
    assert inv.shape == (n, n)
    assert np.all(np.triu(inv, 1) == 0.0)
    np.testing.assert_allclose(inv @ low, np.eye(n), atol=1e-12)
    np.testing.assert_allclose(inv, np.linalg.inv(low), rtol=1e-10, atol=1e-14)


@pytest.mark.parametrize("n", [40, 150])
def test_domain_cholesky_is_exact(n: int) -> None:
    p, e = random_disk_framework(np.random.default_rng(n), n, side_m=30.0, degree=7)
    fim = fisher_information(p, e, 0.1)
    t = orthonormal_basis(trivial_motions(p))
    pinned = pinned_coordinates(t)
    free = np.setdiff1d(np.arange(2 * n), pinned)
    part = coordinate_partition(p, e, 2, pinned, leaf_nodes=24)
    assert len(part.parts) > 1 or n < 24
    dd = DomainCholesky(fim, part)
    assert dd.ok
    inv = np.linalg.inv(fim[np.ix_(free, free)])
    diag = dd.inverse_diagonal(2 * n)
    np.testing.assert_allclose(diag[free], np.diagonal(inv), rtol=1e-9)
    assert np.all(diag[pinned] == 0.0)
    rhs = np.random.default_rng(1).standard_normal((2 * n, 3))
    x = dd.solve(rhs)
    np.testing.assert_allclose(x[free], inv @ rhs[free], rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize(("n", "dim", "slabs"), [(60, 2, False), (180, 2, False), (50, 3, False),
                                               (90, 2, True)])
def test_block_tridiagonal_cholesky_is_exact(n: int, dim: int, slabs: bool) -> None:
    rng = np.random.default_rng(n + dim)
    p = rng.uniform(0.0, 30.0 if dim == 2 else 12.0, (n, dim))
    iu = np.triu_indices(n, 1)
    near = np.linalg.norm(p[iu[0]] - p[iu[1]], axis=1) < (7.0 if dim == 2 else 6.0)
    e = np.stack([iu[0][near], iu[1][near]], axis=1).astype(np.int64)
    sigma = rng.uniform(0.05, 0.2, len(e))
    blocks = bfs_blocks(n, e, min_block_nodes=8)
    if slabs:  # x slabs wider than an edge (a level structure), narrower than two: some
        # nodes are coupled to both neighbouring slabs, others to neither
        slab = np.minimum((p[:, 0] // 7.5).astype(np.intp), 3)
        blocks = tuple(np.flatnonzero(slab == k).astype(np.intp) for k in range(4))
    assert blocks is not None and sorted(np.concatenate(blocks).tolist()) == list(range(n))
    assert len(blocks) > 2
    fim = fisher_information(p, e, sigma)
    pinned = pinned_coordinates(orthonormal_basis(trivial_motions(p)))
    pattern = block_pattern(n, dim, e, blocks, pinned)
    if slabs:  # the coupled rows of some block are not its first: the indexed path
        assert min(pattern.rows_prefix) == -1
    diff = p[e[:, 0]] - p[e[:, 1]]
    u = diff / np.linalg.norm(diff, axis=1)[:, None]
    outer = (1.0 / sigma**2)[:, None, None] * u[:, :, None] * u[:, None, :]
    factor = BlockTridiagonalCholesky(pattern, assemble(pattern, outer))
    assert factor.ok
    free = np.setdiff1d(np.arange(dim * n), pinned)
    inv = np.linalg.inv(fim[np.ix_(free, free)])
    diag = factor.inverse_diagonal(dim * n)
    np.testing.assert_allclose(diag[free], np.diagonal(inv), rtol=1e-9)
    assert np.all(diag[pinned] == 0.0)
    rhs = rng.standard_normal((dim * n, 3))
    np.testing.assert_allclose(factor.solve(rhs)[free], inv @ rhs[free], rtol=1e-8, atol=1e-10)


def test_bfs_blocks_of_a_disconnected_graph_is_none() -> None:
    e = np.array([[0, 1], [1, 2], [3, 4]], dtype=np.int64)
    assert bfs_blocks(5, e) is None


def test_analyzer_tracks_moving_framework_like_dense_solvers() -> None:
    rng = np.random.default_rng(3)
    n = 160
    p, e = random_disk_framework(rng, n, side_m=40.0, degree=8)
    sigma = rng.uniform(0.05, 0.2, len(e))
    health = HealthAnalyzer()
    for _ in range(4):
        p = p + rng.normal(0.0, 0.05, p.shape)
        lam4 = health.rigidity_eigenvalue(p, e)
        assert lam4 == pytest.approx(_dense_lambda4(p, e), rel=1e-9)
        assert health.is_infinitesimally_rigid(p, e)
        assert health.generically_rigid(n, e) and health.is_connected(n, e)
        lap = np.zeros((n, n))
        np.add.at(lap, (e[:, 0], e[:, 1]), -1.0)
        np.add.at(lap, (e[:, 1], e[:, 0]), -1.0)
        lap[np.diag_indices(n)] = -lap.sum(axis=1)
        assert health.algebraic_connectivity(n, e) == pytest.approx(
            np.linalg.eigvalsh(lap)[1], rel=1e-9)
        np.testing.assert_allclose(health.crlb_anchor_free(p, e, sigma),
                                   _dense_crlb(p, e, sigma), rtol=1e-8)
    assert health.refactorizations < 4  # earlier factorisations were reused


def test_analyzer_flags_a_framework_that_loses_rigidity() -> None:
    rng = np.random.default_rng(4)
    n = 30
    p, e = random_disk_framework(rng, n, degree=5)
    health = HealthAnalyzer()
    assert health.generically_rigid(n, e)
    # cut node 0 down to one edge: it can rotate about its neighbour
    keep = ~np.isin(np.arange(len(e)), np.flatnonzero((e == 0).any(axis=1))[1:])
    e_cut = e[keep]
    assert not health.generically_rigid(n, e_cut)
    assert health.rigidity_eigenvalue(p, e_cut) == pytest.approx(0.0, abs=1e-9)
    assert not health.is_infinitesimally_rigid(p, e_cut)
    assert np.all(np.isinf(health.crlb_anchor_free(p, e_cut, 0.1)))
    # adding the edges back (a superset of a rigid set) is rigid again
    assert health.generically_rigid(n, e)
    report = health.analyze(p, e, 0.1)
    assert report.infinitesimally_rigid and report.globally_rigid
    assert report.rigidity_eigenvalue == pytest.approx(_dense_lambda4(p, e), rel=1e-9)
    assert report.crlb_rmse_m is not None
    np.testing.assert_allclose(report.crlb_rmse_m, _dense_crlb(p, e, np.full(len(e), 0.1)),
                               rtol=1e-8)


def test_plane_epoch_matches_numpy_geometry_basis_and_svd() -> None:
    """The compiled per-epoch set-up against NumPy: edge vectors and lengths, an orthonormal
    basis of the trivial motions (same span as ``trivial_motions``), and the singular-value
    ratio of the pinned rows against ``numpy.linalg.svd``."""
    pytest.importorskip("numba")
    from covis.graph._health_jit import plane_epoch

    rng = np.random.default_rng(7)
    for trial in range(20):
        n = 30
        p = rng.normal(size=(n, 2)) * 10.0 ** rng.uniform(-2, 2) + rng.normal(size=2)
        e = np.array([(i, j) for i in range(n) for j in range(i + 1, n) if (i + j) % 5 == 0],
                     dtype=np.int64)
        pinned = np.sort(rng.choice(2 * n, 3, replace=False)).astype(np.intp)
        diff, length = np.empty((len(e), 2)), np.empty(len(e))
        basis, rows = np.empty((2 * n, 3)), np.empty((3, 2 * n))
        ratio = plane_epoch(p, e[:, 0].copy(), e[:, 1].copy(), pinned, diff, length, basis, rows)
        np.testing.assert_allclose(diff, p[e[:, 0]] - p[e[:, 1]], rtol=0, atol=1e-12 * abs(p).max())
        np.testing.assert_allclose(length, np.linalg.norm(p[e[:, 0]] - p[e[:, 1]], axis=1),
                                   rtol=1e-14)
        np.testing.assert_allclose(basis.T @ basis, np.eye(3), atol=1e-12)
        np.testing.assert_array_equal(rows, basis.T)
        t = orthonormal_basis(trivial_motions(p))
        np.testing.assert_allclose(basis @ (basis.T @ t), t, atol=1e-10)  # same span
        sv = np.linalg.svd(basis[pinned], compute_uv=False)
        assert abs(ratio - sv[-1] / sv[0]) < 1e-6, trial
