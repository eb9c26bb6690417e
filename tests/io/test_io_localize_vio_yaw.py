"""``nodes.<id>.vio_yaw_offset``: a surveyed VIO-frame yaw reaches both localizers, and the
config refuses what it cannot mean."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from covis.errors import InputError
from covis.io.localize_config import load_run_config, vio_yaw_offsets_rad
from covis.io.uwb_replay import build_localizer, team_from_config
from covis.localization import CollaborativeLocalizer
from covis.localization.tracker_localizer import TrackerLocalizer
from covis.localization.types import LocalizationEpoch, VioSample

ANCHORS = {"a1": [0.0, 0.0, 0.0], "a2": [5.0, 0.0, 0.0], "a3": [0.0, 5.0, 0.0]}


def _write(tmp: Path, nodes: dict[str, dict[str, object]], tracker: bool) -> Path:
    cfg: dict[str, object] = {"nodes": nodes, "origin": "a1", "axis": "a2"}
    if tracker:
        cfg["localizer"] = {"tracker": {"bias": "none"}}
    path = tmp / "c.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def _nodes(**robot: object) -> dict[str, dict[str, object]]:
    nodes: dict[str, dict[str, object]] = {
        k: {"position": v, "position_sigma_m": 0.01} for k, v in ANCHORS.items()}
    nodes["r"] = {"role": "ugv", "vio": "/r/odom", "antenna_m": [-0.14, 0.0, 0.0], **robot}
    return nodes


def _localizer(path: Path) -> object:
    cfg = load_run_config(path)
    names = list(cfg.nodes)
    return build_localizer(cfg, names, team_from_config(cfg, names))


def test_vio_yaw_offset_reaches_the_tracker_heading(tmp_path: Path) -> None:
    path = _write(tmp_path, _nodes(vio_yaw_offset={"yaw_rad": 0.5, "sigma_rad": 0.02}), True)
    assert vio_yaw_offsets_rad(load_run_config(path)) == {"r": 0.5}
    loc = _localizer(path)
    assert isinstance(loc, TrackerLocalizer)
    yaw_vio = 1.2   # the robot's odometry yaw; world yaw = survey + odometry = 1.7 rad
    q = np.array([math.cos(yaw_vio / 2), 0.0, 0.0, math.sin(yaw_vio / 2)])
    loc.step(LocalizationEpoch(t_s=1.0, ranges=(), vio={"r": VioSample(1.0, np.zeros(3), q)}))
    i = loc.tracker.index["r"]
    assert loc.tracker.yaw_rad[i] == pytest.approx(1.7, abs=1e-12)
    assert loc.tracker.frame_of(i) == "body"
    # the lever arm (14 cm) at 1.7 rad: R(1.7) (-0.14, 0)
    np.testing.assert_allclose(loc.tracker._lever_w[i],
                               [-0.14 * math.cos(1.7), -0.14 * math.sin(1.7)], atol=1e-12)
    # heading sigma 0.02 rad moves a 14 cm antenna by 2.8 mm (variance added to its ranges)
    assert loc.tracker._lever_var[i] == pytest.approx((0.14 * 0.02) ** 2)


def test_vio_yaw_offset_reaches_the_collaborative_localizer(tmp_path: Path) -> None:
    path = _write(tmp_path, _nodes(vio_yaw_offset={"yaw_rad": -0.3}), False)
    loc = _localizer(path)
    assert isinstance(loc, CollaborativeLocalizer)
    assert loc._frames.yaw_offsets_rad["r"] == -0.3


@pytest.mark.parametrize(("robot", "tracker", "field", "words"), [
    ({"vio_yaw_offset": {"yaw_rad": 0.1}, "vio": None}, False, "nodes.r", "vio topic"),
    ({"vio_yaw_offset": {"yaw_rad": ".nan"}}, False, "nodes.r.vio_yaw_offset.yaw_rad", ""),
    ({"vio_yaw_offset": {"yaw_rad": 0.1, "sigma_rad": -0.1}}, False,
     "nodes.r.vio_yaw_offset.sigma_rad", ""),
    ({"vio_yaw_offset": {"yaw_rad": 0.1, "sigma": 0.1}}, False, "sigma", "unknown"),
    ({"vio_yaw_offset": {"sigma_rad": 0.1}}, False, "nodes.r.vio_yaw_offset.yaw_rad", ""),
])
def test_vio_yaw_offset_bad_input(tmp_path: Path, robot: dict[str, object], tracker: bool,
                                  field: str, words: str) -> None:
    nodes = _nodes(**robot)
    if nodes["r"].get("vio") is None:
        del nodes["r"]["vio"]
    text = yaml.safe_dump({"nodes": nodes, "origin": "a1", "axis": "a2"}).replace(
        "'.nan'", ".nan")
    path = tmp_path / "c.yaml"
    path.write_text(text)
    with pytest.raises(InputError) as exc:
        load_run_config(path)
    assert field in str(exc.value) and words in str(exc.value)


def test_tracker_needs_anchors_for_a_vio_yaw_offset(tmp_path: Path) -> None:
    nodes = _nodes(vio_yaw_offset={"yaw_rad": 0.1})
    del nodes["a3"]   # two anchors: the tracker's frame is its own gauge
    path = _write(tmp_path, nodes, True)
    with pytest.raises(InputError, match="non-collinear surveyed anchors"):
        load_run_config(path)
