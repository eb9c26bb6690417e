"""The mission's team from the hardware config: mounts per robot, refusals."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from covis.drivers.config import HardwareConfig, load_hardware_config
from covis.drivers.team import team_spec
from covis.drivers.topics import camera_extrinsics
from covis.errors import CovisError, InputError

EXAMPLE = Path(__file__).resolve().parents[2] / "configs" / "hardware" / "team-2ugv-3mav.yaml"


def test_example_team_carries_every_mount() -> None:
    hw = load_hardware_config(EXAMPLE)
    team = team_spec(hw, origin="ugv1", axis="ugv2",
                     start_in_view_of={"mav1": "ugv1", "mav2": "ugv1", "mav3": "ugv2"})
    assert team.ugv_ids == ("ugv1", "ugv2") and team.mav_ids == ("mav1", "mav2", "mav3")
    assert team.origin == "ugv1" and team.axis == "ugv2"
    for u in team.ugvs:
        assert u.lidar_height_m == pytest.approx(0.41)        # lidar.T_base_sensor z
        assert u.antenna_m == pytest.approx((0.0, 0.0, 0.62))
    cams = camera_extrinsics(hw)
    for m in team.mavs:
        assert m.antenna_m == pytest.approx((0.0, 0.0, -0.06))
        assert m.T_body_cam is not None
        np.testing.assert_allclose(np.asarray(m.T_body_cam), cams[m.id], atol=1e-12)
        # 15 deg down, 9 cm ahead, 2 cm below (by hand): optical z (forward) in the body
        np.testing.assert_allclose(np.asarray(m.T_body_cam)[:3, 2],
                                   [math.cos(0.2618), 0.0, -math.sin(0.2618)], atol=1e-12)
        np.testing.assert_allclose(np.asarray(m.T_body_cam)[:3, 3], [0.09, 0.0, -0.02])
    assert [m.start_in_view_of for m in team.mavs] == ["ugv1", "ugv1", "ugv2"]


def test_node_ids_and_anchors() -> None:
    hw = HardwareConfig.model_validate({"robots": {
        "a": {"role": "ugv", "uwb": {"node": "7"}},
        "b": {"role": "mav", "uwb": {"node": "8"}},
        "pole": {"role": "anchor", "uwb": {"node": "9"}},
        "nouwb": {"role": "mav"},
    }})
    team = team_spec(hw, origin="a", axis="pole", start_in_view_of={"b": "a"})
    assert team.ugv_ids == ("7",) and team.mav_ids == ("8",) and team.static_nodes == ("9",)
    assert team.axis == "9" and team.mavs[0].start_in_view_of == "7"
    assert team.mavs[0].T_body_cam is None                    # no camera: the shared mount
    with pytest.raises(InputError, match="nouwb"):
        team_spec(hw, origin="a", axis="nouwb")


@pytest.mark.parametrize(("rpy", "ok"), [
    ([0.0, 0.0, 0.0], True), ([math.pi, 0.0, 0.0], True),      # upright or upside down
    ([0.0, 0.0, math.pi / 2], False), ([math.pi / 2, 0.0, 0.0], False),
    ([0.0, 0.2, 0.0], False),
])
def test_lidar_mounts_the_mission_cannot_model_are_refused(rpy: list[float], ok: bool) -> None:
    hw = HardwareConfig.model_validate({"robots": {
        "u": {"role": "ugv", "uwb": {}, "lidar": {"topic": "/u/l", "T_base_sensor": {
            "xyz_m": [0.1, 0.0, 0.5], "rpy_rad": rpy}}},
        "m": {"role": "mav", "uwb": {}}}})
    if ok:
        assert team_spec(hw, origin="u", axis="m").ugvs[0].lidar_height_m == 0.5
    else:
        with pytest.raises(InputError, match=r"robots\.u\.lidar\.T_base_sensor"):
            team_spec(hw, origin="u", axis="m")


def test_the_mission_takes_each_mavs_camera_extrinsic() -> None:
    from covis.mission import Mission

    hw = load_hardware_config(EXAMPLE)
    team = team_spec(hw, origin="ugv1", axis="ugv2")
    Mission(team, rng=np.random.default_rng(0))               # rigid extrinsics: accepted
    bad = team.model_copy(update={"mavs": (team.mavs[0].model_copy(update={
        "T_body_cam": ((2.0, 0, 0, 0), (0, 1.0, 0, 0), (0, 0, 1.0, 0), (0, 0, 0, 1.0))}),
        *team.mavs[1:])})
    with pytest.raises(CovisError, match="camera extrinsic of mav1"):
        Mission(bad, rng=np.random.default_rng(0))


def test_surveyed_launch_headings_reach_the_mission_as_priors() -> None:
    """The operator's survey (yaw, sigma per robot) in the config, or over it with
    ``--heading``, is each robot's frame-offset prior in the mission."""
    from typer.testing import CliRunner

    from covis.cli import app
    from covis.cli.driver import _with_headings
    from covis.mission import Mission

    hw = HardwareConfig.model_validate({"robots": {
        "a": {"role": "ugv", "uwb": {"node": "7"}},
        "b": {"role": "mav", "uwb": {"node": "8"}, "launch_heading": {"yaw_deg": 30.0,
                                                                    "sigma_deg": 2.0}},
        "c": {"role": "mav", "uwb": {"node": "9"}, "launch_heading": {"yaw_deg": -90.0}},
        "pole": {"role": "anchor", "uwb": {"node": "5"}},
    }})
    team = team_spec(hw, origin="a", axis="pole", start_in_view_of={"b": "a", "c": "a"})
    assert team.launch_heading_prior_rad == pytest.approx({"8": math.radians(30.0),
                                                           "9": math.radians(-90.0)})
    assert team.launch_heading_sigma_by_robot_rad == pytest.approx(
        {"8": math.radians(2.0), "9": math.radians(5.0)})
    frames = Mission(team, rng=np.random.default_rng(0)).frames
    for node, yaw, sigma in (("8", 30.0, 2.0), ("9", -90.0, 5.0)):
        fo = frames.offset(node)
        assert fo.source == "prior" and fo.yaw_rad == pytest.approx(math.radians(yaw))
        assert fo.sigma_rad == pytest.approx(math.radians(sigma))
    # a caller's own priors win over the config's survey
    own = team_spec(hw, origin="a", axis="pole", launch_heading_prior_rad={"7": 0.1})
    assert own.launch_heading_prior_rad == {"7": 0.1} and not own.launch_heading_sigma_by_robot_rad

    over = _with_headings(hw, ["c=45:1.5", "a=10"])
    team = team_spec(over, origin="a", axis="pole")
    assert team.launch_heading_prior_rad == pytest.approx(
        {"7": math.radians(10.0), "8": math.radians(30.0), "9": math.radians(45.0)})
    assert team.launch_heading_sigma_by_robot_rad["9"] == pytest.approx(math.radians(1.5))
    assert team.launch_heading_sigma_by_robot_rad["7"] == pytest.approx(math.radians(5.0))

    for bad, msg in (("c", "expected ROBOT=YAW_DEG[:SIGMA_DEG]"),
                     ("c=abc", "expected ROBOT=YAW_DEG[:SIGMA_DEG]"),
                     ("c=10:0", "expected ROBOT=YAW_DEG[:SIGMA_DEG]"),
                     ("c=nan", "expected ROBOT=YAW_DEG[:SIGMA_DEG]"),
                     ("zz=10", "no robot 'zz'")):
        res = CliRunner().invoke(app, ["driver", "mission", "rec.mcap", "--config", str(EXAMPLE),
                                       "--localize-config", "x.yaml", "--origin", "ugv1",
                                       "--axis", "ugv2", "--heading", bad, "--out", "o"])
        assert res.exit_code == 2, res.output
        lines = [x for x in res.output.splitlines() if x.strip()]
        assert len(lines) == 1 and lines[0].startswith(f"covis: error: --heading {bad!r}: ")
        assert msg in lines[0]
