"""Simulated robots: a UGV with yaw-rate-limited heading control, point-mass MAVs.

UGV: planar pose (x, y, yaw); the lidar sits ``lidar_height_m`` above the base, facing
forward. MAV: a point mass that follows a time-parameterized plan given as samples
``[t, x, y, z, yaw, ...]`` with linear interpolation (yaw along the shortest arc),
holding the first/last sample outside the plan's time span.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from covis.errors import SimulationError
from covis.rotations import wrap_angle
from covis.sim.camera import T_body_cam, pose_matrix
from covis.sim.world import Sphere

__all__ = [
    "MavState",
    "MavTrajectory",
    "Ugv",
    "concat_samples",
    "hover_samples",
    "mav_sphere",
    "step_yaw",
    "takeoff_samples",
    "wrap_angle",
]


def step_yaw(yaw_rad: float, target_yaw_rad: float, dt_s: float, max_yaw_rate_rad_s: float) -> float:
    """Turn toward the target along the shortest arc, at most ``max_rate * dt`` per step."""
    err = float(wrap_angle(target_yaw_rad - yaw_rad))
    lim = max_yaw_rate_rad_s * dt_s
    return float(wrap_angle(yaw_rad + float(np.clip(err, -lim, lim))))


@dataclass(frozen=True)
class Ugv:
    """A UGV's true state and its fixed parameters."""

    id: str
    x: float
    y: float
    yaw_rad: float
    lidar_height_m: float = 0.4
    uwb_height_m: float = 0.0
    max_yaw_rate_rad_s: float = 0.8
    antenna_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    max_speed_mps: float = 0.5

    @property
    def position_xyz(self) -> np.ndarray:
        """The UWB antenna position (what the ranges measure): the body-frame antenna
        offset rotated by the heading, ``uwb_height_m`` above the base."""
        c, s = np.cos(self.yaw_rad), np.sin(self.yaw_rad)
        ax, ay, az = self.antenna_m
        return np.array([self.x + c * ax - s * ay, self.y + s * ax + c * ay,
                         self.uwb_height_m + az])

    @property
    def base_xyz(self) -> np.ndarray:
        """The base origin on the ground (what the UGV's pose refers to)."""
        return np.array([self.x, self.y, 0.0])

    @property
    def T_world_base(self) -> np.ndarray:
        return pose_matrix(np.array([self.x, self.y, 0.0]), self.yaw_rad)

    @property
    def T_world_lidar(self) -> np.ndarray:
        """4x4 lidar pose: base pose raised by ``lidar_height_m`` (lidar x forward, z up)."""
        return pose_matrix(np.array([self.x, self.y, self.lidar_height_m]), self.yaw_rad)

    def turned_toward(self, target_yaw_rad: float, dt_s: float) -> Ugv:
        """New state after ``dt_s`` of yaw-rate-limited turning toward the target."""
        return replace(self, yaw_rad=step_yaw(self.yaw_rad, target_yaw_rad, dt_s,
                                              self.max_yaw_rate_rad_s))

    def moved_to(self, x: float, y: float, yaw_rad: float) -> Ugv:
        return replace(self, x=float(x), y=float(y), yaw_rad=float(yaw_rad))


@dataclass(frozen=True)
class MavState:
    """A MAV's true state at one time."""

    t_s: float
    position_xyz: np.ndarray
    yaw_rad: float
    velocity_xyz: np.ndarray

    @property
    def T_world_body(self) -> np.ndarray:
        return pose_matrix(self.position_xyz, self.yaw_rad)

    def T_world_cam(self, pitch_down_rad: float = float(np.deg2rad(36.0))) -> np.ndarray:
        """4x4 optical camera pose for a camera pitched down by ``pitch_down_rad``."""
        return np.asarray(self.T_world_body @ T_body_cam(pitch_down_rad))


def mav_sphere(position_xyz: np.ndarray, radius_m: float = 0.2, label: str = "") -> Sphere:
    """The MAV body as a sphere (so it appears in UGV lidar scans)."""
    return Sphere(np.asarray(position_xyz, dtype=np.float64), radius_m, label)


