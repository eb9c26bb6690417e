"""Bad input to the runtime commands: one `covis: error:` line, exit 2; command encoding."""

from __future__ import annotations

import math

import numpy as np
import pytest
from typer.testing import CliRunner

from covis.cli import app
from covis.mission.messages import MavCommand, MavMode, UgvCommand
from covis.runtime.nodes import command_from_msg, command_msg

CASES = [
    (["echo", "/not/a/covis/topic", "--timeout-s", "0"], "not a covis topic"),
    (["echo", "/a/b", "--type", "pkg/msg/Nope", "--timeout-s", "0"], "unknown"),
    (["echo", "relative/topic", "--type", "sensor_msgs/msg/Range", "--timeout-s", "0"],
     "absolute"),
    (["echo", "/team/health", "--domain-id", "999", "--timeout-s", "0"], "--domain-id"),
    (["echo", "/team/health", "--network", "unicast", "--timeout-s", "0"], "interface"),
    (["record", "out.txt", "--robots", "a:anchor"], ".mcap"),
    (["record", "x.mcap", "--robots", "a:tank"], "ID:ugv|mav|anchor"),
    (["record", "x.mcap", "--robots", "a-b:ugv"], "ROS name token"),
    (["record", "x.mcap", "--robots", "a:ugv", "--topic", "/x:pkg/msg/Nope"], "--topic"),
    (["node", "--role", "boat", "--id", "x"], "--role"),
    (["node", "--role", "mav"], "--id"),
    (["node", "--role", "mav", "--id", "nobody"], "not in scenario"),
    (["node", "--role", "ugv", "--id", "mav0", "--network", "loopback",
      "--domain-id", "229"], "is a mav"),
    (["node", "--role", "team", "--sim", "nowhere"], "unknown scenario"),
    (["node", "--role", "ugv", "--id", "ugv0", "--sensors", "huge"], "--sensors"),
    (["team", "up", "--record", "x.txt"], ".mcap"),
    (["team", "up", "--sensors", "huge"], "--sensors"),
    (["team", "report", "garbage.mcap", "--sensors", "huge"], "--sensors"),
    (["team", "report", "missing.mcap"], "file not found"),
    (["team", "report", "run.txt"], ".mcap"),
    (["team", "report", "garbage.mcap"], "not an MCAP"),
]


@pytest.mark.parametrize(("args", "needle"), CASES, ids=[" ".join(c[0][:2]) for c in CASES])
def test_bad_input_is_one_line_exit_2(args: list[str], needle: str, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    inputs = {"run.txt": b"x", "garbage.mcap": b"not an mcap file at all"}
    for name, data in inputs.items():
        (tmp_path / name).write_bytes(data)
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2, result.output
    lines = [x for x in result.output.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("covis: error: "), result.output
    assert needle in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(inputs)   # no partial output


def test_ros_domain_id_garbage_is_a_user_error(monkeypatch) -> None:
    monkeypatch.setenv("ROS_DOMAIN_ID", "abc")
    result = CliRunner().invoke(app, ["echo", "/team/health", "--timeout-s", "0"])
    assert result.exit_code == 2 and "ROS_DOMAIN_ID" in result.output


@pytest.mark.parametrize("cmd", [
    MavCommand(MavMode.TRACK, position_xyz=np.array([1.0, -2.0, 1.5]), yaw_rad=0.3),
    MavCommand(MavMode.TAKE_OFF, altitude_m=1.2),
    MavCommand(MavMode.HOLD),
    MavCommand(MavMode.GROUND),
    MavCommand(MavMode.ODOM, altitude_m=1.1, position_xyz=np.array([0.8, 0.0, 1.1])),
    UgvCommand(yaw_rad=-1.0),
    UgvCommand(odom_x_m=1.5),
    UgvCommand(yaw_rate_rad_s=0.25),
    UgvCommand(),
])
def test_commands_roundtrip_through_pose_stamped(cmd) -> None:
    msg = command_msg(cmd, 123)
    back = command_from_msg(type(msg).deserialize(msg.serialize()))
    assert type(back) is type(cmd)
    if isinstance(cmd, MavCommand):
        assert back.mode is cmd.mode
        if cmd.position_xyz is not None:
            np.testing.assert_allclose(back.position_xyz, cmd.position_xyz)
        if cmd.altitude_m is not None:
            assert back.altitude_m == pytest.approx(cmd.altitude_m)
        if cmd.yaw_rad is not None:
            assert back.yaw_rad == pytest.approx(cmd.yaw_rad)
        else:
            assert back.yaw_rad is None
    else:
        for f in ("yaw_rad", "yaw_rate_rad_s", "odom_x_m"):
            a, b = getattr(cmd, f), getattr(back, f)
            assert (a is None and b is None) or math.isclose(a, b, abs_tol=1e-12)


def test_setpoint_velocity_round_trips_and_none_is_nan() -> None:
    from covis.runtime.nodes import velocity_from_msg, velocity_msg

    cmd = MavCommand(MavMode.TRACK, position_xyz=np.zeros(3), yaw_rad=0.0,
                     velocity_xyz=np.array([0.25, -0.5, 0.125]))
    msg = velocity_msg(cmd, 7)
    back = type(msg).deserialize(msg.serialize())
    assert back.header.frame_id == "common/track" and back.header.stamp.nanosec == 7
    np.testing.assert_array_equal(velocity_from_msg(back), [0.25, -0.5, 0.125])
    none = velocity_msg(MavCommand(MavMode.HOLD), 8)
    assert math.isnan(none.twist.linear.x) and velocity_from_msg(none) is None


@pytest.mark.parametrize("sizes", ["quick", "full"])
def test_a_robot_nodes_sensor_sizes_are_the_demos(sizes: str) -> None:
    """``--sensors quick`` simulates ``covis demo --quick``'s sensors, ``full`` a full-size
    ``covis demo``'s (the scenario's lidar and camera): the robot node's simulator
    settings equal the demo's driver's in every sensor field."""
    from covis.runtime.nodes import NodeConfig, _driver_config, sensor_sizes
    from covis.sim.demo_config import QUICK_DRIVER
    from covis.sim.mission_driver import DriverConfig

    demo = QUICK_DRIVER if sizes == "quick" else DriverConfig()
    node = _driver_config(NodeConfig(**sensor_sizes(sizes)))
    fields = ("lidar_points", "depth_width", "depth_height", "depth_rate_hz")
    assert {k: getattr(node, k) for k in fields} == {k: getattr(demo, k) for k in fields}
    if sizes == "full":
        assert node.lidar_points is None and node.depth_width is None   # the scenario's
