"""Range tracker on synthetic data with known truth (closed forms, generator truth)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from covis.errors import LocalizationError
from covis.evaluation import align_2d
from covis.localization.tracker import (
    RangeSample,
    RangeTracker,
    TrackerConfig,
    TrackerNode,
    TrackerState,
    track,
)
from covis.localization.tracker_health import (
    flippable_nodes,
    median_nis_limit,
    window_graph_state,
)
from covis.localization.tracker_init import multilaterate
from covis.sim.uwb_bag import static_layout

NS = 1_000_000_000


def _ranges(positions: dict[str, np.ndarray], pairs: list[tuple[str, str]], t_s: np.ndarray,
            noise: np.ndarray | None = None, lever: dict[str, np.ndarray] | None = None,
            yaw: dict[str, np.ndarray] | None = None) -> list[RangeSample]:
    """Exact ranges between antenna points at every stamp (one pair per stamp, cycling)."""
    out = []
    for k, t in enumerate(t_s):
        a, b = pairs[k % len(pairs)]
        pa, pb = positions[a][k].copy(), positions[b][k].copy()
        for n, p in ((a, pa), (b, pb)):
            if lever is not None and n in lever:
                c, s = math.cos(yaw[n][k]), math.sin(yaw[n][k])  # type: ignore[index]
                p += np.array([c * lever[n][0] - s * lever[n][1],
                               s * lever[n][0] + c * lever[n][1]])
        r = float(np.linalg.norm(pa - pb)) + (0.0 if noise is None else float(noise[k]))
        out.append(RangeSample(round(t * NS), a, b, r))
    return out


def test_exact_recovery_noise_free_static() -> None:
    """Noise-free all-pairs ranges: the layout is recovered to < 1 mm (up to a motion)."""
    rng = np.random.default_rng(0)
    team = static_layout(rng, 7, duration_s=6.0, sigma_m=0.0)
    names = [str(i) for i in range(7)]
    cfg = TrackerConfig(range_sigma_m=0.01, range_sigma_min_m=0.005, bias="none")
    est = track([TrackerNode(n) for n in names], [RangeSample(*r) for r in team.ranges],
                NS // 10, config=cfg)
    last = est[-1]
    assert last.state is TrackerState.LOCALIZED
    p = np.stack([team.truth_xy_yaw[n][0, :2] for n in names])
    err = align_2d(np.stack([last.positions_xy[n] for n in names]), p).errors_m
    assert err.max() < 1e-3
    assert all(last.frame[n] == "antenna" for n in names)


def test_anchored_tag_moving_exact_in_anchor_frame() -> None:
    """Three anchors, one tag driving a straight line at 0.35 m/s: exact ranges give the
    tag's truth in the anchor frame (no alignment), each range at its own stamp."""
    anchors = {"A": (0.0, 0.0, 0.0), "B": (8.0, 0.0, 0.0), "C": (0.0, 8.0, 0.0)}
    t = np.arange(0.0, 20.0, 1.0 / 60.0)          # one range every 1/60 s, pairs cycling
    tag = np.stack([2.0 + 0.35 * t, 3.0 + 0.1 * t], axis=1)
    pos = {k: np.tile(np.array(v[:2]), (len(t), 1)) for k, v in anchors.items()}
    pos["T"] = tag
    ranges = _ranges(pos, [("A", "T"), ("B", "T"), ("C", "T")], t)
    nodes = [TrackerNode(k, v, 0.001) for k, v in anchors.items()] + [TrackerNode("T")]
    est = track(nodes, ranges, NS // 10, config=TrackerConfig(bias="none",
                                                             range_sigma_min_m=0.005,
                                                             range_sigma_m=0.01))
    errs = [float(np.linalg.norm(e.positions_xy["T"] - [2.0 + 0.35 * e.t_ns / NS,
                                                          3.0 + 0.1 * e.t_ns / NS]))
            for e in est if e.positions_xy and e.t_ns > 5 * NS]
    assert max(errs) < 0.01
    assert est[-1].moving["T"]
    assert est[-1].state is TrackerState.LOCALIZED


