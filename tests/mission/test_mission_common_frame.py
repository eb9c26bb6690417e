"""Scoring in the common frame: an origin UGV away from the world origin, no truth inside.

The default scene turned by 90 degrees and shifted (axis-aligned boxes stay axis-aligned):
the mission knows nothing of the world frame, so its estimates are in the origin UGV's
odometry frame, and the evaluation must map the truth there through the origin UGV's
true start pose. Run up to the UGV scan (take-off, orientation, calibration manoeuvre).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from covis.evaluation.demo import compute_metrics, truth_in_common
from covis.mission import MissionPhase
from covis.runs.demo import QUICK_DRIVER
from covis.sim.mission_driver import run_mission
from covis.sim.scenario import BoxSpec, SimScenario, default_scenario

_YAW = math.pi / 2
_SHIFT = np.array([3.0, -2.0])


def _move(x: float, y: float) -> tuple[float, float]:
    c, s = math.cos(_YAW), math.sin(_YAW)
    return float(c * x - s * y + _SHIFT[0]), float(s * x + c * y + _SHIFT[1])


def _turned(scn: SimScenario) -> SimScenario:
    boxes = []
    for b in scn.boxes:
        (x0, y0), (x1, y1) = _move(b.min_xyz[0], b.min_xyz[1]), _move(b.max_xyz[0], b.max_xyz[1])
        boxes.append(BoxSpec(min=(min(x0, x1), min(y0, y1), b.min_xyz[2]),
                             max=(max(x0, x1), max(y0, y1), b.max_xyz[2])))
    assert scn.room_half_size_m is not None
    hx, hy = scn.room_half_size_m
    return scn.model_copy(update={
        "boxes": tuple(boxes),
        "room_half_size_m": (hy, hx),
        "room_center_xy": _move(*scn.room_center_xy),
        "ugvs": tuple(u.model_copy(update=dict(zip(("x", "y"), _move(u.x, u.y), strict=True))
                                   | {"yaw_rad": u.yaw_rad + _YAW}) for u in scn.ugvs),
        "mavs": tuple(m.model_copy(update=dict(zip(("x", "y"), _move(m.x, m.y), strict=True))
                                   | {"yaw_rad": m.yaw_rad + _YAW}) for m in scn.mavs),
        "static_nodes": tuple(s.model_copy(update=dict(zip(("x", "y"), _move(s.x, s.y),
                                                           strict=True)))
                              for s in scn.static_nodes),
    })


@pytest.fixture(scope="module")
def turned_run():  # type: ignore[no-untyped-def]
    scn = _turned(default_scenario(3))
    drv = QUICK_DRIVER.model_copy(update={"stop_at_phase": MissionPhase.UGV_SCAN})
    return run_mission(scn, rng=np.random.default_rng(3), driver=drv)


def test_truth_maps_into_the_origin_ugvs_start_frame(turned_run) -> None:  # type: ignore[no-untyped-def]
    truth = truth_in_common(turned_run)
    assert truth.xyz["ugv0"][0] == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)
    assert truth.yaw["ugv0"][0] == pytest.approx(0.0, abs=1e-9)
    # In the default scene mav0 starts 3.5 m ahead and 1.2 m left of the UGV.
    assert truth.xyz["mav0"][0] == pytest.approx([3.5, 1.2, 0.0], abs=1e-9)


def test_estimates_agree_with_the_mapped_truth(turned_run) -> None:  # type: ignore[no-untyped-def]
    run = turned_run
    assert run.phases[-1] == "ugv_scan" and "calibrate" in run.phases  # stopped there
    m = compute_metrics(run)
    loc = m.values["localization"]
    # Unmapped truth would be metres off (the scene is 3.6 m and 90 degrees away).
    assert loc["rmse_m"] < 0.2
    assert loc["orientation_error_deg"] < 2.0
    assert loc["time_to_first_pose_s"] is not None
    for r in ("mav0", "mav1"):
        row = loc["frames"][r]
        assert row["known"] and abs(row["error_deg"]) < 4 * row["sigma_deg"] + 0.5
