"""Per-MAV depth-camera extrinsics: from the hardware team config to the merged depth points.

A single valid pixel at the principal point, depth ``d``, is the optical-frame point
``(0, 0, d)``: the camera looks along its own x (``camera_link``), so in the MAV body it is
``T_base_sensor`` applied to ``(d, 0, 0)``; the expected world points below are written out by
hand from that (pitch ``p`` down: ``(d cos p, 0, -d sin p)``), not computed by the code under
test.
"""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from covis.drivers.config import HardwareConfig, load_hardware_config
from covis.drivers.topics import camera_extrinsics
from covis.errors import ReconstructionError
from covis.localization.types import Pose
from covis.mission.config import MissionConfig, TeamMav, TeamSpec, TeamUgv
from covis.mission.depth_merge import DepthMerge
from covis.mission.messages import DepthFrame

TEAM_YAML = Path(__file__).resolve().parents[2] / "configs" / "hardware" / "team-2ugv-3mav.yaml"
P15 = 0.2618                      # the example config's camera pitch (15 deg down)


def _team() -> TeamSpec:
    return TeamSpec(ugvs=(TeamUgv(id="ugv1"),), mavs=(TeamMav(id="mav1"), TeamMav(id="mav2")),
                    origin="ugv1", axis="mav1")


def _frame(mav: str, d: float) -> DepthFrame:
    depth = np.zeros((3, 3))
    depth[1, 1] = d
    return DepthFrame(mav=mav, t_s=1.0, depth_m=depth, fx=100.0, fy=100.0, cx=1.0, cy=1.0)


def test_example_team_config_extrinsics_by_hand() -> None:
    T = camera_extrinsics(load_hardware_config(TEAM_YAML))
    assert sorted(T) == ["mav1", "mav2", "mav3"]          # MAVs with a camera, by node id
    d = 2.0
    got = T["mav1"] @ np.array([0.0, 0.0, d, 1.0])        # optical z forward
    np.testing.assert_allclose(got[:3], [0.09 + d * math.cos(P15), 0.0,
                                         -0.02 - d * math.sin(P15)], atol=1e-12)
    # optical x (image right) is the body's -y, optical y (image down) the body's -z pitched
    right = T["mav1"][:3, :3] @ [1.0, 0.0, 0.0]
    down = T["mav1"][:3, :3] @ [0.0, 1.0, 0.0]
    np.testing.assert_allclose(right, [0.0, -1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(down, [-math.sin(P15), 0.0, -math.cos(P15)], atol=1e-12)


def test_depth_points_placed_with_each_mavs_own_camera() -> None:
    hw = HardwareConfig.model_validate({"robots": {"mav1": {
        "role": "mav", "uwb": {},
        "camera": {"image_topic": "/mav1/d", "info_topic": "/mav1/i",
                   "T_base_sensor": {"xyz_m": [0.09, 0.0, -0.02], "rpy_rad": [0.0, P15, 0.0]}},
    }}})
    merge = DepthMerge(_team(), MissionConfig(), T_body_cam_by_mav=camera_extrinsics(hw))
    c, s = math.cos(math.pi / 4), math.sin(math.pi / 4)   # both MAVs at (1, 2, 3), yaw 90 deg
    pose = Pose(position_xyz=np.array([1.0, 2.0, 3.0]), orientation_wxyz=np.array([c, 0, 0, s]))
    loc = SimpleNamespace(poses={"mav1": pose, "mav2": pose})
    d = 2.0
    merge.record(loc, (_frame("mav1", d), _frame("mav2", d)))  # type: ignore[arg-type]
    placed = {f.mav: (f.T_world_cam_est @ np.append(f.points_cam[0], 1.0))[:3]
              for f in merge.frames}
    # yaw 90 deg: body (bx, by, bz) -> world (1 - by, 2 + bx, 3 + bz)
    bx, bz = 0.09 + d * math.cos(P15), -0.02 - d * math.sin(P15)
    np.testing.assert_allclose(placed["mav1"], [1.0, 2.0 + bx, 3.0 + bz], atol=1e-9)
    # mav2 has no camera of its own: the team's shared mount (36 deg down, 0.1 m forward)
    p36 = math.radians(36.0)
    bx, bz = 0.1 + d * math.cos(p36), -d * math.sin(p36)
    np.testing.assert_allclose(placed["mav2"], [1.0, 2.0 + bx, 3.0 + bz], atol=1e-9)


def test_bad_extrinsics_are_refused() -> None:
    with pytest.raises(ReconstructionError, match="not MAVs of the team"):
        DepthMerge(_team(), MissionConfig(), T_body_cam_by_mav={"ugv1": np.eye(4)})
    sheared = np.eye(4)
    sheared[0, 1] = 0.3
    with pytest.raises(ReconstructionError, match="camera extrinsic of mav1: not a rigid"):
        DepthMerge(_team(), MissionConfig(), T_body_cam_by_mav={"mav1": sheared})
    with pytest.raises(ReconstructionError, match="not a finite 4x4"):
        DepthMerge(_team(), MissionConfig(), T_body_cam_by_mav={"mav1": np.eye(3)})
