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


@pytest.mark.parametrize("motion", ["static", "moving"])
def test_dense_chunk_is_the_kalman_update(motion: str) -> None:
    """The dense update (H P and H P H^T by the compiled sparse kernels) of one chunk of
    all-pairs ranges of a 7-node team is the Kalman update P - K H P, x + K nu written
    out on the full matrix (parked velocities: not active, no H entries)."""
    rng = np.random.default_rng(11)
    n = 7
    tr = _placed_tracker(n, rng, motion)
    tr.local_update = False
    x0, P0 = tr.x.copy(), tr.P.copy()
    pairs = np.array(list(itertools.combinations(range(n), 2)))
    t = tr.t_ns - rng.integers(0, NS // 20, len(pairs))  # type: ignore[operator]
    _, nu0, _ = _closed_form(tr, t, pairs[:, 0], pairs[:, 1], np.zeros(len(pairs)), x0, P0)
    z = -nu0 + rng.normal(0.0, 0.05, len(pairs))
    H, nu, R = _closed_form(tr, t, pairs[:, 0], pairs[:, 1], z, x0, P0)
    tr._update(t, pairs[:, 0], pairs[:, 1], z)
    K = P0 @ H.T @ np.linalg.inv(H @ P0 @ H.T + np.diag(R))
    assert np.allclose(tr.P, P0 - K @ H @ P0, rtol=0, atol=1e-12)
    assert np.allclose(tr.x, x0 + K @ nu, rtol=0, atol=1e-12)


def test_window_pairs_and_range_log_caches_match_the_ranges() -> None:
    """The cached window pairs and innovation log, read at moving horizons while ranges
    keep coming, are the pairs / stamps of the ranges themselves (counted directly)."""
    from covis.localization.tracker import RangeSample

    rng = np.random.default_rng(12)
    n = 9
    tr = RangeTracker([TrackerNode(str(i)) for i in range(n)], TrackerConfig(init_s=0.2))
    sent: list[RangeSample] = []
    p = rng.uniform(0.0, 8.0, (n, 2))
    for step in range(1, 41):
        t1 = step * NS // 10
        batch = []
        for _ in range(12):
            a, b = rng.choice(n, 2, replace=False)
            batch.append(RangeSample(int(t1 - rng.integers(1, NS // 10)), str(a), str(b),
                                     float(np.linalg.norm(p[a] - p[b]) + rng.normal(0, 0.05))))
        batch.sort(key=lambda r: r.t_ns)
        tr.add_ranges(batch)
        sent += batch
        est = tr.estimate(t1)
        horizon = t1 - int(tr.cfg.window_s * NS)
        expected = sorted({(min(int(r.a), int(r.b)), max(int(r.a), int(r.b)))
                           for r in sent if r.t_ns >= horizon})
        assert tr.window_pairs() == expected
        assert tr.window_pairs() == expected       # (the memo's second read)
        assert est.window_pairs == len(expected)
        _, cnt = tr._window_pairs()
        counts = {k: 0 for k in expected}
        for r in sent:
            if r.t_ns >= horizon:
                counts[(min(int(r.a), int(r.b)), max(int(r.a), int(r.b)))] += 1
        assert cnt.tolist() == [counts[k] for k in expected]
        if tr.t_ns is not None and step > 5:
            t_log = tr._log.since(horizon)[0]
            direct = np.concatenate(tr._log.t_ns)
            assert np.array_equal(t_log, direct[direct >= horizon])
            assert np.array_equal(tr._log.since(horizon)[0], t_log)


def test_health_record_edges_match_the_pair_sets() -> None:
    """The localizer's health record (edges built with arrays) against the same library
    quantities on the edges built the slow way (sets of window and anchor pairs, sorted,
    relabelled through a dict), every epoch of a synthetic 3-anchor, 10-node recording."""
    from covis.graph.health import HealthAnalyzer
    from covis.graph.measurements import RangeMeasurement
    from covis.localization.tracker_localizer import TrackerLocalizer
    from covis.localization.types import LocalizationEpoch

    rng = np.random.default_rng(13)
    n = 10
    p = rng.uniform(0.0, 10.0, (n, 2))
    nodes = [TrackerNode(str(i), position_xyz=(p[i, 0], p[i, 1], 0.0)) if i < 3
             else TrackerNode(str(i)) for i in range(n)]
    loc = TrackerLocalizer(nodes, TrackerConfig(init_s=0.3))
    ref = HealthAnalyzer()
    with_crlb = 0
    for step in range(1, 31):
        t1 = step * NS // 10
        ranges = []
        for a, b in itertools.combinations(range(n), 2):
            if rng.uniform() < 0.4:
                ranges.append(RangeMeasurement(str(a), str(b), float(
                    np.linalg.norm(p[a] - p[b]) + rng.normal(0, 0.05)),
                    t_ns=int(t1 - rng.integers(1, NS // 10))))
        res = loc.step(LocalizationEpoch(t_s=t1 / NS, ranges=tuple(ranges), t_ns=t1))
        keys = set(loc.tracker.window_pairs()) | {(0, 1), (0, 2), (1, 2)}
        used = sorted({i for k in keys for i in k})
        sub = {v: r for r, v in enumerate(used)}
        edges = np.array([[sub[i], sub[j]] for i, j in sorted(keys)]).reshape(-1, 2)
        h = res.health
        assert (h.n_nodes, h.n_edges) == (len(used), len(edges))
        assert h.connected == ref.is_connected(len(used), edges)
        assert h.algebraic_connectivity == ref.algebraic_connectivity(len(used), edges)
        if res.positions_xy:
            pos = np.stack([res.positions_xy[str(i)] for i in used])
            assert h.rigidity_eigenvalue == ref.rigidity_eigenvalue(pos, edges)
            if h.crlb_rmse_m is not None:
                per = ref.crlb_anchor_free(pos, edges, np.full(len(edges), res.sigma_measured_m))
                assert h.crlb_rmse_m == float(np.sqrt(np.mean(per**2)))
                with_crlb += 1
    assert with_crlb >= 20
