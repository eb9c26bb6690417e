"""Closed-loop robot dynamics: the controller steers the estimate, the truth follows."""

from __future__ import annotations

import math

import numpy as np
import pytest

from covis.localization import Pose, VioSample
from covis.mission import MavCommand, MavMode, UgvCommand
from covis.rotations import yaw_to_wxyz
from covis.sim.mission_driver import DriverConfig, _Robots
from covis.sim.scenario import default_scenario


def _vio(p: np.ndarray, yaw: float) -> VioSample:
    return VioSample(t_s=0.0, position_xyz=p.copy(), orientation_wxyz=yaw_to_wxyz(yaw))


def _fly(robots: _Robots, steps: int, sp: np.ndarray, bias: np.ndarray, yaw_err: float,
         drv: DriverConfig) -> tuple[list[float], list[float]]:
    """Track ``sp`` with an estimate off the truth by ``bias`` (m) and ``yaw_err`` (rad)."""
    speeds, accels = [], []
    v_prev = robots.mav_vel["mav0"].copy()
    for _ in range(steps):
        p, yaw = robots.pose("mav0")
        est = Pose(p + bias, yaw_to_wxyz(yaw + yaw_err))
        cmd = MavCommand(MavMode.TRACK, position_xyz=sp, yaw_rad=0.0)
        robots._fly("mav0", cmd, drv.dt_s, drv, _vio(p, yaw), est)
        v = robots.mav_vel["mav0"]
        speeds.append(float(np.linalg.norm(v[:2])))
        accels.append(float(np.linalg.norm(v - v_prev)) / drv.dt_s)
        v_prev = v.copy()
    return speeds, accels


@pytest.mark.parametrize("yaw_err", [0.0, math.radians(10.0)])
def test_truth_settles_at_the_setpoint_minus_the_estimate_error(yaw_err: float) -> None:
    scn = default_scenario(0)
    robots = _Robots(scn)
    robots.mav_xyz["mav0"] = np.array([3.5, 1.2, 1.0])
    drv = DriverConfig()
    bias = np.array([0.12, -0.08, 0.03])
    sp = np.array([5.0, 2.0, 1.0])
    speeds, accels = _fly(robots, 400, sp, bias, yaw_err, drv)
    # Steady state of the PD loop on the estimate: p_true + bias = sp.
    assert robots.mav_xyz["mav0"] == pytest.approx(sp - bias, abs=2e-3)
    spec = scn.mavs[0]
    assert max(speeds) <= spec.max_speed_mps + 1e-9
    assert max(accels) <= spec.max_accel_mps2 * 1.001 + 1e-9


def test_ugv_turns_by_its_estimated_heading() -> None:
    """A UGV whose estimate is 5 degrees off ends 5 degrees off the command (truth)."""
    scn = default_scenario(0)
    robots = _Robots(scn)
    err = math.radians(5.0)
    for _ in range(100):
        u = robots.ugvs["ugv0"]
        est = Pose(np.array([u.x, u.y, 0.0]), yaw_to_wxyz(u.yaw_rad + err))
        robots._drive("ugv0", UgvCommand(yaw_rad=1.0), 0.1,
                      _vio(np.zeros(3), u.yaw_rad), est)
    assert robots.ugvs["ugv0"].yaw_rad == pytest.approx(1.0 - err, abs=1e-6)


def test_calibration_leg_is_driven_by_the_ugvs_own_odometry() -> None:
    scn = default_scenario(0, ugvs=(default_scenario(0).ugvs[0].model_copy(
        update={"yaw_rad": 0.6}),))
    robots = _Robots(scn)
    start = np.array([robots.ugvs["ugv0"].x, robots.ugvs["ugv0"].y])
    for _ in range(60):
        u = robots.ugvs["ugv0"]
        travelled = math.hypot(u.x - start[0], u.y - start[1])
        odom = np.array([-travelled if _ else 0.0, 0.0, 0.0])
        robots._drive("ugv0", UgvCommand(odom_x_m=-1.0), 0.1, _vio(odom, 0.0), None)
    u = robots.ugvs["ugv0"]
    # Backwards along its heading, 1 m, without turning.
    assert u.yaw_rad == pytest.approx(0.6)
    assert (u.x - start[0], u.y - start[1]) == pytest.approx(
        (-math.cos(0.6), -math.sin(0.6)), abs=0.06)
