"""`covis echo TOPIC` and `covis record OUT.mcap`: print and record what is on the DDS bus."""

from __future__ import annotations

import functools
import inspect
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import typer

from covis.cli._app import app
from covis.cli._common import fail, print_json, user_errors
from covis.cli._errors import check_out_file

EXIT_INTERRUPTED = 130

DOMAIN_HELP = "DDS domain id (default: $ROS_DOMAIN_ID, else 0)"
NETWORK_HELP = ("default (Cyclone's own / $CYCLONEDDS_URI), loopback (this host, no multicast), "
                "unicast (--interface and --peer, no multicast)")
INTERFACE_HELP = "network interface of --network unicast (e.g. eth0)"
PEER_HELP = "peer address of --network unicast (repeatable; include every host of the team)"


DISTRO_HELP = ("ROS 2 message layouts: humble (default, the recordings here) or jazzy "
               "(sensor_msgs/Range with variance)")


def bus_config(domain_id: int | None, network: str, partition: str | None,
               interface: str | None = None, peers: list[str] | None = None,
               distro: str = "humble") -> Any:
    """A BusConfig from the shared CLI options (BusError on a bad value)."""
    from pydantic import ValidationError

    from covis.runtime.bus import BusConfig, BusError

    kwargs: dict[str, Any] = {"network": network, "partition": partition,
                              "interface": interface, "peers": tuple(peers or ()),
                              "distro": distro}
    if domain_id is not None:
        kwargs["domain_id"] = domain_id
    try:
        return BusConfig(**kwargs)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(x) for x in err["loc"]) or "bus"
        raise BusError(f"--{loc.replace('_', '-')}: {err['msg']}") from None


def bus_options(network: str = "default",
                partition_help: str = "DDS partition (tests)") -> Callable[[Any], Any]:
    """Give a command the shared bus options (``--domain-id``, ``--network``,
    ``--partition``, ``--interface``, ``--peer``, ``--distro``); the command receives them as
    one ``bus`` keyword, a validated ``BusConfig`` (a bad value: one ``covis: error:`` line)."""
    K = inspect.Parameter.KEYWORD_ONLY
    added = [
        ("domain_id", int | None, typer.Option(None, "--domain-id", help=DOMAIN_HELP)),
        ("network", str, typer.Option(network, "--network", help=NETWORK_HELP)),
        ("partition", str | None, typer.Option(None, "--partition", help=partition_help)),
        ("interface", str | None, typer.Option(None, "--interface", help=INTERFACE_HELP)),
        ("peer", list[str], typer.Option([], "--peer", help=PEER_HELP)),
        ("distro", str, typer.Option("humble", "--distro", help=DISTRO_HELP)),
    ]

    def decorate(command: Any) -> Any:
        sig = inspect.signature(command)
        own = [p for name, p in sig.parameters.items() if name != "bus"]

        @functools.wraps(command)
        def wrapper(*args: Any, domain_id: int | None, network: str, partition: str | None,
                    interface: str | None, peer: list[str], distro: str, **kwargs: Any) -> Any:
            cfg = bus_config(domain_id, network, partition, interface, peer, distro)
            return command(*args, bus=cfg, **kwargs)

        wrapper.__signature__ = sig.replace(  # type: ignore[attr-defined]
            parameters=[*own, *(inspect.Parameter(n, K, default=d, annotation=a)
                                for n, a, d in added)])
        hints = {k: v for k, v in command.__annotations__.items() if k != "bus"}
        wrapper.__annotations__ = {**hints, **{n: a for n, a, _ in added}}
        return wrapper

    return decorate


def bus_cli_args(cfg: Any) -> list[str]:
    """The bus options that give a child process the bus of ``cfg``."""
    out = ["--domain-id", str(cfg.domain_id), "--network", cfg.network, "--distro", cfg.distro]
    if cfg.partition is not None:
        out += ["--partition", cfg.partition]
    if cfg.interface is not None:
        out += ["--interface", cfg.interface]
    for p in cfg.peers:
        out += ["--peer", p]
    return out


