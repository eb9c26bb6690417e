"""The common frame's yaw refined from the origin UGV's lidar detections of the MAVs:
blob bearings against closed-form sphere geometry, and the refinement against the known
frame error of a synthetic team."""

from __future__ import annotations

import math

import numpy as np
import pytest

from covis.localization.config import OrientationConfig
from covis.localization.frames import FrameTracker, LidarRefineConfig
from covis.localization.orientation import mav_detections
from covis.localization.types import LidarScan, VioSample
from covis.rotations import yaw_to_wxyz

R_MAV = 0.2


def _sphere_front(centre: np.ndarray, rng: np.random.Generator, n: int = 400) -> np.ndarray:
    """Points on the half of a sphere facing the sensor at the origin (lidar noise 1 cm)."""
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    pts = centre + R_MAV * d
    facing = np.sum(d * (pts - 0.0), axis=1) < 0.0
    return np.asarray(pts[facing] + rng.normal(0.0, 0.01, (int(facing.sum()), 3)))


def _ground(rng: np.random.Generator, n: int = 3000) -> np.ndarray:
    r, a = rng.uniform(1.0, 12.0, n), rng.uniform(-0.7, 0.7, n)
    return np.column_stack([r * np.cos(a), r * np.sin(a), np.full(n, -0.4)])


def test_blob_bearing_is_the_sphere_centre_bearing() -> None:
    rng = np.random.default_rng(2)
    centres = np.array([[5.0, 1.0, 0.3], [4.0, -1.5, 0.5], [7.5, 0.2, 0.2]])
    wall = np.column_stack([np.full(2000, 7.6), rng.uniform(-3, 3, 2000),
                            rng.uniform(-0.4, 1.5, 2000)])
    cloud = np.vstack([_ground(rng)] + [_sphere_front(c, rng) for c in centres[:2]]
                      + [_sphere_front(centres[2], rng), wall])
    # predictions off by 8-12 cm across the line of sight
    pred = centres + np.array([[0.05, -0.1, 0.02], [-0.04, 0.08, -0.05], [0.0, 0.1, 0.0]])
    det = mav_detections(cloud, pred, r_mav_m=0.25)
    for j in range(2):
        assert np.all(np.isfinite(det[j]))
        bearing = math.atan2(det[j, 1], det[j, 0])
        assert bearing == pytest.approx(math.atan2(centres[j, 1], centres[j, 0]), abs=2e-3)
    assert np.all(np.isnan(det[2]))           # next to a wall: not isolated, no detection
    far = mav_detections(cloud, np.array([[3.0, 3.0, 1.0]]))
    assert np.all(np.isnan(far))               # nothing there
    assert np.all(np.isnan(mav_detections(np.zeros((0, 3)), pred)))


NODES = ("ugv0", "uwb0", "uwb1", "mav0", "mav1", "mav2")
MAVS = ("mav0", "mav1", "mav2")


def _rot(a: float) -> np.ndarray:
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


def _team(t: float, speed_m_s: float) -> dict[str, np.ndarray]:
    """True positions (common frame = the origin UGV's start frame): static nodes, the
    origin UGV at the origin, three MAVs in front of it, hovering (``speed_m_s`` 0) or
    flying sideways."""
    out = {"ugv0": np.zeros(2), "uwb0": np.array([-1.5, 3.0]), "uwb1": np.array([-1.5, -3.0])}
    for k, m in enumerate(MAVS):
        out[m] = np.array([4.0 + k, -2.0 + 2.0 * k + speed_m_s * t])
    return out


def _scan(true: dict[str, np.ndarray], heights: dict[str, float], ugv_yaw: float, t: float,
          rng: np.random.Generator) -> LidarScan:
    R = _rot(-ugv_yaw)
    spheres = [_sphere_front(np.array([*(R @ true[m]), heights[m]]), rng) for m in MAVS]
    return LidarScan(ugv="ugv0", t_s=t, points_xyz=np.vstack([_ground(rng), *spheres]),
                     visible_mavs=MAVS, t_ns=round(t * 1e9))


