"""Hardware config: validation, topic bindings, and a driver recording replayed by covis localize."""

from __future__ import annotations

import itertools
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from covis.drivers.config import HardwareConfig, load_hardware_config
from covis.drivers.record import McapRecorder
from covis.drivers.topics import localize_config, topic_bindings
from covis.drivers.uwb.driver import RangeSample
from covis.errors import InputError
from covis.io.localize_config import load_run_config
from covis.io.uwb_replay import replay_bag

ROOT = Path(__file__).resolve().parents[2]
TEAM = ROOT / "configs" / "hardware" / "team-2ugv-3mav.yaml"


def test_example_team_config_loads_and_maps_every_stream() -> None:
    hw = load_hardware_config(TEAM)
    assert {r.role for r in hw.robots.values()} == {"ugv", "mav"}
    assert sum(r.role == "ugv" for r in hw.robots.values()) == 2
    assert sum(r.role == "mav" for r in hw.robots.values()) == 3
    kinds = {(b.robot, b.kind) for b in topic_bindings(hw)}
    for mav in ("mav1", "mav2", "mav3"):
        assert {(mav, k) for k in ("depth_image", "camera_info", "odometry", "rangefinder")} <= kinds
        assert hw.robots[mav].px4 is not None and hw.robots[mav].px4.geofence is not None
    assert {("ugv1", "lidar"), ("ugv2", "lidar")} <= kinds
    assert hw.address_map() == {"5C19": "ugv1", "0CA8": "ugv2", "111C": "mav1",
                                "1150": "mav2", "4B2D": "mav3"}
    # the camera is pitched 15 degrees down: its optical x axis points forward and down
    T = hw.robots["mav1"].camera.T_base_sensor.matrix()  # type: ignore[union-attr]
    np.testing.assert_allclose(T[:3, 0], [math.cos(0.2618), 0.0, -math.sin(0.2618)], atol=1e-9)


@pytest.mark.parametrize(("text", "field"), [
    ("uwb: {baudrate: 9600}\n", "uwb.baudrate"),
    ("robots: {a: {role: ugv, lidar: {topic: /x, type: sensor_msgs/msg/Image}}}\n",
     "robots.a.lidar.type"),
    ("px4: {geofence: {min: [0, 0, 0], max: [1, -1, 1]}}\n", "px4.geofence"),
    ("px4: {setpoint_rate_hz: 2}\n", "px4.setpoint_rate_hz"),
    ("robots: {a: {role: ugv, uwb: {node: ugv-1}}}\n", "robots.a.uwb.node"),
    ("robots: {a: {role: ugv, px4: {}}}\n", "robots.a"),
    ("uwb: {addresses: {5C19: '1'}}\nrobots: {a: {role: ugv, uwb: {node: '2', address: 5c19}}}\n",
     "(root)"),
])
def test_bad_config_names_file_and_field(tmp_path: Path, text: str, field: str) -> None:
    p = tmp_path / "hw.yaml"
    p.write_text(text)
    with pytest.raises(InputError) as exc:
        load_hardware_config(p)
    assert str(exc.value).startswith(f"{p}: {field}")


def test_unknown_key_names_the_closest_known_key(tmp_path: Path) -> None:
    p = tmp_path / "hw.yaml"
    p.write_text("robots: {mav1: {role: mav, camera: {image_topic: /i, info_topic: /c,\n"
                 "  T_base_sensr: {xyz_m: [0, 0, 0]}}}}\n")
    with pytest.raises(InputError) as exc:
        load_hardware_config(p)
    assert str(exc.value) == (f"{p}: robots.mav1.camera.T_base_sensr: unknown key "
                              "(did you mean 'T_base_sensor'?)")
    p.write_bytes(bytes(range(256)))
    with pytest.raises(InputError, match="not a text file"):
        load_hardware_config(p)
    p.write_text("uwb: {baud: 9600\nrobots: []\n")
    with pytest.raises(InputError, match=r"hw.yaml: invalid YAML \(line \d+\)"):
        load_hardware_config(p)
    p.write_text("- a list\n")
    with pytest.raises(InputError, match="expected a mapping at the top level"):
        load_hardware_config(p)
    p.write_text("")
    with pytest.raises(InputError, match=r"hw\.yaml: the file is empty"):
        load_hardware_config(p)
    with pytest.raises(InputError, match="config file not found"):
        load_hardware_config(tmp_path / "missing.yaml")


