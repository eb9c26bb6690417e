"""Redwood RGB-D folder: readers, and real-data merging of depth frames with their poses.

Measured once on the shared data (stride 2, depth <= 4 m): the median nearest-neighbour
distance between consecutive frames moved to the world with trajectory.log is 4.7-5.0 mm
(frames 0-4: 5.4 mm); without poses 7 mm (0-4: 21 mm); with the inverse convention
13 mm (0-4: 52 mm); a 1 deg / 2 cm pose error already gives 12-16 mm, 10 deg / 20 cm
gives 120-190 mm. The 1 cm threshold below sits at twice the measured agreement.
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy.spatial.transform import Rotation

from covis.errors import InputError
from covis.io.redwood import (
    read_depth_png,
    read_pinhole_json,
    read_redwood,
    read_trajectory_log,
)
from covis.reconstruction import (
    backproject_depth,
    make_transform,
    merge_clouds,
    nearest_neighbor_distances,
    transform_points,
)

AGREE_M = 0.01


@pytest.fixture(scope="module")
def redwood(shared_data: Path):  # type: ignore[no-untyped-def]
    return read_redwood(shared_data / "rgbd-redwood")


def _cloud(seq, i: int, T: np.ndarray | None = None) -> np.ndarray:  # type: ignore[no-untyped-def]
    K = seq.intrinsics
    cam = backproject_depth(seq.depth_m[i], K.fx, K.fy, K.cx, K.cy, max_depth_m=4.0, stride=2)
    return transform_points(seq.T_world_cam[i] if T is None else T, cam)


def test_reads_the_shared_folder(redwood) -> None:  # type: ignore[no-untyped-def]
    K = redwood.intrinsics
    assert (K.width, K.height, K.fx, K.fy, K.cx, K.cy) == (640, 480, 525.0, 525.0, 319.5, 239.5)
    assert redwood.frame_names == ("00000", "00001", "00002", "00003", "00004")
    for depth, T in zip(redwood.depth_m, redwood.T_world_cam, strict=True):
        assert depth.shape == (480, 640)
        valid = depth[depth > 0]
        # Millimetres -> metres: an indoor scene between 0.5 and 5 m.
        assert 0.5 < np.median(valid) < 5.0 and valid.max() < 10.0
        np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-6)
    # The camera moves a few centimetres per frame.
    steps = [np.linalg.norm(b[:3, 3] - a[:3, 3])
             for a, b in itertools.pairwise(redwood.T_world_cam)]
    assert all(0.005 < s < 0.1 for s in steps)


def test_consecutive_frames_agree_in_the_world(redwood) -> None:  # type: ignore[no-untyped-def]
    clouds = [_cloud(redwood, i) for i in range(len(redwood.depth_m))]
    for a, b in itertools.pairwise(clouds):
        assert np.median(nearest_neighbor_distances(b, a)) < AGREE_M
    # First against last frame: the poses matter (camera-frame clouds disagree).
    posed = np.median(nearest_neighbor_distances(clouds[4], clouds[0]))
    raw = np.median(nearest_neighbor_distances(_cloud(redwood, 4, np.eye(4)),
                                               _cloud(redwood, 0, np.eye(4))))
    assert posed < AGREE_M < raw
    # The log holds camera-to-world poses: reading them as world-to-camera disagrees.
    inverse = np.median(nearest_neighbor_distances(
        _cloud(redwood, 4, np.linalg.inv(redwood.T_world_cam[4])),
        _cloud(redwood, 0, np.linalg.inv(redwood.T_world_cam[0]))))
    assert inverse > 2 * AGREE_M
    # Merging all frames with a 1 cm voxel keeps one point per voxel of the overlap.
    K = redwood.intrinsics
    merged = merge_clouds([(backproject_depth(d, K.fx, K.fy, K.cx, K.cy, max_depth_m=4.0,
                                              stride=2), T)
                           for d, T in zip(redwood.depth_m, redwood.T_world_cam, strict=True)],
                          voxel_m=0.01)
    assert len(merged) < 0.5 * sum(len(c) for c in clouds)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_a_wrong_pose_is_detected(redwood, axis: int) -> None:  # type: ignore[no-untyped-def]
    ref = _cloud(redwood, 0)
    e = np.eye(3)[axis]
    dT = make_transform(Rotation.from_rotvec(np.deg2rad(10.0) * e).as_matrix(), 0.2 * e)
    bad = _cloud(redwood, 1, redwood.T_world_cam[1] @ dT)
    assert np.median(nearest_neighbor_distances(bad, ref)) > 5 * AGREE_M


def test_bad_files_raise_input_error(tmp_path: Path) -> None:
    bad_json = tmp_path / "cam.json"
    bad_json.write_text(json.dumps({"width": 640, "height": 480, "intrinsic_matrix": [1, 2]}))
    with pytest.raises(InputError) as err:
        read_pinhole_json(bad_json)
    assert err.value.field == "intrinsic_matrix"
    bad_json.write_text("{not json")
    with pytest.raises(InputError, match="invalid JSON"):
        read_pinhole_json(bad_json)

    log = tmp_path / "traj.log"
    log.write_text("0 0 1\n2 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n")    # scaled, not rigid
    with pytest.raises(InputError, match="rigid"):
        read_trajectory_log(log)
    log.write_text("0 0 1\n1 0 0 0\n0 1 0 0\n0 0 1 0\n")
    with pytest.raises(InputError, match="multiple of 5"):
        read_trajectory_log(log)
    log.write_text("0 0 1\n1 0 0 0\n0 1 0 x\n0 0 1 0\n0 0 0 1\n")
    with pytest.raises(InputError) as err:
        read_trajectory_log(log)
    assert err.value.field == "line 1"

    png8 = tmp_path / "d8.png"
    Image.fromarray(np.zeros((4, 4), dtype=np.uint8)).save(png8)
    with pytest.raises(InputError, match="16-bit"):
        read_depth_png(png8)
    png16 = tmp_path / "d16.png"
    Image.fromarray(np.array([[0, 1500], [65535, 2]], dtype=np.uint16)).save(png16)
    np.testing.assert_allclose(read_depth_png(png16), [[0.0, 1.5], [65.535, 0.002]])
    with pytest.raises(InputError, match="not a folder"):
        read_redwood(tmp_path / "nowhere")
