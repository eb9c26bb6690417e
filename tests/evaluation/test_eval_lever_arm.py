"""Evaluation-only antenna lever arm: fit of one body-frame offset l with the alignments.

Independent truth: synthetic parked (and turning) robots with known yaws and a known
lever arm; the estimate is the antenna constellation in an arbitrary (possibly mirrored)
frame plus Gaussian noise.  Cross-checks against the existing per-epoch ``align_2d``
(a separate SVD implementation) and a brute-force grid over l.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from covis.errors import EvaluationError, InputError
from covis.evaluation import align_2d, fit_lever_arm_alignment, fit_range_model
from covis.io.localize_config import load_run_config
from covis.runs.localize import run_localize

N_NODES = 7
NAMES = [str(k + 1) for k in range(N_NODES)]


def _rot(theta: float) -> np.ndarray:
    return np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])


def _scene(rng: np.random.Generator, lever: np.ndarray, *, epochs: int = 60,
           sigma: float = 0.01, mirror_every: int = 0, turning: bool = False
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Body-origin truth (T, N, 2), yaw (T, N), estimate of the antennas (T, N, 2)."""
    body = rng.uniform(-4, 4, (N_NODES, 2))
    yaw0 = rng.uniform(-math.pi, math.pi, N_NODES)
    truth = np.broadcast_to(body, (epochs, N_NODES, 2)).copy()
    yaw = np.broadcast_to(yaw0, (epochs, N_NODES)).copy()
    if turning:   # robot 1 turns on the spot while the others stay parked
        yaw[:, 0] = yaw0[0] + np.linspace(0, 2.0, epochs)
    est = np.empty_like(truth)
    for t in range(epochs):
        ant = truth[t] + np.einsum("nij,j->ni", np.stack([_rot(y) for y in yaw[t]]), lever)
        g = _rot(rng.uniform(-math.pi, math.pi))      # arbitrary estimate frame
        if mirror_every and t % mirror_every == 0:
            g = g @ np.diag([1.0, -1.0])
        est[t] = ant @ g.T + rng.normal(0, 3, 2) + rng.normal(0, sigma, (N_NODES, 2))
    return truth, yaw, est


def _noise_rmse(sigma: float) -> float:
    # per epoch: 2N coordinates, 3 alignment parameters -> E[SSE] = sigma^2 (2N - 3)
    return sigma * math.sqrt((2 * N_NODES - 3) / N_NODES)


@pytest.mark.parametrize("mirror_every", [0, 3])
def test_recovers_known_lever_arm_and_noise_level(mirror_every: int) -> None:
    lever = np.array([-0.13, 0.03])
    sigma = 0.01
    truth, yaw, est = _scene(np.random.default_rng(1), lever, sigma=sigma,
                             mirror_every=mirror_every)
    ev = fit_lever_arm_alignment(est, truth, yaw, NAMES)
    # sigma_l ~ sigma / sqrt(T N) ~ 5e-4 m
    assert np.abs(ev.lever_arm_m - lever).max() < 0.004
    assert ev.rmse_m == pytest.approx(_noise_rmse(sigma), rel=0.1)
    assert ev.body_rmse_m > 5 * ev.rmse_m          # the body-origin truth is off by ~|l|
    assert bool(np.any(ev.reflected)) == bool(mirror_every)
    assert set(ev.per_node_rmse_m) == set(NAMES)
    for n in NAMES:   # leave-one-out: l from the other six, node n evaluated
        assert np.abs(ev.heldout_lever_arm_m[n] - lever).max() < 0.006
        assert ev.heldout_rmse_m[n] < 2 * _noise_rmse(sigma)


def test_zero_lever_arm_fits_zero() -> None:
    truth, yaw, est = _scene(np.random.default_rng(2), np.zeros(2), sigma=0.02)
    ev = fit_lever_arm_alignment(est, truth, yaw, NAMES, heldout=False)
    assert np.linalg.norm(ev.lever_arm_m) < 0.008
    assert ev.rmse_m == pytest.approx(_noise_rmse(0.02), rel=0.1)
    # l = 0 truth: the body frame evaluation is already at the noise level
    assert ev.body_rmse_m == pytest.approx(ev.rmse_m, rel=0.05)
    assert ev.heldout_rmse_m == {}


