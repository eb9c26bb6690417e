"""RealSense D435 depth camera model and the MAV-body-to-camera mounting.

Camera frame (OpenCV): x right, y down, z forward. ``T_world_cam`` maps camera
points to the world. Pixel (u, v) looks along ((u - cx)/fx, (v - cy)/fy, 1); the
image stores the depth z (not the ray length), 0 where there is no valid return.
Intrinsics follow from the FoV: fx = (W/2) / tan(fov_h/2), fy = (H/2) / tan(fov_v/2),
cx = (W-1)/2, cy = (H-1)/2 (pixel centres at integer coordinates).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from covis.errors import SimulationError
from covis.sim.raycast import raycast
from covis.sim.world import Sphere, World

__all__ = ["R_BODY_CAM0", "DepthCameraD435", "T_body_cam", "pose_matrix"]

# Camera axes expressed in the body frame (FLU: x forward, y left, z up) for a camera
# looking straight ahead: cam x (right) = -body y, cam y (down) = -body z, cam z = body x.
R_BODY_CAM0 = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def pose_matrix(
    position_xyz: np.ndarray, yaw_rad: float, pitch_rad: float = 0.0, roll_rad: float = 0.0
) -> np.ndarray:
    """4x4 T_world_body from a position and ZYX Euler angles (yaw, pitch, roll)."""
    cy, sy = np.cos(yaw_rad), np.sin(yaw_rad)
    cp, sp = np.cos(pitch_rad), np.sin(pitch_rad)
    cr, sr = np.cos(roll_rad), np.sin(roll_rad)
    Rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    Ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    T = np.eye(4)
    T[:3, :3] = Rz @ Ry @ Rx
    T[:3, 3] = np.asarray(position_xyz, dtype=np.float64).reshape(3)
    return T


def T_body_cam(
    pitch_down_rad: float = float(np.deg2rad(36.0)),
    offset_xyz: Sequence[float] = (0.1, 0.0, 0.0),
) -> np.ndarray:
    """4x4 MAV body (FLU) -> optical camera transform; camera pitched down (design: 36 deg).

    Pitching down is a rotation about body +y by ``+pitch_down_rad`` (nose down in FLU).
    """
    c, s = np.cos(pitch_down_rad), np.sin(pitch_down_rad)
    Ry = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    T = np.eye(4)
    T[:3, :3] = Ry @ R_BODY_CAM0
    T[:3, 3] = np.asarray(offset_xyz, dtype=np.float64)
    return T


class DepthCameraD435(BaseModel):
    """RealSense D435 depth: 87 x 58 deg FoV, sigma_z = 0.002 z^2 m, 0.2..10 m.

    The default resolution is the D435's 424x240 mode (fast); 848x480 is one override away.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    width: int = Field(default=424, gt=1)
    height: int = Field(default=240, gt=1)
    fov_h_rad: float = Field(default=float(np.deg2rad(87.0)), gt=0, lt=np.pi)
    fov_v_rad: float = Field(default=float(np.deg2rad(58.0)), gt=0, lt=np.pi)
    depth_sigma_coeff: float = Field(default=0.002, ge=0, description="sigma_z = coeff * z^2 (1/m)")
    min_depth_m: float = Field(default=0.2, ge=0)
    max_depth_m: float = Field(default=10.0, gt=0)

    @property
    def fx(self) -> float:
        return (self.width / 2.0) / float(np.tan(self.fov_h_rad / 2.0))

    @property
    def fy(self) -> float:
        return (self.height / 2.0) / float(np.tan(self.fov_v_rad / 2.0))

    @property
    def cx(self) -> float:
        return (self.width - 1) / 2.0

    @property
    def cy(self) -> float:
        return (self.height - 1) / 2.0

    @property
    def K(self) -> np.ndarray:
        """3x3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def pixel_rays(self) -> np.ndarray:
        """(H, W, 3) camera-frame rays with z = 1 through every pixel centre."""
        u = np.arange(self.width, dtype=np.float64)
        v = np.arange(self.height, dtype=np.float64)
        uu, vv = np.meshgrid(u, v)
        return np.stack(
            [(uu - self.cx) / self.fx, (vv - self.cy) / self.fy, np.ones_like(uu)], axis=2
        )

    def capture(
        self,
        world: World,
        T_world_cam: np.ndarray,
        rng: np.random.Generator,
        extra_spheres: Sequence[Sphere] = (),
        *,
        noise: bool = True,
    ) -> np.ndarray:
        """(H, W) depth image in metres along the optical axis (0 = no valid return)."""
        T = np.asarray(T_world_cam, dtype=np.float64)
        if T.shape != (4, 4):
            raise SimulationError(f"T_world_cam must be 4x4, got {T.shape}")
        rays = self.pixel_rays().reshape(-1, 3)
        norms = np.linalg.norm(rays, axis=1)
        d_world = (rays / norms[:, None]) @ T[:3, :3].T
        # ray length to the depth limit along the slowest (corner) pixel direction
        max_len = self.max_depth_m * float(norms.max())
        r = raycast(world, np.broadcast_to(T[:3, 3], d_world.shape), d_world, max_len,
                    extra_spheres)
        z = r / norms
        if noise:
            z = z + rng.normal(0.0, 1.0, size=z.shape) * self.depth_sigma_coeff * np.where(
                np.isfinite(z), z, 0.0) ** 2
        valid = np.isfinite(z) & (z >= self.min_depth_m) & (z <= self.max_depth_m)
        return np.where(valid, z, 0.0).reshape(self.height, self.width)
