"""Fisher information and Cramer-Rao bounds against a Monte-Carlo maximum-likelihood solve."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from covis.errors import GraphError
from covis.graph import crlb_anchor_free, crlb_gauge_fixed, fisher_information, gauge_frame

POSITIONS = np.array(
    [[0.0, 0.0], [8.0, 1.0], [9.0, 7.5], [2.0, 9.0], [-3.0, 4.0], [4.5, 4.0]]
)
EDGES = np.array(
    [[0, 1], [1, 2], [2, 3], [3, 4], [4, 0], [0, 5], [1, 5], [2, 5], [3, 5], [0, 2], [1, 3]]
)


def _ranges(p: np.ndarray, edges: np.ndarray) -> np.ndarray:
    return np.linalg.norm(p[edges[:, 0]] - p[edges[:, 1]], axis=1)


def test_fisher_information_is_jacobian_form() -> None:
    rng = np.random.default_rng(0)
    sig = rng.uniform(0.05, 0.2, len(EDGES))
    h = 1e-6
    x0 = POSITIONS.reshape(-1)
    jac = np.stack(
        [
            (_ranges((x0 + h * ev).reshape(-1, 2), EDGES) - _ranges((x0 - h * ev).reshape(-1, 2), EDGES))
            / (2 * h)
            for ev in np.eye(x0.size)
        ],
        axis=1,
    )
    ref = jac.T @ np.diag(1 / sig**2) @ jac
    np.testing.assert_allclose(fisher_information(POSITIONS, EDGES, sig), ref, atol=1e-5)
    bound = crlb_anchor_free(POSITIONS, EDGES, sig)
    assert np.sum(bound**2) == pytest.approx(np.trace(np.linalg.pinv(ref, rcond=1e-10, hermitian=True)), rel=1e-6)


def _procrustes(est: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Best rotation + translation (no reflection, no scale) of est onto truth."""
    ce, ct = est.mean(axis=0), truth.mean(axis=0)
    u, _, vt = np.linalg.svd((est - ce).T @ (truth - ct))
    s = np.diag([1.0, np.sign(np.linalg.det(u @ vt))])
    rot = u @ s @ vt
    return (est - ce) @ rot + ct


def test_crlb_matches_monte_carlo_ml() -> None:
    rng = np.random.default_rng(42)
    sig = np.where(np.arange(len(EDGES)) % 3 == 0, 0.15, 0.08)
    truth = gauge_frame(POSITIONS, 0, 1)
    n = len(truth)
    true_r = _ranges(truth, EDGES)

    def unpack(theta: np.ndarray) -> np.ndarray:
        p = np.zeros((n, 2))
        p[1, 0] = theta[0]
        p[2:] = theta[1:].reshape(-1, 2)
        return p

    theta0 = np.concatenate([[truth[1, 0]], truth[2:].reshape(-1)])
    trials = 400
    err_gauge = np.zeros((trials, n))
    err_free = np.zeros((trials, n))
    for t in range(trials):
        meas = true_r + sig * rng.standard_normal(len(EDGES))
        sol = least_squares(lambda th, m=meas: (m - _ranges(unpack(th), EDGES)) / sig, theta0,
                            method="lm", xtol=1e-12, ftol=1e-12)
        est = unpack(sol.x)
        err_gauge[t] = np.sum((est - truth) ** 2, axis=1)
        err_free[t] = np.sum((_procrustes(est, truth) - truth) ** 2, axis=1)
    mc_gauge = np.sqrt(err_gauge.mean(axis=0))
    mc_free = np.sqrt(err_free.mean(axis=0))
    bound_gauge = crlb_gauge_fixed(POSITIONS, EDGES, sig, 0, 1)
    bound_free = crlb_anchor_free(POSITIONS, EDGES, sig)
    assert bound_gauge[0] == 0.0 and mc_gauge[0] == 0.0
    np.testing.assert_allclose(mc_gauge[1:], bound_gauge[1:], rtol=0.15)
    np.testing.assert_allclose(mc_free, bound_free, rtol=0.15)
    assert np.sqrt(err_free.sum(axis=1).mean()) == pytest.approx(
        np.sqrt(np.sum(bound_free**2)), rel=0.08
    )
    # The gauge-fixed bound puts all error on the nodes away from the gauge nodes.
    assert np.sum(bound_gauge**2) > np.sum(bound_free**2)


def test_gauge_bound_is_invariant_to_frame_and_flexible_is_inf() -> None:
    ang = 0.7
    rot = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    moved = POSITIONS @ rot.T + [100.0, -50.0]
    np.testing.assert_allclose(
        crlb_gauge_fixed(moved, EDGES, 0.1, 2, 4), crlb_gauge_fixed(POSITIONS, EDGES, 0.1, 2, 4),
        rtol=1e-9,
    )
    np.testing.assert_allclose(
        crlb_anchor_free(moved, EDGES, 0.1), crlb_anchor_free(POSITIONS, EDGES, 0.1), rtol=1e-9
    )
    g = gauge_frame(moved, 2, 4)
    assert np.allclose(g[2], 0.0) and abs(g[4, 1]) < 1e-12 and g[4, 0] > 0
    flexible = EDGES[[0, 1, 2, 3, 4]]  # a 5-cycle + isolated node 5
    assert np.isinf(crlb_anchor_free(POSITIONS, flexible, 0.1)).all()
    assert np.isinf(crlb_gauge_fixed(POSITIONS, flexible, 0.1, 0, 1)).all()
    # Scaling sigma scales the bound linearly.
    np.testing.assert_allclose(
        crlb_anchor_free(POSITIONS, EDGES, 0.2), 2 * crlb_anchor_free(POSITIONS, EDGES, 0.1)
    )