def test_matches_align_2d_and_brute_force_grid() -> None:
    lever = np.array([0.08, -0.05])
    truth, yaw, est = _scene(np.random.default_rng(3), lever, epochs=15, sigma=0.03,
                             mirror_every=4, turning=True)
    ev = fit_lever_arm_alignment(est, truth, yaw, NAMES, heldout=False)

    def cost(l_m: np.ndarray) -> float:     # independent: per-epoch SVD alignment
        s = 0.0
        for t in range(len(est)):
            ant = truth[t] + np.stack([_rot(y) @ l_m for y in yaw[t]])
            s += float(np.sum(align_2d(est[t], ant).errors_m ** 2))
        return s

    ant = truth + np.einsum("tnij,j->tni", np.vectorize(_rot, signature="()->(2,2)")(yaw),
                            ev.lever_arm_m)
    per_epoch = np.stack([align_2d(est[t], ant[t]).errors_m for t in range(len(est))])
    np.testing.assert_allclose(ev.errors_m, per_epoch, atol=1e-9)
    grid = np.linspace(-0.2, 0.2, 41)
    best = min(cost(np.array([x, y])) for x in grid for y in grid)
    assert cost(ev.lever_arm_m) <= best + 1e-12
    assert np.abs(ev.lever_arm_m - lever).max() < 0.02


def test_missing_truth_and_reflection_flag() -> None:
    lever = np.array([-0.1, 0.0])
    truth, yaw, est = _scene(np.random.default_rng(4), lever, epochs=30, mirror_every=1)
    truth[::5, 2] = np.nan                        # node 3 without truth at some epochs
    ev = fit_lever_arm_alignment(est, truth, yaw, NAMES, heldout=False)
    assert np.isnan(ev.errors_m[::5, 2]).all() and np.isfinite(ev.errors_m[1::5]).all()
    assert np.abs(ev.lever_arm_m - lever).max() < 0.004
    # every epoch is mirrored: forbidding the mirror must not be able to fit it
    ev_proper = fit_lever_arm_alignment(est, truth, yaw, NAMES, allow_reflection=False,
                                        heldout=False)
    assert ev_proper.rmse_m > 1.0 and not ev_proper.reflected.any()


def test_unobservable_when_all_yaws_equal() -> None:
    truth, _, est = _scene(np.random.default_rng(5), np.array([-0.1, 0.0]))
    with pytest.raises(EvaluationError, match="not observable"):
        fit_lever_arm_alignment(est, truth, np.full(truth.shape[:2], 0.7), NAMES)
    with pytest.raises(EvaluationError):
        fit_lever_arm_alignment(est[:, :2], truth[:, :2], np.zeros((len(est), 2)), NAMES[:2])


def test_range_model_lever_arm_removes_apparent_scale() -> None:
    # robots facing inward with the antenna behind the origin: the antenna constellation
    # is a scaled-up copy, so a lever-free fit sees a scale > 1
    rng = np.random.default_rng(7)
    ang = np.linspace(0, 2 * math.pi, N_NODES, endpoint=False)
    body = 3.0 * np.c_[np.cos(ang), np.sin(ang)] + rng.normal(0, 0.5, (N_NODES, 2))
    yaw = ang + math.pi + rng.normal(0, 0.3, N_NODES)
    lever = np.array([-0.13, 0.02])
    ant = body + np.stack([_rot(y) @ lever for y in yaw])
    pairs = np.array([(i, j) for i in range(N_NODES) for j in range(i + 1, N_NODES)])
    pairs = np.repeat(pairs, 20, axis=0)
    r = np.linalg.norm(ant[pairs[:, 0]] - ant[pairs[:, 1]], axis=1) + 0.3
    r += rng.normal(0, 0.01, len(r))
    scale_only = fit_range_model(r, pairs, body, yaw, NAMES, lever_arm=False, scale=True)
    assert scale_only.scale > 1.02 and scale_only.residual_rms_m > 0.02
    both = fit_range_model(r, pairs, body, yaw, NAMES, lever_arm=True, scale=True)
    assert both.scale == pytest.approx(1.0, abs=0.003)
    lever_only = fit_range_model(r, pairs, body, yaw, NAMES)
    assert np.abs(lever_only.lever_arm_m - lever).max() < 0.005
    assert lever_only.offset_m == pytest.approx(0.3, abs=0.003)
    assert lever_only.residual_rms_m == pytest.approx(0.01, rel=0.15)
    assert max(lever_only.heldout_residual_rms_m.values()) < 0.02
    none = fit_range_model(r, pairs, body, yaw, NAMES, lever_arm=False, heldout=False)
    assert none.scale == 1.0 and not none.lever_arm_m.any() and none.heldout_residual_rms_m == {}


# --- `covis localize` on a synthetic bag: antennas off the mocap origin -----------------

PATTERN = "/uwb/tof/n_{a}/n_{b}/distance"