def _run(frame_error_rad: float, position_noise_m: float, seconds: int,
         config: LidarRefineConfig | None = None, speed_m_s: float = 0.0
         ) -> tuple[list[float], FrameTracker]:
    """Orient from a first scan whose MAV positions are off by a rotation of
    ``frame_error_rad`` about the UGV (the frame starts with that error), then refine
    every 0.5 s from scans of the true MAVs with positions off by independent noise.
    Returns the frame's true yaw error after each scan."""
    rng = np.random.default_rng(7)
    theta = 0.6                                    # gauge -> common rotation
    ugv_yaw = 0.15
    heights = {m: 0.7 + 0.1 * k for k, m in enumerate(MAVS)}
    ft = FrameTracker(NODES, "ugv0", ugvs=("ugv0",), mavs=MAVS, refine=config)
    cfg = OrientationConfig(r_mav_m=0.25)
    idx = {n: k for k, n in enumerate(NODES)}
    vio = {"ugv0": VioSample(0.0, np.zeros(3), yaw_to_wxyz(ugv_yaw))}

    def gauge(true: dict[str, np.ndarray], err: float, noise: float) -> dict[int, np.ndarray]:
        est = {n: _rot(err) @ p + rng.normal(0.0, noise, 2) if n in MAVS else p
               for n, p in true.items()}
        return {idx[n]: _rot(-theta) @ p for n, p in est.items()}

    def note(t: float, true: dict[str, np.ndarray]) -> None:
        ft.note_motion({m: VioSample(t, np.array([*true[m], heights[m]]), yaw_to_wxyz(0.0))
                        for m in MAVS})

    for k in range(-25, 1):                        # hovering (or flying) before the scan
        note(0.1 * k, _team(0.1 * k, speed_m_s))
    true0 = _team(0.0, speed_m_s)
    assert ft.orient([_scan(true0, heights, ugv_yaw, 0.0, rng)],
                     gauge(true0, -frame_error_rad, 0.0), heights, vio, cfg)
    errors = []
    for k in range(1, 2 * seconds + 1):
        t = 0.5 * k
        true = _team(t, speed_m_s)
        note(t, true)
        pos = gauge(true, 0.0, position_noise_m)
        ft.refine([_scan(true, heights, ugv_yaw, t, rng)], pos, heights, vio, {}, cfg)
        errors.append(float(ft.theta_rad - theta))
    return errors, ft


def test_refinement_removes_a_known_frame_error() -> None:
    err0 = math.radians(1.0)
    errors, ft = _run(err0, 0.0, seconds=20)
    # the first scan's orientation carries the error (to the search's resolution); the
    # scan 0.5 s later is within the period and not used
    assert errors[0] == pytest.approx(err0, abs=math.radians(0.1))
    assert abs(errors[-1]) < math.radians(0.1)          # from 1 degree
    st = ft.refinement
    assert st.scans == 1 + 20              # the orientation's own scan, then one per second
    assert st.detections == 3 * st.scans
    assert st.sigma_rad is not None and st.sigma_rad < math.radians(0.5)


def test_refinement_with_noisy_positions_averages_over_scans() -> None:
    # 5 cm independent position noise at 4-6 m: ~0.6 degrees per MAV per scan; over 60
    # scans the frame error falls well below the first scan's 1 degree
    errors, _ = _run(math.radians(1.0), 0.05, seconds=60)
    assert abs(float(np.mean(errors[-20:]))) < math.radians(0.25)


def test_refinement_off_keeps_the_first_orientation() -> None:
    on, _ = _run(math.radians(1.0), 0.0, seconds=5)
    off, ft = _run(math.radians(1.0), 0.0, seconds=5, config=LidarRefineConfig(enabled=False))
    assert len(set(off)) == 1 and ft.refinement.scans == 0
    assert abs(on[-1]) < abs(off[-1])


def test_moving_mavs_are_not_used() -> None:
    # A tracked position lags a moving MAV: MAVs that moved more than still_max_m over
    # the last still_window_s give no detection, so the frame keeps its orientation.
    errors, ft = _run(math.radians(1.0), 0.0, seconds=5, speed_m_s=0.3)
    assert ft.refinement.detections == 0 and len(set(errors)) == 1
