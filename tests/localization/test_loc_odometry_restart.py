"""A robot's odometry that restarts at a new origin (``CollaborativeLocalizer.
odometry_restarted``): the localizer's own copy of its yaw offset is withdrawn and
estimated anew, and no VIO displacement is taken across the restart."""

from __future__ import annotations

import math

import numpy as np

from covis.localization.config import LocalizerConfig
from covis.localization.frames import FrameTracker
from covis.localization.rigid_alignment import rotation_2d
from covis.localization.types import VioSample
from covis.localization.vio_altitude import VioAltitude
from covis.rotations import wrap_angle

NODES = ("ugv0", "mav0", "mav1")


def _drive(ft: FrameTracker, yaw_odom_rad: float, origin_xy: np.ndarray, t0: float) -> None:
    """mav0 flies a square of 2 m legs in the common frame; its odometry reads the same
    path rotated by ``-yaw_odom_rad`` about its own origin (the frame's yaw offset is
    ``yaw_odom_rad``: common = R(yaw) @ odom + origin)."""
    rot_inv = rotation_2d(-yaw_odom_rad)
    corners = [np.array(c, dtype=float) for c in ((0, 0), (2, 0), (2, 2), (0, 2), (0, 0))]
    for i, g in enumerate(corners):
        p = origin_xy + g
        v = rot_inv @ (p - origin_xy)
        s = VioSample(t0 + i, np.array([v[0], v[1], 1.0]), np.array([1.0, 0, 0, 0]))
        ft.update_yaw_offsets({"mav0": s}, {1: p})


def test_a_restarted_odometry_gets_its_yaw_offset_anew() -> None:
    ft = FrameTracker(NODES, "ugv0", ugvs=("ugv0",), mavs=("mav0", "mav1"))
    ft.oriented = True                       # identity gauge -> common map
    _drive(ft, 0.4, np.array([1.0, 1.0]), 0.0)
    assert math.isclose(ft.yaw_offsets_rad["mav0"], 0.4, abs_tol=1e-9)
    # restart: a new origin and heading; the old offset would be kept for ever
    _drive(ft, -1.1, np.array([3.0, -1.0]), 10.0)
    assert math.isclose(ft.yaw_offsets_rad["mav0"], 0.4, abs_tol=1e-9)
    ft.forget_yaw_offset("mav0")
    ft.forget_yaw_offset("ugv0")             # the origin's frame is the common one
    assert "mav0" not in ft.yaw_offsets_rad and ft.yaw_offsets_rad["ugv0"] == 0.0
    _drive(ft, -1.1, np.array([3.0, -1.0]), 20.0)
    assert abs(wrap_angle(ft.yaw_offsets_rad["mav0"] + 1.1)) < 1e-9


def test_no_displacement_across_a_restart() -> None:
    vio = VioAltitude(NODES, ("mav0", "mav1"), LocalizerConfig())
    q = np.array([1.0, 0, 0, 0])
    vio.displacements({"mav0": VioSample(0.0, np.array([5.0, 5.0, 1.0]), q)}, {}, False)
    d = vio.displacements({"mav0": VioSample(0.1, np.array([5.1, 5.0, 1.0]), q)}, {}, False)
    assert np.allclose(d["mav0"].xy_m, [0.1, 0.0])
    vio.forget("mav0")                        # restarted at its new origin (0, 0)
    d = vio.displacements({"mav0": VioSample(0.2, np.array([0.0, 0.0, 0.0]), q)}, {}, False)
    assert "mav0" not in d                    # not the -5 m jump to the new origin
    d = vio.displacements({"mav0": VioSample(0.3, np.array([0.0, 0.2, 0.0]), q)}, {}, False)
    assert np.allclose(d["mav0"].xy_m, [0.0, 0.2])