def _write_bag(path: Path, body: np.ndarray, yaw: np.ndarray, lever: np.ndarray,
               rng: np.random.Generator, seconds: float = 3.0) -> None:
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    ant = body + np.stack([_rot(y) @ lever for y in yaw])
    t0 = 1_700_000_000_000_000_000
    with Writer(path, version=8) as w:
        rc = {}
        pc = [w.add_connection(f"/mocap/r{k + 1}", "geometry_msgs/msg/PoseStamped", typestore=ts)
              for k in range(len(body))]
        for k in range(int(seconds * 10)):
            t = t0 + k * 100_000_000
            for i in range(len(body)):
                hdr = T["std_msgs/msg/Header"](
                    stamp=T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9),
                    frame_id="")
                q = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw[i] / 2),
                                                     w=math.cos(yaw[i] / 2))
                msg = T["geometry_msgs/msg/PoseStamped"](header=hdr, pose=T["geometry_msgs/msg/Pose"](
                    position=T["geometry_msgs/msg/Point"](x=body[i, 0], y=body[i, 1], z=0.0),
                    orientation=q))
                w.write(pc[i], t, ts.serialize_cdr(msg, msg.__msgtype__))
            for i in range(len(body)):
                for j in range(i + 1, len(body)):
                    topic = PATTERN.format(a=i + 1, b=j + 1)
                    if topic not in rc:
                        rc[topic] = w.add_connection(topic, "sensor_msgs/msg/Range", typestore=ts)
                    tr = t + 1000 * (i * 10 + j + 1)
                    hdr = T["std_msgs/msg/Header"](
                        stamp=T["builtin_interfaces/msg/Time"](sec=tr // 10**9, nanosec=tr % 10**9),
                        frame_id="")
                    r = float(np.linalg.norm(ant[i] - ant[j]) + rng.normal(0, 0.01))
                    msg = T["sensor_msgs/msg/Range"](header=hdr, radiation_type=2,
                                                     field_of_view=0.0, min_range=0.0,
                                                     max_range=100.0, range=r)
                    w.write(rc[topic], tr, ts.serialize_cdr(msg, msg.__msgtype__))


def _cfg(tmp: Path, n: int, evaluation: object | None) -> Path:
    cfg: dict[str, object] = {
        "ranges": {"topic_pattern": PATTERN},
        "nodes": {str(k + 1): {"truth": f"/mocap/r{k + 1}"} for k in range(n)},
        "origin": "1", "axis": "2", "epoch_s": 0.1,
        "localizer": {"bias": {"mode": "none"}, "smoothing": {"range_sigma_m": 0.02}}}
    if evaluation is not None:
        cfg["evaluation"] = evaluation
    p = tmp / "cfg.yaml"
    p.write_text(yaml.safe_dump(cfg))
    return p


def test_replay_emits_antenna_frame_block_only_when_asked(tmp_path: Path) -> None:
    rng = np.random.default_rng(6)
    body = np.array([[0, 0], [4, 0.5], [1, 3.5], [4.5, 4], [2.2, 1.8], [-1, 2.5]])
    yaw = np.array([1.4, 1.6, 1.0, -1.75, 0.8, -2.5])
    lever = np.array([-0.14, 0.04])
    bag = tmp_path / "bag"
    _write_bag(bag, body, yaw, lever, rng)
    s_off = run_localize(bag, load_run_config(_cfg(tmp_path, 6, None)), tmp_path / "off")
    assert "antenna_frame_truth" not in s_off.metrics
    out = tmp_path / "on"
    s_on = run_localize(bag, load_run_config(_cfg(tmp_path, 6, {"lever_arm": "fit"})), out)
    m = json.loads((out / "metrics.json").read_text())
    # the headline stays the body-origin truth, identical with or without the option
    assert m["rmse_m"] == pytest.approx(s_off.metrics["rmse_m"], abs=1e-12)
    a = m["antenna_frame_truth"]
    assert a == s_on.metrics["antenna_frame_truth"]
    assert np.abs(np.array(a["lever_arm_m"]) - lever).max() < 0.01
    assert a["rmse_m"] < 0.03 < m["rmse_m"]
    assert a["rmse_over_crlb"] == pytest.approx(a["rmse_m"] / m["crlb_rmse_m"])
    assert set(a["per_node_rmse_m"]) == set(a["heldout_rmse_m"]) == {str(k) for k in range(1, 7)}
    assert max(a["heldout_rmse_m"].values()) < 0.05


def test_bad_evaluation_option(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"evaluation\.lever_arm"):
        load_run_config(_cfg(tmp_path, 3, {"lever_arm": "guess"}))
