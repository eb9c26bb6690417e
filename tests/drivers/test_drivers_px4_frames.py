"""ENU <-> NED and setpoint limits against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from covis.drivers.px4.frames import (
    LocalFrame,
    SetpointLimits,
    TeamSetpoint,
    clip_setpoint,
    wrap_pi,
)
from covis.rotations import wxyz_to_matrix, wxyz_to_yaw

LIM = SetpointLimits(fence_min_m=(-5.0, -5.0, 0.5), fence_max_m=(5.0, 5.0, 3.0),
                     max_speed_xy_mps=1.0, max_speed_z_mps=0.5, max_yawspeed_radps=0.8)


def test_default_frame_is_the_textbook_enu_ned_swap() -> None:
    f = LocalFrame()
    np.testing.assert_allclose(f.to_ned(np.array([1.0, 2.0, 3.0])), [2.0, 1.0, -3.0], atol=1e-12)
    np.testing.assert_allclose(f.to_team(np.array([2.0, 1.0, -3.0])), [1.0, 2.0, 3.0], atol=1e-12)
    assert f.yaw_to_ned(0.0) == pytest.approx(math.pi / 2)        # facing east
    assert f.yaw_to_ned(math.pi / 2) == pytest.approx(0.0)        # facing north


def test_rotated_and_shifted_local_frame() -> None:
    # PX4 north along team +x, PX4 origin at team (10, 0, 1): east is team -y.
    f = LocalFrame(origin_m=(10.0, 0.0, 1.0), north_yaw_rad=0.0)
    np.testing.assert_allclose(f.to_ned(np.array([12.0, -3.0, 4.0])), [2.0, 3.0, -3.0],
                               atol=1e-12)
    rng = np.random.default_rng(3)
    for _ in range(20):
        g = LocalFrame(origin_m=tuple(rng.normal(size=3)), north_yaw_rad=float(rng.uniform(-4, 4)))
        p = rng.normal(size=3)
        np.testing.assert_allclose(g.to_team(g.to_ned(p)), p, atol=1e-12)
        y = float(rng.uniform(-math.pi, math.pi))
        assert wrap_pi(g.yaw_to_team(g.yaw_to_ned(y)) - y) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("north_yaw", [math.pi / 2, 0.0, 1.1])
@pytest.mark.parametrize("yaw_ned", [0.0, 0.7, -2.5])
def test_attitude_frd_ned_to_flu_team(north_yaw: float, yaw_ned: float) -> None:
    f = LocalFrame(north_yaw_rad=north_yaw)
    q_ned = np.array([math.cos(yaw_ned / 2), 0.0, 0.0, math.sin(yaw_ned / 2)])
    q_team = f.quat_to_team_flu(q_ned)
    assert wxyz_to_yaw(q_team) == pytest.approx(wrap_pi(north_yaw - yaw_ned), abs=1e-9)
    R = wxyz_to_matrix(q_team)
    np.testing.assert_allclose(R[:, 2], [0.0, 0.0, 1.0], atol=1e-12)   # body up = team up
    forward_team = R[:, 0]
    forward_ned = np.array([math.cos(yaw_ned), math.sin(yaw_ned), 0.0])
    np.testing.assert_allclose(f.vec_to_ned(forward_team), forward_ned, atol=1e-12)


def test_clip_position_into_fence_and_speeds_to_limits() -> None:
    sp = clip_setpoint(TeamSetpoint(position_m=(9.0, -1.0, 0.0), velocity_mps=(3.0, 4.0, -2.0),
                                    yaw_rad=7.0, yawspeed_radps=-5.0), LIM)
    assert sp.position_m == (5.0, -1.0, 0.5)
    assert sp.velocity_mps == pytest.approx((0.6, 0.8, -0.5))      # direction kept, |v_xy| = 1
    assert sp.yaw_rad == pytest.approx(7.0 - 2 * math.pi)
    assert sp.yawspeed_radps == -0.8


def test_velocity_pushing_out_of_the_fence_is_removed_at_the_boundary() -> None:
    sp = clip_setpoint(TeamSetpoint(velocity_mps=(0.5, -0.5, 0.3)), LIM,
                       current_m=np.array([5.0, 0.0, 3.2]))
    assert sp.velocity_mps == (0.0, -0.5, 0.0)


def test_non_finite_setpoints_are_errors() -> None:
    with pytest.raises(ValueError, match="finite"):
        clip_setpoint(TeamSetpoint(position_m=(0.0, math.nan, 1.0)), LIM)
