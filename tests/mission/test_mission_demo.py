"""The demo scenario end to end at reduced size: metrics against the targets, every output.

Reduced size (``QUICK_DRIVER``): 6000 lidar points per scan instead of 24000, 106x60
depth images instead of 424x240, one depth frame per second instead of two. The
mission itself (localization, orientation, scan, blind spots, planning, flight,
merging) is the full default mission.
"""

from __future__ import annotations

import base64
import json
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from covis.io.pointcloud import read_ply
from covis.io.tum import read_tum
from covis.runs.demo import QUICK_DRIVER, DemoOutcome, run_demo

SEED = 7


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> tuple[DemoOutcome, Path]:
    out = tmp_path_factory.mktemp("demo")
    return run_demo("default", seed=SEED, out_dir=out, driver=QUICK_DRIVER), out


def test_demo_meets_the_targets(demo: tuple[DemoOutcome, Path]) -> None:
    outcome, _ = demo
    m = outcome.metrics
    # Localization and orientation do not depend on the reduced sizes: full targets.
    assert m.get("localization.rmse_m") < 0.15
    assert m.get("localization.orientation_error_deg") < 2.0
    assert m.get("localization.crlb_rmse_m") > 0.0
    assert m.get("rigidity.min_eigenvalue") > 0.0
    # Our plan never leaves the FoV; the baseline is evaluated on the same scenario.
    assert m.get("planning.fov_violation_fraction") == 0.0
    assert m.get("planning.los_violation_fraction") == 0.0
    assert m.get("planning.max_angular_separation_rad") <= m.get("planning.fov_h_rad") + 1e-9
    base = m.get("planning.baseline_fov_violation_fraction")
    if base is None:  # the baseline could not be timed: the reason is reported instead
        assert m.get("planning.baseline_error")
    else:
        assert 0.0 <= base <= 1.0
    assert m.get("planning.makespan_s") > 0.0
    # Alignment is pointwise (estimated vs true pose of the same points): full target,
    # and the refinement must not make it worse.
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
