"""``UgvSweep`` registers the origin UGV's sweep onto its first (orientation) scan.

The origin UGV stands at the common frame's origin facing +x, scans once before the
sweep (t = 0.5 s) and sweeps a full turn from t = 13 s; its odometry yaw drifts at
2 deg/min from the start (0.017 deg at the reference, 0.43-0.87 deg over the sweep)
and the tracker's position is (3, -2) cm off. The registered sweep cloud must match
the cloud placed with the true poses point for point (to 5 mm RMS, 0.05 deg per scan:
the reference's own drift is 2 mm at 6 m); without the registration it is off by the
drift and the position error.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from covis.localization import (
    HealthRecord,
    LidarScan,
    LocalizationResult,
    LocalizerState,
    Pose,
    VioSample,
)
from covis.mission import MissionConfig, TeamMav, TeamSpec, TeamUgv
from covis.mission.sweep import UgvSweep
from covis.reconstruction import transform_points
from covis.reconstruction.scan_registration import planar_transform
from covis.rotations import yaw_to_wxyz
from covis.sim import default_scenario, pose_matrix
from covis.sim.lidar import LivoxHorizon

TEAM = TeamSpec(ugvs=(TeamUgv(id="ugv0"),),
                mavs=(TeamMav(id="mav0", start_in_view_of="ugv0"),
                      TeamMav(id="mav1", start_in_view_of="ugv0")),
                static_nodes=("uwb0", "uwb1"), origin="ugv0", axis="uwb0")
RATE = math.radians(2.0) / 60.0   # the odometry's yaw drift (rad/s), its specification here
XY_ERR = np.array([0.03, -0.02])  # the tracker's position error during the sweep
MAVS = {"mav0": np.array([3.5, 1.2, 0.7]), "mav1": np.array([3.5, -1.2, 1.2])}
H = 0.3


def _loc(t: float, ugv_xy: np.ndarray, ugv_yaw: float) -> LocalizationResult:
    h = HealthRecord(t, 5, 10, True, 1.0, 1.0, True, LocalizerState.TRACKING, 0.05)
    poses = {"ugv0": Pose(np.r_[ugv_xy, 0.0], yaw_to_wxyz(ugv_yaw)),
             **{m: Pose(p, yaw_to_wxyz(0.0)) for m, p in MAVS.items()}}
    return LocalizationResult(t, LocalizerState.TRACKING, h, {}, poses, 0.0, False)


def _run(registration: bool):  # type: ignore[no-untyped-def]
    world = default_scenario(0).world()
    lidar, rng = LivoxHorizon(), np.random.default_rng(11)
    sweep = UgvSweep(TEAM, MissionConfig(sweep_registration=registration),
                     yaw_drift_rad_s=RATE)

    def scan(yaw: float, t: float) -> LidarScan:
        pts = lidar.scan(world, pose_matrix(np.array([0.0, 0.0, H]), yaw), t, 5000, rng)
        return LidarScan(ugv="ugv0", t_s=t, points_xyz=pts + np.array([0.0, 0.0, H]),
                         visible_mavs=())

    def vio(yaw_odom: float, t: float) -> dict[str, VioSample]:
        return {"ugv0": VioSample(t, np.zeros(3), yaw_to_wxyz(yaw_odom))}

    assert sweep.reference(vio(RATE * 0.5, 0.5), (scan(0.0, 0.5),))   # up to 3 wanted
    assert len(sweep.reference_scans) == 1
    truth = []
    for k, t in enumerate(13.0 + 0.2 * np.arange(64)):
        yaw = 0.1 * k                               # 0.5 rad/s, a full turn
        odo = yaw + RATE * t
        sc = scan(yaw, float(t))
        sweep.accumulate(_loc(float(t), XY_ERR, odo), (sc,), vio(odo, float(t)))
        truth.append(transform_points(planar_transform((0.0, 0.0, yaw)), sc.points_xyz))
    return sweep, np.concatenate(truth)


@pytest.mark.parametrize("registration", [True, False])
def test_the_registered_sweep_is_placed_as_the_truth(registration: bool) -> None:
    sweep, truth = _run(registration)
    cloud = sweep.cloud()
    assert cloud.shape == truth.shape          # nothing cut: no MAV near the scans' points
    rms = math.sqrt(np.mean(np.sum((cloud - truth) ** 2, axis=1)))
    if registration:
        assert rms < 0.005, rms
        yaw_err = sweep.registered_poses("ugv0")[:, 2] - 0.1 * np.arange(64)
        assert np.degrees(np.abs(np.angle(np.exp(1j * yaw_err)))).max() < 0.05
        assert 0 < sweep.corrections["ugv0"].registered < 64
    else:
        # the drift (0.43-0.87 deg at 3-8 m) and the tracker's 3.6 cm
        assert rms > 0.04, rms
