"""The demo's replayable outputs on a short run (through the first oriented epoch):
mission.mcap read by independent readers, positions.csv, replay.yaml, and the replay
with ``covis localize`` (the full-length replay test is in tests/mission/test_mission_demo.py)."""

from __future__ import annotations

import csv
import itertools
import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from typer.testing import CliRunner

from covis.cli import app
from covis.io.localize_config import load_run_config
from covis.io.mcap_writer import SIM_START_NS
from covis.mission import MissionPhase
from covis.runs.demo import QUICK_DRIVER, DemoOutcome, run_demo

SEED = 3


@pytest.fixture(scope="module")
def short(tmp_path_factory: pytest.TempPathFactory) -> tuple[DemoOutcome, Path]:
    out = tmp_path_factory.mktemp("short_demo")
    driver = QUICK_DRIVER.model_copy(update={"stop_at_phase": MissionPhase.UGV_SCAN})
    return run_demo("default", seed=SEED, out_dir=out, driver=driver), out


def read_positions(path: Path) -> dict[tuple[float, str], tuple[float, float]]:
    with path.open() as fh:
        return {(round(float(r["t"]), 3), r["node"]): (float(r["x"]), float(r["y"]))
                for r in csv.DictReader(fh)}


def _oriented_from(outcome: DemoOutcome) -> float:
    run = outcome.run
    k = next(i for i, s in enumerate(run.states) if s.upper() in ("ORIENTED", "TRACKING"))
    return round((SIM_START_NS + round(float(run.t_s[k]) * 1e9)) / 1e9, 3)


def test_mcap_holds_the_raw_streams_tf_and_diagnostics(short: tuple[DemoOutcome, Path]) -> None:
    outcome, out = short
    run = outcome.run
    counts: dict[str, int] = {}
    schemas: dict[str, str] = {}
    first_ns = None
    tf_children: set[str] = set()
    robots_in_health: set[str] = set()
    with (out / "mission.mcap").open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for schema, channel, msg, ros in reader.iter_decoded_messages(log_time_order=True):
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            schemas[channel.topic] = schema.name
            first_ns = msg.log_time if first_ns is None else min(first_ns, msg.log_time)
            if channel.topic == "/tf":
                tf_children |= {t.child_frame_id for t in ros.transforms}
            if channel.topic == "/team/health":
                names = [s.name for s in ros.status]
                assert names[0] == "covis/team"
                robots_in_health |= {n.removeprefix("covis/robot/") for n in names[1:]}
    n = run.t_s.size
    # realistic time: the run's t = 0 is 2025-06-02T10:00:00Z, not 1970
    assert first_ns == SIM_START_NS
    assert schemas["/team/health"] == "diagnostic_msgs/msg/DiagnosticArray"
    assert counts["/team/health"] == n and counts["/covis/health"] == n
    assert counts["/tf"] == n and counts["/covis/epoch"] == n
    assert {f"{r}/base_link" for r in run.team.ugv_ids + run.team.mav_ids} <= tf_children
    assert robots_in_health == set(run.team.nodes)
    for u in run.team.ugv_ids:
        assert schemas[f"/{u}/odom"] == "nav_msgs/msg/Odometry" and counts[f"/{u}/odom"] == n
        assert schemas[f"/{u}/lidar/points"] == "sensor_msgs/msg/PointCloud2"
    for m in run.team.mav_ids:
        assert counts[f"/{m}/odom"] == n
        assert schemas[f"/{m}/rangefinder"] == "sensor_msgs/msg/Range"
        assert counts[f"/{m}/rangefinder"] == n
    ranges = [t for t in counts if t.startswith("/uwb/tof/")]
    assert ranges and all(schemas[t] == "sensor_msgs/msg/Range" for t in ranges)
    # one topic per measured pair, every pair of the team among them (all in range here)
    pairs = {frozenset(t.split("/")[3:5]) for t in ranges}
    nodes = list(run.team.nodes)
    assert {frozenset((f"n_{a}", f"n_{b}")) for i, a in enumerate(nodes)
            for b in nodes[i + 1:]} == pairs


def test_positions_csv_is_the_localizers_own_output(short: tuple[DemoOutcome, Path]) -> None:
    outcome, out = short
    rows = read_positions(out / "positions.csv")
    header = (out / "positions.csv").read_text().splitlines()[0].split(",")
    assert header[:4] == ["t", "node", "x", "y"]
    t = sorted({k[0] for k in rows})
    assert len(t) == outcome.run.t_s.size and t[0] == round(SIM_START_NS / 1e9, 3)
    # the origin node is the gauge origin of the localizer's realization
    origin = outcome.run.team.origin
    assert all(rows[(tk, origin)] == (0.0, 0.0) for tk in t if (tk, origin) in rows
               and tk < _oriented_from(outcome))
    rig = (out / "rigidity.csv").read_text().splitlines()
    assert rig[0].startswith("t,n_nodes,n_edges") and len(rig) == 1 + len(t)