def parse_team(spec: str) -> Any:
    """``ugv0:ugv,mav0:mav,a0:anchor`` -> TeamLayout (BusError naming the bad item)."""
    from covis.runtime.bus import BusError
    from covis.runtime.source import TeamLayout
    from covis.runtime.topics import validate_robot_id

    roles: dict[str, Any] = {}
    for item in (x.strip() for x in spec.split(",") if x.strip()):
        rid, _, role = item.partition(":")
        if role not in ("ugv", "mav", "anchor"):
            raise BusError(f"--robots: {item!r}: expected ID:ugv|mav|anchor")
        try:
            roles[validate_robot_id(rid)] = role
        except ValueError as exc:
            raise BusError(f"--robots: {exc}") from None
    if not roles:
        raise BusError("--robots: no robot given")
    return TeamLayout(roles)


def team_topics(team: Any) -> dict[str, str]:
    """Every topic of the team's layout: sensor streams, commands, plans, health, tf, clock."""
    from covis.runtime.topics import CLOCK, HEALTH, TF, robot_topic

    out = dict(team.sensor_topics())
    for rid, role in team.roles.items():
        if role in ("ugv", "mav"):
            out[robot_topic(rid, "cmd")] = "geometry_msgs/msg/PoseStamped"
        if role == "mav":
            out[robot_topic(rid, "cmd/velocity")] = "geometry_msgs/msg/TwistStamped"
            out[robot_topic(rid, "plan")] = "nav_msgs/msg/Path"
    out[HEALTH] = "diagnostic_msgs/msg/DiagnosticArray"
    out[TF] = "tf2_msgs/msg/TFMessage"
    out[CLOCK] = "rosgraph_msgs/msg/Clock"
    return out


def _to_plain(obj: Any) -> Any:
    import dataclasses

    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, bytes | bytearray):
        return f"<{len(obj)} bytes>"
    if isinstance(obj, list):
        if len(obj) > 32 and all(isinstance(x, int) for x in obj[:32]):
            return f"<{len(obj)} bytes>"
        return [_to_plain(x) for x in obj]
    return obj


class _Interrupt:
    """SIGINT/SIGTERM set a flag: the loop ends, outputs are closed, exit 130."""

    def __init__(self) -> None:
        self.hit = False
        signal.signal(signal.SIGINT, self._set)
        signal.signal(signal.SIGTERM, self._set)

    def _set(self, *_: object) -> None:
        self.hit = True


@app.command("echo")
@user_errors
@bus_options()
def echo_command(
    topic: str = typer.Argument(..., help="ROS 2 topic, e.g. /uwb/tof/n_1/n_2/distance"),
    msgtype: str | None = typer.Option(
        None, "--type", help="ROS 2 type (pkg/msg/Type); default: from the covis topic table"),
    count: int | None = typer.Option(None, "--count", "-n", min=1, help="stop after N messages"),
    timeout_s: float | None = typer.Option(
        None, "--timeout-s", min=0.0, help="stop after this many seconds"),
    *, bus: Any,
) -> None:
    """Print the messages on one topic as YAML documents (separated by "---" lines)."""
    import yaml

    from covis.runtime.bus import Bus, BusError
    from covis.runtime.msgs import MESSAGE_TYPES
    from covis.runtime.record import reader_profile
    from covis.runtime.topics import spec_for

    if msgtype is None:
        spec = spec_for(topic)
        if spec is None:
            raise BusError(f"{topic}: not a covis topic; give its type with --type pkg/msg/Type")
        msgtype = spec.msgtype
    if msgtype not in MESSAGE_TYPES:
        raise BusError(f"--type {msgtype}: unknown (one of {', '.join(sorted(MESSAGE_TYPES))})")
    stop = _Interrupt()
    n = 0
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    with Bus(bus) as dds:
        reader = dds.reader(topic, MESSAGE_TYPES[msgtype], reader_profile(topic))
        from covis.runtime.bus import Waiter

        waiter = Waiter(dds, [reader])
        while not stop.hit and (count is None or n < count):
            if deadline is not None and time.monotonic() >= deadline:
                break
            if not waiter.wait(0.1):
                continue
            for rec in reader.take():
                sys.stdout.write(yaml.safe_dump(_to_plain(rec.msg), sort_keys=False) + "---\n")
                n += 1
                if count is not None and n >= count:
                    break
            sys.stdout.flush()
    if stop.hit:
        raise typer.Exit(EXIT_INTERRUPTED)


