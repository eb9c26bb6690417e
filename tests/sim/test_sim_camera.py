"""D435 depth model: fronto-parallel wall, back-projection, noise law, mounting."""

from __future__ import annotations

import numpy as np
import pytest

from covis.sim import (
    R_BODY_CAM0,
    Box,
    DepthCameraD435,
    MavState,
    Sphere,
    T_body_cam,
    World,
    pose_matrix,
)

CAM = DepthCameraD435(width=160, height=120)


def _wall(x: float) -> World:
    """A wall x >= const filling the view; the ground plane far below, out of sight."""
    return World(boxes=(Box(np.array([x, -100.0, -100.0]), np.array([x + 1.0, 100.0, 100.0])),),
                 ground_z=-1000.0)


def _T_cam_looking_plus_x(position_xyz: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R_BODY_CAM0  # optical z along world +x
    T[:3, 3] = position_xyz
    return T


def _backproject(depth: np.ndarray, fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    v, u = np.nonzero(depth > 0)
    z = depth[v, u]
    return np.column_stack([(u - cx) / fx * z, (v - cy) / fy * z, z])


def test_intrinsics_from_fov() -> None:
    assert 2 * np.degrees(np.arctan(CAM.width / 2 / CAM.fx)) == pytest.approx(87.0)
    assert 2 * np.degrees(np.arctan(CAM.height / 2 / CAM.fy)) == pytest.approx(58.0)
    assert CAM.K[0, 2] == pytest.approx((CAM.width - 1) / 2)


def test_fronto_parallel_wall_depth_and_backprojected_plane() -> None:
    D = 4.0
    o = np.array([0.5, 0.3, 1.0])
    depth = CAM.capture(_wall(o[0] + D), _T_cam_looking_plus_x(o), np.random.default_rng(0),
                        noise=False)
    assert depth.shape == (CAM.height, CAM.width)
    np.testing.assert_allclose(depth, D, atol=1e-9)
    pts_cam = _backproject(depth, CAM.fx, CAM.fy, CAM.cx, CAM.cy)
    T = _T_cam_looking_plus_x(o)
    pts_w = pts_cam @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(pts_w[:, 0], o[0] + D, atol=1e-9)  # the wall plane x = const
    # the image spans the FoV on the wall: half-width D tan(87/2)
    assert np.ptp(pts_w[:, 1]) == pytest.approx(2 * D * np.tan(np.radians(43.5)), rel=0.02)
    # image right (+u) is world -y, image down (+v) is world -z (camera x right, y down)
    assert pts_w[np.argmax(pts_cam[:, 0]), 1] < o[1] and pts_w[np.argmax(pts_cam[:, 1]), 2] < o[2]


def test_depth_noise_grows_with_depth_squared() -> None:
    cam = DepthCameraD435(width=200, height=150)
    for D in (2.0, 5.0):
        depth = cam.capture(_wall(D), _T_cam_looking_plus_x(np.zeros(3)), np.random.default_rng(1))
        err = depth[depth > 0] - D
        assert err.size > 0.99 * depth.size
        assert abs(err.mean()) < 4 * 0.002 * D**2 / np.sqrt(err.size)
        assert err.std() == pytest.approx(0.002 * D**2, rel=0.03)


def test_depth_limits_give_zero() -> None:
    far = CAM.capture(_wall(12.0), _T_cam_looking_plus_x(np.zeros(3)), np.random.default_rng(0))
    assert np.all(far == 0.0)
    near = CAM.capture(_wall(0.1), _T_cam_looking_plus_x(np.zeros(3)), np.random.default_rng(0))
    assert np.all(near == 0.0)


def test_mav_mount_pitched_down_sees_ground_at_h_over_sin_pitch() -> None:
    h, pitch = 1.5, np.radians(36.0)
    T_bc = T_body_cam(pitch, offset_xyz=(0.0, 0.0, 0.0))
    # the optical axis in the body frame points forward and down by the pitch
    np.testing.assert_allclose(T_bc[:3, 2], [np.cos(pitch), 0.0, -np.sin(pitch)], atol=1e-12)
    state = MavState(0.0, np.array([1.0, 2.0, h]), 0.7, np.zeros(3))
    T_wc = state.T_world_body @ T_bc
    cam = DepthCameraD435(width=161, height=121)  # odd size: a pixel on the optical axis
    depth = cam.capture(World(boxes=()), T_wc, np.random.default_rng(0), noise=False)
    assert depth[60, 80] == pytest.approx(h / np.sin(pitch))
    np.testing.assert_allclose(state.T_world_cam(pitch)[:3, :3], T_wc[:3, :3])


def test_spheres_appear_in_depth() -> None:
    s = [Sphere(np.array([3.0, 0.0, 0.0]), 0.5)]
    cam = DepthCameraD435(width=161, height=121)
    depth = cam.capture(_wall(8.0), _T_cam_looking_plus_x(np.zeros(3)), np.random.default_rng(0),
                        s, noise=False)
    assert depth[60, 80] == pytest.approx(2.5)
    assert depth[0, 0] == pytest.approx(8.0)


def test_pose_matrix_is_a_rotation() -> None:
    T = pose_matrix(np.array([1.0, 2.0, 3.0]), 0.4, 0.2, -0.1)
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)
