"""plan.json: one format for `covis plan` and the demo, the neighbourhood geometry in it."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from covis.io.plan_json import PLAN_FORMAT, plan_document, write_plan_json
from covis.planning.results import MavTrajectory, MissionPlan, SkippedRegion, UgvTrajectory
from covis.planning.scenario import PlanningScenario

SCENARIO = {
    "fov_h_rad": 1.2, "fov_v_rad": 0.6,
    "ugvs": [{"id": "u0", "x": 0.0, "y": 0.0, "yaw": 0.3}],
    "mavs": [{"id": "m0", "x": 1.0, "y": 0.5, "altitude_m": 1.5}],
    "limits": {"max_speed_m_s": 1.0, "max_accel_m_s2": 0.5, "turning_radius_m": 0.5,
               "min_altitude_m": 0.5, "max_altitude_m": 4.0},
    "obstacles": [{"min": [2.0, -1.0, 0.0], "max": [3.0, 1.0, 1.2]}],
    "neighborhoods": [{"x": 4.0, "y": 0.0, "radius": 0.5}, {"x": 2.0, "y": 2.5, "radius": 0.8}],
}


def _plan(constrained: bool) -> MissionPlan:
    t = np.arange(0.0, 1.0001, 0.05)
    mav = np.column_stack([t, 1 + t, 0.5 + 2 * t, 1.5 + 0 * t, 0 * t, 0 * t + 1.0])
    ugv = np.column_stack([t, 0 * t, 0 * t, 0.3 + 0 * t])
    return MissionPlan(makespan_s=1.0, dt_s=0.05, constrained=constrained,
                       ugvs=(UgvTrajectory("u0", ugv),),
                       mavs=(MavTrajectory("m0", "u0", (1,), mav),),
                       visit_disks={1: (2.1, 2.4, 0.3)},
                       skipped=(SkippedRegion(0, "no line of sight from u0"),))


def test_plan_document_carries_the_geometry_and_both_plans(tmp_path: Path) -> None:
    sc = PlanningScenario.model_validate(SCENARIO)
    ours, base = _plan(True), _plan(False)
    doc = plan_document(ours, base, sc, t_start_s=12.5, source_index=[3, 5],
                        notes=["region 4: dropped"])
    path = write_plan_json(tmp_path / "plan.json", doc)
    back = json.loads(path.read_text())
    assert back["format"] == PLAN_FORMAT and back["frame"] == "common"
    assert back["t_start_s"] == 12.5 and back["fov_v_rad"] == 0.6
    hoods = back["neighborhoods"]
    assert [(h["x"], h["y"], h["radius"]) for h in hoods] == [
        (n["x"], n["y"], n["radius"]) for n in SCENARIO["neighborhoods"]]
    assert [h["source_index"] for h in hoods] == [3, 5]
    assert hoods[0]["skipped"] == "no line of sight from u0" and hoods[0]["visit_disk"] is None
    x, y, r = hoods[1]["visit_disk"]
    # the aimed disk lies inside its region
    assert math.hypot(x - 2.0, y - 2.5) + r <= 0.8 + 1e-12 and hoods[1]["skipped"] is None
    assert back["obstacles"] == [{"min": [2.0, -1.0, 0.0], "max": [3.0, 1.0, 1.2]}]
    assert back["ugvs"] == [{"id": "u0", "x": 0.0, "y": 0.0, "yaw": 0.3}]
    assert back["skipped"] == [{"region": 0, "reason": "no line of sight from u0"}]
    assert back["notes"] == ["region 4: dropped"] and back["baseline_error"] is None
    for key in ("ours", "baseline"):
        m = back[key]["mavs"][0]
        assert m["visits"] == [1] and m["tracker"] == "u0"
        np.testing.assert_allclose(np.array(m["samples"]), ours.mavs[0].samples, atol=1e-6)


def test_plan_document_without_baseline_and_bad_index() -> None:
    sc = PlanningScenario.model_validate(SCENARIO)
    doc = plan_document(_plan(True), None, sc, baseline_error="baseline could not be timed")
    assert doc["baseline"] is None and doc["baseline_error"] == "baseline could not be timed"
    assert [h["source_index"] for h in doc["neighborhoods"]] == [0, 1]
    with pytest.raises(ValueError, match="source_index"):
        plan_document(_plan(True), None, sc, source_index=[0])


def test_covis_plan_writes_this_format(tmp_path: Path) -> None:
    import yaml
    from typer.testing import CliRunner

    from covis.cli import app

    scn = tmp_path / "s.yaml"   # the MAV starts in view of its tracker
    scn.write_text(yaml.safe_dump({**SCENARIO, "fov_v_rad": 0.8,
                                   "mavs": [{"id": "m0", "x": 4.0, "y": 3.5, "altitude_m": 1.5}]}))
    res = CliRunner().invoke(app, ["plan", str(scn), "--out", str(tmp_path / "o"),
                                   "--no-figures"])
    assert res.exit_code == 0, res.output
    doc = json.loads((tmp_path / "o" / "plan.json").read_text())
    assert doc["format"] == PLAN_FORMAT and doc["baseline"] is not None
    assert [(h["x"], h["y"], h["radius"]) for h in doc["neighborhoods"]] == [
        (n["x"], n["y"], n["radius"]) for n in SCENARIO["neighborhoods"]]
    skipped = {s["region"] for s in doc["skipped"]}
    visited = {v for m in doc["ours"]["mavs"] for v in m["visits"]}
    assert skipped | visited == {0, 1} and not skipped & visited
    for h in doc["neighborhoods"]:
        assert (h["skipped"] is None) == (h["region"] in visited)
        if h["visit_disk"] is not None:
            x, y, r = h["visit_disk"]
            assert math.hypot(x - h["x"], y - h["y"]) + r <= h["radius"] + 1e-9
