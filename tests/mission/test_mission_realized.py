"""Realized constraint scoring against hand-computed geometry (true world, true FoV)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from covis.evaluation.demo import _fov_los
from covis.sim.mission_driver import team_for
from covis.sim.scenario import BoxSpec, SimMav, SimScenario, SimUgv


def test_fov_h_v_and_los_counted_without_tolerance() -> None:
    scn = SimScenario(ugvs=(SimUgv(id="ugv0"),),
                      mavs=(SimMav(id="mav0", x=3.0, start_in_view_of="ugv0"),),
                      boxes=(BoxSpec(min=(1.3, -0.7, 0.0), max=(1.7, -0.3, 1.0)),))
    team = team_for(scn)
    run = SimpleNamespace(scenario=scn, world=scn.world(), team=team)
    h = scn.ugvs[0].lidar_height_m
    half_h, half_v = team.fov_h_rad / 2, team.fov_v_rad / 2
    eps = math.radians(0.05)
    mav = np.array([
        [3.0, 0.0, h],                                   # on the axis
        [3.0, 3.0 * math.tan(half_h + eps), h],          # just outside horizontally
        [3.0, 3.0 * math.tan(half_h - eps), h],          # just inside horizontally
        [3.0, 0.0, h + 3.0 * math.tan(half_v + eps)],    # just outside vertically
        [3.0, -1.0, h],                                  # behind the box
    ])
    ugv = np.zeros((len(mav), 3))                        # x, y, yaw of the tracker
    r = _fov_los(run, {"ugv0": ugv}, {"mav0": mav}, {"mav0": "ugv0"})
    assert r["n"] == 5
    assert r["hfov"] == pytest.approx(1 / 5)
    assert r["vfov"] == pytest.approx(1 / 5)
    assert r["fov"] == pytest.approx(2 / 5)
    assert r["los"] == pytest.approx(1 / 5)
    # The same MAV seen from a tracker turned by the FoV: now the axis sample is outside.
    turned = ugv.copy()
    turned[:, 2] = half_h + 2 * eps
    r2 = _fov_los(run, {"ugv0": turned[:1]}, {"mav0": mav[:1]}, {"mav0": "ugv0"})
    assert r2["hfov"] == 1.0
