"""The one weighted 2D rigid alignment: exact recovery, brute force, weights, batches."""

from __future__ import annotations

import numpy as np
import pytest

from covis.localization.rigid_alignment import rotation_2d, weighted_kabsch_2d


def _svd_procrustes(a: np.ndarray, b: np.ndarray, w: np.ndarray, reflection: bool
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Textbook weighted Umeyama (SVD of the weighted cross-covariance), for comparison."""
    ma = (w[:, None] * a).sum(0) / w.sum()
    mb = (w[:, None] * b).sum(0) / w.sum()
    h = ((a - ma) * w[:, None]).T @ (b - mb)
    u, _, vt = np.linalg.svd(h)
    d = np.eye(2)
    if not reflection and np.linalg.det(vt.T @ u.T) < 0:
        d[1, 1] = -1.0
    r = vt.T @ d @ u.T
    return r, mb - r @ ma


def test_noise_free_rigid_motion_is_recovered_exactly() -> None:
    rng = np.random.default_rng(0)
    a = rng.uniform(-5, 5, (7, 2))
    r_true = rotation_2d(2.3)
    b = a @ r_true.T + np.array([1.5, -4.0])
    fit = weighted_kabsch_2d(a, b)
    np.testing.assert_allclose(fit.rotation, r_true, atol=1e-12)
    np.testing.assert_allclose(fit.translation, [1.5, -4.0], atol=1e-12)
    assert fit.errors_m.max() < 1e-12 and not fit.reflected
    assert float(fit.angle_rad) == pytest.approx(2.3)
    # a mirrored copy: found only when reflection is allowed
    bm = (a * [1.0, -1.0]) @ r_true.T
    assert weighted_kabsch_2d(a, bm, allow_reflection=True).errors_m.max() < 1e-12
    assert bool(weighted_kabsch_2d(a, bm, allow_reflection=True).reflected)
    assert weighted_kabsch_2d(a, bm).errors_m.max() > 0.1


@pytest.mark.parametrize("reflection", [False, True])
def test_weighted_matches_svd_umeyama_and_a_brute_force_angle_scan(reflection: bool) -> None:
    rng = np.random.default_rng(1)
    for _ in range(10):
        a = rng.normal(size=(6, 2)) * 3
        b = rng.normal(size=(6, 2)) * 3          # unrelated: a genuine least-squares fit
        w = rng.uniform(0.1, 2.0, 6)
        fit = weighted_kabsch_2d(a, b, w, allow_reflection=reflection)
        r, t = _svd_procrustes(a, b, w, reflection)
        np.testing.assert_allclose(fit.rotation, r, atol=1e-10)
        np.testing.assert_allclose(fit.translation, t, atol=1e-10)
        # no angle (and mirror) on a fine grid does better
        best = np.inf
        th = np.linspace(-np.pi, np.pi, 3601)
        rr = rotation_2d(th)                                     # (K, 2, 2)
        for m in ((1.0, -1.0) if reflection else (1.0,)):
            am = a * [1.0, m]
            ma = (w[:, None] * am).sum(0) / w.sum()
            mb = (w[:, None] * b).sum(0) / w.sum()
            res = np.einsum("kij,nj->kni", rr, am - ma) - (b - mb)
            best = min(best, float(np.min(np.sum(w * np.sum(res**2, -1), -1))))
        assert float(fit.sse) <= best + 1e-9
        res = a @ fit.rotation.T + fit.translation - b
        assert float(fit.sse) == pytest.approx(float(np.sum(w * np.sum(res**2, 1))))


def test_zero_weight_points_do_not_matter_and_batches_equal_loops() -> None:
    rng = np.random.default_rng(2)
    a = rng.normal(size=(5, 8, 2))
    b = rng.normal(size=(5, 8, 2))
    w = (rng.uniform(size=(5, 8)) > 0.3).astype(float)
    w[:, :3] = 1.0
    refl = np.array([True, False, True, False, True])
    batch = weighted_kabsch_2d(a, b, w, allow_reflection=refl)
    for k in range(5):
        keep = w[k] > 0
        one = weighted_kabsch_2d(a[k][keep], b[k][keep], allow_reflection=bool(refl[k]))
        np.testing.assert_allclose(batch.rotation[k], one.rotation, atol=1e-12)
        np.testing.assert_allclose(batch.translation[k], one.translation, atol=1e-12)
        assert bool(batch.reflected[k]) == bool(one.reflected)
        assert not (batch.reflected[k] and not refl[k])
    np.testing.assert_allclose(batch.apply(a) - b, batch.residuals_m, atol=1e-12)


def test_shape_errors() -> None:
    with pytest.raises(ValueError):
        weighted_kabsch_2d(np.zeros((3, 2)), np.zeros((4, 2)))
    with pytest.raises(ValueError):
        weighted_kabsch_2d(np.zeros((3, 2)), np.zeros((3, 2)), np.ones(4))
