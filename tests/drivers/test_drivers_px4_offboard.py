"""The PX4 driver against a fake PX4 participant on loopback-only DDS.

Each test gets its own DDS domain and its own namespace, so parallel workers (and other
DDS tests on the machine) never see each other's topics.  Waits are bounded.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import time
from collections.abc import Iterator

import numpy as np
import pytest

pytest.importorskip("cyclonedds")

from fake_px4 import FakePx4

from covis.drivers.config import Px4Config
from covis.drivers.errors import Px4Error
from covis.drivers.px4 import msgs
from covis.drivers.px4.dds import LOOPBACK_CONFIG
from covis.drivers.px4.frames import TeamSetpoint
from covis.drivers.px4.offboard import Px4Offboard

_counter = itertools.count()


@pytest.fixture
def dds() -> tuple[int, str]:
    """(domain id, namespace) unique to this test in this process."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw")
    n = next(_counter)
    # 20..94: below the 100..229 the runtime's bus tests draw from, because this process
    # keeps the domains it configures and the bus cannot reconfigure one.
    domain = 20 + (int(worker or 0) * 37 + os.getpid() + n) % 75
    return domain, f"/t{os.getpid()}_{n}/fmu"


def _cfg(ns: str, **kw: object) -> Px4Config:
    base: dict[str, object] = {
        "namespace": ns, "setpoint_rate_hz": 10.0,
        "geofence": {"min": [-5.0, -5.0, 0.0], "max": [5.0, 5.0, 3.0]},
        "limits": {"max_speed_xy_mps": 1.0, "max_speed_z_mps": 0.5, "max_yawspeed_radps": 0.5},
    }
    base.update(kw)
    return Px4Config.model_validate(base)


@contextlib.contextmanager
def _flying(ns: str, domain: int, cfg: Px4Config | None = None, *, engage: bool = True,
            allow_arm: bool = False, **fake_kw: object) -> Iterator[tuple[FakePx4, Px4Offboard]]:
    """A fake PX4 and the driver streaming to it (engaged unless told not to); both are
    stopped on the way out, the driver first."""
    fake = FakePx4(ns, domain, LOOPBACK_CONFIG, **fake_kw).start()  # type: ignore[arg-type]
    drv = Px4Offboard(cfg or _cfg(ns), allow_arm=allow_arm, domain_id=domain,
                      dds_config=LOOPBACK_CONFIG)
    try:
        drv.start()
        if engage:
            drv.engage(timeout_s=8.0)
        yield fake, drv
    finally:
        drv.stop()
        fake.stop()


def _wait(cond, timeout_s: float) -> None:  # type: ignore[no-untyped-def]
    t_end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < t_end, "timed out"
        time.sleep(0.02)


def test_stream_rate_and_no_arming_without_the_flag(dds: tuple[int, str]) -> None:
    domain, ns = dds
    with _flying(ns, domain) as (fake, _drv):
        time.sleep(0.5)
    t_ocm = np.array([t for t, _ in fake.ocm])
    assert len(t_ocm) >= 10
    gaps = np.diff(t_ocm)
    rate_hz = (len(t_ocm) - 1) / (t_ocm[-1] - t_ocm[0])
    assert rate_hz > 5.0 and gaps.max() < 0.5            # well above PX4's 2 Hz minimum
    assert all(m.position and not m.velocity for _, m in fake.ocm)
    cmds = [(t, c.command) for t, c in fake.commands]
    assert [c for _, c in cmds][:1] == [msgs.VEHICLE_CMD_DO_SET_MODE]
    t_mode = cmds[0][0]
    assert t_mode - t_ocm[0] >= 0.9                      # >= 1 s of stream before the switch
    assert msgs.VEHICLE_CMD_COMPONENT_ARM_DISARM not in [c for _, c in cmds]
    assert fake.arming_state == msgs.ARMING_STATE_DISARMED
    assert ("offboard" in [e for _, e in fake.events])
    mode = fake.commands[0][1]
    assert (mode.param1, mode.param2) == (1.0, 6.0) and mode.from_external


