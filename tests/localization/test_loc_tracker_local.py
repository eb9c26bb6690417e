"""The tracker's local (Schmidt) update and its caches, against closed forms."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from covis.localization.tracker import RangeTracker, TrackerConfig, TrackerNode, _group_medians
from covis.localization.tracker_health import (
    WindowGraphCache,
    median_nis_limit,
    median_nis_limits,
    window_graph_state,
)

NS = 1_000_000_000


def _placed_tracker(n: int, rng: np.random.Generator, motion: str) -> RangeTracker:
    """A local-update tracker with every node placed at random and a random SPD covariance
    over its active states (positions, velocities when driving, the common bias)."""
    tr = RangeTracker([TrackerNode(str(i)) for i in range(n)],
                      TrackerConfig(local_update_above_nodes=2, motion=motion,  # type: ignore[arg-type]
                                    adapt_sigma=False, range_sigma_m=0.1))
    assert tr.local_update
    tr.placed[:] = True
    tr.t_ns = 10 * NS
    tr.x[tr.pos_idx] = rng.uniform(0.0, 10.0, (n, 2))
    act = tr._active_idx()
    if motion == "moving":
        tr.x[tr.vel_idx] = rng.normal(0.0, 0.3, (n, 2))
    tr.x[tr.bias_idx] = 0.1
    A = rng.normal(size=(len(act), len(act)))
    C = A @ A.T / len(act) + np.eye(len(act))
    tr.P[np.ix_(act, act)] = 0.05 * (C + C.T)
    return tr


def _closed_form(tr: RangeTracker, t_ns: np.ndarray, ia: np.ndarray, ib: np.ndarray,
                 z: np.ndarray, x: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                       np.ndarray]:
    """H (range Jacobian: +-u on the positions, +-u tau on driving velocities, 1 on the
    bias), the innovation and R, written out directly in the original state layout."""
    tau = (t_ns - tr.t_ns) / NS  # type: ignore[operator]
    H = np.zeros((len(z), len(x)))
    nu = np.zeros(len(z))
    for k, (i, j) in enumerate(zip(ia, ib, strict=True)):
        pi, pj = x[2 * i * 2:2 * i * 2 + 2], x[2 * j * 2:2 * j * 2 + 2]
        vi, vj = x[4 * i + 2:4 * i + 4], x[4 * j + 2:4 * j + 4]
        moving = tr.cfg.motion == "moving"
        d_xy = (pi + moving * vi * tau[k]) - (pj + moving * vj * tau[k])
        d = float(np.linalg.norm(d_xy))
        u = d_xy / d
        H[k, 4 * i:4 * i + 2] += u
        H[k, 4 * j:4 * j + 2] -= u
        if moving:
            H[k, 4 * i + 2:4 * i + 4] += u * tau[k]
            H[k, 4 * j + 2:4 * j + 4] -= u * tau[k]
        H[k, -1] = 1.0
        nu[k] = z[k] - d - x[-1]
    return H, nu, np.full(len(z), tr.sigma_m**2)


@pytest.mark.parametrize("motion", ["static", "moving"])
def test_schmidt_chunk_is_the_joseph_form_of_its_gain(motion: str) -> None:
    """One chunk of a local update on a 30-node team (ranges on the pairs of a 6-node
    cluster, the window's range graph a path through the team and the cluster): the states U whose variance changes hold
    every touched state; the new
    covariance is the Joseph form (I - K H) P (I - K H)^T + K R K^T of the gain
    K_U = P_U. H^T S^-1, K = 0 elsewhere (the Schmidt-Kalman update, written out on the
    full matrix in the original layout), and the state moves by K nu; the covariance of
    the other states is unchanged."""
    rng = np.random.default_rng(4)
    n = 30
    tr = _placed_tracker(n, rng, motion)
    x0_orig, P0_orig = tr.x.copy(), tr.P.copy()
    # the window's graph (the graph order of the update): a path through the team and
    # the cluster's pairs; the cluster skips node 3 (inside its run of states)
    pairs = np.array(list(itertools.combinations([0, 1, 2, 4, 5, 6], 2)))
    window = np.unique(np.r_[pairs[:, 0] * n + pairs[:, 1], np.arange(n - 1) * n + np.arange(1, n)])
    tr._pair_log.append((np.full(len(window), tr.t_ns), window))
    ia, ib = pairs[:, 0], pairs[:, 1]
    t = tr.t_ns - rng.integers(0, NS // 20, len(pairs))  # type: ignore[operator]
    H, nu0, R = _closed_form(tr, t, ia, ib, np.zeros(len(pairs)), x0_orig, P0_orig)
    z = -nu0 + rng.normal(0.0, 0.05, len(pairs))     # ranges near their prediction
    H, nu, R = _closed_form(tr, t, ia, ib, z, x0_orig, P0_orig)
    tr._update(t, ia, ib, z)
    # back to the original layout through the index arrays
    old = np.concatenate([tr.pos_idx, tr.vel_idx], axis=1).ravel()
    orig = np.r_[old, tr.bias_idx]
    x1 = tr.x[orig]
    P1 = tr.P[np.ix_(orig, orig)]
    moved = np.flatnonzero(np.diag(P1) != np.diag(P0_orig))   # U: their variance drops
    touched = np.flatnonzero(np.any(H != 0.0, axis=0))
    assert set(touched) <= set(moved)
    S = H @ P0_orig @ H.T + np.diag(R)
    K = np.zeros((len(x1), len(z)))
    K[moved] = (P0_orig @ H.T @ np.linalg.inv(S))[moved]
    I_KH = np.eye(len(x1)) - K @ H
    expected = I_KH @ P0_orig @ I_KH.T + K @ np.diag(R) @ K.T
    assert np.allclose(P1, expected, rtol=0, atol=1e-12)
    assert np.array_equal(P1, P1.T)
    assert np.allclose(x1, x0_orig + K @ nu, rtol=0, atol=1e-12)
    rest = np.setdiff1d(np.arange(len(x1)), moved)
    assert np.array_equal(P1[np.ix_(rest, rest)], P0_orig[np.ix_(rest, rest)])
    assert len(rest) > 0.5 * len(x1)    # a local update: most states left as they are


def test_schmidt_update_of_every_state_is_the_kalman_update() -> None:
    """When the chunk touches every node, the local update is the Kalman update."""
    rng = np.random.default_rng(5)
    n = 5
    tr = _placed_tracker(n, rng, "moving")
    x0, P0 = tr.x.copy(), tr.P.copy()
    pairs = np.array(list(itertools.combinations(range(n), 2)))
    t = np.full(len(pairs), tr.t_ns)
    _, nu0, _ = _closed_form(tr, t, pairs[:, 0], pairs[:, 1], np.zeros(len(pairs)), x0, P0)
    z = -nu0 + rng.normal(0.0, 0.05, len(pairs))
    H, nu, R = _closed_form(tr, t, pairs[:, 0], pairs[:, 1], z, x0, P0)
    tr._update(t, pairs[:, 0], pairs[:, 1], z)
    orig = np.r_[np.concatenate([tr.pos_idx, tr.vel_idx], axis=1).ravel(), tr.bias_idx]
    K = P0 @ H.T @ np.linalg.inv(H @ P0 @ H.T + np.diag(R))
    assert np.allclose(tr.P[np.ix_(orig, orig)], P0 - K @ H @ P0, rtol=0, atol=1e-12)
    assert np.allclose(tr.x[orig], x0 + K @ nu, rtol=0, atol=1e-12)


def test_lay_out_permutes_the_state_consistently() -> None:
    """A new graph order re-lays the state out; read through the index arrays, the
    state and covariance are unchanged, the active states (positions, driving nodes'
    velocities, bias) lead, node by node in rank order."""
    rng = np.random.default_rng(8)
    n = 12
    tr = _placed_tracker(n, rng, "moving")
    tr.moving[[2, 5]] = False
    idx = np.r_[np.concatenate([tr.pos_idx, tr.vel_idx], axis=1).ravel(), tr.bias_idx]
    x0, P0 = tr.x[idx].copy(), tr.P[np.ix_(idx, idx)].copy()
    tr._rank = rng.permutation(n)
    tr._lay_out()
    idx = np.r_[np.concatenate([tr.pos_idx, tr.vel_idx], axis=1).ravel(), tr.bias_idx]
    assert np.array_equal(tr.x[idx], x0)
    assert np.array_equal(tr.P[np.ix_(idx, idx)], P0)
    na = tr._n_layout_active
    assert na == 2 * n + 2 * (n - 2) + 1
    assert sorted(tr._active_idx().tolist()) == list(range(na))
    first = np.argsort(tr.pos_idx[:, 0])
    assert np.array_equal(tr._rank[first], np.arange(n))


def test_window_graph_cache_agrees_with_the_direct_answer() -> None:
    """The memoized (and monotone-shortcut) health graph state equals the direct pebble
    game answer on a sequence of growing and shrinking random graphs, with and without
    anchors."""
    rng = np.random.default_rng(9)
    n = 9
    all_pairs = np.array(list(itertools.combinations(range(n), 2)))
    for anchors in ([], [0, 1, 2], [0, 4]):
        cache = WindowGraphCache(n, anchors)
        keep = rng.random(len(all_pairs)) < 0.3
        for _ in range(20):
            flip = rng.integers(0, len(all_pairs), 3)
            keep[flip] = rng.random(3) < 0.7       # mostly growing, sometimes shrinking
            e = all_pairs[keep][rng.permutation(int(keep.sum()))]
            for collinear in (False, True):
                assert cache.state(e, collinear) == window_graph_state(n, e, anchors,
                                                                       collinear)
                assert cache.state(e[:, ::-1], collinear, list_flips=False)[0] == \
                    window_graph_state(n, e, anchors, collinear, list_flips=False)[0]


def test_group_medians_and_vectorized_nis_limits() -> None:
    rng = np.random.default_rng(10)
    groups = [rng.normal(size=int(k)).tolist() for k in rng.integers(1, 30, 50)]
    assert np.array_equal(_group_medians(groups), [np.median(g) for g in groups])
    counts = np.array([1, 5, 6, 40, 41, 300])
    assert np.allclose(median_nis_limits(counts, 1e-3),
                       [median_nis_limit(int(c), 1e-3) for c in counts], rtol=1e-12)
