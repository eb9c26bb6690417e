"""Planar scan registration and the sweep's pose graph against closed-form truth.

A UGV turns in place through a full turn in the default scenario's room (the
simulator's Livox model, 81.7 deg FoV); its odometry yaw carries a known drift (0.65
deg at the sweep's start plus 0.5 deg/min). Registered onto one scan taken at the true
start pose, the sweep's poses must recover the true yaw of every scan to 0.05 deg
(those that do not see the reference's view through the pose graph); a scan that sees
a single wall must keep the odometry along the wall.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from covis.reconstruction import RegistrationTarget
from covis.reconstruction.geometry import transform_points
from covis.reconstruction.scan_registration import (
    PlanarFit,
    correct_sweep,
    planar_transform,
    register_planar,
)
from covis.sim import default_scenario, pose_matrix
from covis.sim.lidar import LivoxHorizon
from covis.sim.world import Box, World

H = 0.3                        # lidar height above the base
DRIFT0 = math.radians(0.65)    # odometry yaw error at the sweep's start
RATE = math.radians(0.5) / 60  # and its drift rate
DT = 0.3                       # s between the sweep's scans (0.15 rad of turn)
TURN = 0.5                     # rad/s


def _scan(world: World, lidar: LivoxHorizon, xy: tuple[float, float], yaw: float, t: float,
          rng: np.random.Generator, n: int = 4000) -> np.ndarray:
    T = pose_matrix(np.array([xy[0], xy[1], H]), yaw)
    return lidar.scan(world, T, t, n, rng) + np.array([0.0, 0.0, H])   # body frame


@pytest.fixture(scope="module")
def sweep():  # type: ignore[no-untyped-def]
    world = default_scenario(0).world()
    lidar, rng = LivoxHorizon(), np.random.default_rng(3)
    xy = (0.0, 0.0)
    ref = _scan(world, lidar, xy, 0.0, 0.0, rng)     # one scan at the start pose
    t = 60.0 + DT * np.arange(round(2 * math.pi / (TURN * DT)) + 1)
    true_yaw = TURN * (t - t[0])
    scans = [_scan(world, lidar, xy, y, tk, rng) for y, tk in zip(true_yaw, t, strict=True)]
    drift = DRIFT0 + RATE * (t - t[0])
    odo = np.column_stack((np.full(t.size, xy[0]), np.full(t.size, xy[1]), true_yaw + drift))
    return ref, scans, t, true_yaw, odo


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * np.asarray(a)))


def test_registered_sweep_recovers_the_yaw_drift(sweep) -> None:  # type: ignore[no-untyped-def]
    ref, scans, t, true_yaw, odo = sweep
    target = RegistrationTarget(ref, 0.05)
    fits = [register_planar(s, target, p) for s, p in zip(scans, odo, strict=True)]
    corr = correct_sweep(odo, t, fits, prior_sigma_xy_m=0.05,
                         prior_sigma_yaw_rad=RATE * 60.0 + 1e-4, yaw_drift_rad_s=RATE)
    err = np.degrees(_wrap(corr.poses[:, 2] - true_yaw))
    before = np.degrees(_wrap(odo[:, 2] - true_yaw))
    assert np.abs(before).min() > 0.6                      # the drift is there ...
    assert np.abs(err).max() < 0.05, err                   # ... and gone from every scan
    assert np.abs(corr.poses[:, :2]).max() < 0.01          # the UGV stayed where it was
    # the scans facing away from the reference view have no registration of their own
    assert 0 < corr.registered < len(scans)
    # the registered cloud fits the truth-placed one point for point
    placed = [transform_points(planar_transform(p), s) for p, s in zip(corr.poses, scans, strict=True)]
    truth = [transform_points(planar_transform((0.0, 0.0, y)), s)
             for y, s in zip(true_yaw, scans, strict=True)]
    rms = math.sqrt(np.mean(np.sum((np.concatenate(placed) - np.concatenate(truth)) ** 2, axis=1)))
    assert rms < 0.005, rms


def test_single_wall_keeps_the_odometry_along_it() -> None:
    # one long wall 4 m ahead (normal along x): x and yaw are constrained, y is not
    world = World(boxes=(Box.from_center([4.1, 0.0, 1.5], [0.2, 30.0, 3.0]),))
    lidar, rng = LivoxHorizon(), np.random.default_rng(5)
    ref = np.concatenate([_scan(world, lidar, (0.0, 0.0), 0.0, 0.1 * k, rng) for k in range(2)])
    target = RegistrationTarget(ref, 0.05)
    scan = _scan(world, lidar, (0.0, 0.0), 0.0, 1.0, rng)
    init = (0.04, 0.07, math.radians(0.8))
    fit = register_planar(scan, target, init)
    assert fit is not None and fit.constrained == 2
    assert abs(fit.pose[0]) < 0.005                        # across the wall: recovered
    assert abs(math.degrees(fit.pose[2])) < 0.1            # its orientation: recovered
    # along it the odometry's (up to the tilt the normals' noise gives the wall's
    # direction: 4 cm across move less than 1 mm along)
    assert fit.pose[1] == pytest.approx(init[1], abs=1e-3)
    ew, ev = np.linalg.eigh(fit.information)
    assert abs(ev[1, 0]) > 0.999 and ew[0] < 1e-9 * ew[-1]  # no information along y


def test_pose_graph_spreads_one_registration_over_a_stiff_chain() -> None:
    # closed form: a registration of scan 3 by +0.01 rad with great weight and a chain far
    # stiffer than the prior moves every scan by it; with no registration nothing moves
    n = 6
    t = np.arange(n) * 0.1
    odo = np.column_stack((np.zeros(n), np.zeros(n), 0.2 * np.arange(n)))
    none: list[PlanarFit | None] = [None] * n
    c0 = correct_sweep(odo, t, none, prior_sigma_xy_m=0.05, prior_sigma_yaw_rad=0.01,
                       yaw_drift_rad_s=1e-4)
    assert np.allclose(c0.delta, 0.0) and c0.registered == 0
    info = np.diag([0.0, 0.0, 1e12])
    fits = list(none)
    fits[3] = PlanarFit(odo[3] + [0.0, 0.0, 0.01], info, 500, 0.01, 1)
    c1 = correct_sweep(odo, t, fits, prior_sigma_xy_m=0.05, prior_sigma_yaw_rad=0.01,
                       yaw_drift_rad_s=1e-4)
    assert np.allclose(c1.delta[:, 2], 0.01, atol=1e-5)
    assert np.allclose(c1.delta[:, :2], 0.0, atol=1e-9)   # turning in place: no xy change
    assert c1.registered == 1