def test_a_driver_recording_replays_through_covis_localize(tmp_path: Path) -> None:
    """Four static modules ranging each other, recorded the way `covis driver uwb` records,
    replayed with the localize config generated from the hardware config: the estimated
    inter-node distances equal the true ones (the realization is exact for exact ranges)."""
    truth = {"1": (0.0, 0.0), "2": (4.0, 0.0), "3": (4.5, 3.0), "4": (-0.5, 3.5)}
    hw_yaml = tmp_path / "hw.yaml"
    hw_yaml.write_text(yaml.safe_dump({"robots": {
        f"a{n}": {"role": "anchor", "uwb": {"node": n, "T_base_antenna": {"xyz_m": [0, 0, 1.0]}}}
        for n in truth}}))
    hw = load_hardware_config(hw_yaml)
    cfg_path = tmp_path / "localize.yaml"
    cfg_path.write_text(yaml.safe_dump(localize_config(hw, origin="a1", axis="a2")))
    cfg = load_run_config(cfg_path)
    bag = tmp_path / "ranges.mcap"
    rec = McapRecorder(bag)
    t0_ns = 1_700_000_000 * 10**9
    for k in range(60):                                     # 6 s at 10 Hz, every ordered pair
        for a, b in itertools.permutations(truth, 2):
            d = math.dist(truth[a], truth[b])
            rec.write_range(RangeSample(node=a, peer=b, distance_m=d,
                                        t_receive_ns=t0_ns + k * 100_000_000
                                        + int(a) * 1_000_000))
    rec.close()
    run = replay_bag(bag, cfg, tmp_path / "out")
    assert run.complete and not run.missing_nodes
    localized = [r for r in run.results if set(r.positions_xy) == set(truth)]
    assert len(localized) > 20
    est = {n: tuple(p) for n, p in localized[-1].positions_xy.items()}
    for a, b in itertools.combinations(truth, 2):
        assert math.dist(est[a], est[b]) == pytest.approx(math.dist(truth[a], truth[b]), abs=0.03)
    assert (tmp_path / "out" / "positions.csv").exists()


def test_cli_topics_writes_a_localize_config(tmp_path: Path) -> None:
    out = tmp_path / "loc.yaml"
    proc = subprocess.run(
        [sys.executable, "-c", "from covis.cli import main; main()", "driver", "topics",
         "--config", str(TEAM), "--localize-config", str(out), "--origin", "ugv1",
         "--axis", "ugv2"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    cfg = load_run_config(out)
    assert (cfg.origin, cfg.axis) == ("ugv1", "ugv2")
    assert cfg.nodes["mav1"].rangefinder == "/mav1/rangefinder"
    assert cfg.nodes["ugv1"].vio == "/ugv1/odom"
    assert cfg.nodes["ugv1"].height_m == pytest.approx(0.62)
    # lidar: the relay's body-frame cloud (the Horizon sits 0.41 m up, 0.18 m forward)
    assert cfg.nodes["ugv1"].lidar == "/ugv1/lidar/points"
    assert cfg.nodes["mav1"].depth == "/mav1/camera/depth/image_rect_raw"
    assert cfg.nodes["mav1"].camera_info == "/mav1/camera/depth/camera_info"


def test_localize_config_carries_the_antenna_lever_arm_and_the_base_odometry() -> None:
    from covis.io.localize_config import LocalizeRunConfig

    hw = HardwareConfig.model_validate({"robots": {
        "ugv1": {"role": "ugv", "uwb": {"T_base_antenna": {"xyz_m": [-0.14, 0.05, 0.62]}},
                 "odometry": {"topic": "/ugv1/vio/odom"}},
        "ugv2": {"role": "ugv", "uwb": {"T_base_antenna": {"xyz_m": [0.0, 0.0, 0.5]}}},
        "mav1": {"role": "mav", "uwb": {"T_base_antenna": {"xyz_m": [0.03, 0.0, -0.06]}},
                 "odometry": {"topic": "/mav1/vio/odom",
                              "T_base_sensor": {"xyz_m": [0.05, 0.0, 0.02]}}},
    }})
    cfg = LocalizeRunConfig.model_validate(localize_config(hw, origin="ugv1", axis="ugv2"))
    assert cfg.nodes["ugv1"].antenna_m == (-0.14, 0.05, 0.0)
    assert cfg.nodes["ugv1"].vio == "/ugv1/vio/odom"                 # identity mount: as is
    assert cfg.nodes["mav1"].vio == "/mav1/odom"       # mounted VIO: the relay's base pose
    assert cfg.nodes["ugv1"].height_m == pytest.approx(0.62)
    assert cfg.nodes["ugv2"].antenna_m == (0.0, 0.0, 0.0)
    assert cfg.nodes["mav1"].antenna_m == (0.03, 0.0, 0.0)


def test_merge_of_per_module_recordings(tmp_path: Path) -> None:
    """Two modules recorded separately, merged: every message once, in time order."""
    from covis.drivers.record import merge_mcaps
    from covis.io.bag import iter_messages

    files = []
    for node, offset in (("1", 0), ("2", 50)):
        rec = McapRecorder(tmp_path / f"n{node}.mcap")
        for k in range(20):
            rec.write_range(RangeSample(node=node, peer="9", distance_m=1.0 + k,
                                        t_receive_ns=(100_000 + 100 * k + offset) * 10**6))
        files.append(rec.close())
    counts = merge_mcaps(files, tmp_path / "all.mcap")
    assert counts == {"/uwb/tof/n_1/n_9/distance": 20, "/uwb/tof/n_2/n_9/distance": 20}
    msgs = list(iter_messages(tmp_path / "all.mcap"))
    assert len(msgs) == 40
    t = [m.t_ns for m in msgs]
    assert t == sorted(t)
    got = sorted((m.topic, round(float(m.msg.range), 6)) for m in msgs)  # type: ignore[union-attr]
    want = sorted((f"/uwb/tof/n_{n}/n_9/distance", 1.0 + k) for n in "12" for k in range(20))
    assert got == want
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap")
    with pytest.raises(InputError, match="not a readable MCAP"):
        merge_mcaps([bad], tmp_path / "x.mcap")
    assert not (tmp_path / "x.mcap").exists()
