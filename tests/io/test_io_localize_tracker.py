"""`covis localize` with the range tracker selected (``localizer.tracker``), end to end on
a synthetic bag with surveyed anchors: outputs, metrics against the simulator's truth,
truth TUMs, and the resolved config repeating the run."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from covis.cli import app
from covis.sim.uwb_bag import static_layout, write_tiers_bag

NODES = [str(i) for i in range(6)]
ANCHORS = ("0", "1", "2")


@pytest.fixture(scope="module")
def bag_and_team(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    team = static_layout(np.random.default_rng(11), 6, duration_s=8.0, sigma_m=0.05)
    # truth at 10 Hz (the layout is parked: its two samples repeated)
    t_ns = np.arange(0, 8_000_000_001, 100_000_000, dtype=np.int64)
    team = dataclasses.replace(team, truth_t_ns=t_ns, truth_xy_yaw={
        k: np.repeat(v[:1], len(t_ns), axis=0) for k, v in team.truth_xy_yaw.items()})
    bag = write_tiers_bag(team, tmp_path_factory.mktemp("bag") / "static",
                          truth_nodes=tuple(NODES))
    return bag, team


def _config(tmp: Path, team: object, **tracker: object) -> Path:
    truth = team.truth_xy_yaw  # type: ignore[attr-defined]
    nodes: dict[str, dict[str, object]] = {}
    for n in NODES:
        if n in ANCHORS:   # the survey: declared positions (the simulator's layout)
            nodes[n] = {"position": [float(truth[n][0, 0]), float(truth[n][0, 1]), 0.0],
                        "position_sigma_m": 0.01}
        else:
            nodes[n] = {"truth": f"/vrpn_client_node/turtlebot{n}/pose"}
    cfg = {"nodes": nodes, "origin": "0", "axis": "1", "epoch_s": 0.1,
           "localizer": {"tracker": {"bias": "none", **tracker}}}
    path = tmp / "tracker.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def _run(bag: Path, cfg: Path, out: Path) -> dict[str, object]:
    res = CliRunner().invoke(app, ["localize", str(bag), "--config", str(cfg),
                                   "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    m: dict[str, object] = json.loads((out / "metrics.json").read_text())
    return m


def test_tracker_through_covis_localize(bag_and_team: tuple[Path, object],
                                        tmp_path: Path) -> None:
    bag, team = bag_and_team
    out = tmp_path / "out"
    m = _run(bag, _config(tmp_path, team), out)
    truth = team.truth_xy_yaw  # type: ignore[attr-defined]
    # anchored: positions in the survey frame, scored without alignment
    assert m["rmse_unaligned_m"] < 0.08               # sigma 0.05 m ranges, 8 s
    assert m["localized_fraction"] >= 0.9
    pe = m["pair_error_cm"]
    assert 0 <= pe["s50"] <= pe["s75"] <= pe["s90"] < 10
    assert m["nlos_rejected"] >= 0 and m["ambiguous_nodes"] == []
    assert set(m["anchor_residual_sigma"]) == set(ANCHORS) and m["anchors_disagreeing"] == []
    rows = (out / "positions.csv").read_text().splitlines()
    assert rows[0] == "t,node,x,y,sigma_x_m,sigma_y_m,frame"
    last: dict[str, list[str]] = {}
    for r in rows[1:]:
        f = r.split(",")
        assert len(f) == 7 and f[6] == "antenna"
        assert 0 < float(f[4]) < 1 and 0 < float(f[5]) < 1
        last[f[1]] = f
    for n in NODES:   # the last epoch against the simulator's layout, no alignment
        err = math.hypot(float(last[n][2]) - truth[n][0, 0], float(last[n][3]) - truth[n][0, 1])
        assert err < 0.1, (n, err)
    states = [r.split(",")[-1] for r in (out / "rigidity.csv").read_text().splitlines()[1:]]
    assert states[-1] == "LOCALIZED"
    # truth TUMs beside the estimates: the simulator's truth, for evo
    for n in NODES[3:]:
        tum = np.loadtxt(out / "trajectories" / f"{n}_true.tum")
        np.testing.assert_allclose(tum[:, 1:3], np.broadcast_to(truth[n][0, :2], tum[:, 1:3].shape),
                                   atol=1e-9)
        assert (out / "trajectories" / f"{n}.tum").is_file()
    # the resolved config holds the mission mode and repeats the run exactly
    resolved = yaml.safe_load((out / "config.resolved.yaml").read_text())
    assert resolved["mission"]["mode"] == "localize"
    assert resolved["localizer"]["tracker"]["bias"] == "none"
    again = tmp_path / "again"
    _run(bag, out / "config.resolved.yaml", again)
    assert (again / "positions.csv").read_bytes() == (out / "positions.csv").read_bytes()


def test_localize_config_refuses_a_full_mission(bag_and_team: tuple[Path, object],
                                                tmp_path: Path) -> None:
    bag, team = bag_and_team
    cfg = _config(tmp_path, team)
    raw = yaml.safe_load(cfg.read_text())
    raw["mission"] = {"mode": "full"}
    cfg.write_text(yaml.safe_dump(raw))
    res = CliRunner().invoke(app, ["localize", str(bag), "--config", str(cfg),
                                   "--out", str(tmp_path / "o"), "--quiet"])
    assert res.exit_code == 2 and "mission" in res.output and "localize" in res.output