@app.command("record")
@user_errors
@bus_options()
def record_command(
    out: Path = typer.Argument(..., help="output .mcap (rosbag2-compatible)"),
    robots: str = typer.Option(
        ..., "--robots", help="the team: ID:ROLE,... with ROLE ugv|mav|anchor (its topics)"),
    topic: list[str] = typer.Option(
        [], "--topic", help="extra topic as /name:pkg/msg/Type (repeatable)"),
    duration_s: float | None = typer.Option(
        None, "--duration-s", min=0.0, help="stop after this many seconds (default: Ctrl-C)"),
    time_source: str = typer.Option(
        "receive", "--time", help="log time: receive (this host) or header (message stamps)"),
    reliable: bool = typer.Option(
        False, "--reliable", help="subscribe to sensor streams reliably (a lock-stepped team)"),
    *, bus: Any,
) -> None:
    """Record the team's topics from the bus into an MCAP that `covis localize` reads."""
    from covis.runtime.bus import Bus, BusError
    from covis.runtime.msgs import MESSAGE_TYPES
    from covis.runtime.record import BusRecorder

    if out.suffix != ".mcap":
        raise BusError(f"{out}: the output must be a .mcap file")
    check_out_file(out, field=None)
    if time_source not in ("receive", "header"):
        raise BusError(f"--time {time_source}: expected receive or header")
    topics = team_topics(parse_team(robots))
    for item in topic:
        name, _, ty = item.partition(":")
        if ty not in MESSAGE_TYPES:
            raise BusError(f"--topic {item}: expected /name:pkg/msg/Type with a known type")
        topics[name] = ty
    stop = _Interrupt()
    deadline = None if duration_s is None else time.monotonic() + duration_s
    with Bus(bus) as dds:
        rec = BusRecorder(dds, out, topics, time_source=time_source,  # type: ignore[arg-type]
                          reliable=reliable)
        try:
            while not stop.hit and (deadline is None or time.monotonic() < deadline):
                rec.poll(0.1)
            drain_end = time.monotonic() + 2.0   # what arrived before the stop is recorded
            while rec.poll(0.0) and time.monotonic() < drain_end:
                pass
            summary = rec.close()
        except BaseException:
            rec.abort()
            raise
    print_json({"out": str(out), "messages": summary.messages,
                "topics": {k: v for k, v in summary.counts.items() if v}})
    if stop.hit:
        raise typer.Exit(EXIT_INTERRUPTED)





@app.command("view")
@user_errors
@bus_options()
def view_command(
    robots: str = typer.Option(..., "--robots", help="the team: ID:ROLE,... (ugv|mav|anchor)"),
    host: str = typer.Option("127.0.0.1", "--host", help="address the WebSocket server binds"),
    port: int = typer.Option(8765, "--port", min=0, max=65535, help="0: any free port"),
    *, bus: Any,
) -> None:
    """Serve the running team to Foxglove (robots, clouds, paths, health); needs the view extra."""
    from covis.runtime.bus import Bus, BusError

    team = parse_team(robots)
    try:
        from covis.runtime.view import LiveView
    except ImportError:
        raise BusError("the live view needs foxglove-sdk: pip install 'covis[view]'") from None
    stop = _Interrupt()
    with Bus(bus) as dds:
        view = LiveView(dds, team, host=host, port=port)
        print(f"covis view: ws://{host}:{view.port} (open it in Foxglove)", file=sys.stderr,
              flush=True)
        try:
            view.spin(lambda: stop.hit)
        finally:
            view.close()
    raise typer.Exit(EXIT_INTERRUPTED)


__all__ = ["bus_cli_args", "bus_config", "bus_options", "echo_command", "fail", "parse_team",
           "record_command", "team_topics", "view_command"]
