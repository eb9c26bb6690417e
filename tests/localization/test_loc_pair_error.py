"""Per-pair correlated range errors: the simulator's path Gauss-Markov mode (closed-form
statistics) and the tracker's per-pair error model (consistency against known truth)."""

from __future__ import annotations

import math

import numpy as np

from covis.localization.tracker import RangeSample, TrackerConfig, TrackerNode, track
from covis.sim.uwb_bag import driving_team, path_gauss_markov

NS = 1_000_000_000


def test_path_gauss_markov_closed_form() -> None:
    """Constant path steps: an AR(1) with phi = exp(-ds / length), variance sigma^2,
    lag-k correlation phi^k; no motion: the error stays at its first draw."""
    rng = np.random.default_rng(3)
    sigma, length, ds = 0.1, 1.0, 0.05
    phi = math.exp(-ds / length)
    e = np.concatenate([path_gauss_markov(rng, np.full(4000, ds), sigma, length)
                        for _ in range(25)]).reshape(25, 4000)
    assert abs(float(np.std(e)) / sigma - 1.0) < 0.1
    x = e - e.mean(axis=1, keepdims=True)
    for k in (1, 10, 40):
        rho = float(np.sum(x[:, :-k] * x[:, k:]) / np.sum(x[:, :-k] ** 2))
        assert abs(rho - phi**k) < 0.05, (k, rho, phi**k)
    still = path_gauss_markov(rng, np.zeros(50), sigma, length)
    assert np.all(still == still[0]) and still[0] != 0.0


def test_driving_team_correlated_mode_parked_pair_constant() -> None:
    """In the correlated mode a pair of parked nodes (1 and 5) keeps a constant error
    (its spread is the white sigma), a pair of driving nodes (2 and 3) does not."""
    rng = np.random.default_rng(1)
    team = driving_team(rng, duration_s=30.0, nlos_rate=0.0, pair_error_sigma_m=0.1,
                        pair_error_length_m=1.0)

    def residual(a: str, b: str) -> np.ndarray:
        rows = [r for r in team.ranges if (r[1], r[2]) == (a, b)]
        t = np.array([r[0] for r in rows]) / NS
        pa = np.stack([np.interp(t, team.truth_t_ns / NS, team.antenna_xy(a)[:, k])
                       for k in range(2)], axis=1)
        pb = np.stack([np.interp(t, team.truth_t_ns / NS, team.antenna_xy(b)[:, k])
                       for k in range(2)], axis=1)
        return np.array([r[3] for r in rows]) - np.linalg.norm(pa - pb, axis=1)

    assert float(np.std(residual("1", "5"))) < 1.3 * team.sigma_m
    drive = residual("2", "3")[(np.arange(len(residual("2", "3"))) / 7.0) > 5.0]
    assert float(np.std(drive)) > 2.0 * team.sigma_m


def _nees(cfg: TrackerConfig, seeds: range) -> float:
    """Mean NEES (2 DOF) of a parked tag among four anchors whose ranges carry constant
    per-pair offsets N(0, 0.1 m) and white noise 0.02 m at 40 Hz per pair, 8 s."""
    anchors = {"A": (0.0, 0.0, 0.0), "B": (8.0, 0.0, 0.0), "C": (0.0, 8.0, 0.0),
               "D": (8.0, 8.0, 0.0)}
    tag = np.array([2.5, 3.0])
    out = []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        off = {a: float(rng.normal(0.0, 0.1)) for a in anchors}
        rows = []
        for a, p in anchors.items():
            t = np.arange(rng.uniform(0, 0.025), 8.0, 0.025)
            d = float(np.linalg.norm(tag - np.array(p[:2])))
            z = d + off[a] + rng.normal(0.0, 0.02, len(t))
            rows += [RangeSample(round(s * NS), a, "T", float(v)) for s, v in zip(t, z,
                                                                                  strict=True)]
        rows.sort(key=lambda r: r.t_ns)
        nodes = [TrackerNode(k, v, 0.001) for k, v in anchors.items()] + [TrackerNode("T")]
        est = track(nodes, rows, NS // 10, config=cfg)[-1]
        err = est.positions_xy["T"] - tag
        s = est.sigma_xy_m["T"]
        out.append(float(np.sum((err / s) ** 2)))
    return float(np.mean(out))


def test_pair_error_model_makes_a_parked_tag_consistent() -> None:
    """White-noise model: the 0.1 m per-pair offsets average out in its covariance
    (NEES far above 2); with the per-pair error model of the offsets' sigma (a parked
    pair's information bounded by 1 / sigma^2) the tag's reported sigma covers its error
    (mean NEES near 2, the chi-square(2) mean; measured 3.3 over these 12 seeds)."""
    base = dict(bias="none", motion="static", range_sigma_m=0.02, range_sigma_min_m=0.02,
                adapt_sigma=False)
    seeds = range(12)
    white = _nees(TrackerConfig(**base), seeds)
    pair = _nees(TrackerConfig(**base, pair_error_sigma_m=0.1), seeds)
    assert white > 20.0
    assert 0.5 < pair < 5.0
