"""Range-finder mount: a downward reading -> the base's height, by hand-computed geometry."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from covis.drivers.config import HardwareConfig, Transform
from covis.drivers.rangefinder import base_height_m, beam_tilt_rad, is_straight_down
from covis.drivers.relay import relayed_range_m
from covis.errors import InputError


def _T(xyz: tuple[float, float, float], rpy: tuple[float, float, float]) -> np.ndarray:
    return Transform(xyz_m=xyz, rpy_rad=rpy).matrix()


DOWN = (0.0, math.pi / 2, 0.0)


def test_straight_down_at_the_base_origin_is_the_reading() -> None:
    T = _T((0.0, 0.0, 0.0), DOWN)
    assert is_straight_down(T)
    assert base_height_m(1.2, T) == pytest.approx(1.2, abs=1e-12)
    # the config's default mount is that one
    rf = HardwareConfig.model_validate({"robots": {"mav1": {
        "role": "mav", "rangefinder": {"topic": "/mav1/range"}}}}).robots["mav1"].rangefinder
    assert rf is not None and is_straight_down(rf.T_base_sensor.matrix())


def test_offset_and_tilt_by_hand() -> None:
    # 5 cm below the base, straight down: the base is 5 cm higher than the reading
    assert base_height_m(1.0, _T((0.0, 0.0, -0.05), DOWN)) == pytest.approx(1.05, abs=1e-12)
    # beam pitched 30 deg past vertical (pointing down and back): x axis (-1/2, 0, -sqrt3/2)
    T = _T((0.0, 0.0, 0.0), (0.0, math.radians(120.0), 0.0))
    assert beam_tilt_rad(T) == pytest.approx(math.radians(30.0), abs=1e-12)
    assert base_height_m(2.0, T) == pytest.approx(math.sqrt(3.0), abs=1e-12)
    # base rolled 10 deg (left side up), sensor 0.1 m to the left, straight down:
    # the return (0, 0.1, -1) in the base frame is at z = 0.1 sin 10 - cos 10 in the world
    roll = math.radians(10.0)
    q = np.array([math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0])
    want = math.cos(roll) - 0.1 * math.sin(roll)              # 0.967443...
    assert base_height_m(1.0, _T((0.0, 0.1, 0.0), DOWN), q) == pytest.approx(want, abs=1e-12)
    assert want == pytest.approx(0.967443, abs=1e-6)
    # yaw does not change a height
    qy = np.array([math.cos(0.7), 0.0, 0.0, math.sin(0.7)])
    assert base_height_m(1.0, _T((0.2, 0.0, -0.05), DOWN), qy) == pytest.approx(1.05, abs=1e-12)


def test_invalid_readings_stay_invalid() -> None:
    T = _T((0.0, 0.0, -0.05), DOWN)

    def msg(r: float) -> SimpleNamespace:
        return SimpleNamespace(range=r, min_range=0.1, max_range=8.0)

    assert relayed_range_m(msg(2.0), T, None) == pytest.approx(2.05)
    for r in (float("nan"), float("inf"), 0.05, 9.0):
        assert math.isnan(relayed_range_m(msg(r), T, None))


def test_a_beam_that_does_not_look_down_is_refused() -> None:
    with pytest.raises(ValueError, match="straight down"):   # x forward: not a height
        HardwareConfig.model_validate({"robots": {"mav1": {"role": "mav", "rangefinder": {
            "topic": "/r", "T_base_sensor": {"xyz_m": [0.0, 0.0, -0.05]}}}}})


def test_the_example_config_has_its_range_finders_relayed() -> None:
    from covis.drivers.config import load_hardware_config
    from covis.drivers.topics import localize_config

    hw = load_hardware_config(Path(__file__).resolve().parents[2] / "configs" / "hardware"
                              / "team-2ugv-3mav.yaml")
    cfg = localize_config(hw, origin="ugv1", axis="ugv2")
    nodes = cfg["nodes"]
    assert isinstance(nodes, dict)
    for mav in ("mav1", "mav2", "mav3"):
        rf = hw.robots[mav].rangefinder
        assert rf is not None and rf.topic == f"/{mav}/rangefinder/range"
        assert nodes[mav]["rangefinder"] == f"/{mav}/rangefinder"    # the relay's base height
        assert base_height_m(1.0, rf.T_base_sensor.matrix()) == pytest.approx(1.05, abs=1e-4)
    with pytest.raises(InputError):
        localize_config(hw, origin="ugv1", axis="ugv1")
