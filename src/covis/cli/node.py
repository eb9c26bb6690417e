"""`covis node --role ugv|mav|anchor|team --id ID --sim SCENARIO`: one process of a team."""

from __future__ import annotations

import logging
import sys
from pathlib import Path
from typing import Any, Literal

import typer

from covis.cli._app import app
from covis.cli._common import user_errors
from covis.cli.bus import EXIT_INTERRUPTED, _Interrupt, bus_options


@app.command("node")
@user_errors
@bus_options()
def node_command(
    role: str = typer.Option(..., "--role",
                             help="ugv, mav, anchor (one robot), team, or clock (simulation time)"),
    robot_id: str | None = typer.Option(None, "--id", help="robot id (robots); instance name (team)"),
    sim: str = typer.Option("default", "--sim", help="simulated scenario (default, large or allround)"),
    seed: int = typer.Option(0, "--seed", min=0, help="scenario and noise seed"),
    standby: bool = typer.Option(False, "--standby", help="team: hot standby (takes over)"),
    clock: str = typer.Option(
        "wall", "--clock", help="wall (own clock) or sim (lock-step on /clock, simulated team)"),
    clock_readers: int = typer.Option(
        1, "--clock-readers", min=0, help="clock: /clock subscribers to wait for at start"),
    clock_teams: int = typer.Option(
        1, "--clock-teams", min=0, help="clock: team nodes to wait for at start"),
    clock_offset_s: float = typer.Option(
        0.0, "--clock-offset-s", help="robots: shift this robot's stamps (a clock that is off)"),
    trace: Path | None = typer.Option(
        None, "--trace", help="team: write one JSON line per epoch (inputs' digest, "
        "estimates; active or standing by) to this file"),
    sensors: str = typer.Option(
        "quick", "--sensors", help="robots: simulated sensor sizes, quick (`covis demo "
        "--quick`'s) or full (a full-size `covis demo`'s: the scenario's lidar and camera)"),
    warm_up: bool = typer.Option(
        True, "--warm-up/--no-warm-up", help="team: step a throw-away mission on a few "
        "simulated epochs before joining (loads the localizer's imports and kernels)"),
    *, bus: Any,
) -> None:
    """Run one robot (simulated sensors, moves by its commands) or the team's mission."""
    import numpy as np

    from covis.cli._errors import check_out_file, scenario_option
    from covis.errors import InputError, SimulationError
    from covis.runtime.bus import Bus
    from covis.runtime.nodes import (
        SENSOR_SIZES,
        NodeConfig,
        RobotNode,
        TeamNode,
        sensor_sizes,
        team_layout_of,
    )

    if role not in ("ugv", "mav", "anchor", "team", "clock"):
        raise InputError(f"--role {role}: expected ugv, mav, anchor, team or clock")
    if clock not in ("wall", "sim"):
        raise InputError(f"--clock {clock}: expected wall or sim")
    mode: Literal["wall", "sim"] = "sim" if clock == "sim" else "wall"
    if sensors not in SENSOR_SIZES:
        raise InputError(f"--sensors {sensors}: expected {' or '.join(SENSOR_SIZES)}")
    if role not in ("team", "clock") and not robot_id:
        raise InputError("--id: a robot node needs its robot id")
    if trace is not None:
        check_out_file(trace, field="--trace")
    import faulthandler
    import signal

    try:   # `kill -USR1 PID` prints every thread's stack (a node that seems stuck)
        faulthandler.register(signal.SIGUSR1)
    except (AttributeError, OSError, ValueError):   # stderr without a file descriptor
        pass
    logging.basicConfig(level=logging.WARNING, format=f"covis node {robot_id or role}: %(message)s")
    scn = scenario_option(sim, seed, field="--sim")
    if robot_id is not None and role not in ("team", "clock"):
        roles = team_layout_of(scn).roles
        if robot_id not in roles:
            raise InputError(f"--id {robot_id}: not in scenario {sim} "
                             f"(robots: {', '.join(roles)})")
        if roles[robot_id] != role:
            raise InputError(f"--role {role}: robot {robot_id} is a {roles[robot_id]} in {sim}")
    stop = _Interrupt()
    seq = np.random.SeedSequence([seed, sum(map(ord, robot_id or role))])
    bus_cfg = bus
    with Bus(bus_cfg) as bus:
        if role == "clock":
            from covis.runtime.lockstep import ClockConfig, SimClock

            res = SimClock(bus, ClockConfig(max_time_s=scn.duration_s, readers=clock_readers,
                                            teams=clock_teams)).run(lambda: stop.hit)
            print(f"clock: {res.reason} at t={res.t_end_s:.1f} s after {res.ticks} ticks "
                  f"(phase {res.phase or '-'})", file=sys.stderr, flush=True)
            if res.reason == "max_time":
                raise SimulationError(f"the mission did not finish within {scn.duration_s:.0f} s "
                                 f"of simulated time (phase {res.phase or '-'})")
            if not stop.hit:
                return
        elif role == "team":
            if warm_up:
                from covis.runtime.nodes import warm_up_team

                warm_s = warm_up_team(scn, seed)
                print(f"{robot_id or ('standby' if standby else 'team')}: warmed up in "
                      f"{warm_s:.1f} s", file=sys.stderr, flush=True)
            trace_fh = open(trace, "a", encoding="utf-8") if trace is not None else None
            team = TeamNode(bus, scn, name=robot_id or ("standby" if standby else "team"),
                            standby=standby, config=NodeConfig(clock=mode), seed=seed,
                            trace=trace_fh)

            shown: list[tuple[object, ...]] = []

            def show(st) -> None:   # type: ignore[no-untyped-def]
                key = (st.active, st.phase, st.state, st.lost)
                if st.active and (not shown or shown[-1] != key):   # changes only
                    shown.append(key)
                    lost = f" lost={','.join(st.lost)}" if st.lost else ""
                    print(f"{team.name}: t={st.t_ns * 1e-9:.1f} phase={st.phase} "
                          f"state={st.state}{lost}", file=sys.stderr, flush=True)

            team.spin(lambda: stop.hit, on_status=show)
        else:
            assert robot_id is not None
            node = RobotNode(bus, scn, robot_id, np.random.default_rng(seq),
                             NodeConfig(clock_offset_s=clock_offset_s, clock=mode,
                                        **sensor_sizes(sensors)),
                             seed=seed)
            node.spin(lambda: stop.hit)
    raise typer.Exit(EXIT_INTERRUPTED)
