"""The demo scenario end to end at reduced size: metrics against the targets, every output.

Reduced size (``QUICK_DRIVER``): 6000 lidar points per scan instead of 24000, 106x60
depth images instead of 424x240, one depth frame per second instead of two. The
mission itself (localization, orientation, scan, blind spots, planning, flight,
merging) is the full default mission.
"""

from __future__ import annotations

import base64
import json
import math
from html.parser import HTMLParser
from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from covis.io.pointcloud import read_ply
from covis.io.tum import read_tum
from covis.runs.demo import QUICK_DRIVER, DemoOutcome, run_demo
from covis.sim.mission_driver import SimRun

SEED = 7


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> tuple[DemoOutcome, Path]:
    out = tmp_path_factory.mktemp("demo")
    return run_demo("default", seed=SEED, out_dir=out, driver=QUICK_DRIVER), out


def _crlb_rms_of_truth(run: SimRun) -> float:
    """RMS over the localized epochs of the anchor-free CRLB of the true planar positions,
    every pair ranged at the UWB model's sigma (Fisher information from unit rows)."""
    ids = list(run.true_xyz)
    pairs = list(combinations(range(len(ids)), 2))
    sq = []
    for i in _localized(run):
        p = np.array([run.true_xyz[n][i, :2] for n in ids])
        rows = np.zeros((len(pairs), 2 * len(ids)))
        for k, (a, b) in enumerate(pairs):
            u = (p[a] - p[b]) / np.linalg.norm(p[a] - p[b])
            rows[k, 2 * a:2 * a + 2], rows[k, 2 * b:2 * b + 2] = u, -u
        cov = np.linalg.pinv(rows.T @ rows / run.scenario.uwb.sigma_m**2)
        sq.append(float(np.mean(cov.diagonal().reshape(-1, 2).sum(axis=1))))
    return float(np.sqrt(np.mean(sq)))


def _localized(run: SimRun) -> list[int]:
    return [i for i, s in enumerate(run.states) if s.upper() not in ("WAIT_CONNECTED",
                                                                     "WAIT_RIGID")]


def _lambda4_true_and_health(run: SimRun) -> tuple[np.ndarray, np.ndarray]:
    """lambda_4 of R^T R (rows p_i - p_j) of the true planar positions, and the health
    record's, at the localized epochs where every pair is in the graph."""
    ids = list(run.true_xyz)
    pairs = list(combinations(range(len(ids)), 2))
    lam_true, lam_health = [], []
    for i in _localized(run):
        if run.health[i].n_edges != len(pairs):
            continue
        p = np.array([run.true_xyz[n][i, :2] for n in ids])
        rows = np.zeros((len(pairs), 2 * len(ids)))
        for k, (a, b) in enumerate(pairs):
            rows[k, 2 * a:2 * a + 2], rows[k, 2 * b:2 * b + 2] = p[a] - p[b], p[b] - p[a]
        lam_true.append(float(np.linalg.eigvalsh(rows.T @ rows)[3]))
        lam_health.append(run.health[i].rigidity_eigenvalue)
    return np.array(lam_true), np.array(lam_health)


