"""`covis plan SCENARIO.yaml --out DIR`: happy path and every bad-input case (exit 2, one line)."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from covis.cli import app

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "plan" / "two_mavs.yaml"

SMALL = {
    "fov_h_rad": 1.5708, "fov_v_rad": 0.438,
    "ugvs": [{"id": "ugv1", "x": 0.0, "y": 0.0, "yaw": 0.0, "lidar_height_m": 0.4,
              "max_yaw_rate_rad_s": 0.6}],
    "mavs": [{"id": "mav1", "x": 2.5, "y": 0.65, "altitude_m": 0.8},
             {"id": "mav2", "x": 2.5, "y": -0.65, "altitude_m": 0.8}],
    "limits": {"max_speed_m_s": 1.0, "max_accel_m_s2": 0.5, "turning_radius_m": 0.5,
               "min_altitude_m": 0.5, "max_altitude_m": 4.0},
    "obstacles": [{"min": [3.0, -1.0, 0.0], "max": [4.0, 1.0, 1.2]}],
    "neighborhoods": [{"x": 5.0, "y": 3.0, "radius": 0.5}, {"x": 5.0, "y": -2.5, "radius": 0.5},
                      {"x": 7.0, "y": 2.0, "radius": 0.5}],
}


def _run(args: list[str]) -> tuple[int, str, str]:
    res = CliRunner().invoke(app, ["plan", *args])
    return res.exit_code, res.stdout, res.stderr


def test_example_writes_plan_report_scenario_and_three_figures(tmp_path: Path) -> None:
    code, out, err = _run([str(EXAMPLE), "--out", str(tmp_path), "--seed", "0"])
    assert code == 0, err
    summary = json.loads(out)
    for name in ("plan.json", "report.json", "scenario.resolved.yaml",
                 "paths.png", "profiles.png", "separation.png"):
        assert (tmp_path / name).is_file() and (tmp_path / name).stat().st_size > 0
    for png in ("paths.png", "profiles.png", "separation.png"):
        assert (tmp_path / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    plan = json.loads((tmp_path / "plan.json").read_text())
    assert plan["fov_h_rad"] == pytest.approx(1.5708)
    assert summary["ours"]["ok"] is True
    assert summary["ours"]["makespan_s"] == pytest.approx(plan["ours"]["makespan_s"])
    # the neighbourhood right behind the 1.2 m box is reported, not planned
    skipped = {s["region"]: s["reason"] for s in plan["skipped"]}
    assert "line of sight" in skipped[0]
    visited = sorted(v for m in plan["ours"]["mavs"] for v in m["visits"])
    assert visited == sorted(set(range(11)) - set(skipped))
    resolved = yaml.safe_load((tmp_path / "scenario.resolved.yaml").read_text())
    assert resolved["planner"]["fov_margin_rad"] > 0 and resolved["obstacles"][0]["min"] == [3, -1, 0]
    t = np.array(plan["ours"]["mavs"][0]["samples"])[:, 0]
    assert np.allclose(np.diff(t), 0.05)


def _case(tmp_path: Path, name: str, data: object | str) -> Path:
    p = tmp_path / f"{name}.yaml"
    p.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return p


def _edit(fn) -> dict:  # type: ignore[no-untyped-def]
    d = copy.deepcopy(SMALL)
    fn(d)
    return d


BAD = {
    "bad_yaml": ("fov_h_rad: [1.5\nugvs: {", "invalid YAML"),
    "not_mapping": ("- 1\n- 2\n", "expected a mapping"),
    "missing_limits": (_edit(lambda d: d.pop("limits")), "limits: Field required"),
    "wrong_type": (_edit(lambda d: d["neighborhoods"][1].update(radius="big")),
                   "neighborhoods[1].radius"),
    "non_finite": (_edit(lambda d: d["mavs"][0].update(x=math.inf)), "mavs[0].x"),
    "nan": ("fov_h_rad: .nan\n", "fov_h_rad"),
    "box_min_gt_max": (_edit(lambda d: d["obstacles"][0].update(min=[5.0, -1.0, 0.0])),
                       "obstacles[0]: min x (5.0) must be smaller than max x (4.0)"),
    "inside_hull_one_ugv": (_edit(lambda d: d["neighborhoods"].append(
        {"x": 0.3, "y": 0.0, "radius": 0.5})), "neighborhoods[3]"),
    "inside_hull_two_ugvs": (_edit(lambda d: (d["ugvs"].append(
        {"id": "ugv2", "x": 0.0, "y": 6.0, "yaw": 0.0}), d["neighborhoods"].append(
        {"x": 0.0, "y": 3.0, "radius": 0.2}))), "neighborhoods[3]"),
    "inside_hull_three_ugvs": (_edit(lambda d: (d["ugvs"].extend(
        [{"id": "ugv2", "x": 0.0, "y": 6.0, "yaw": 0.0}, {"id": "ugv3", "x": -4.0, "y": 3.0,
                                                        "yaw": 0.0}]), d["neighborhoods"].append(
        {"x": -1.0, "y": 3.0, "radius": 0.3}))), "convex hull of the UGVs"),
    "too_few_regions": (_edit(lambda d: d.update(neighborhoods=d["neighborhoods"][:1])),
                        "1 neighbourhood(s) for 2 MAVs"),
    "mav_outside_fov": (_edit(lambda d: d["mavs"][1].update(x=-2.0, y=0.0)), "mavs[1]"),
    "duplicate_id": (_edit(lambda d: d["mavs"][1].update(id="mav1")), "mavs[1].id"),
    "unknown_key": (_edit(lambda d: d["neighborhoods"][0].update(radius_m=0.5)),
                    "neighborhoods[0].radius_m: unknown key (did you mean 'radius'?)"),
    "mavs_too_close": (_edit(lambda d: d["mavs"][1].update(y=0.0)), "closer than the separation"),
    "start_out_of_los": (_edit(lambda d: d["mavs"][1].update(x=5.0, y=0.0, altitude_m=0.6)),
                         "mavs[1]"),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_input_exits_2_with_one_line_naming_the_item(tmp_path: Path, name: str) -> None:
    data, needle = BAD[name]
    path = _case(tmp_path, name, data)
    code, out, err = _run([str(path), "--out", str(tmp_path / "out")])
    lines = err.strip().splitlines()
    assert code == 2, (out, err)
    assert len(lines) == 1 and "Traceback" not in err, err
    assert str(path) in lines[0] and needle in lines[0], lines[0]
    assert not (tmp_path / "out" / "plan.json").exists()


def test_missing_file_and_bad_dt(tmp_path: Path) -> None:
    code, _, err = _run([str(tmp_path / "nope.yaml"), "--out", str(tmp_path)])
    assert code == 2 and len(err.strip().splitlines()) == 1 and "nope.yaml" in err
    code, _, err = _run([str(EXAMPLE), "--out", str(tmp_path), "--dt", "0.1"])
    assert code == 2 and "--dt" in err
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, _, err = _run([str(EXAMPLE), "--out", str(blocker)])
    assert code == 2 and "--out" in err and len(err.strip().splitlines()) == 1
