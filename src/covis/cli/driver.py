"""`covis driver uwb|px4`: real hardware (UWB modules over serial, PX4 over uXRCE-DDS)."""

from __future__ import annotations

import json
import logging
import math
import signal
import sys
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any

import typer

from covis.cli._app import app
from covis.cli._common import fail, user_errors
from covis.cli._errors import check_out_file, check_out_path, check_positive

if TYPE_CHECKING:
    from covis.drivers.config import HardwareConfig

driver_app = typer.Typer(
    help="Drivers for real sensors and vehicles (see docs/hardware.md).",
    no_args_is_help=True,
)
app.add_typer(driver_app, name="driver")

EXIT_INTERRUPTED = 130


def _sigterm_as_interrupt() -> None:
    """SIGTERM stops a driver like Ctrl-C does (recording closed, exit 130)."""

    def handler(signum: int, frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, handler)


def _logging(quiet: bool) -> None:
    logging.basicConfig(level=logging.ERROR if quiet else logging.WARNING,
                        format="covis: %(message)s", stream=sys.stderr)


@driver_app.command("uwb")
@user_errors
def uwb_command(
    port: str = typer.Option(..., "--port", help="serial device, e.g. /dev/ttyACM0 or a "
                             "/dev/serial/by-id/... link (reopened by this path after unplug)"),
    protocol: str = typer.Option(..., "--protocol",
                                 help="dwm1001-shell | dwm1001-tlv | line"),
    node_id: str = typer.Option(..., "--id", help="node id of this module (topic n_{ID})"),
    record: Path | None = typer.Option(None, "--record", help="write ranges to this MCAP"),
    config: Path | None = typer.Option(None, "--config", "-c",
                                       help="hardware team YAML (configs/hardware/)"),
    duration_s: float | None = typer.Option(None, "--duration-s",
                                            help="stop after this many seconds"),
    publish: bool = typer.Option(False, "--publish",
                                 help="publish the ranges on the covis DDS bus"),
    bus_network: str = typer.Option("default", "--bus-network",
                                    help="default | loopback (the bus' network)"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no periodic diagnostics"),
) -> None:
    """Read a UWB module; record / publish each distance as sensor_msgs/Range until Ctrl-C."""
    from covis.drivers.config import load_hardware_config
    from covis.drivers.record import McapRecorder
    from covis.drivers.uwb.driver import UwbDiagnostics, UwbDriver, UwbSessionConfig
    from covis.drivers.uwb.link import ReopeningSerial
    from covis.drivers.uwb.protocols import PROTOCOLS

    _logging(quiet)
    if protocol not in PROTOCOLS:
        raise fail(f"--protocol: {protocol!r}: expected one of {', '.join(PROTOCOLS)}")
    check_positive(duration_s, field="--duration-s", unit=" of seconds")
    if record is not None:
        check_out_file(record, field="--record")
    hw = load_hardware_config(config)
    u = hw.uwb
    session = UwbSessionConfig(
        protocol=protocol, no_frame_timeout_s=u.no_frame_timeout_s,
        shell_probe_s=u.shell_probe_s, shell_retry_s=u.shell_retry_s,
        poll_period_s=u.poll_period_s, init_commands=u.init_commands,
        line_pattern=u.line_pattern, distance_scale_to_m=u.distance_scale_to_m,
    )
    link = ReopeningSerial(port, u.baud, read_timeout_s=u.read_timeout_s,
                           backoff_initial_s=u.reopen_backoff_initial_s,
                           backoff_max_s=u.reopen_backoff_max_s)
    driver = UwbDriver(link, session, node=node_id, addresses=hw.address_map())

    def tick(d: UwbDiagnostics) -> None:
        if not quiet:
            gaps = f", {len(d.gaps)} gaps" if d.gaps else ""
            print(f"covis: uwb n_{d.node}: {d.samples} ranges, {d.frames} frames, "
                  f"{d.rejected} rejected, {d.garbage_bytes} garbage bytes{gaps}",
                  file=sys.stderr, flush=True)

    _sigterm_as_interrupt()
    interrupted = False
    recorder: McapRecorder | None = None
    try:
        driver.start()      # a port that cannot be opened is an error before any file exists
        if publish:
            from covis.drivers.bus import BusRangePublisher, open_bus

            bus = open_bus(bus_network)
            driver.sinks.append(BusRangePublisher(bus, max_range_m=u.max_range_m))
        if record is not None:
            recorder = McapRecorder(record, max_range_m=u.max_range_m)
            driver.sinks.append(recorder)
        diag = driver.run(max_duration_s=duration_s, on_tick=tick)
    except KeyboardInterrupt:
        interrupted = True
        diag = driver.diagnostics()
    finally:
        link.close()
        if recorder is not None:
            recorder.close()     # keep what was recorded, also on errors and Ctrl-C
    print(json.dumps({"diagnostics": diag.as_dict(),
                      "record": str(record) if record is not None else None}), flush=True)
    if interrupted:
        raise typer.Exit(EXIT_INTERRUPTED)


@driver_app.command("px4")
@user_errors
def px4_command(
    namespace: str | None = typer.Option(None, "--namespace",
                                         help="PX4 uXRCE-DDS namespace, e.g. /fmu or "
                                         "/px4_1/fmu (default: from the config)"),
    config: Path | None = typer.Option(None, "--config", "-c",
                                       help="hardware team YAML (limits, geofence, frames)"),
    robot: str | None = typer.Option(None, "--robot",
                                     help="use robots.ROBOT.px4 of the config"),
    allow_arm: bool = typer.Option(False, "--allow-arm",
                                   help="arm the vehicle (never without this flag)"),
    setpoints: Path | None = typer.Option(None, "--setpoints",
                                          help="CSV t_s,x_m,y_m,z_m,yaw_rad (team ENU) to "
                                          "fly after engaging; default: hold position"),
    record: Path | None = typer.Option(None, "--record", help="write odometry to this MCAP"),
    domain_id: int | None = typer.Option(None, "--domain-id",
                                         help="DDS domain (default: config, ROS_DOMAIN_ID, 0)"),
    loopback: bool = typer.Option(False, "--loopback",
                                  help="loopback-only DDS (agent on this computer)"),
    duration_s: float | None = typer.Option(None, "--duration-s",
                                            help="stop after this many seconds engaged"),
    publish: bool = typer.Option(False, "--publish",
                                 help="publish odometry on the bus as /ROBOT/odom"),
    cmd_from_bus: bool = typer.Option(False, "--cmd-from-bus",
                                      help="fly the team's /ROBOT/cmd setpoints (bus)"),
    bus_network: str = typer.Option("default", "--bus-network",
                                    help="default | loopback (the bus' network)"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress lines"),
) -> None:
    """Offboard control of a PX4 MAV: stream setpoints, switch to offboard, odometry out."""
    import os
    import time

    from covis.drivers.config import load_hardware_config
    from covis.drivers.px4.dds import LOOPBACK_CONFIG
    from covis.drivers.px4.offboard import Px4Odometry, Px4Offboard
    from covis.drivers.px4.setpoints import load_setpoints_csv
    from covis.drivers.record import McapRecorder

    _logging(quiet)
    check_positive(duration_s, field="--duration-s", unit=" of seconds")
    if record is not None:
        check_out_file(record, field="--record")
    hw = load_hardware_config(config)
    cfg = hw.px4_for(robot)
    if namespace is not None:
        cfg = cfg.model_copy(update={"namespace": "/" + namespace.strip("/")})
    if domain_id is None:
        env = os.environ.get("ROS_DOMAIN_ID")
        domain_id = cfg.ros_domain_id if cfg.ros_domain_id is not None else int(env or 0)
    if (publish or cmd_from_bus) and robot is None:
        raise fail("--publish / --cmd-from-bus need --robot (the bus topics are /ROBOT/...)")
    if cmd_from_bus and setpoints is not None:
        raise fail("--setpoints and --cmd-from-bus: choose one source of setpoints")
    script: Any = load_setpoints_csv(setpoints) if setpoints is not None else None
    odom_topic = f"/{robot or 'mav'}/odom"
    recorder: McapRecorder | None = None
    bus_odom: Any = None
    if publish or cmd_from_bus:
        from covis.drivers.bus import BusOdometryPublisher, BusSetpointSource, open_bus

        bus = open_bus("loopback" if loopback else bus_network, domain_id=domain_id)
        bus_odom = BusOdometryPublisher(bus, str(robot)) if publish else None
        if cmd_from_bus:
            script = BusSetpointSource(bus, str(robot))

    def on_odometry(o: Px4Odometry) -> None:
        if bus_odom is not None:
            bus_odom(o)
        if recorder is not None:
            recorder.write_odometry(odom_topic, o.t_receive_ns, frame_id="map",
                                    child_frame_id=f"{robot or 'mav'}/base_link",
                                    position_xyz=o.position_m, orientation_wxyz=o.orientation_wxyz,
                                    velocity_xyz=o.velocity_mps)

    link = Px4Offboard(cfg, allow_arm=allow_arm, domain_id=domain_id,
                       dds_config=LOOPBACK_CONFIG if loopback else None, on_odometry=on_odometry)
    _sigterm_as_interrupt()
    interrupted = False
    try:
        if record is not None:
            recorder = McapRecorder(record)
        link.start()
        link.engage()
        if not quiet:
            print(f"covis: px4 {cfg.namespace}: offboard engaged"
                  f"{', armed' if allow_arm else ' (not armed: no --allow-arm)'}",
                  file=sys.stderr, flush=True)
        t0 = time.monotonic()
        while duration_s is None or time.monotonic() - t0 < duration_s:
            link.check()
            if script is not None:
                sp = script.setpoint_at(time.monotonic() - t0)
                if sp is not None:
                    link.set_setpoint(sp)
            time.sleep(0.05)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        link.stop()      # stream stops; PX4's offboard-loss failsafe takes over (no disarm)
        if recorder is not None:
            recorder.close()
    print(json.dumps({"namespace": cfg.namespace, "domain_id": domain_id,
                      "offboard_modes_sent": link.stats.offboard_modes_sent,
                      "setpoints_sent": link.stats.setpoints_sent,
                      "commands_sent": [c for _, c, _ in link.stats.commands_sent],
                      "odometry_received": link.stats.odometry_received,
                      "record": str(record) if record is not None else None}), flush=True)
    if interrupted:
        raise typer.Exit(EXIT_INTERRUPTED)


@driver_app.command("topics")
@user_errors
def topics_command(
    config: Path = typer.Option(..., "--config", "-c", help="hardware team YAML"),
    localize_out: Path | None = typer.Option(None, "--localize-config",
                                             help="write the covis localize YAML of a "
                                             "recording of this team here"),
    origin: str | None = typer.Option(None, "--origin", help="robot fixing the frame origin"),
    axis: str | None = typer.Option(None, "--axis", help="robot fixing the frame's x axis"),
) -> None:
    """The team's sensor topics (type, extrinsics) and, optionally, its localize config."""
    import yaml

    from covis.cli._common import print_json
    from covis.drivers.config import load_hardware_config
    from covis.drivers.topics import localize_config, topic_bindings
    from covis.io.atomic import write_atomic

    if localize_out is not None:
        check_out_file(localize_out, field="--localize-config")
    hw = load_hardware_config(config)
    result: dict[str, object] = {
        "topics": [b.as_dict() for b in topic_bindings(hw)],
        "uwb_addresses": hw.address_map(),
    }
    if localize_out is not None:
        if origin is None or axis is None:
            raise fail("--localize-config needs --origin ROBOT and --axis ROBOT")
        for name, robot in (("--origin", origin), ("--axis", axis)):
            if robot not in hw.robots:
                raise fail(f"{name}: no robot {robot!r} in {config} "
                           f"({', '.join(hw.robots) or 'none'})")
        cfg = localize_config(hw, origin=origin, axis=axis)
        write_atomic(localize_out, yaml.safe_dump(cfg, sort_keys=False))
        result["localize_config"] = str(localize_out)
    print_json(result)


@driver_app.command("merge")
@user_errors
def merge_command(
    inputs: list[Path] = typer.Argument(..., help="MCAP recordings (one per module / robot)"),
    out: Path = typer.Option(..., "--out", "-o", help="merged MCAP"),
) -> None:
    """Merge driver recordings into one MCAP (log-time order) for covis localize."""
    from covis.cli._common import print_json
    from covis.drivers.record import merge_mcaps

    check_out_file(out, field="--out")
    counts = merge_mcaps(list(inputs), out)
    print_json({"out": str(out), "messages": sum(counts.values()), "topics": counts})


@driver_app.command("relay")
@user_errors
def relay_command(
    config: Path = typer.Option(..., "--config", "-c", help="hardware team YAML"),
    robot: str = typer.Option(..., "--robot", help="the robot whose sensors this host relays"),
    bus_network: str = typer.Option("default", "--bus-network",
                                    help="default | loopback (the bus' network)"),
    duration_s: float | None = typer.Option(None, "--duration-s",
                                            help="stop after this many seconds"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no periodic counts"),
) -> None:
    """Relay a robot's sensor topics (lidar, depth, odometry, range finder) onto the bus."""
    import time

    from covis.drivers.bus import open_bus
    from covis.drivers.config import load_hardware_config
    from covis.drivers.relay import SensorRelay

    _logging(quiet)
    check_positive(duration_s, field="--duration-s", unit=" of seconds")
    hw = load_hardware_config(config)
    bus = open_bus(bus_network)
    relay = SensorRelay(bus, hw, robot)
    _sigterm_as_interrupt()
    interrupted = False
    t0 = next_tick = time.monotonic()
    try:
        while duration_s is None or time.monotonic() - t0 < duration_s:
            if relay.step() == 0:
                time.sleep(0.005)
            if not quiet and time.monotonic() >= next_tick + 5.0:
                next_tick = time.monotonic()
                counts = ", ".join(f"{r.kind} {r.relayed}" for r in relay.routes)
                print(f"covis: relay {robot}: {counts}; dropped {dict(relay.dropped)}",
                      file=sys.stderr, flush=True)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bus.close()
    print(json.dumps({"robot": robot, "relayed": {r.kind: r.relayed for r in relay.routes},
                      "dropped": dict(relay.dropped)}), flush=True)
    if interrupted:
        raise typer.Exit(EXIT_INTERRUPTED)


@driver_app.command("mission")
@user_errors
def mission_command(
    recording: Path = typer.Argument(..., help="MCAP / rosbag2 recording of the team"),
    config: Path = typer.Option(..., "--config", "-c", help="hardware team YAML"),
    localize_config: Path = typer.Option(..., "--localize-config",
                                         help="the recording's topics (covis driver topics)"),
    origin: str = typer.Option(..., "--origin", help="robot fixing the frame origin"),
    axis: str = typer.Option(..., "--axis", help="robot fixing the frame's x axis"),
    launch: list[str] = typer.Option([], "--launch",
                                     help="MAV=UGV: the UGV whose lidar sees the MAV after "
                                     "take-off (repeat per MAV)"),
    heading: list[str] = typer.Option([], "--heading",
                                      help="ROBOT=YAW_DEG[:SIGMA_DEG]: the surveyed launch "
                                      "heading of the robot's odometry frame (default sigma "
                                      "5 deg; over the config's launch_heading; repeat)"),
    mission_config: Path | None = typer.Option(None, "--mission-config",
                                               help="mission tunables YAML (MissionConfig)"),
    seed: int = typer.Option(0, "--seed", min=0, help="the planner's random seed (>= 0)"),
    max_duration_s: float | None = typer.Option(None, "--max-duration-s",
                                                help="replay only the first seconds"),
    out: Path = typer.Option(..., "--out", "-o", help="output directory"),
) -> None:
    """Replay a recording of the team through the whole mission (sweep, plan, depth merge)."""
    from covis.cli._common import print_json
    from covis.drivers.config import load_hardware_config
    from covis.drivers.mission_replay import replay_mission
    from covis.io.atomic import write_atomic
    from covis.io.config_file import load_config
    from covis.io.localize_config import load_run_config
    from covis.io.pointcloud import write_ply
    from covis.mission import MissionConfig

    check_out_path(out)
    check_positive(max_duration_s, field="--max-duration-s", unit=" of seconds")
    in_view: dict[str, str] = {}
    for item in launch:
        mav, sep, ugv = item.partition("=")
        if not sep or not mav or not ugv:
            raise fail(f"--launch {item!r}: expected MAV=UGV")
        in_view[mav] = ugv
    hw = _with_headings(load_hardware_config(config), heading)
    cfg = load_run_config(localize_config)
    for name, robot in (("--origin", origin), ("--axis", axis)):
        if robot not in cfg.nodes:
            raise fail(f"{name}: {robot!r} is not a node of {localize_config} "
                       f"({', '.join(cfg.nodes)})")
    mcfg = MissionConfig() if mission_config is None else load_config(MissionConfig,
                                                                       mission_config)
    run = replay_mission(recording, hw, cfg, origin=origin, axis=axis,
                         start_in_view_of=in_view, mission=mcfg, seed=seed,
                         max_duration_s=max_duration_s)
    out.mkdir(parents=True, exist_ok=True)
    summary = run.summary()
    if len(run.result.ugv_cloud_world):
        write_ply(out / "ugv_cloud.ply", run.result.ugv_cloud_world)
    if len(run.result.merged_cloud):
        write_ply(out / "merged.ply", run.result.merged_cloud)
    write_atomic(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    print_json({"out": str(out), **summary})


def _with_headings(hw: HardwareConfig, items: list[str]) -> HardwareConfig:
    """``hw`` with the ``--heading ROBOT=YAW_DEG[:SIGMA_DEG]`` surveys as its robots'
    ``launch_heading``."""
    from pydantic import ValidationError

    from covis.drivers.config import LaunchHeading

    robots = dict(hw.robots)
    for item in items:
        robot, sep, value = item.partition("=")
        yaw, _, sigma = value.partition(":")
        try:
            h = LaunchHeading(yaw_deg=float(yaw), **({"sigma_deg": float(sigma)} if sigma else {}))
        except (ValueError, ValidationError):
            h = None
        if not sep or h is None or not math.isfinite(h.yaw_deg):
            raise fail(f"--heading {item!r}: expected ROBOT=YAW_DEG[:SIGMA_DEG] "
                       "(|yaw| <= 360, 0 < sigma <= 180)")
        if robot not in robots:
            raise fail(f"--heading {item!r}: no robot {robot!r} in the hardware config")
        robots[robot] = robots[robot].model_copy(update={"launch_heading": h})
    return hw.model_copy(update={"robots": robots}) if items else hw