def test_slow_driving_tag_is_not_parked_and_a_parked_one_is() -> None:
    """Four anchors, a tag parked 4 s, driving 0.2 m/s for 12 s, parked 6 s (sigma 0.1 m
    ranges at 40 Hz per pair): while driving the tag stays in the driving model (a
    jitter allowance of twice the range sigma, 0.2-0.3 m per 1.5 s, parked it at 0.2 m/s
    and let its estimate lag by 0.3 m); parked again, it parks."""
    anchors = {"A": (0.0, 0.0, 0.0), "B": (8.0, 0.0, 0.0), "C": (0.0, 8.0, 0.0),
               "D": (8.0, 8.0, 0.0)}
    t = np.arange(0.0, 22.0, 1.0 / 160.0)
    s_m = 0.2 * np.clip(t - 4.0, 0.0, 12.0)
    pos = {k: np.tile(np.array(v[:2]), (len(t), 1)) for k, v in anchors.items()}
    pos["T"] = np.stack([2.0 + s_m, 3.0 + 0.0 * t], axis=1)
    noise = np.random.default_rng(5).normal(0.0, 0.1, len(t))
    ranges = _ranges(pos, [(a, "T") for a in anchors], t, noise=noise)
    nodes = [TrackerNode(k, v, 0.001) for k, v in anchors.items()] + [TrackerNode("T")]
    est = track(nodes, ranges, NS // 10, config=TrackerConfig(bias="none"))
    driving = [e for e in est if 7 * NS <= e.t_ns <= 16 * NS]
    assert np.mean([e.moving["T"] for e in driving]) >= 0.9
    err = [abs(e.positions_xy["T"][0] - (2.0 + 0.2 * min(max(e.t_ns / NS - 4.0, 0.0), 12.0)))
           for e in driving]
    assert float(np.sqrt(np.mean(np.square(err)))) < 0.08
    assert not est[-1].moving["T"]


_DRIVES = [(4.0, 8.0, 0.15), (11.0, 14.0, 0.25)]


def _slow_drive_with_stops() -> tuple[list[TrackerNode], list[RangeSample], np.ndarray,
                                      np.ndarray]:
    """Four anchors and a tag parked 4 s, driving 0.15 m/s for 4 s (turning), parked 3 s,
    driving 0.25 m/s for 3 s, parked 3 s (sigma 0.1 m ranges at 40 Hz per anchor): the
    nodes, the ranges, the generator's stamps and tag positions."""
    anchors = {"A": (0.0, 0.0, 0.0), "B": (8.0, 0.0, 0.0), "C": (0.0, 8.0, 0.0),
               "D": (8.0, 8.0, 0.0)}
    dt = 1.0 / 160.0
    t = np.arange(0.0, 17.0, dt)
    speed = np.zeros_like(t)
    for a, b, v in _DRIVES:
        speed[(t >= a) & (t < b)] = v
    yaw = 0.25 * np.cumsum(speed) * dt
    step = np.stack([np.cos(yaw), np.sin(yaw)], axis=1) * (speed * dt)[:, None]
    tag = np.array([2.0, 2.5]) + np.vstack([[0.0, 0.0], np.cumsum(step[:-1], axis=0)])
    pos = {k: np.tile(np.array(v[:2]), (len(t), 1)) for k, v in anchors.items()}
    pos["T"] = tag
    noise = np.random.default_rng(11).normal(0.0, 0.1, len(t))
    ranges = _ranges(pos, [(a, "T") for a in anchors], t, noise=noise)
    nodes = [TrackerNode(k, v, 0.001) for k, v in anchors.items()] + [TrackerNode("T")]
    return nodes, ranges, t, tag


def test_slow_drive_with_stops_switches_within_a_second() -> None:
    """The slow drive with stops (:func:`_slow_drive_with_stops`): each restart switches
    to the driving model within 1.0 s (the displacement allowance took 1.5-1.9 s, 0.3 m
    behind), the tag is never parked mid-drive, it parks within 2 s of each stop, and the
    errors against the generator's truth are those of the driving model while it drives
    (0.04 m) and of the parked model while parked."""
    nodes, ranges, t, tag = _slow_drive_with_stops()
    est = [e for e in track(nodes, ranges, NS // 10, config=TrackerConfig(bias="none"))
           if e.positions_xy]
    te = np.array([e.t_ns / NS for e in est])
    moving = np.array([e.moving["T"] for e in est])
    truth = np.stack([np.interp(te, t, tag[:, 0]), np.interp(te, t, tag[:, 1])], axis=1)
    err = np.hypot(*(np.stack([e.positions_xy["T"] for e in est]) - truth).T)
    driving = np.zeros(len(te), dtype=bool)
    for a, b, _ in _DRIVES:
        w = (te >= a) & (te < b)
        first = te[w & moving]
        assert len(first) and first[0] - a <= 1.0
        assert moving[w & (te >= first[0])].all()       # not parked mid-drive
        assert not moving[(te >= b + 2.0) & (te < b + 3.0)].any()
        driving |= w & (te >= a + 1.0)
    assert float(np.sqrt(np.mean(err[driving] ** 2))) < 0.06
    parked = ~moving & (te > 2.0)
    assert float(np.sqrt(np.mean(err[parked] ** 2))) < 0.04


def _velocity_fit_reference(tr: RangeTracker, cand: np.ndarray, t: np.ndarray,
                            ia: np.ndarray, ib: np.ndarray, z: np.ndarray
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The motion switch's velocity fit written plainly (full 4x4 normal matrices summed
    range by range, numpy's condition number, solve and inverse): three Huber
    Gauss-Newton steps of p + v tau per candidate node, the other ends where the tracker
    puts them (``_other_ends``)."""
    n = len(tr.nodes)
    assert tr.t_ns is not None
    keep = cand[np.concatenate([ia, ib])]
    node = np.concatenate([ia, ib])[keep]
    other = np.concatenate([ib, ia])[keep]
    tau = (np.concatenate([t, t])[keep] - tr.t_ns) / NS
    r = np.concatenate([z, z])[keep] - tr._bias_of(node, other)
    ok = cand & (np.bincount(node, minlength=n) >= 6)
    q = np.stack(tr._other_ends(other, np.concatenate([t, t])[keep]), axis=1)
    dz = tr._antenna_z(node) - tr._antenna_z(other)
    theta = np.zeros((n, 4))
    theta[:, :2] = tr._antenna_xy(np.arange(n), np.zeros(n))
    moving = (tr.vel_idx[:, 0] >= 0) & tr.moving
    theta[moving, 2:] = tr.x[tr.vel_idx[moving]]
    sigma = tr.cfg.range_sigma_m
    A = np.zeros((n, 4, 4))
    for _ in range(3):
        dxy = theta[node, :2] + theta[node, 2:] * tau[:, None] - q
        d = np.maximum(np.sqrt(np.sum(dxy**2, axis=1) + dz**2), 1e-6)
        J = np.concatenate([dxy / d[:, None], dxy / d[:, None] * tau[:, None]], axis=1)
        res = r - d
        w = np.minimum(1.0, 2.0 * sigma / np.maximum(np.abs(res), 1e-12)) / sigma**2
        A = np.zeros((n, 4, 4))
        np.add.at(A, node, w[:, None, None] * J[:, :, None] * J[:, None, :])
        g = np.zeros((n, 4))
        np.add.at(g, node, w[:, None] * J * res[:, None])
        A_reg = A + np.eye(4) * 1e-9
        ok &= np.linalg.cond(A_reg) < 1e12
        if ok.any():
            theta[ok] += np.linalg.solve(A_reg[ok], g[ok][:, :, None])[:, :, 0]
    v = np.where(ok[:, None], theta[:, 2:], 0.0)
    cov = np.tile(np.eye(2) * 1e6, (n, 1, 1))
    if ok.any():
        cov[ok] = np.linalg.inv(A[ok] + np.eye(4) * 1e-9)[:, 2:, 2:]
    return v, cov, ok


def test_velocity_fits_and_switch_decisions_equal_the_plain_fit(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The compiled velocity fit of the motion switch against the plain numpy fit
    (:func:`_velocity_fit_reference`) at every call on the slow drive with stops (one
    tag, four anchors) and a 6-node anchor-free team (common offset, 6 s of the synthetic
    case-4 driving team: several nodes fitted at once, parked and driving): the same
    valid fits, velocities and covariances to 1e-9, and then the same parked/driving
    decisions at every epoch when the tracker runs on the plain fit."""
    from covis.sim.uwb_bag import driving_team

    fast = RangeTracker._velocity_fit
    calls = []

    def both(self: RangeTracker, *args: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        v, cov, ok = fast(self, *args)
        v_ref, cov_ref, ok_ref = _velocity_fit_reference(self, *args)
        calls.append(int(ok.sum()))
        assert np.array_equal(ok, ok_ref)
        np.testing.assert_allclose(v[ok], v_ref[ok], atol=1e-9)
        np.testing.assert_allclose(cov[ok], cov_ref[ok], rtol=1e-9, atol=1e-15)
        return v, cov, ok

    team = driving_team(np.random.default_rng(3), duration_s=12.0, park_s=4.0)
    names = sorted(team.truth_xy_yaw)[:6]
    team_ranges = [RangeSample(*r) for r in team.ranges if r[1] in names and r[2] in names]
    nodes, ranges, _, _ = _slow_drive_with_stops()
    cases = [(nodes, ranges, TrackerConfig(bias="none")),
             ([TrackerNode(k) for k in names], team_ranges, TrackerConfig())]
    for case_nodes, case_ranges, cfg in cases:
        monkeypatch.setattr(RangeTracker, "_velocity_fit", both)
        calls.clear()
        est = track(case_nodes, case_ranges, NS // 10, config=cfg)
        assert len(calls) >= 20 and sum(calls) >= 40
        monkeypatch.setattr(RangeTracker, "_velocity_fit", _velocity_fit_reference)
        est_ref = track(case_nodes, case_ranges, NS // 10, config=cfg)
        assert [e.moving for e in est] == [e.moving for e in est_ref]
        assert len({tuple(e.moving.values()) for e in est}) >= 2


def test_known_lever_arm_with_heading_outputs_body_origin() -> None:
    """A turning robot with a 0.14 m lever arm and a known heading: the state is the body
    origin (frame 'body'), within 1 cm of the truth on exact ranges."""
    anchors = {"A": (0.0, 0.0, 0.0), "B": (6.0, 0.0, 0.0), "C": (0.0, 6.0, 0.0),
               "D": (6.0, 6.0, 0.0)}
    t = np.arange(0.0, 30.0, 1.0 / 80.0)
    w, radius = 0.3, 1.2
    yaw = w * t
    body = np.stack([3.0 + radius * np.sin(yaw), 3.0 - radius * np.cos(yaw)], axis=1)
    pos = {k: np.tile(np.array(v[:2]), (len(t), 1)) for k, v in anchors.items()}
    pos["R"] = body
    lever = {"R": np.array([-0.14, 0.0])}
    ranges = _ranges(pos, [(a, "R") for a in anchors], t, lever=lever, yaw={"R": yaw})
    nodes = [TrackerNode(k, v, 0.001) for k, v in anchors.items()] + [
        TrackerNode("R", antenna_m=(-0.14, 0.0, 0.0))]
    headings = {"R": [(round(tt * NS), float(y)) for tt, y in zip(t, yaw, strict=True)]}
    est = track(nodes, ranges, NS // 20, headings=headings,
                config=TrackerConfig(bias="none", range_sigma_m=0.01, range_sigma_min_m=0.005))
    late = [e for e in est if e.t_ns > 10 * NS]
    errs = []
    for e in late:
        tt = e.t_ns / NS
        truth = [3.0 + radius * math.sin(w * tt), 3.0 - radius * math.cos(w * tt)]
        errs.append(float(np.linalg.norm(e.positions_xy["R"] - truth)))
    assert late[-1].frame["R"] == "body"
    assert np.sqrt(np.mean(np.square(errs))) < 0.01
    # without the heading the output is the antenna, 0.14 m from the body origin
    est2 = track(nodes, ranges, NS // 20,
                 config=TrackerConfig(bias="none", range_sigma_m=0.01, range_sigma_min_m=0.005))
    e2 = est2[-1]
    tt = e2.t_ns / NS
    y = w * tt
    ant = np.array([3.0 + radius * math.sin(y) - 0.14 * math.cos(y),
                    3.0 - radius * math.cos(y) - 0.14 * math.sin(y)])
    assert e2.frame["R"] == "antenna"
    assert np.linalg.norm(e2.positions_xy["R"] - ant) < 0.03


def test_common_bias_calibrated_from_ranges() -> None:
    """A 0.3 m antenna delay on every range of a static all-pairs layout is estimated."""
    rng = np.random.default_rng(3)
    team = static_layout(rng, 8, duration_s=10.0, sigma_m=0.05)
    ranges = [RangeSample(t, a, b, r + 0.3) for t, a, b, r in team.ranges]
    est = track([TrackerNode(str(i)) for i in range(8)], ranges, NS // 10)
    assert est[-1].range_bias_m["common"] == pytest.approx(0.3, abs=0.02)


def test_nlos_gated_and_counted() -> None:
    rng = np.random.default_rng(4)
    team = static_layout(rng, 8, duration_s=10.0, nlos_rate=0.05)
    est = track([TrackerNode(str(i)) for i in range(8)], [RangeSample(*r) for r in team.ranges],
                NS // 10)
    n_nlos = int(team.nlos.sum())
    assert 0.5 * n_nlos <= est[-1].nlos_rejected <= 1.5 * n_nlos
    p = np.stack([team.truth_xy_yaw[str(i)][0, :2] for i in range(8)])
    err = align_2d(np.stack([est[-1].positions_xy[str(i)] for i in range(8)]), p).errors_m
    assert np.sqrt(np.mean(err**2)) < 0.06


def test_ambiguous_flip_detected() -> None:
    """A node ranged by only two others can reflect about their line: never LOCALIZED,
    AMBIGUOUS naming that node."""
    rng = np.random.default_rng(5)
    p = {"0": (0.0, 0.0), "1": (5.0, 0.0), "2": (0.0, 5.0), "3": (5.0, 5.0), "4": (2.0, 8.0)}
    pairs = [(a, b) for a in "0123" for b in "0123" if a < b] + [("2", "4"), ("3", "4")]
    t = np.arange(0.0, 8.0, 1.0 / 100.0)
    pos = {k: np.tile(np.array(v), (len(t), 1)) for k, v in p.items()}
    ranges = _ranges(pos, pairs, t, noise=rng.normal(0, 0.02, len(t)))
    est = track([TrackerNode(k) for k in p], ranges, NS // 10)
    placed = [e for e in est if e.positions_xy]
    assert all(e.state is not TrackerState.LOCALIZED for e in est)
    assert all(e.state in (TrackerState.AMBIGUOUS, TrackerState.WAIT_RIGID) for e in est)
    assert not placed   # no made-up positions: the flip is never resolved
    state, flip = window_graph_state(5, np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3],
                                                  [2, 3], [2, 4], [3, 4]]), [], True)
    assert state == "AMBIGUOUS" and flip == [4]


def test_flippable_nodes_two_separator() -> None:
    # two K4s sharing an edge (nodes 2, 3): either side can reflect about that edge
    e = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3], [2, 4], [2, 5], [3, 4],
                  [3, 5], [4, 5]])
    assert flippable_nodes(6, e) in ([0, 1], [4, 5])


def test_k24_with_anchors_is_unique() -> None:
    """Case 2's graph: two tags ranged to four platforms, not rigid alone, unique once the
    platforms are anchors."""
    e = np.array([[a, t] for a in range(4) for t in (4, 5)])
    assert window_graph_state(6, e, [], True)[0] == "NOT_RIGID"
    assert window_graph_state(6, e, [0, 1, 2, 3], False)[0] == "UNIQUE"


def test_median_nis_limit_matches_simulation() -> None:
    """The median-NIS limit holds its level on chi-square(1) draws (Monte Carlo)."""
    rng = np.random.default_rng(6)
    n = 41
    lim = median_nis_limit(n, 0.01)
    med = np.median(rng.chisquare(1, size=(20000, n)), axis=1)
    assert np.mean(med > lim) == pytest.approx(0.01, abs=0.004)


def test_wrong_anchor_survey_reported() -> None:
    """An anchor surveyed 0.5 m off (sigma 0.02) is flagged by its residual (> 5 sigma)."""
    truth = {"A": (0.0, 0.0), "B": (8.0, 0.0), "C": (0.0, 8.0), "D": (8.0, 8.0)}
    t = np.arange(0.0, 10.0, 1.0 / 100.0)
    pos = {k: np.tile(np.array(v), (len(t), 1)) for k, v in truth.items()}
    pos["T"] = np.tile(np.array([3.0, 4.0]), (len(t), 1))
    pos["U"] = np.tile(np.array([5.0, 2.0]), (len(t), 1))
    pairs = [(a, b) for a in truth for b in ("T", "U")] + [("T", "U")]
    ranges = _ranges(pos, pairs, t)
    nodes = [TrackerNode(k, (v[0] + (0.5 if k == "D" else 0.0), v[1], 0.0), 0.02)
             for k, v in truth.items()] + [TrackerNode("T"), TrackerNode("U")]
    est = track(nodes, ranges, NS // 10, config=TrackerConfig(bias="none"))
    res = est[-1].anchor_residual_sigma
    assert res["D"] > 5.0
    assert max(res[k] for k in "ABC") < res["D"]


def test_seeded_runs_repeat_and_bad_input() -> None:
    team = static_layout(np.random.default_rng(9), 6, duration_s=4.0)
    nodes = [TrackerNode(str(i)) for i in range(6)]
    a = track(nodes, [RangeSample(*r) for r in team.ranges], NS // 10)
    b = track(nodes, [RangeSample(*r) for r in team.ranges], NS // 10)
    assert np.array_equal(a[-1].positions_xy["3"], b[-1].positions_xy["3"])
    with pytest.raises(LocalizationError):
        RangeTracker([TrackerNode("x")])
    with pytest.raises(LocalizationError):
        RangeTracker([TrackerNode("x"), TrackerNode("x")])
    assert multilaterate(np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]),
                         np.array([1.0, 1.0, 1.0])) is None    # collinear references


def test_local_schmidt_update_matches_the_dense_filter() -> None:
    """The local (Schmidt) update, forced on a 12-node static team (all pairs, sigma
    0.1 m, 10 s): the RMSE over the epochs after 1 s below half the single-epoch CRLB (as
    the dense filter; measured 0.028 / 0.027 m, CRLB 0.059 m), the final layout within
    20 % of the dense filter's error, and its sigmas not over-confident (mean error over
    sigma 0.71; the Schmidt update keeps the cross-covariances exact)."""
    from covis.graph import crlb_anchor_free

    n = 12
    team = static_layout(np.random.default_rng(3), n, duration_s=10.0)
    names = [str(i) for i in range(n)]
    ranges = [RangeSample(*r) for r in team.ranges]
    p = np.stack([team.truth_xy_yaw[k][0, :2] for k in names])
    e = np.array(np.triu_indices(n, 1)).T
    crlb = float(np.sqrt(np.mean(crlb_anchor_free(p, e, np.full(len(e), 0.1)) ** 2)))
    out = {}
    for label, above in (("local", 2), ("dense", 1000)):
        tr = RangeTracker([TrackerNode(k) for k in names],
                          TrackerConfig(local_update_above_nodes=above))
        assert tr.local_update == (label == "local")
        est = track([TrackerNode(k) for k in names], ranges, NS // 10, t_start_ns=0,
                    config=TrackerConfig(local_update_above_nodes=above))
        rms = [float(np.sqrt(np.mean(align_2d(np.stack([es.positions_xy[k] for k in names]),
                                              p).errors_m ** 2)))
               for es in est if es.t_ns >= NS and es.positions_xy]
        last = est[-1]
        err = align_2d(np.stack([last.positions_xy[k] for k in names]), p).errors_m
        sig = np.array([np.hypot(*last.sigma_xy_m[k]) for k in names])
        out[label] = (float(np.sqrt(np.mean(np.square(rms)))), float(np.sqrt(np.mean(err**2))), float(np.mean(err / sig)))
    assert out["local"][0] < 0.5 * crlb and out["dense"][0] < 0.5 * crlb
    assert out["local"][1] < 1.2 * out["dense"][1] + 0.002
    assert out["local"][2] < 2.0