def test_replay_yaml_runs_covis_localize_and_reproduces_positions(
        short: tuple[DemoOutcome, Path], tmp_path: Path) -> None:
    outcome, out = short
    cfg = load_run_config(out / "replay.yaml")     # a valid covis localize config as is
    assert cfg.origin == outcome.run.team.origin and cfg.epoch_topic == "/covis/epoch"
    res = CliRunner().invoke(app, ["localize", str(out / "mission.mcap"), "--config",
                                   str(out / "replay.yaml"), "--out", str(tmp_path), "-q"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["epochs"] == outcome.run.t_s.size
    demo, replay = read_positions(out / "positions.csv"), read_positions(tmp_path /
                                                                         "positions.csv")
    assert demo.keys() == replay.keys()
    oriented = _oriented_from(outcome)
    err = {k: float(np.hypot(demo[k][0] - replay[k][0], demo[k][1] - replay[k][1]))
           for k in demo}
    before = [e for k, e in err.items() if k[0] < oriented]
    after = [e for k, e in err.items() if k[0] >= oriented]
    # through the orientation from the recorded scans and the calibration manoeuvre
    # (the frame yaw offsets the mission handed its localizer, from the MCAP)
    assert before and after and max(err.values()) < 0.01
    assert replay_yaml_inputs(out) == "/covis/localizer/input"
    # the replay runs the demo's own localizer settings
    replay_cfg = yaml.safe_load((out / "replay.yaml").read_text())
    resolved = yaml.safe_load((out / "config.resolved.yaml").read_text())
    assert replay_cfg["localizer"] == resolved["localizer"]


def replay_yaml_inputs(out: Path) -> str | None:
    """The localizer-inputs topic replay.yaml names, checked to be in the MCAP with the
    frame offsets of every robot but the origin."""
    topic = yaml.safe_load((out / "replay.yaml").read_text()).get("localizer_inputs")
    frames: set[str] = set()
    with (out / "mission.mcap").open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _s, _c, _m, ros in reader.iter_decoded_messages(topics=[topic]):
            frames |= {st.name for st in ros.status if st.name.startswith("covis/frame/")}
    assert frames >= {"covis/frame/mav0", "covis/frame/mav1"}
    return str(topic)


def _png_width(png: bytes) -> int:
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and png[12:16] == b"IHDR"
    return int.from_bytes(png[16:20], "big")


def test_report_figures_are_wide_and_the_node_crlb_section_is_there(
        short: tuple[DemoOutcome, Path]) -> None:
    import base64
    from html.parser import HTMLParser

    class Imgs(HTMLParser):
        def __init__(self) -> None:
            super().__init__()
            self.src: list[str] = []

        def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
            if tag == "img":
                self.src.append(dict(attrs).get("src") or "")

    _, out = short
    text = (out / "report.html").read_text()
    p = Imgs()
    p.feed(text)
    assert len(p.src) >= 4 and "failed:" not in text
    for src in p.src:
        assert _png_width(base64.b64decode(src.split(",", 1)[1])) >= 1000
    assert "Per-node error and CRLB" in text and "RMSE / CRLB" in text
    vs = json.loads((out / "metrics.json").read_text())["localization_vs_crlb"]
    per = [v for v in vs["per_node"].values() if v["samples"]]
    assert vs["mav_samples"] > 0 and per and all(v["crlb_rms_m"] > 0 for v in per)
    # the 3D view has the robots and their estimated paths
    assert "estimated path" in text and "(MAV)" in text and "(UGV)" in text


def test_twelve_distinct_robot_colours_and_legend_outside() -> None:
    import matplotlib.colors as mcolors

    from covis.report.style import legend_outside, png_bytes, pyplot, robot_color

    rgb = np.array([mcolors.to_rgb(robot_color(k)) for k in range(12)])
    d = np.linalg.norm(rgb[:, None] - rgb[None], axis=2) + np.eye(12) * 9
    assert d.min() > 0.25            # every pair clearly apart
    from covis.report.style import BLIND_SPOT_COLOR, MAPPED_OBSTACLE_COLOR, UGV_COLOR
    for feature in (BLIND_SPOT_COLOR, MAPPED_OBSTACLE_COLOR, UGV_COLOR):   # scene features apart
        assert np.linalg.norm(rgb - np.array(mcolors.to_rgb(feature)), axis=1).min() > 0.25
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(3, 2))
    for k in range(12):
        ax.plot([0, 1], [k, k + 1], color=robot_color(k), label=f"mav{k}")
    leg = legend_outside(ax)
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    a, b = ax.get_window_extent(r), leg.get_window_extent(r)
    assert b.x0 >= a.x1             # the legend is right of the axes, not over the data
    assert _png_width(png_bytes(fig)) >= 1000


def test_phase_labels_never_overlap_when_three_rows_suffice() -> None:
    """label_rows against the interval-graph bound: whenever at most three labels (widened by
    the gap) cover any point, labels of one row keep the gap; else it still returns a row."""
    from covis.report.figures import label_rows

    rng = np.random.default_rng(3)
    gap = 4.0
    checked = 0
    for _ in range(300):
        n = int(rng.integers(1, 12))
        x0 = np.sort(rng.uniform(0, 400, n))
        w = rng.uniform(10, 90, n)
        ext = [(float(a), float(a + b)) for a, b in zip(x0, w, strict=True)]
        rows = label_rows(ext, n_rows=3, gap_px=gap)
        assert len(rows) == n and all(0 <= r < 3 for r in rows)
        # depth: most labels, each widened by the gap on its right, over one point
        pts = np.concatenate([x0, x0 + w + gap - 1e-9])
        depth = max(int(np.sum((x0 <= p) & (p < x0 + w + gap))) for p in pts)
        if depth > 3:
            continue
        checked += 1
        for r in range(3):
            mine = sorted(e for e, rr in zip(ext, rows, strict=True) if rr == r)
            assert all(b[0] - a[1] >= gap - 1e-9 for a, b in itertools.pairwise(mine))
    assert checked > 100
