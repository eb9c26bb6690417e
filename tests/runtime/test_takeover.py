"""The takeover rule's terms: a team instance that stalls (SIGSTOP) while its standby takes
over steps down when it resumes, within one health period, and the newer term stays
active; a standby that stalls does not take over when it resumes.

Two ``covis node --role team`` processes on a loopback bus (no robots: their missions step
empty epochs, which is all the rule needs); this test reads ``/team/health`` and the two
processes' logs.  Every wait is a deadline on an event, not a fixed sleep."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from covis.runtime import msgs
from covis.runtime.bus import Bus
from covis.runtime.convert import health_fields
from covis.runtime.nodes import NodeConfig
from covis.runtime.qos import QosProfile
from covis.runtime.topics import HEALTH

COVIS = (sys.executable, "-c", "from covis.cli import main; main()")


class _Log:
    """A child's stderr lines, read on a thread."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.lines: list[str] = []
        assert proc.stderr is not None
        threading.Thread(target=lambda: self.lines.extend(iter(proc.stderr.readline, "")),
                         daemon=True).start()

    def wait_for(self, text: str, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if any(text in ln for ln in self.lines):
                return True
            time.sleep(0.02)
        return False


def _health(reader, rows: list[tuple[int, str, int]]) -> None:  # type: ignore[no-untyped-def]
    """(writer's source time, instance, term) of every health record taken."""
    for rec in reader.take():
        team, _ = health_fields(rec.msg)
        rows.append((rec.source_ns, team.get("instance", ""), int(team.get("term", "0"))))


def _until(reader, rows, pred, timeout_s: float):  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        _health(reader, rows)
        hit = [r for r in rows if pred(r)]
        if hit:
            return hit[0]
        time.sleep(0.02)
    return None


@pytest.mark.slow
def test_a_stalled_active_instance_steps_down_for_the_newer_term_on_resume(
        bus_config) -> None:
    args = ["--domain-id", str(bus_config.domain_id), "--network", "loopback",
            "--partition", str(bus_config.partition)]
    period_ns = round(1e9 / NodeConfig().heartbeat_hz)       # one health period
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    node = [*COVIS, "node", "--role", "team", "--sim", "default", "--no-warm-up", *args]
    with Bus(bus_config) as bus:
        reader = bus.reader(HEALTH, msgs.DiagnosticArray, QosProfile.RELIABLE_DEEP)
        a = subprocess.Popen([*node, "--id", "a"], stderr=subprocess.PIPE, text=True, env=env)
        b = subprocess.Popen([*node, "--id", "b", "--standby"], stderr=subprocess.PIPE,
                             text=True, env=env)
        a_log, b_log = _Log(a), _Log(b)
        rows: list[tuple[int, str, int]] = []
        try:
            first = _until(reader, rows, lambda r: r[1] == "a", 180.0)
            assert first is not None, a_log.lines[-20:]
            assert first[2] == 1                      # the primary's first term
            assert b_log.wait_for("b: standing by", 120.0), b_log.lines[-20:]
            assert not any(r[1] == "b" for r in rows)   # one active before the stall
            # a stalled standby does not take over when it resumes: its own stall is not
            # the active instance's silence (a publishes all along)
            window_ns = round(NodeConfig().takeover_after_s * 1e9)
            os.kill(b.pid, signal.SIGSTOP)
            t_b = time.time_ns()
            assert _until(reader, rows, lambda r: r[1] == "a" and r[0] > t_b + 2 * window_ns,
                          60.0) is not None
            os.kill(b.pid, signal.SIGCONT)
            t_b = time.time_ns()
            assert _until(reader, rows, lambda r: r[1] == "a" and r[0] > t_b + 2 * window_ns,
                          60.0) is not None
            assert not any(r[1] == "b" for r in rows), b_log.lines[-20:]
            os.kill(a.pid, signal.SIGSTOP)
            t_stop = time.time_ns()
            took = _until(reader, rows, lambda r: r[1] == "b" and r[0] > t_stop, 60.0)
            assert took is not None, b_log.lines[-20:]
            assert took[2] == 2                       # a newer term than the stalled one's
            # b has been active a while (it keeps publishing) before a resumes
            assert _until(reader, rows, lambda r: r[1] == "b" and r[0] > took[0] + 5 * period_ns,
                          60.0) is not None
            t_cont = time.time_ns()
            os.kill(a.pid, signal.SIGCONT)
            assert a_log.wait_for("a: instance b is active with term 2 (this one's: 1): "
                                  "stepping down", 60.0), a_log.lines[-20:]
            t_down = time.time_ns()
            # b goes on after a stepped down: its records after that arrive
            assert _until(reader, rows, lambda r: r[1] == "b" and r[0] > t_down + 3 * period_ns,
                          60.0) is not None
            _health(reader, rows)
        finally:
            for p in (a, b):
                if p.poll() is None:
                    os.kill(p.pid, signal.SIGCONT)
                    p.send_signal(signal.SIGINT)
            for p in (a, b):
                try:
                    p.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
    resumed = sorted(t for t, who, _ in rows if who == "a" and t > t_cont)
    # two actives after the resume: a's records on its own clock span at most one period
    span_ns = resumed[-1] - resumed[0] if resumed else 0
    print(f"a published {len(resumed)} records after resume over {span_ns * 1e-6:.1f} ms; "
          f"b took over {(took[0] - t_stop) * 1e-9:.2f} s after the stall")
    assert span_ns <= period_ns, (span_ns, resumed)
    assert all(term == 1 for t, who, term in rows if who == "a")     # never a newer term
    assert {term for _, who, term in rows if who == "b"} == {2}      # b never stepped down
