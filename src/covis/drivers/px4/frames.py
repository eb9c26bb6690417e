"""Team ENU frame <-> PX4 local NED frame, and the setpoint limits (pure functions).

PX4's local frame is NED (x north, y east, z down; yaw clockwise from north) with its origin
where EKF2 started; the team frame is ENU (x, y horizontal, z up; yaw counter-clockwise).
:class:`LocalFrame` places PX4's frame in the team frame: ``origin_m`` (team coordinates of
PX4's origin) and ``north_yaw_rad`` (team yaw of PX4's north axis; pi/2 when the team's y axis
points north, which gives the textbook ENU <-> NED swap).  With d = p_team - origin and
psi = north_yaw_rad::

    north = cos(psi) dx + sin(psi) dy,   east = sin(psi) dx - cos(psi) dy,   down = -dz
    yaw_ned = psi - yaw_team,            yawspeed_ned = -yawspeed_team

Body frames: PX4's FRD (forward, right, down) vs ROS' FLU (forward, left, up), a rotation by pi
about the forward axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from covis.rotations import quat_mul_wxyz, wrap_angle, yaw_to_wxyz

__all__ = [
    "LocalFrame",
    "SetpointLimits",
    "TeamSetpoint",
    "clip_setpoint",
    "wrap_pi",
]

_Q_X_PI = np.array([0.0, 1.0, 0.0, 0.0])   # rotation by pi about x: FRD <-> FLU, NED <-> ENU'


def wrap_pi(angle_rad: float) -> float:
    """Angle wrapped to [-pi, pi) (``covis.rotations.wrap_angle``)."""
    return wrap_angle(float(angle_rad))


@dataclass(frozen=True)
class LocalFrame:
    origin_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    north_yaw_rad: float = math.pi / 2

    def _rot(self) -> np.ndarray:
        """R_team_ned: columns are PX4's north, east, down axes in team coordinates."""
        c, s = math.cos(self.north_yaw_rad), math.sin(self.north_yaw_rad)
        return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])

    def to_ned(self, p_team_m: np.ndarray) -> np.ndarray:
        d = np.asarray(p_team_m, dtype=np.float64).reshape(3) - np.asarray(self.origin_m)
        out: np.ndarray = self._rot().T @ d
        return out

    def vec_to_ned(self, v_team: np.ndarray) -> np.ndarray:
        out: np.ndarray = self._rot().T @ np.asarray(v_team, dtype=np.float64).reshape(3)
        return out

    def to_team(self, p_ned_m: np.ndarray) -> np.ndarray:
        out: np.ndarray = self._rot() @ np.asarray(p_ned_m, dtype=np.float64).reshape(3)
        out += np.asarray(self.origin_m)
        return out

    def vec_to_team(self, v_ned: np.ndarray) -> np.ndarray:
        out: np.ndarray = self._rot() @ np.asarray(v_ned, dtype=np.float64).reshape(3)
        return out

    def yaw_to_ned(self, yaw_team_rad: float) -> float:
        return wrap_pi(self.north_yaw_rad - yaw_team_rad)

    def yaw_to_team(self, yaw_ned_rad: float) -> float:
        return wrap_pi(self.north_yaw_rad - yaw_ned_rad)

    def quat_to_team_flu(self, q_ned_frd_wxyz: np.ndarray) -> np.ndarray:
        """PX4 attitude (FRD body -> NED) as a team-frame orientation of the FLU body."""
        q_team_ned = quat_mul_wxyz(yaw_to_wxyz(self.north_yaw_rad), _Q_X_PI)
        q = quat_mul_wxyz(quat_mul_wxyz(q_team_ned, np.asarray(q_ned_frd_wxyz, float)), _Q_X_PI)
        q = q / float(np.linalg.norm(q))
        out: np.ndarray = q if q[0] >= 0 else -q
        return out


@dataclass(frozen=True)
class TeamSetpoint:
    """What the team asks a MAV to do, in the team ENU frame; None = not controlled."""

    position_m: tuple[float, float, float] | None = None
    velocity_mps: tuple[float, float, float] | None = None
    yaw_rad: float | None = None
    yawspeed_radps: float | None = None


@dataclass(frozen=True)
class SetpointLimits:
    fence_min_m: tuple[float, float, float]
    fence_max_m: tuple[float, float, float]
    max_speed_xy_mps: float
    max_speed_z_mps: float
    max_yawspeed_radps: float


def clip_setpoint(sp: TeamSetpoint, lim: SetpointLimits,
                  current_m: np.ndarray | None = None) -> TeamSetpoint:
    """The setpoint made safe: position clipped into the geofence box, horizontal speed to
    ``max_speed_xy_mps`` (direction kept), vertical speed and yaw rate to their limits, and
    velocity components that push further out of the fence removed when the vehicle is at
    (or beyond) its boundary.  Non-finite entries are errors, not silently dropped."""
    lo, hi = np.asarray(lim.fence_min_m), np.asarray(lim.fence_max_m)
    pos = None
    if sp.position_m is not None:
        p = np.asarray(sp.position_m, dtype=np.float64)
        if not np.all(np.isfinite(p)):
            raise ValueError("position setpoint must be finite")
        c = np.clip(p, lo, hi)
        pos = (float(c[0]), float(c[1]), float(c[2]))
    vel = None
    if sp.velocity_mps is not None:
        v = np.asarray(sp.velocity_mps, dtype=np.float64).copy()
        if not np.all(np.isfinite(v)):
            raise ValueError("velocity setpoint must be finite")
        speed_xy = float(np.hypot(v[0], v[1]))
        if speed_xy > lim.max_speed_xy_mps:
            v[:2] *= lim.max_speed_xy_mps / speed_xy
        v[2] = float(np.clip(v[2], -lim.max_speed_z_mps, lim.max_speed_z_mps))
        if current_m is not None:
            c = np.asarray(current_m, dtype=np.float64).reshape(3)
            v[(c >= hi) & (v > 0)] = 0.0
            v[(c <= lo) & (v < 0)] = 0.0
        vel = (float(v[0]), float(v[1]), float(v[2]))
    yaw = None if sp.yaw_rad is None else wrap_pi(float(sp.yaw_rad))
    rate = None
    if sp.yawspeed_radps is not None:
        rate = float(np.clip(sp.yawspeed_radps, -lim.max_yawspeed_radps, lim.max_yawspeed_radps))
    return TeamSetpoint(position_m=pos, velocity_mps=vel, yaw_rad=yaw, yawspeed_radps=rate)
