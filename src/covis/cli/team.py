"""`covis team up --scenario default [--record out.mcap]`: the simulated team as processes."""

from __future__ import annotations

import secrets
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import typer

from covis.cli._app import app
from covis.cli._common import print_json, user_errors
from covis.cli._errors import check_out_file, check_out_path, scenario_option
from covis.cli.bus import EXIT_INTERRUPTED, _Interrupt, bus_cli_args, bus_options

team_app = typer.Typer(help="Run a whole team as separate processes on this machine.",
                       no_args_is_help=True)
app.add_typer(team_app, name="team")

_COVIS = (sys.executable, "-c", "from covis.cli import main; main()")


def _stop_all(children: list[subprocess.Popen[bytes]],
              timeout_s: float = 10.0) -> tuple[set[int], set[int]]:
    """SIGTERM every child, wait, SIGKILL what is left: no process stays behind.

    Returns the indices of the children sent SIGTERM (still running at the stop) and of
    those killed.
    """
    stopped = {k for k, c in enumerate(children) if c.poll() is None}
    for k in stopped:
        children[k].send_signal(signal.SIGTERM)
    killed: set[int] = set()
    deadline = time.monotonic() + timeout_s
    for k, c in enumerate(children):
        try:
            c.wait(timeout=max(deadline - time.monotonic(), 0.01))
        except subprocess.TimeoutExpired:
            c.kill()
            c.wait()
            killed.add(k)
    return stopped, killed


def child_endings(names: list[str], returncodes: list[int], stopped: set[int],
                  killed: set[int], why: str | None) -> tuple[dict[str, int], dict[str, str]]:
    """Each child's exit code and how it ended, as the summary reports them.

    A child the parent stopped (SIGTERM) exits as on Ctrl-C (130, or -15 if it had no
    handler yet); ``why`` is the parent's reason for the stop (``"mission end"``,
    ``"--duration-s"``) or None for a real interrupt. A normal stop reads 0, "stopped after
    <why>"; an interrupt keeps 130.
    """
    codes: dict[str, int] = {}
    ended: dict[str, str] = {}
    for k, (name, rc) in enumerate(zip(names, returncodes, strict=True)):
        if k in killed:
            codes[name], ended[name] = rc, f"killed (still running {_STOP_TIMEOUT_S:g} s after SIGTERM)"
        elif k not in stopped:
            codes[name], ended[name] = rc, "exited" if rc == 0 else f"exited with {rc}"
        elif rc in (EXIT_INTERRUPTED, -signal.SIGTERM):
            if why is None:
                codes[name], ended[name] = EXIT_INTERRUPTED, "interrupted"
            else:
                codes[name], ended[name] = 0, f"stopped after {why}"
        else:
            codes[name], ended[name] = rc, f"exited with {rc} when stopped"
    return codes, ended


_STOP_TIMEOUT_S = 10.0


