"""Visual-inertial odometry with drift: a robot's pose in its own odometry frame.

The odometry frame is the robot's start pose (position and yaw; gravity-aligned), as
a T265 would report it. Errors accumulate with motion and time:

- translation: per update with path length d, the error grows by
  ``drift_fraction * d * u + N(0, noise_m_per_sqrt_m^2 * d)`` per axis, where u is a
  unit drift direction drawn per track that slowly random-walks
  (``drift_dir_walk_rad_per_sqrt_m``). Over a path of length D the error is about
  ``drift_fraction * D`` (1% by default).
- yaw: a constant drift rate of +-``yaw_drift_deg_per_min`` (sign drawn per track) plus a
  small random walk. Roll and pitch are exact (gravity is observable).
- the position integrates the motion along the drifting heading, as a real VIO
  integrates its velocity with its own attitude: each step's displacement (in the start
  frame) is rotated by the yaw error at that step, so after the yaw has drifted by e the
  odometry reads the next metres rotated by e (the heading drift shows in the positions,
  which is how a fit of UWB against VIO motion can see it).

The per-update white noise is far below sigma_UWB / 10 = 1 cm for steps of < 1 m
(2 mm/sqrt(m) by default).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from covis.errors import SimulationError
from covis.rotations import yaw_to_wxyz as yaw_quaternion_wxyz

__all__ = ["VioModel", "VioReading", "VioTrack", "yaw_quaternion_wxyz"]


def _unit(v: np.ndarray) -> np.ndarray:
    return np.asarray(v / np.linalg.norm(v))


@dataclass(frozen=True)
class VioReading:
    """One VIO output in the robot's odometry frame (same fields as localization's VioSample)."""

    t_s: float
    position_xyz: np.ndarray
    orientation_wxyz: np.ndarray
    yaw_rad: float


class VioModel(BaseModel):
    """VIO drift parameters (defaults: 1% of distance, 0.5 deg/min in yaw)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    drift_fraction: float = Field(default=0.01, ge=0, description="translation drift / distance")
    drift_dir_walk_rad_per_sqrt_m: float = Field(default=0.02, ge=0)
    noise_m_per_sqrt_m: float = Field(default=0.002, ge=0)
    yaw_drift_deg_per_min: float = Field(default=0.5, ge=0)
    yaw_noise_rad_per_sqrt_s: float = Field(default=2e-4, ge=0)

    def start(
        self,
        t_s: float,
        position_xyz: np.ndarray,
        yaw_rad: float,
        rng: np.random.Generator,
    ) -> VioTrack:
        """A new track whose odometry frame is the given (true) start pose."""
        return VioTrack(self, t_s, position_xyz, yaw_rad, rng)


class VioTrack:
    """Streaming VIO of one robot: feed true poses in time order, get drifting readings."""

    def __init__(
        self,
        model: VioModel,
        t_s: float,
        position_xyz: np.ndarray,
        yaw_rad: float,
        rng: np.random.Generator,
    ) -> None:
        self.model = model
        p0 = np.asarray(position_xyz, dtype=np.float64).reshape(3)
        self._p_odom = p0.copy()
        self._pos_reading = np.zeros(3)   # the integrated position (odometry frame), no noise
        self._yaw_odom = float(yaw_rad)
        c, s = np.cos(yaw_rad), np.sin(yaw_rad)
        self._R_world_odom = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        self._t_prev = float(t_s)
        self._p_prev = p0.copy()
        self._drift_dir = _unit(rng.normal(size=3))
        self._yaw_sign = 1.0 if rng.random() < 0.5 else -1.0
        self.translation_error_xyz = np.zeros(3)
        self.yaw_error_rad = 0.0
        self.distance_m = 0.0

    @property
    def T_world_odom(self) -> np.ndarray:
        """4x4 true pose of the odometry frame in the world (for evaluation)."""
        T = np.eye(4)
        T[:3, :3] = self._R_world_odom
        T[:3, 3] = self._p_odom
        return T

    def update(
        self, t_s: float, position_xyz: np.ndarray, yaw_rad: float, rng: np.random.Generator
    ) -> VioReading:
        """Advance to the true pose at ``t_s`` and return the drifted odometry reading."""
        m = self.model
        p = np.asarray(position_xyz, dtype=np.float64).reshape(3)
        dt = float(t_s) - self._t_prev
        if dt < 0:
            raise SimulationError(f"VIO updates must be in time order ({t_s} < {self._t_prev})")
        d = float(np.linalg.norm(p - self._p_prev))
        # translation: deterministic drift along a slowly wandering direction + random walk
        self.translation_error_xyz = (
            self.translation_error_xyz
            + m.drift_fraction * d * self._drift_dir
            + rng.normal(0.0, m.noise_m_per_sqrt_m * np.sqrt(d), size=3)
        )
        turn = rng.normal(0.0, m.drift_dir_walk_rad_per_sqrt_m * np.sqrt(d), size=3)
        self._drift_dir = _unit(self._drift_dir + turn)
        # yaw: constant-rate drift + random walk
        yaw_err_prev = self.yaw_error_rad
        self.yaw_error_rad += self._yaw_sign * np.deg2rad(m.yaw_drift_deg_per_min) / 60.0 * dt
        self.yaw_error_rad += float(rng.normal(0.0, m.yaw_noise_rad_per_sqrt_s * np.sqrt(dt)))
        # the step integrated along the heading the odometry believes (mid-step yaw error)
        e = 0.5 * (yaw_err_prev + self.yaw_error_rad)
        ce, se = np.cos(e), np.sin(e)
        step = self._R_world_odom.T @ (p - self._p_prev)
        self._pos_reading = self._pos_reading + np.array(
            [ce * step[0] - se * step[1], se * step[0] + ce * step[1], step[2]])
        self.distance_m += d
        self._t_prev, self._p_prev = float(t_s), p
        pos_odom = self._pos_reading + self.translation_error_xyz
        yaw_odom = float(np.angle(np.exp(1j * (yaw_rad - self._yaw_odom + self.yaw_error_rad))))
        return VioReading(
            t_s=float(t_s),
            position_xyz=pos_odom,
            orientation_wxyz=yaw_quaternion_wxyz(yaw_odom),
            yaw_rad=yaw_odom,
        )