@dataclass(frozen=True, eq=False)
class MavTrajectory:
    """A time-parameterized plan; ``samples`` is (T, 5) [t, x, y, z, yaw], t increasing."""

    samples: np.ndarray

    def __post_init__(self) -> None:
        s = np.asarray(self.samples, dtype=np.float64)
        if s.ndim != 2 or s.shape[1] < 5 or len(s) < 1:
            raise SimulationError(f"MAV plan samples must be (T, >=5) [t,x,y,z,yaw], got {s.shape}")
        s = s[:, :5].copy()
        if not np.all(np.isfinite(s)):
            raise SimulationError("MAV plan samples must be finite")
        if np.any(np.diff(s[:, 0]) < 0):
            raise SimulationError("MAV plan sample times must be non-decreasing")
        s[:, 4] = np.unwrap(s[:, 4])
        s.setflags(write=False)
        object.__setattr__(self, "samples", s)

    @property
    def start_s(self) -> float:
        return float(self.samples[0, 0])

    @property
    def end_s(self) -> float:
        return float(self.samples[-1, 0])

    def state_at(self, t_s: float) -> MavState:
        """Linearly interpolated state (held constant outside the plan's time span)."""
        s = self.samples
        t = s[:, 0]
        if len(s) == 1 or t_s <= t[0] or t_s >= t[-1]:
            k = 0 if (len(s) == 1 or t_s <= t[0]) else len(s) - 1
            return MavState(float(t_s), s[k, 1:4].copy(), float(wrap_angle(s[k, 4])), np.zeros(3))
        k = int(np.searchsorted(t, t_s, side="right")) - 1
        k = min(max(k, 0), len(s) - 2)
        dt = t[k + 1] - t[k]
        a = 0.0 if dt <= 0 else (t_s - t[k]) / dt
        pos = (1 - a) * s[k, 1:4] + a * s[k + 1, 1:4]
        yaw = (1 - a) * s[k, 4] + a * s[k + 1, 4]
        vel = np.zeros(3) if dt <= 0 else (s[k + 1, 1:4] - s[k, 1:4]) / dt
        return MavState(float(t_s), pos, float(wrap_angle(yaw)), vel)


def hover_samples(position_xyz: Sequence[float], yaw_rad: float, t0_s: float, t1_s: float) -> np.ndarray:
    """(2, 5) samples holding one pose from t0 to t1."""
    p = np.asarray(position_xyz, dtype=np.float64)
    return np.array([[t0_s, *p, yaw_rad], [t1_s, *p, yaw_rad]])


def takeoff_samples(
    start_xyz: Sequence[float],
    yaw_rad: float,
    height_m: float,
    t0_s: float,
    *,
    climb_speed_mps: float = 0.5,
    hover_s: float = 1.0,
) -> np.ndarray:
    """(3, 5) samples: vertical climb to ``height_m`` at ``climb_speed_mps``, then hover."""
    if climb_speed_mps <= 0:
        raise SimulationError(f"climb_speed_mps must be positive, got {climb_speed_mps}")
    p0 = np.asarray(start_xyz, dtype=np.float64)
    p1 = np.array([p0[0], p0[1], height_m])
    t1 = t0_s + abs(height_m - p0[2]) / climb_speed_mps
    return np.array([[t0_s, *p0, yaw_rad], [t1, *p1, yaw_rad], [t1 + hover_s, *p1, yaw_rad]])


def concat_samples(*parts: np.ndarray) -> np.ndarray:
    """Join sample blocks in time order, dropping a repeated boundary sample."""
    out: list[np.ndarray] = []
    for part in parts:
        p = np.atleast_2d(np.asarray(part, dtype=np.float64))[:, :5]
        if out and len(p) and p[0, 0] <= out[-1][-1, 0] and np.allclose(p[0], out[-1][-1]):
            p = p[1:]
        out.append(p)
    return np.vstack(out) if out else np.zeros((0, 5))