def test_crlb_3d_tetrahedron_closed_form_total() -> None:
    # Regular-ish check: for a rigid 3D framework the total is trace(pinv(F)).
    p = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]])
    edges = np.array([(i, j) for i in range(5) for j in range(i + 1, 5)])
    f = fisher_information(p, edges, 0.1)
    vals = np.linalg.eigvalsh(f)
    assert np.all(vals[:6] < 1e-9) and vals[6] > 1e-3
    bound = crlb_anchor_free(p, edges, 0.1)
    assert np.sum(bound**2) == pytest.approx(np.sum(1 / vals[6:]), rel=1e-9)


def test_bad_arguments() -> None:
    with pytest.raises(GraphError, match="sigmas_m"):
        crlb_anchor_free(POSITIONS, EDGES, np.full(3, 0.1))
    with pytest.raises(GraphError, match="must be a finite number > 0"):
        crlb_anchor_free(POSITIONS, EDGES, 0.0)
    with pytest.raises(GraphError, match="differ"):
        crlb_gauge_fixed(POSITIONS, EDGES, 0.1, 1, 1)
    with pytest.raises(GraphError, match="plane"):
        crlb_gauge_fixed(np.zeros((4, 3)), EDGES[:3], 0.1, 0, 1)


def _knn(n: int, k: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    p = rng.uniform(0, np.sqrt(n) * 3.0, size=(n, 2))
    d = np.linalg.norm(p[:, None] - p[None], axis=2)
    np.fill_diagonal(d, np.inf)
    nn = np.argsort(d, axis=1)[:, :k]
    edges = np.array(sorted({(min(i, int(j)), max(i, int(j))) for i in range(n) for j in nn[i]}))
    return p, edges


def _knn_case(n: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """A rigid 6-NN framework, per-edge sigmas, its dense anchor-free bound (finite), and
    the same with one dangling node (one edge to node 0) appended."""
    p, edges = _knn(n, 6, rng)
    sig = rng.uniform(0.05, 0.2, len(edges))
    dense = crlb_anchor_free(p, edges, sig, method="dense")
    assert np.isfinite(dense).all()
    p2 = np.vstack([p, p[0] + 1.0])
    e2 = np.vstack([edges, [[0, n]]])
    return p, edges, sig, dense, p2, e2, np.append(sig, 0.1)


def test_sparse_crlb_matches_dense() -> None:
    rng = np.random.default_rng(8)
    p, edges, sig, dense, p2, e2, s2 = _knn_case(220, rng)
    np.testing.assert_allclose(crlb_anchor_free(p, edges, sig, method="sparse"), dense, rtol=1e-7)
    gd = crlb_gauge_fixed(p, edges, sig, 3, 17, method="dense")
    np.testing.assert_allclose(crlb_gauge_fixed(p, edges, sig, 3, 17, method="sparse"), gd,
                               rtol=1e-7, atol=1e-12)
    # A dangling node makes both bounds unbounded on the sparse path too.
    assert np.isinf(crlb_anchor_free(p2, e2, s2, method="sparse")).all()
    assert np.isinf(crlb_gauge_fixed(p2, e2, s2, 0, 1, method="sparse")).all()


def test_sparse_crlb_with_known_rigidity_eigenvalue_matches_dense() -> None:
    from covis.graph import rigidity_eigenvalue
    from covis.graph.crlb import crlb_anchor_free_sparse

    rng = np.random.default_rng(9)
    p, edges, sig, dense, p2, e2, s2 = _knn_case(180, rng)
    lam4 = rigidity_eigenvalue(p, edges)
    np.testing.assert_allclose(crlb_anchor_free_sparse(p, edges, sig, gram_lambda4=lam4), dense,
                               rtol=1e-9)
    # A zero eigenvalue certifies nothing: the eigen-solve of F decides (a dangling node: inf).
    assert np.isinf(crlb_anchor_free_sparse(p2, e2, s2, gram_lambda4=0.0)).all()
    # Two rigid halves joined by one edge (one non-trivial motion): inf like the dense bound.
    q, f = _knn(60, 6, rng)
    both = np.vstack([q, q + np.array([100.0, 0.0])])
    joined = np.vstack([f, f + 60, [[0, 60]]])
    s3 = np.full(len(joined), 0.1)
    assert np.isinf(crlb_anchor_free(both, joined, s3, method="dense")).all()
    assert np.isinf(crlb_anchor_free_sparse(both, joined, s3,
                                            gram_lambda4=rigidity_eigenvalue(both, joined))).all()
