"""`covis driver uwb|px4`: real hardware (UWB modules over serial, PX4 over uXRCE-DDS)."""

from __future__ import annotations

import json
import logging
import signal
import sys
from pathlib import Path
from types import FrameType

import typer

from covis.cli._app import app
from covis.cli._common import fail, user_errors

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
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no periodic diagnostics"),
) -> None:
    """Read a UWB module; record each distance as sensor_msgs/Range until Ctrl-C (exit 130)."""
    from covis.drivers.config import load_hardware_config
    from covis.drivers.record import McapRecorder
    from covis.drivers.uwb.driver import UwbDiagnostics, UwbDriver, UwbSessionConfig
    from covis.drivers.uwb.link import ReopeningSerial
    from covis.drivers.uwb.protocols import PROTOCOLS

    _logging(quiet)
    if protocol not in PROTOCOLS:
        raise fail(f"--protocol: {protocol!r}: expected one of {', '.join(PROTOCOLS)}")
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