def test_arming_sequence_with_allow_arm(dds: tuple[int, str]) -> None:
    domain, ns = dds
    with _flying(ns, domain, allow_arm=True) as (fake, drv):
        pass
    events = [e for _, e in fake.events]
    assert events.index("offboard") < events.index("armed")
    arm = [c for _, c in fake.commands if c.command == msgs.VEHICLE_CMD_COMPONENT_ARM_DISARM]
    assert arm and arm[0].param1 == 1.0
    assert drv.arming_state == msgs.ARMING_STATE_ARMED


def test_setpoints_reach_px4_clipped_and_in_ned(dds: tuple[int, str]) -> None:
    domain, ns = dds
    # PX4 local origin at team (1, 0, 0), north along team +x: NED = (x - 1, -y, -z).
    cfg = _cfg(ns, local_frame={"origin_m": [1.0, 0.0, 0.0], "north_yaw_rad": 0.0})
    with _flying(ns, domain, cfg, start_ned=(0.0, 0.0, -1.0)) as (fake, drv):
        n0 = len(fake.setpoints)
        safe = drv.set_setpoint(TeamSetpoint(position_m=(9.0, 2.0, 7.0), yaw_rad=0.3,
                                             yawspeed_radps=2.0))
        _wait(lambda: len(fake.setpoints) > n0 + 3, 3.0)
        time.sleep(0.3)
    assert safe.position_m == (5.0, 2.0, 3.0)                 # geofence x max 5, z max 3
    last = fake.setpoints[-1][1]
    np.testing.assert_allclose(last.position, [4.0, -2.0, -3.0], atol=1e-6)
    assert last.yaw == pytest.approx(-0.3, abs=1e-6)         # north_yaw 0 - 0.3
    assert last.yawspeed == pytest.approx(-0.5, abs=1e-6)    # clipped to 0.5, NED z down
    assert all(math.isnan(v) for v in last.velocity)
    for _, sp in fake.setpoints:                             # nothing outside the fence, ever
        team = np.array([sp.position[0] + 1.0, -sp.position[1], -sp.position[2]])
        assert np.all(team >= np.array([-5, -5, 0]) - 1e-6)
        assert np.all(team <= np.array([5, 5, 3]) + 1e-6)


def test_velocity_setpoint_switches_the_control_mode_and_is_clipped_in_ned(
        dds: tuple[int, str]) -> None:
    domain, ns = dds
    cfg = _cfg(ns, local_frame={"origin_m": [0.0, 0.0, 0.0], "north_yaw_rad": 0.0})
    with _flying(ns, domain, cfg) as (fake, drv):
        n0 = len(fake.ocm)
        drv.set_setpoint(TeamSetpoint(velocity_mps=(3.0, 4.0, -2.0), yaw_rad=0.0))
        _wait(lambda: any(m.velocity for _, m in fake.ocm[n0:]), 3.0)
        time.sleep(0.3)
    ocm = fake.ocm[-1][1]
    assert ocm.velocity and not ocm.position
    last = fake.setpoints[-1][1]
    np.testing.assert_allclose(last.velocity, [0.6, -0.8, 0.5], atol=1e-6)  # |v_xy| 1, vz 0.5
    assert all(math.isnan(v) for v in last.position)


def test_odometry_in_the_team_frame(dds: tuple[int, str]) -> None:
    domain, ns = dds
    fake = FakePx4(ns, domain, LOOPBACK_CONFIG, start_ned=(1.0, 2.0, -3.0),
                   heading_ned_rad=0.5).start()
    got = []
    for source in ("vehicle_odometry", "vehicle_local_position"):
        drv = Px4Offboard(_cfg(ns, odometry=source), domain_id=domain,
                          dds_config=LOOPBACK_CONFIG)
        try:
            drv.start()
            _wait(lambda: drv.odometry is not None, 5.0)  # noqa: B023
            got.append(drv.odometry)
        finally:
            drv.stop()
    fake.stop()
    from covis.rotations import wxyz_to_yaw

    for odo in got:
        assert odo is not None
        np.testing.assert_allclose(odo.position_m, [2.0, 1.0, 3.0], atol=1e-6)  # ENU
        assert wxyz_to_yaw(odo.orientation_wxyz) == pytest.approx(math.pi / 2 - 0.5, abs=1e-6)


