"""Realization: exact recovery, gauge, agreement of the solvers, bias calibration, CRLB."""

from __future__ import annotations

import numpy as np
import pytest

from covis.evaluation import align_2d
from covis.graph import crlb_anchor_free, random_disk_framework
from covis.localization import (
    apply_gauge,
    calibrate_biases,
    classical_mds,
    realize,
    realize_scipy,
)


def _dist(p: np.ndarray, e: np.ndarray) -> np.ndarray:
    return np.linalg.norm(p[e[:, 0]] - p[e[:, 1]], axis=1)


@pytest.mark.parametrize("n", [4, 7, 15, 40])
def test_noise_free_exact_recovery_and_gauge(n: int) -> None:
    rng = np.random.default_rng(n)
    p, e = random_disk_framework(rng, n)
    truth = apply_gauge(p, 0, 1)
    for solver in (realize, realize_scipy):
        est = solver(n, e, _dist(p, e), 0.1, 0, 1).positions_xy
        assert np.all(est[0] == 0.0) and est[1, 1] == 0.0 and est[1, 0] > 0   # the gauge
        err = min(np.abs(est - truth).max(), np.abs(est - truth * [1, -1]).max())
        assert err < 1e-6, solver.__name__


def test_mds_exact_on_complete_graph() -> None:
    rng = np.random.default_rng(0)
    p = rng.normal(size=(9, 2)) * 5
    iu = np.triu_indices(9, 1)
    e = np.stack(iu, 1)
    x = classical_mds(9, e, _dist(p, e))
    assert align_2d(x, p).errors_m.max() < 1e-9


def test_warm_lm_matches_scipy_optimum_with_noise_and_outliers() -> None:
    rng = np.random.default_rng(1)
    p, e = random_disk_framework(rng, 20)
    z = _dist(p, e) + rng.normal(0, 0.1, len(e))
    z[:3] += 1.5   # NLOS-like outliers: the Huber loss bounds their pull
    a = realize_scipy(20, e, z, 0.1, 0, 1, huber_m=0.2)
    b = realize(20, e, z, 0.1, 0, 1, huber_m=0.2, init_xy=apply_gauge(p, 0, 1))
    assert np.abs(a.positions_xy - b.positions_xy).max() < 1e-4
    # with 10% NLOS-like outliers the Huber loss beats plain least squares (on average)
    rms_h, rms_ls = [], []
    for _ in range(5):
        p, e = random_disk_framework(rng, 20, degree=10)
        z = _dist(p, e) + rng.normal(0, 0.1, len(e))
        z[rng.random(len(e)) < 0.1] += 1.5
        for huber, acc in ((0.2, rms_h), (1e6, rms_ls)):
            est = realize(20, e, z, 0.1, 0, 1, huber_m=huber, init_xy=apply_gauge(p, 0, 1))
            acc.append(np.sqrt(np.mean(align_2d(est.positions_xy, p).errors_m ** 2)))
    assert np.mean(rms_h) < 0.7 * np.mean(rms_ls)


def test_common_bias_self_calibration() -> None:
    rng = np.random.default_rng(2)
    p, e = random_disk_framework(rng, 10, degree=8)
    z = _dist(p, e) + 0.35 + rng.normal(0, 0.01, len(e))
    init = realize(10, e, z - 0.2, 0.01, 0, 1).positions_xy
    cal = calibrate_biases(10, e, z[None], 0.01, 0, 1, init_xy=init[None], mode="common")
    assert cal.common_m == pytest.approx(0.35, abs=0.02)
    assert align_2d(cal.positions_xy[0], p).errors_m.max() < 0.05
    # per-node offsets on top of the common one: observable from several epochs of a
    # moving team (the offsets stay, the geometry changes)
    n, k_snap = 6, 4
    e = np.stack(np.triu_indices(n, 1), 1)
    b = rng.uniform(-0.05, 0.05, n)
    ps = rng.uniform(0, 10, (k_snap, n, 2))
    zz = np.stack([_dist(q, e) + 0.3 + b[e[:, 0]] + b[e[:, 1]] + rng.normal(0, 0.002, len(e))
                   for q in ps])
    init = np.stack([realize(n, e, z - 0.3, 0.01, 0, 1).positions_xy for z in zz])
    cal2 = calibrate_biases(n, e, zz, 0.002, 0, 1, init_xy=init, mode="per_node",
                            prior_sigma_m=0.1)
    est = cal2.common_m + cal2.per_node_m[e[:, 0]] + cal2.per_node_m[e[:, 1]]
    assert np.abs(est - (0.3 + b[e[:, 0]] + b[e[:, 1]])).max() < 0.01


