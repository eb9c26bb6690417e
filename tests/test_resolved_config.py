"""``config.resolved.yaml`` holds every config in force, and repeats the run from it alone.

``covis demo --config OUT/config.resolved.yaml`` and ``covis localize --config
OUT/config.resolved.yaml`` must give the same results as the run that wrote the file.
The demo runs at a small size (1500 lidar points, 40x24 depth images, at most four
neighbourhoods) so that two runs stay cheap; the mission itself is the full one.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from _range_bag import PATTERN, write_range_bag
from covis.cli import app
from covis.errors import InputError
from covis.sim.demo_config import DemoConfig, demo_config, load_demo_config
from covis.sim.mission_driver import DriverConfig
from covis.sim.scenario import default_scenario

SMALL_DRIVER = DriverConfig(lidar_points=1500, depth_width=40, depth_height=24,
                            depth_rate_hz=0.5, log_scan_points=300, log_scan_every=20)


def _small_config() -> DemoConfig:
    cfg = demo_config(default_scenario(7), seed=7, driver=SMALL_DRIVER,
                      mission_overrides={"max_neighborhoods": 8})
    planner = cfg.planner.model_copy(
        update={"options": cfg.planner.options.model_copy(update={"max_iterations": 2})})
    return cfg.model_copy(update={"planner": planner})


def _write(path: Path, data: dict[str, object]) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _comparable(metrics: dict[str, object]) -> dict[str, object]:
    """metrics.json without the wall-clock entries (they differ from run to run)."""
    out = {k: v for k, v in metrics.items() if k != "runtime_s"}
    phases = dict(out["phases"])  # type: ignore[call-overload]
    phases.pop("wall_s")
    out["phases"] = phases
    return out


def test_demo_resolved_config_has_every_section(tmp_path: Path) -> None:
    cfg = _small_config()
    resolved = cfg.resolved()
    assert list(resolved) == ["seed", "scenario", "team", "driver", "mission", "localizer",
                              "planner", "notes"]
    for model in ("uwb", "vio", "rangefinder", "lidar", "camera"):   # the noise models
        assert resolved["scenario"][model], model
    assert resolved["mission"]["max_neighborhoods"] == 8
    assert resolved["planner"]["options"]["max_iterations"] == 2
    assert resolved["driver"]["lidar_points"] == 1500
    assert resolved["localizer"]["smoothing"]["range_sigma_m"] > 0
    back = load_demo_config(_write(tmp_path / "c.yaml", resolved))
    assert back == cfg.model_copy(update={"team": cfg.derived_team()})


def test_demo_repeats_from_its_output_folder(tmp_path: Path) -> None:
    runner = CliRunner()
    first = tmp_path / "first"
    res = runner.invoke(app, ["demo", "--config", str(_write(tmp_path / "c.yaml",
                                                             _small_config().resolved())),
                              "--out", str(first)])
    assert res.exit_code == 0, res.output
    again = tmp_path / "again"
    res = runner.invoke(app, ["demo", "--config", str(first / "config.resolved.yaml"),
                              "--out", str(again)])
    assert res.exit_code == 0, res.output
    m1 = json.loads((first / "metrics.json").read_text())
    m2 = json.loads((again / "metrics.json").read_text())
    assert m1["planning"]["planned"] and m1["reconstruction"]["merged_points"] > 0
    assert _comparable(m1) == _comparable(m2)
    for name in ("config.resolved.yaml", "plan.json"):
        assert (first / name).read_bytes() == (again / name).read_bytes(), name
    for traj in sorted((first / "trajectories").iterdir()):
        assert traj.read_bytes() == (again / "trajectories" / traj.name).read_bytes()


def test_demo_config_is_checked(tmp_path: Path) -> None:
    resolved = _small_config().resolved()
    resolved["team"]["origin"] = resolved["team"]["axis"]   # type: ignore[index]
    with pytest.raises(InputError, match="team"):
        load_demo_config(_write(tmp_path / "team.yaml", resolved))
    resolved = _small_config().resolved()
    resolved["scenario"]["uwb"]["sigma"] = 0.2   # type: ignore[index]
    with pytest.raises(InputError, match=r"scenario\.uwb\.sigma: unknown key"):
        load_demo_config(_write(tmp_path / "typo.yaml", resolved))
    res = CliRunner().invoke(app, ["demo", "--config", str(tmp_path / "typo.yaml"), "--seed", "3",
                                   "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "either --config or" in res.stderr
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------ covis localize

XY = {"1": (0.0, 0.0), "2": (4.0, 0.0), "3": (4.5, 3.0), "4": (-0.5, 2.5)}


def _bag(path: Path, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    return write_range_bag(path, XY, epochs=60, noise_m=lambda: 0.2 + 0.05 * rng.normal())


def test_localize_repeats_from_its_output_folder(tmp_path: Path) -> None:
    bag = _bag(tmp_path / "bag")
    cfg = _write(tmp_path / "cfg.yaml", {
        "ranges": {"topic_pattern": PATTERN, "max_range_m": 30.0},
        "nodes": {n: {} for n in XY}, "origin": "1", "axis": "2",
        "localizer": {"bias": {"mode": "common", "calibration_s": 2.0},
                      "smoothing": {"range_sigma_m": 0.05}},
        "notes": "synthetic square with a 0.2 m range bias"})
    runner = CliRunner()
    first, again = tmp_path / "first", tmp_path / "again"
    res = runner.invoke(app, ["localize", str(bag), "-c", str(cfg), "-o", str(first), "-q"])
    assert res.exit_code == 0, res.output
    resolved = yaml.safe_load((first / "config.resolved.yaml").read_text())
    # every setting in force, defaults filled in
    assert resolved["localizer"]["realization"]["huber_m"] > 0
    assert resolved["ranges"]["max_range_m"] == 30.0 and resolved["epoch_s"] == 0.1
    res = runner.invoke(app, ["localize", str(bag), "-c", str(first / "config.resolved.yaml"),
                              "-o", str(again), "-q"])
    assert res.exit_code == 0, res.output
    for name in ("positions.csv", "rigidity.csv", "metrics.json", "config.resolved.yaml"):
        assert (first / name).read_bytes() == (again / name).read_bytes(), name
    metrics = json.loads((first / "metrics.json").read_text())
    assert metrics["localized_epochs"] > 0
    assert metrics["range_bias_common_m"] == pytest.approx(0.2, abs=0.05)


def test_planner_options_reach_the_planner() -> None:
    """The demo config's planner options are the ones the mission's planner plans with."""
    from covis.errors import PlanningError
    from covis.mission.planner import DmtspnPlanner
    from covis.planning.scenario import PlannerOptions

    scenario = {
        "fov_h_rad": 1.5708, "fov_v_rad": 0.438, "ugvs": [{"id": "ugv1", "x": 0.0, "y": 0.0}],
        "mavs": [{"id": "mav1", "x": 2.5, "y": 0.4, "altitude_m": 0.8}],
        "limits": {"max_speed_m_s": 1.0, "max_accel_m_s2": 0.5, "turning_radius_m": 0.5,
                   "min_altitude_m": 0.5, "max_altitude_m": 4.0},
        "neighborhoods": [{"x": 6.0, "y": 0.5, "radius": 0.6}]}
    options = PlannerOptions(max_iterations=1)
    scn, outcome = DmtspnPlanner(options=options).plan(
        scenario, rng=np.random.default_rng(0), t_start_s=0.0)
    assert scn.planner == options and outcome.ours.makespan_s > 0
    # a 0.2 rad FoV margin leaves the MAV's start (0.157 rad above the lidar's axis; half
    # the vertical FoV is 0.219 rad) outside the admissible cone: the planner must refuse it
    elevation = math.atan2(0.8 - 0.4, math.hypot(2.5, 0.4))
    assert 0.219 - 0.2 < elevation < 0.219 - 0.03
    with pytest.raises(PlanningError, match=r"0\.2 rad margin"):
        DmtspnPlanner(options=PlannerOptions(fov_margin_rad=0.2, max_iterations=1)).plan(
            scenario, rng=np.random.default_rng(0), t_start_s=0.0)
