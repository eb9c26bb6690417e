"""The UWB driver against a DWM1001 emulator on a pseudo-terminal (bounded waits).

Truth is the emulator's anchor table: every recorded distance must equal the distance the
emulator encoded (to the protocol's resolution), under the node ids of the address map.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from dwm_emulator import Dwm1001Emulator

from covis.drivers.errors import UwbNoDataError
from covis.drivers.uwb.driver import RangeSample, UwbDriver, UwbSessionConfig
from covis.drivers.uwb.link import ReopeningSerial

pytest.importorskip("serial")

ANCHORS = {"5C19": (5.0, 8.0, 2.25, 6.44), "0CA8": (0.0, 8.0, 2.25, 3.19),
           "111C": (5.0, 0.0, 2.25, 1.07)}
TRUTH = {a: v[3] for a, v in ANCHORS.items()}
ADDRESSES = {"5C19": "3", "0CA8": "4"}         # 111C deliberately unmapped


class _Collect:
    def __init__(self) -> None:
        self.samples: list[RangeSample] = []

    def write_range(self, sample: RangeSample) -> None:
        self.samples.append(sample)


def _driver(link: Path, protocol: str, **session: object) -> tuple[UwbDriver, _Collect]:
    sink = _Collect()
    cfg = UwbSessionConfig(protocol=protocol, **session)  # type: ignore[arg-type]
    serial_link = ReopeningSerial(str(link), 115200, read_timeout_s=0.02,
                                  backoff_initial_s=0.05, backoff_max_s=0.2)
    drv = UwbDriver(serial_link, cfg, node="7", addresses=ADDRESSES, sinks=[sink])
    return drv, sink


@contextlib.contextmanager
def _session(tmp_path: Path, mode: str, protocol: str, emulator: dict[str, object] | None = None,
             **session: object) -> Iterator[tuple[Dwm1001Emulator, UwbDriver, _Collect]]:
    """An emulated module in ``mode`` behind ``tmp_path/ttyUWB`` and a (not yet started)
    driver on it; the port and the emulator are closed on the way out."""
    emu = Dwm1001Emulator(tmp_path / "ttyUWB", ANCHORS, mode=mode,
                          **(emulator or {})).start()  # type: ignore[arg-type]
    try:
        drv, sink = _driver(emu.link, protocol, **session)
        try:
            yield emu, drv, sink
        finally:
            drv.link.close()
    finally:
        emu.stop()


def _run_until(drv: UwbDriver, cond, timeout_s: float) -> None:  # type: ignore[no-untyped-def]
    t_end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < t_end, f"condition not met within {timeout_s} s"
        drv.step()


def _expected_peer(addr: str) -> str:
    return ADDRESSES.get(addr, addr)


def _check_values(samples: list[RangeSample], tol_m: float) -> None:
    by_peer = {_expected_peer(a): d for a, d in TRUTH.items()}
    assert samples
    for s in samples:
        assert s.node == "7"
        assert s.distance_m == pytest.approx(by_peer[s.peer], abs=tol_m)
        assert s.topic == f"/uwb/tof/n_7/n_{s.peer}/distance"


def test_shell_mode_enters_shell_starts_lec_and_records_truth(tmp_path: Path) -> None:
    emulator: dict[str, object] = {"rate_hz": 20, "garbage_every": 3, "split_frames": True}
    with _session(tmp_path, "shell", "dwm1001-shell", emulator,
                  shell_probe_s=0.2) as (emu, drv, sink):
        t0 = time.time_ns()
        drv.start()
        _run_until(drv, lambda: len(sink.samples) >= 30, 5.0)
        t1 = time.time_ns()
    assert b"\r\r" in emu.received and b"lec\r" in emu.received
    assert emu.received.index(b"\r\r") < emu.received.index(b"lec\r")
    _check_values(sink.samples, tol_m=0.005)
    assert {s.peer for s in sink.samples} == {"3", "4", "111C"}
    assert all(t0 <= s.t_receive_ns <= t1 for s in sink.samples)
    assert drv.diagnostics().garbage_bytes + drv.diagnostics().rejected > 0


def test_shell_module_already_streaming_is_not_toggled_off(tmp_path: Path) -> None:
    with _session(tmp_path, "shell", "dwm1001-shell", {"rate_hz": 20},
                  shell_probe_s=0.3) as (emu, drv, sink):
        emu.state, emu.streaming = "shell", True          # left streaming by a previous run
        drv.start()
        _run_until(drv, lambda: len(sink.samples) >= 15, 3.0)
    assert b"lec" not in emu.received


def test_tlv_mode_polls_loc_get_and_records_millimetre_distances(tmp_path: Path) -> None:
    with _session(tmp_path, "tlv", "dwm1001-tlv", {"garbage_every": 2, "split_frames": True},
                  poll_period_s=0.02) as (emu, drv, sink):
        drv.start()
        _run_until(drv, lambda: len(sink.samples) >= 30, 5.0)
    assert emu.received.startswith(b"\x0c\x00")
    _check_values(sink.samples, tol_m=0.0005)
    assert {s.quality for s in sink.samples} == {87}


def test_line_pattern_for_a_peer_to_peer_firmware(tmp_path: Path) -> None:
    pattern = r"RANGE (?P<node>\w+) -> (?P<peer>\w+) : (?P<distance>\d+) mm"
    with _session(tmp_path, "line", "line", {"rate_hz": 20}, line_pattern=pattern,
                  distance_scale_to_m=0.001) as (_emu, drv, sink):
        drv.addresses["1A2B"] = "7"
        drv.start()
        _run_until(drv, lambda: len(sink.samples) >= 9, 3.0)
    _check_values(sink.samples, tol_m=0.0005)


def test_unplug_replug_reopens_with_backoff_and_reports_the_gap(tmp_path: Path) -> None:
    with _session(tmp_path, "shell", "dwm1001-shell", {"rate_hz": 20},
                  shell_probe_s=0.1) as (emu, drv, sink):
        drv.start()
        _run_until(drv, lambda: len(sink.samples) >= 6, 3.0)
        emu.unplug()
        t_unplug = time.time_ns()
        _run_until(drv, lambda: not drv.link.connected, 2.0)
        t_end = time.monotonic() + 0.6                    # stay unplugged ~0.6 s
        while time.monotonic() < t_end:
            drv.step()
        assert not drv.link.connected
        n_before = len(sink.samples)
        emu.replug()                                      # new pty, same symlink, TLV mode
        t_replug = time.time_ns()
        _run_until(drv, lambda: len(sink.samples) >= n_before + 6, 5.0)
    d = drv.diagnostics()
    assert d.opens == 2 and len(d.gaps) == 1
    gap = d.gaps[0]
    assert t_unplug - 500_000_000 <= gap.lost_ns <= t_replug
    assert gap.back_ns >= t_replug and gap.duration_s >= 0.5
    assert gap.duration_s == (gap.back_ns - gap.lost_ns) / 1e9      # integer difference
    assert gap.attempts >= 2                               # backed off, retried
    assert "gaps" in d.as_dict() and d.as_dict()["gaps"][0]["duration_s"] >= 0.5
    _check_values(sink.samples[n_before:], tol_m=0.005)    # re-entered the shell, lec again


def test_no_valid_frame_gives_a_clear_message(tmp_path: Path) -> None:
    with _session(tmp_path, "tlv", "dwm1001-shell", no_frame_timeout_s=1.0,
                  shell_probe_s=0.1) as (emu, drv, _sink):
        emu.mute = True
        drv.start()
        t0 = time.monotonic()
        with pytest.raises(UwbNoDataError, match="check the baud rate") as exc:
            _run_until(drv, lambda: False, 4.0)
        elapsed = time.monotonic() - t0
    assert 1.0 <= elapsed < 3.0
    assert "dwm1001-shell" in str(exc.value) and str(emu.link) in str(exc.value)


def _covis(spawn, *args: str, cwd: Path) -> subprocess.Popen[str]:  # type: ignore[no-untyped-def]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-c", "from covis.cli import main; main()", *args]
    return spawn(cmd, cwd=cwd, env=env)


def test_cli_records_until_ctrl_c_exit_130_and_mcap_reads_back(tmp_path: Path,
                                                               spawn) -> None:  # type: ignore[no-untyped-def]
    from covis.io.bag import iter_messages

    cfg = tmp_path / "hw.yaml"
    cfg.write_text("uwb:\n  shell_probe_s: 0.2\n  addresses: {5c19: 3, 0CA8: 4}\n")
    emu = Dwm1001Emulator(tmp_path / "ttyUWB", ANCHORS, mode="shell", rate_hz=20).start()
    out = tmp_path / "ranges.mcap"
    try:
        t0 = time.time()
        proc = _covis(spawn, "driver", "uwb", "--port", str(emu.link), "--protocol", "dwm1001-shell",
                      "--id", "7", "--record", str(out), "--config", str(cfg), "-q", cwd=tmp_path)
        t_end = time.monotonic() + 30.0          # generous: the machine may be loaded
        while b"lec\r" not in emu.received and time.monotonic() < t_end:
            time.sleep(0.05)                     # the driver is up and has started lec
        n0 = emu.frames_sent
        while emu.frames_sent < n0 + 20 and time.monotonic() < t_end:
            time.sleep(0.05)
        assert emu.frames_sent >= n0 + 20, "the driver did not start the stream in time"
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=90)  # exit after SIGINT: generous, the machine may be loaded
        t1 = time.time()
    finally:
        emu.stop()
    assert proc.returncode == 130, stderr
    assert out.exists() and not list(tmp_path.glob(".ranges.mcap.*"))
    msgs = [m for m in iter_messages(out)]
    assert len(msgs) >= 15
    peers = set()
    for m in msgs:
        assert m.msgtype == "sensor_msgs/msg/Range"
        peer = m.topic.split("/")[4].removeprefix("n_")
        peers.add(peer)
        assert m.topic.startswith("/uwb/tof/n_7/n_")
        truth = {"3": 6.44, "4": 3.19, "111C": 1.07}[peer]
        assert float(m.msg.range) == pytest.approx(truth, abs=1e-5)   # type: ignore[union-attr]
        st = m.msg.header.stamp                                        # type: ignore[union-attr]
        assert st.sec * 1_000_000_000 + st.nanosec == m.t_ns            # header = receive time
        assert t0 * 1e9 <= m.t_ns <= t1 * 1e9
    assert peers == {"3", "4", "111C"}
    assert '"diagnostics"' in stdout


def test_cli_no_data_is_one_line_exit_2(tmp_path: Path, spawn) -> None:  # type: ignore[no-untyped-def]
    cfg = tmp_path / "hw.yaml"
    cfg.write_text("uwb:\n  no_frame_timeout_s: 1.0\n")
    emu = Dwm1001Emulator(tmp_path / "ttyUWB", ANCHORS, mode="tlv").start()
    emu.mute = True
    try:
        proc = _covis(spawn, "driver", "uwb", "--port", str(emu.link), "--protocol", "dwm1001-tlv",
                      "--id", "7", "--config", str(cfg), "--record", str(tmp_path / "x.mcap"),
                      "-q", cwd=tmp_path)
        _, stderr = proc.communicate(timeout=40)
    finally:
        emu.stop()
    assert proc.returncode == 2
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("covis: error: ")
    assert "check the baud rate" in lines[0] and "Traceback" not in stderr