@team_app.command("up")
@user_errors
@bus_options(network="loopback", partition_help="DDS partition (default: a fresh one per run)")
def team_up_command(
    scenario: str = typer.Option("default", "--scenario", help="simulated scenario"),
    seed: int = typer.Option(0, "--seed", min=0, help="scenario and noise seed"),
    record: Path | None = typer.Option(None, "--record", help="record the bus to this .mcap"),
    standby: bool = typer.Option(False, "--standby", help="also run a hot-standby team node"),
    duration_s: float | None = typer.Option(
        None, "--duration-s", min=0.0,
        help="stop after this many seconds (default: when the mission is done, or Ctrl-C)"),
    clock: str = typer.Option(
        "sim", "--clock", help="sim (lock-step on /clock, comparable with `covis demo --quick`) "
        "or wall (every node on its own clock, as on real robots)"),
    sensors: str = typer.Option(
        "quick", "--sensors", help="simulated sensor sizes: quick (`covis demo --quick`'s) "
        "or full (a full-size `covis demo`'s)"),
    trace_dir: Path | None = typer.Option(
        None, "--trace-dir", help="each team instance writes DIR/<instance>.jsonl: one line "
        "per epoch (inputs' digest, estimates), standing by or not"),
    *, bus: Any,
) -> None:
    """Launch one process per robot, the team node (and standby, recorder); Ctrl-C stops all."""
    from covis.errors import InputError
    from covis.runtime.bus import BusError
    from covis.runtime.nodes import SENSOR_SIZES, team_layout_of, truth_topic

    scn = scenario_option(scenario, seed, field="--scenario")
    if sensors not in SENSOR_SIZES:
        raise InputError(f"--sensors {sensors}: expected {' or '.join(SENSOR_SIZES)}")
    if record is not None:
        if record.suffix != ".mcap":
            raise InputError("expected a .mcap file name", source=f"--record {record}")
        check_out_file(record, field="--record")
    if trace_dir is not None:
        check_out_path(trace_dir, field="--trace-dir")
    if clock not in ("sim", "wall"):
        raise BusError(f"--clock {clock}: expected sim or wall")
    sim = clock == "sim"
    cfg = bus if bus.partition else bus.model_copy(
        update={"partition": f"covis-team-{secrets.token_hex(4)}"})
    bus_args = bus_cli_args(cfg)
    layout = team_layout_of(scn)
    stop = _Interrupt()
    finished: int | None = None
    children: list[subprocess.Popen[bytes]] = []
    names: list[str] = []
    try:
        if record is not None:
            robots = ",".join(f"{r}:{k}" for r, k in layout.roles.items())
            truth = [x for r in layout.ids
                     for x in ("--topic", f"{truth_topic(r)}:geometry_msgs/msg/PoseStamped")]
            extra = ["--time", "header", "--reliable"] if sim else []
            children.append(subprocess.Popen([*_COVIS, "record", str(record), "--robots", robots,
                                              *truth, *extra, *bus_args],
                                             stdout=subprocess.DEVNULL, start_new_session=True))
            names.append("record")
        node_args = ["--sim", scenario, "--seed", str(seed), "--clock", clock,
                     "--sensors", sensors, *bus_args]
        if sim:
            readers = len(layout.ids) + (record is not None)
            children.append(subprocess.Popen(
                [*_COVIS, "node", "--role", "clock", "--clock-readers", str(readers),
                 "--clock-teams", str(1 + standby), *node_args], start_new_session=True))
            names.append("clock")
        def traced(name: str) -> list[str]:
            return [] if trace_dir is None else ["--trace", str(trace_dir / f"{name}.jsonl")]

        if trace_dir is not None:
            trace_dir.mkdir(parents=True, exist_ok=True)
        children.append(subprocess.Popen([*_COVIS, "node", "--role", "team", *traced("team"),
                                          *node_args], start_new_session=True))
        names.append("team")
        if standby:
            children.append(subprocess.Popen([*_COVIS, "node", "--role", "team", "--standby",
                                              "--id", "standby", *traced("standby"),
                                              *node_args],
                                             start_new_session=True))
            names.append("standby")
        for rid, role in layout.roles.items():
            children.append(subprocess.Popen([*_COVIS, "node", "--role", role, "--id", rid,
                                              *node_args], start_new_session=True))
            names.append(rid)
        print(f"covis team up: {len(children)} processes "
              f"({', '.join(f'{n}={c.pid}' for n, c in zip(names, children, strict=True))}), "
              f"domain {cfg.domain_id}, partition {cfg.partition}", file=sys.stderr, flush=True)
        deadline = None if duration_s is None else time.monotonic() + duration_s
        clock_p = children[names.index("clock")] if sim else None
        while not stop.hit and (deadline is None or time.monotonic() < deadline):
            if clock_p is not None and clock_p.poll() is not None:
                finished = clock_p.returncode
                time.sleep(1.0)              # the last messages reach the recorder
                break
            time.sleep(0.1)
    finally:
        stopped, killed = _stop_all(children, _STOP_TIMEOUT_S)
    why = None if stop.hit else "mission end" if finished is not None else "--duration-s"
    codes, ended = child_endings(names, [c.returncode for c in children], stopped, killed, why)
    print_json({"processes": dict(zip(names, [c.pid for c in children], strict=True)),
                "exit_codes": codes, "ended": ended,
                "record": str(record) if record else None})
    if stop.hit:
        raise typer.Exit(EXIT_INTERRUPTED)
    if finished:
        raise typer.Exit(1)              # the clock said why (the mission did not finish)


@team_app.command("report")
@user_errors
def team_report_command(
    recording: Path = typer.Argument(..., help="the .mcap of `covis team up --record`"),
    scenario: str = typer.Option("default", "--scenario", help="the scenario the team ran"),
    seed: int = typer.Option(0, "--seed", min=0, help="the seed the team ran with"),
    out: Path = typer.Option(Path("out/team-report"), "--out", help="output folder"),
    sensors: str = typer.Option("quick", "--sensors",
                                help="the sensor sizes the team ran with (quick or full)"),
) -> None:
    """Rebuild the demo's outputs (metrics.json, report.html, MCAP, trajectories) from a
    recording of the bus: the recorded messages replayed through the team's mission."""
    from covis.errors import InputError
    from covis.evaluation.demo import compute_metrics
    from covis.report.outputs import write_outputs
    from covis.runs.demo import check_out_dir
    from covis.runs.team_report import replay_team_recording
    from covis.runtime.nodes import SENSOR_SIZES, sensor_driver

    scn = scenario_option(scenario, seed, field="--scenario")
    if sensors not in SENSOR_SIZES:
        raise InputError(f"--sensors {sensors}: expected {' or '.join(SENSOR_SIZES)}")
    if recording.suffix != ".mcap":
        raise InputError("expected the .mcap of `covis team up --record`", source=str(recording))
    if not recording.is_file():
        raise InputError("file not found", source=str(recording))
    with open(recording, "rb") as fh:
        if fh.read(8) != b"\x89MCAP0\r\n":
            raise InputError("not an MCAP file", source=str(recording))
    check_out_dir(check_out_path(out))
    t0 = time.perf_counter()
    rep = replay_team_recording(recording, scn, seed, driver=sensor_driver(sensors))
    metrics = compute_metrics(rep.run, runtime_s=time.perf_counter() - t0)
    files = write_outputs(rep.run, metrics, out, resolved=rep.config.resolved(), log=rep.log,
                          localizer=rep.config.localizer)
    print_json({"recording": str(recording), "epochs": rep.epochs,
                "replay_vs_recorded_tf_max_m": rep.max_tf_diff_m,
                "phase": rep.run.phases[-1] if rep.run.phases else None,
                "targets": [{k: r[k] for k in ("metric", "value", "target", "met")}
                            for r in metrics.target_rows()],
                "files": sorted(files)})
