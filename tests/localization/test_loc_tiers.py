"""The real TIERS recording: node mapping re-derived from the data, and `covis localize`."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from covis.cli import app
from covis.evaluation.node_mapping import derive_node_mapping
from covis.io.bag import iter_messages

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "configs" / "tiers-uwb-case4.yaml"


def _series(bag: Path) -> tuple[dict, dict]:
    ranges: dict[tuple[str, str], list[tuple[float, float]]] = {}
    truth: dict[str, list[tuple[float, np.ndarray]]] = {}
    for m in iter_messages(bag):
        t = m.t_ns * 1e-9
        if (g := re.match(r"/uwb/tof/n_(\w+)/n_(\w+)/distance$", m.topic)):
            ranges.setdefault((g[1], g[2]), []).append((t, m.msg.range))  # type: ignore[attr-defined]
        elif (g := re.match(r"/vrpn_client_node/(\w+)/pose$", m.topic)):
            p = m.msg.pose.position  # type: ignore[attr-defined]
            truth.setdefault(g[1], []).append((t, np.array([p.x, p.y, p.z])))
    rr = {k: (np.array([a for a, _ in v]), np.array([b for _, b in v])) for k, v in ranges.items()}
    tt = {k: (np.array([a for a, _ in v]), np.stack([b for _, b in v])) for k, v in truth.items()}
    return rr, tt


@pytest.fixture(scope="module")
def tiers(shared_data: Path) -> Path:
    return shared_data / "tiers-uwb-case4-test1"


def test_node_mapping_rederived_matches_config(tiers: Path) -> None:
    ranges, truth = _series(tiers)
    mapping = derive_node_mapping(ranges, truth)
    cfg = yaml.safe_load(CONFIG.read_text())
    # the config keeps the mapping as truth topics: /vrpn_client_node/<robot>/pose
    from_config = {str(n): (c["truth"].split("/")[2] if c and c.get("truth") else None)
                   for n, c in cfg["nodes"].items()}
    assert mapping.assignment == from_config
    assert mapping.n_candidates == 40320 and mapping.margin > 1.05
    assert 0.2 < mapping.offset_m < 0.6          # "a bias of a few tens of centimetres"


def test_node_mapping_synthetic_moving_robots() -> None:
    rng = np.random.default_rng(0)
    t = np.linspace(0, 30, 300)
    robots = {f"r{k}": (t, np.c_[rng.uniform(0, 8) + np.cos(0.1 * (k + 1) * t + k),
                                 rng.uniform(0, 8) + np.sin(0.2 * (k + 1) * t),
                                 np.zeros_like(t)]) for k in range(4)}
    on = {"a": "r2", "b": "r0", "c": "r3", "d": "r1"}
    ranges = {}
    names = sorted(on)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            d = np.linalg.norm(robots[on[a]][1] - robots[on[b]][1], axis=1)
            ranges[(a, b)] = (t, d + 0.3 + rng.normal(0, 0.05, len(t)))
    m = derive_node_mapping(ranges, robots)
    assert m.assignment == on and m.offset_m == pytest.approx(0.3, abs=0.02)
    assert m.margin > 2


def test_localize_tiers_end_to_end(tiers: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["localize", str(tiers), "--config", str(CONFIG),
                                   "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    m = json.loads((out / "metrics.json").read_text())
    # the config selects the range tracker (localizer.tracker): parked robots here
    assert m["epochs"] >= 340 and m["evaluated_epochs"] >= m["epochs"] - 15
    assert m["localized_fraction"] >= 0.9
    assert m["bias_calibrated"] and 0.1 < m["range_bias_common_m"] < 0.5
    # measured on this recording (docs/tiers-uwb-case4.md): aligned body-frame rmse ~0.14 m;
    # against the antenna with a lever arm fitted, ~0.064 m, leave-one-robot-out ~0.083 m
    assert m["rmse_m"] < 0.2 and m["p90_m"] < 0.3
    ant = m["antenna_frame_truth"]
    assert ant["rmse_m"] < 0.08 and ant["loro_rmse_m"] < 0.1
    assert ant["body_rmse_after_s_m"] > ant["rmse_after_s_m"]   # the antenna is off the body
    assert 0 < m["pair_error_cm"]["s50"] < m["pair_error_cm"]["s90"] < 40
    assert m["rejected_ranges"]["duplicate"] > 7000       # n_a/n_b and n_b/n_a copies
    assert m["nlos_rejected"] == m["rejected_ranges"]["nlos_gated"] > 0
    rig = (out / "rigidity.csv").read_text().splitlines()
    assert len(rig) == m["epochs"] + 1 and rig[-1].endswith(",LOCALIZED")
    pos = (out / "positions.csv").read_text().splitlines()
    assert len(pos) == 1 + 8 * m["localized_epochs"]
    names = sorted(p.name for p in (out / "trajectories").iterdir())
    assert names == sorted([f"{k}.tum" for k in range(1, 9)]
                           + [f"{k}_true.tum" for k in range(1, 8)])
    resolved = yaml.safe_load((out / "config.resolved.yaml").read_text())
    assert resolved["origin"] == "1" and resolved["localizer"]["tracker"]["bias"] == "common"
    assert resolved["mission"]["mode"] == "localize"
