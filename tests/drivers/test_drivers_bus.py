"""Driver streams on the covis DDS bus (runs when covis.runtime's bus is in the build)."""

from __future__ import annotations

import importlib.util
import itertools
import os
import time
from pathlib import Path

import pytest
from dwm_emulator import Dwm1001Emulator

from covis.drivers.errors import DriverError
from covis.drivers.uwb.driver import UwbDriver, UwbSessionConfig
from covis.drivers.uwb.link import ReopeningSerial

pytest.importorskip("serial")
pytest.importorskip("cyclonedds")

HAS_BUS = importlib.util.find_spec("covis.runtime.bus") is not None
_n = itertools.count()


@pytest.mark.skipif(HAS_BUS, reason="the runtime bus is present")
def test_without_the_runtime_publishing_is_a_clear_error() -> None:
    from covis.drivers.bus import open_bus

    with pytest.raises(DriverError, match="covis DDS runtime"):
        open_bus("loopback")


@pytest.mark.skipif(not HAS_BUS, reason="covis.runtime.bus is not in this build")
def test_uwb_ranges_and_px4_setpoints_over_the_bus(tmp_path: Path) -> None:
    from covis.drivers.bus import BusRangePublisher, BusSetpointSource, open_bus
    from covis.runtime import msgs, qos

    domain = 100 + (os.getpid() + next(_n)) % 100
    part = f"hw{os.getpid()}_{next(_n)}"
    pub_bus = open_bus("loopback", domain_id=domain, partition=part)
    sub_bus = open_bus("loopback", domain_id=domain, partition=part)
    emu = Dwm1001Emulator(tmp_path / "tty", {"5C19": (0.0, 0.0, 0.0, 2.5)}, mode="tlv").start()
    try:
        reader = sub_bus.reader("/uwb/tof/n_7/n_ugv3/distance", msgs.Range, qos.QosProfile.SENSOR)
        link = ReopeningSerial(str(emu.link), 115200, read_timeout_s=0.02)
        drv = UwbDriver(link, UwbSessionConfig(protocol="dwm1001-tlv", poll_period_s=0.02),
                        node="7", addresses={"5C19": "ugv3"},
                        sinks=[BusRangePublisher(pub_bus)])
        drv.start()
        got = []
        t_end = time.monotonic() + 8.0
        while len(got) < 5 and time.monotonic() < t_end:
            drv.step()
            got += reader.take()
        link.close()
        assert len(got) >= 5
        assert all(float(r.msg.range) == pytest.approx(2.5, abs=1e-6) for r in got)

        src = BusSetpointSource(sub_bus, "mav1")
        w = pub_bus.writer("/mav1/cmd", msgs.PoseStamped, qos.QosProfile.RELIABLE)
        pose = msgs.PoseStamped(header=msgs.header(1, "common"), pose=msgs.Pose(
            position=msgs.Point(x=1.0, y=2.0, z=3.0),
            orientation=msgs.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)))
        sp = None
        t_end = time.monotonic() + 8.0
        while sp is None and time.monotonic() < t_end:
            w.write(pose)
            time.sleep(0.05)
            sp = src.setpoint_at(0.0)
        assert sp is not None and sp.position_m == (1.0, 2.0, 3.0)
        assert sp.yaw_rad == pytest.approx(0.0)
    finally:
        emu.stop()
        pub_bus.close()
        sub_bus.close()


@pytest.mark.skipif(not HAS_BUS, reason="covis.runtime.bus is not in this build")
def test_px4_flies_the_teams_cmd_and_publishes_odometry(
        tmp_path: Path, spawn) -> None:  # type: ignore[no-untyped-def]
    import signal
    import sys

    import numpy as np
    from fake_px4 import FakePx4

    from covis.drivers.bus import open_bus
    from covis.drivers.px4.dds import LOOPBACK_CONFIG
    from covis.runtime import msgs, qos

    domain = 100 + (os.getpid() + next(_n)) % 100
    ns = f"/b{os.getpid()}_{next(_n)}/fmu"
    cfg = tmp_path / "team.yaml"
    cfg.write_text("robots:\n  mav1:\n    role: mav\n    px4:\n"
                   f"      namespace: {ns}\n"
                   "      geofence: {min: [-5, -5, 0], max: [5, 5, 3]}\n")
    team = open_bus("loopback", domain_id=domain)      # first: it configures the domain
    fake = FakePx4(ns, domain, LOOPBACK_CONFIG, start_ned=(0.0, 0.0, -1.0)).start()
    try:
        w_cmd = team.writer("/mav1/cmd", msgs.PoseStamped, qos.QosProfile.RELIABLE)
        r_odom = team.reader("/mav1/odom", msgs.Odometry, qos.QosProfile.SENSOR)
        proc = spawn(
            [sys.executable, "-c", "from covis.cli import main; main()", "driver", "px4",
             "--config", str(cfg), "--robot", "mav1", "--loopback", "--domain-id", str(domain),
             "--cmd-from-bus", "--publish", "-q"])
        cmd = msgs.PoseStamped(header=msgs.header(1, "common"), pose=msgs.Pose(
            position=msgs.Point(x=2.0, y=1.0, z=2.5),
            orientation=msgs.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)))
        odoms = []
        t_end = time.monotonic() + 40.0
        while time.monotonic() < t_end and not (
                odoms and any(sp.position[0] > 0.5 for _, sp in fake.setpoints)):
            w_cmd.write(cmd)
            odoms += r_odom.take()
            time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=90)  # exit after SIGINT: generous, the machine may be loaded
    finally:
        fake.stop()
        team.close()
    assert proc.returncode == 130, stderr
    np.testing.assert_allclose(fake.setpoints[-1][1].position, [1.0, 2.0, -2.5], atol=1e-6)
    assert odoms and odoms[-1].msg.child_frame_id == "mav1/base_link"
