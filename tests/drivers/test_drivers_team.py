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