def test_per_edge_bias_calibration_from_a_moving_team() -> None:
    rng = np.random.default_rng(9)
    n, k_snap = 6, 8
    e = np.stack(np.triu_indices(n, 1), 1)
    b = rng.uniform(-0.08, 0.08, len(e))
    ps = rng.uniform(0, 10, (k_snap, n, 2))
    zz = np.stack([_dist(q, e) + 0.25 + b + rng.normal(0, 0.002, len(e)) for q in ps])
    init = np.stack([realize(n, e, z - 0.25, 0.01, 0, 1).positions_xy for z in zz])
    cal = calibrate_biases(n, e, zz, 0.002, 0, 1, init_xy=init, mode="per_edge",
                           prior_sigma_m=0.2)
    assert cal.per_edge_m is not None
    assert np.abs(cal.common_m + cal.per_edge_m - (0.25 + b)).max() < 0.01
    for k in range(k_snap):
        assert align_2d(cal.positions_xy[k], ps[k]).errors_m.max() < 0.02


def test_single_epoch_rmse_reaches_crlb() -> None:
    """Monte Carlo: sigma 0.1 m Gaussian ranges, rmse after rigid alignment ~ CRLB.

    (A smaller instance set than the benchmark, which runs N = 4..50.)"""
    rng = np.random.default_rng(7)
    sq_err, sq_crlb = [], []
    for n in (4, 8, 16):
        for _ in range(3):
            p, e = random_disk_framework(rng, n)
            d = _dist(p, e)
            sq_crlb.append(np.mean(crlb_anchor_free(p, e, np.full(len(e), 0.1)) ** 2))
            errs = []
            for _ in range(40):
                est = realize(n, e, d + rng.normal(0, 0.1, len(e)), 0.1, 0, 1, huber_m=0.3,
                              max_iterations=100)
                errs.append(np.mean(align_2d(est.positions_xy, p).errors_m ** 2))
            sq_err.append(np.mean(errs))
    ratio = np.sqrt(np.mean(sq_err) / np.mean(sq_crlb))
    assert 0.85 < ratio < 1.1


def test_same_result_from_same_inputs() -> None:
    rng = np.random.default_rng(3)
    p, e = random_disk_framework(rng, 12)
    z = _dist(p, e) + rng.normal(0, 0.1, len(e))
    a = realize(12, e, z, 0.1, 0, 1).positions_xy
    b = realize(12, e, z, 0.1, 0, 1).positions_xy
    assert np.array_equal(a, b)


def _knn_graph(rng: np.random.Generator, n: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    from scipy.spatial import cKDTree

    p = rng.uniform(0, np.sqrt(n) * 3, (n, 2))
    _, nb = cKDTree(p).query(p, k + 1)
    pairs = np.stack([np.repeat(np.arange(n), k), nb[:, 1:].reshape(-1)], 1)
    return p, np.unique(np.sort(pairs, axis=1), axis=0).astype(np.int64)


def test_banded_warm_update_recovers_exact_positions_and_finds_the_optimum() -> None:
    """N = 200 (the banded solve): noise-free ranges give the true positions in the gauge;
    with noise and outliers the result is a stationary point and a local minimum of the
    Huber objective (gradient written out here; random perturbations cost more)."""
    from covis.localization.realization import apply_gauge

    rng = np.random.default_rng(11)
    p, e = _knn_graph(rng, 200, 10)
    d = np.linalg.norm(p[e[:, 0]] - p[e[:, 1]], axis=1)
    start = p + rng.uniform(-0.05, 0.05, p.shape)
    exact = realize(200, e, d, 0.1, 0, 1, init_xy=start, tolerance_m=1e-10,
                    max_iterations=50)
    np.testing.assert_allclose(exact.positions_xy, apply_gauge(p, 0, 1), atol=1e-6)
    z = d + rng.normal(0, 0.1, len(e))
    z[::37] += 1.0   # outliers beyond the Huber threshold
    ours = realize(200, e, z, 0.1, 0, 1, init_xy=start, tolerance_m=1e-9, max_iterations=50)
    assert ours.converged
    c = 0.2 / 0.1

    def cost(x: np.ndarray) -> float:
        r = (np.linalg.norm(x[e[:, 0]] - x[e[:, 1]], axis=1) - z) / 0.1
        a = np.abs(r)
        return float(np.sum(np.where(a <= c, 0.5 * a * a, c * a - 0.5 * c * c)))

    x = ours.positions_xy
    diff = x[e[:, 0]] - x[e[:, 1]]
    dist = np.linalg.norm(diff, axis=1)
    psi = np.clip((dist - z) / 0.1, -c, c) / 0.1
    grad = np.zeros_like(x)
    np.add.at(grad, e[:, 0], psi[:, None] * diff / dist[:, None])
    np.add.at(grad, e[:, 1], -psi[:, None] * diff / dist[:, None])
    grad[0] = 0.0          # gauge: origin fixed,
    grad[1, 1] = 0.0       # axis node's y fixed
    assert np.max(np.abs(grad)) < 1e-3   # per metre; single terms are up to 200
    base = cost(x)
    for _ in range(5):
        step = rng.normal(0, 1e-3, x.shape)
        step[0] = 0.0
        step[1, 1] = 0.0
        assert cost(x + step) > base