def test_refuses_to_engage_outside_the_geofence(dds: tuple[int, str]) -> None:
    domain, ns = dds
    with _flying(ns, domain, engage=False, start_ned=(0.0, 9.0, -1.0)) as (fake, drv):  # x = 9
        with pytest.raises(Px4Error, match="outside the geofence"):
            drv.engage(timeout_s=5.0)
    assert not fake.commands


def test_on_the_pad_just_below_the_floor_engages_and_holds_on_the_floor(
        dds: tuple[int, str]) -> None:
    domain, ns = dds
    with _flying(ns, domain, start_ned=(1.0, 2.0, 0.2)) as (fake, _drv):  # z = -0.2
        _wait(lambda: len(fake.setpoints) > 0, 2.0)
    np.testing.assert_allclose(fake.setpoints[-1][1].position, [1.0, 2.0, 0.0], atol=1e-6)


def test_no_geofence_no_driver() -> None:
    with pytest.raises(Px4Error, match="geofence"):
        Px4Offboard(Px4Config(), domain_id=0)


def test_stream_loss_leaves_offboard_at_the_fake(dds: tuple[int, str]) -> None:
    """Stopping streams nothing more; PX4's own failsafe (here: the fake's) takes over."""
    domain, ns = dds
    with _flying(ns, domain) as (fake, drv):
        drv.stop()
        _wait(lambda: "offboard lost" in [e for _, e in fake.events], 3.0)
    assert fake.nav_state == msgs.NAVIGATION_STATE_AUTO_LOITER


def test_cli_flies_a_setpoint_script_records_odometry_and_exits_130(
        dds: tuple[int, str], tmp_path, spawn) -> None:  # type: ignore[no-untyped-def]
    import signal
    import sys

    from covis.io.bag import iter_messages

    domain, ns = dds
    cfg = tmp_path / "team.yaml"
    cfg.write_text(
        "px4:\n  setpoint_rate_hz: 10\n"
        "  geofence: {min: [-5, -5, 0], max: [5, 5, 3]}\n"
        "robots:\n  mav1:\n    role: mav\n    px4:\n"
        f"      namespace: {ns}\n"
        "      geofence: {min: [-5, -5, 0], max: [5, 5, 3]}\n")
    script = tmp_path / "sp.csv"
    script.write_text("t_s,x_m,y_m,z_m,yaw_rad\n0.0,0.0,0.0,1.0,0.0\n0.3,9.0,0.0,2.0,0.0\n")
    out = tmp_path / "odom.mcap"
    fake = FakePx4(ns, domain, LOOPBACK_CONFIG, start_ned=(0.0, 0.0, -1.0)).start()
    try:
        proc = spawn(
            [sys.executable, "-c", "from covis.cli import main; main()", "driver", "px4",
             "--config", str(cfg), "--robot", "mav1", "--loopback", "--domain-id", str(domain),
             "--setpoints", str(script), "--record", str(out)])
        t_end = time.monotonic() + 40.0          # generous: the machine may be loaded
        while time.monotonic() < t_end and not any(
                sp.position[1] > 4.0 for _, sp in fake.setpoints):   # NED east = team x
            time.sleep(0.05)
        assert any(sp.position[1] > 4.0 for _, sp in fake.setpoints), "script not flown"
        time.sleep(0.3)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=90)  # exit after SIGINT: generous, the machine may be loaded
    finally:
        fake.stop()
    assert proc.returncode == 130, stderr
    assert '"commands_sent": [176]' in stdout
    np.testing.assert_allclose(fake.setpoints[-1][1].position, [0.0, 5.0, -2.0], atol=1e-6)
    assert [c.command for _, c in fake.commands] == [msgs.VEHICLE_CMD_DO_SET_MODE]
    odo = [m for m in iter_messages(out) if m.topic == "/mav1/odom"]
    assert len(odo) > 10
    assert all(m.msgtype == "nav_msgs/msg/Odometry" for m in odo)
    p = odo[-1].msg.pose.pose.position                                  # type: ignore[union-attr]
    assert 0.0 < p.x <= 5.0 and abs(p.y) < 1e-6 and 1.0 <= p.z <= 2.0   # moving toward (5,0,2)