def _interior_depth(a: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """How deep the segment a-b gets inside the box (< 0: it stays outside). The depth
    min_k min(p_k - lo_k, hi_k - p_k) is concave piecewise linear along the segment:
    its maximum is at an end or where two of its six lines cross."""
    d = b - a
    c, s = np.concatenate([a - lo, hi - a]), np.concatenate([d, -d])
    ts = [0.0, 1.0] + [float((c[n] - c[m]) / (s[m] - s[n])) for m in range(6)
                       for n in range(m + 1, 6) if s[m] != s[n]]
    tt = np.clip(np.array(ts), 0.0, 1.0)
    return float(np.max(np.min(c[None, :] + tt[:, None] * s[None, :], axis=1)))


def _violations(run: SimRun, mav_xyz: np.ndarray, ugv_xy_yaw: np.ndarray, ugv: str,
                out: dict[str, int]) -> None:
    fov_h, fov_v = run.team.fov_h_rad, run.team.fov_v_rad
    h = run.team.ugv(ugv).lidar_height_m
    d = mav_xyz[:, :2] - ugv_xy_yaw[:, :2]
    bearing = np.angle(np.exp(1j * (np.arctan2(d[:, 1], d[:, 0]) - ugv_xy_yaw[:, 2])))
    elevation = np.arctan2(mav_xyz[:, 2] - h, np.hypot(d[:, 0], d[:, 1]))
    out["samples"] += len(mav_xyz)
    out["fov_h"] += int(np.sum(np.abs(bearing) > fov_h / 2))
    out["fov_v"] += int(np.sum(np.abs(elevation) > fov_v / 2))
    for q, u in zip(mav_xyz, ugv_xy_yaw, strict=True):
        lidar = np.array([u[0], u[1], h])
        out["los"] += any(_interior_depth(lidar, q, b.min_xyz, b.max_xyz) > 0
                          for b in run.world.boxes)


def _fov_los_violations(run: SimRun, plan: dict[str, Any]) -> dict[str, int]:
    """Samples of plan.json (MAV rows t x y z yaw ..., UGV rows t x y yaw) outside the
    tracker's horizontal / vertical FoV, or with the lidar-MAV segment through a true box."""
    out = {"samples": 0, "fov_h": 0, "fov_v": 0, "los": 0}
    ugvs = {u["id"]: np.asarray(u["samples"], dtype=float) for u in plan["ugvs"]}
    for mav in plan["mavs"]:
        s, u = np.asarray(mav["samples"], dtype=float), ugvs[mav["tracker"]]
        assert np.array_equal(s[:, 0], u[:, 0])
        _violations(run, s[:, 1:4], u[:, 1:4], mav["tracker"], out)
    return out


def _realized_fov_violations(run: SimRun) -> dict[str, int]:
    """The same on the true trajectories of the flight (every MAV against its tracker)."""
    out = {"samples": 0, "fov_h": 0, "fov_v": 0, "los": 0}
    fly = np.array([p == "fly" for p in run.phases])
    plan = run.result.plan
    assert plan is not None
    for mav in plan.ours.mavs:
        u = mav.tracker
        ugv = np.column_stack([run.true_xyz[u][fly, :2], run.true_yaw[u][fly]])
        _violations(run, run.true_xyz[mav.id][fly], ugv, u, out)
    return out


def test_demo_meets_the_targets(demo: tuple[DemoOutcome, Path]) -> None:
    outcome, out = demo
    m = outcome.metrics
    # Localization and orientation do not depend on the reduced sizes: full targets.
    assert m.get("localization.rmse_m") < 0.15
    assert m.get("localization.orientation_error_deg") < 2.0
    # The localizer's bound uses the estimated geometry and the sigma it measures from its
    # (filtered) residuals; the bound of the true geometry at the UWB model's nominal sigma
    # agrees with it to a factor of 2.5 (this seed: 0.040 m against 0.086 m, the MAVs
    # flying out to the side boxes; a variance-for-sigma slip at 0.1 m is a factor of 10).
    crlb_truth = _crlb_rms_of_truth(outcome.run)
    assert crlb_truth / 2.5 < m.get("localization.crlb_rmse_m") < 2.5 * crlb_truth
    # The rigidity eigenvalue of the health record against lambda_4 of the true planar
    # geometry (rigidity matrix built here, every pair ranged): within 10 % at 99 % of the
    # epochs and 20 % at every one (where lambda_4 dips to about 3, the estimated
    # geometry's decimetre errors move it by up to 18 %).
    lam_true, lam_health = _lambda4_true_and_health(outcome.run)
    assert lam_true.size > 100
    rel = np.abs(lam_health - lam_true) / lam_true
    assert np.mean(rel < 0.1) >= 0.99 and float(rel.max()) < 0.2
    assert m.get("rigidity.min_eigenvalue") == pytest.approx(lam_true.min(), rel=0.2)
    # Our plan keeps every MAV inside its tracker's FoV and in its line of sight: checked on
    # plan.json with a bearing/elevation test and a segment-box test of our own against the
    # true boxes (not the planner's checker on the estimated map); the realized flight too.
    fov = _fov_los_violations(outcome.run, json.loads((out / "plan.json").read_text())["ours"])
    assert fov == {"samples": fov["samples"], "fov_h": 0, "fov_v": 0, "los": 0}
    assert fov["samples"] > 100
    flown = _realized_fov_violations(outcome.run)
    assert flown["samples"] > 100 and flown["fov_h"] == 0 and flown["los"] == 0
    # metrics.json's realized figures are the same count on the true trajectories.
    assert m.get("planning.realized_samples") == flown["samples"]
    assert m.get("planning.realized_hfov_violation_fraction") == flown["fov_h"] / flown["samples"]
    assert m.get("planning.realized_vfov_violation_fraction") == flown["fov_v"] / flown["samples"]
    assert m.get("planning.realized_fov_violation_fraction") == 0.0
    assert m.get("planning.realized_los_violation_fraction") == 0.0
    assert m.get("planning.realized_collisions") == 0
    assert m.get("planning.min_mav_separation_m") >= 1.0
    assert m.get("planning.skipped_regions") == len(m.get("planning.skipped"))
    # The default scene shows the claim: no neighbourhood skipped, and the unconstrained
    # baseline, replayed with our flight's deviations, leaves the true FoV on more than
    # 10 % of its samples while ours stays inside (above).
    assert m.get("planning.skipped_regions") == 0
    assert m.get("planning.baseline_realized_fov_violation_fraction") > 0.1
    # No truth into the mission: a pose only once the frame offset is known, available
    # on most MAV epochs after take-off, the survey error recorded.
    assert m.get("localization.available_fraction") >= 0.9
    assert 0.0 < m.get("localization.time_to_first_pose_s") < 20.0
    assert m.get("localization.launch_heading_error_deg") > 0.0
    assert m.get("planning.max_angular_separation_rad") <= m.get("planning.fov_h_rad") + 1e-9
    base = m.get("planning.baseline_fov_violation_fraction")
    if base is None:  # the baseline could not be timed: the reason is reported instead
        assert m.get("planning.baseline_error")
    else:
        assert 0.0 <= base <= 1.0
    assert m.get("planning.makespan_s") > 0.0
    # Alignment is pointwise (estimated vs true pose of the same points), and the
    # refinement must not make it worse. The 5 cm target holds on this seed (3.2 cm, the
    # recorded frames re-merged; 3.4-3.7 cm with the merges before it) but not on every
    # seed yet (benchmarks/bench_demo.py at the reduced sizes, the same frames re-merged:
    # seeds 0-4 4.8, 6.8, 4.5, 3.4, 3.9 cm; 5-9 3.2, 3.8, 3.2, 3.5, 8.1 cm).
    assert m.get("reconstruction.alignment_rmse_m") < 0.05
    assert (m.get("reconstruction.alignment_rmse_m")
            <= m.get("reconstruction.alignment_rmse_before_refinement_m"))
    # Coverage: a quarter of the image resolution and half the frame rate leave gaps
    # between the footprints of successive frames; 0.7 instead of 0.8 at this size.
    assert m.get("reconstruction.blind_spot_coverage") > 0.7
    assert m.get("reconstruction.n_neighborhoods") >= 2


def test_demo_writes_every_output(demo: tuple[DemoOutcome, Path]) -> None:
    outcome, out = demo
    for name in ("report.html", "metrics.json", "merged_cloud.ply", "plan.json", "mission.mcap",
                 "config.resolved.yaml"):
        assert (out / name).is_file(), name
    metrics = json.loads((out / "metrics.json").read_text())
    for group, key in (("localization", "rmse_m"), ("localization", "crlb_rmse_m"),
                       ("localization", "orientation_error_deg"), ("rigidity", "min_eigenvalue"),
                       ("planning", "fov_violation_fraction"),
                       ("planning", "baseline_fov_violation_fraction"),
                       ("planning", "max_angular_separation_rad"), ("planning", "makespan_s"),
                       ("reconstruction", "alignment_rmse_m"),
                       ("reconstruction", "blind_spot_coverage")):
        if key.startswith("baseline") and metrics["planning"].get("baseline_error"):
            assert metrics[group][key] is None
            continue
        assert isinstance(metrics[group][key], float), (group, key)
    assert metrics["runtime_s"] > 0
    assert metrics["localization"]["rmse_m"] == outcome.metrics.get("localization.rmse_m")
    plan = json.loads((out / "plan.json").read_text())
    assert set(plan) >= {"fov_h_rad", "ours", "baseline"}
    for which in ("ours", "baseline"):
        p = plan[which]
        if p is None:
            assert which == "baseline" and plan["baseline_error"]
            continue
        assert p["makespan_s"] > 0 and p["mavs"] and p["ugvs"]
        grids = [np.asarray(r["samples"])[:, 0] for r in p["mavs"] + p["ugvs"]]
        assert all(np.array_equal(g, grids[0]) for g in grids)  # one time grid
        assert np.all(np.diff(grids[0]) <= 0.05 + 1e-9)
    cloud = read_ply(out / "merged_cloud.ply")
    assert cloud.points_xyz.shape == outcome.run.result.merged_cloud.shape
    run = outcome.run
    for rid in (*run.team.ugv_ids, *run.team.mav_ids):
        t, p, _q = read_tum(out / "trajectories" / f"{rid}_true.tum")
        np.testing.assert_allclose(p, run.true_xyz[rid], atol=1e-6)
        t_e, p_e, _ = read_tum(out / "trajectories" / f"{rid}_est.tum")
        ok = np.all(np.isfinite(run.est_xyz[rid]), axis=1)
        np.testing.assert_allclose(p_e, run.est_xyz[rid][ok], atol=1e-6)
        assert t_e.size and t.size == run.t_s.size


class _Collect(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.imgs: list[str] = []
        self.divs: list[str] = []
        self.scripts_src: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        if tag == "img":
            self.imgs.append(a.get("src") or "")
        if tag == "div" and a.get("id"):
            self.divs.append(a["id"] or "")
        if tag == "script" and a.get("src"):
            self.scripts_src.append(a["src"] or "")


def test_report_html_has_figures_and_3d_view(demo: tuple[DemoOutcome, Path]) -> None:
    _, out = demo
    text = (out / "report.html").read_text()
    parser = _Collect()
    parser.feed(text)
    # scene, paths, profiles, separation, trajectory, rigidity, merged top view
    assert len(parser.imgs) >= 7
    for src in parser.imgs:
        assert src.startswith("data:image/png;base64,")
        png = base64.b64decode(src.split(",", 1)[1], validate=True)
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert "cloud3d" in parser.divs
    assert parser.scripts_src == []  # plotly.js is inline: the page opens offline
    assert "Plotly.newPlot" in text or "Plotly.react" in text
    assert "failed:" not in text  # every figure rendered
    for section in ("Scene and neighbourhoods", "MAV paths", "Speed and acceleration",
                    "Angular separation", "Estimated MAV trajectory", "Rigidity eigenvalue",
                    "Merged cloud: top view", "All metrics"):
        assert section in text, section


def test_mcap_reads_back(demo: tuple[DemoOutcome, Path]) -> None:
    outcome, out = demo
    run = outcome.run
    counts: dict[str, int] = {}
    merged = None
    with (out / "mission.mcap").open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for schema, channel, _msg, ros in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/covis/merged_cloud":
                assert schema.name == "sensor_msgs/msg/PointCloud2"
                merged = ros
            if channel.topic == "/covis/health":
                assert schema.name == "covis_msgs/msg/Health"
    assert counts["/covis/health"] == run.t_s.size
    mav = run.team.mav_ids[0]
    assert counts[f"/{mav}/pose/true"] == run.t_s.size
    assert counts[f"/{mav}/pose/estimated"] == int(np.all(np.isfinite(run.est_xyz[mav]), axis=1).sum())
    assert counts[f"/{mav}/plan"] == 1
    assert counts.get(f"/{mav}/baseline_plan", 0) == int(run.result.plan.baseline is not None)
    assert any(t.endswith("/lidar/points") for t in counts)
    assert merged is not None
    assert [f.name for f in merged.fields] == ["x", "y", "z"]
    pts = np.frombuffer(bytes(merged.data), dtype="<f4").reshape(-1, 3)
    np.testing.assert_allclose(pts, run.result.merged_cloud, atol=1e-4)


def _positions_csv(path: Path) -> dict[tuple[float, str], tuple[float, float]]:
    import csv

    with path.open() as fh:
        return {(round(float(r["t"]), 3), r["node"]): (float(r["x"]), float(r["y"]))
                for r in csv.DictReader(fh)}


def test_covis_localize_on_the_demo_mcap_reproduces_positions_csv(
        demo: tuple[DemoOutcome, Path], tmp_path: Path) -> None:
    """`covis localize out/mission.mcap --config out/replay.yaml --out DIR` reproduces the
    demo's positions.csv (its localizer's output before the VIO fusion) within 1 cm per row:
    the MCAP carries what the mission gave its localizer beyond the raw streams (the
    frame yaw offsets, the heights over mapped terrain, the NLOS range sigmas, the MAVs in
    view of each scan) and the replay orients from the recorded scans."""
    from typer.testing import CliRunner

    from covis.cli import app

    _, out = demo
    res = CliRunner().invoke(app, ["localize", str(out / "mission.mcap"), "--config",
                                   str(out / "replay.yaml"), "--out", str(tmp_path), "-q"])
    assert res.exit_code == 0, res.output
    ours, replay = _positions_csv(out / "positions.csv"), _positions_csv(tmp_path /
                                                                         "positions.csv")
    assert ours.keys() == replay.keys()
    worst = max(math.hypot(ours[k][0] - replay[k][0], ours[k][1] - replay[k][1])
                for k in ours)
    assert worst < 0.01
