"""A simulated team as separate processes (`covis team up`): faults, standby, Ctrl-C.

The latencies (lost within 1 s, takeover within 2 s are the targets) are printed (run
with ``-s``), not asserted tightly: the machine running the tests is shared."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time

import pytest

from covis.runtime import msgs
from covis.runtime.bus import Bus
from covis.runtime.convert import health_fields
from covis.runtime.qos import QosProfile
from covis.runtime.topics import HEALTH

COVIS = (sys.executable, "-c", "from covis.cli import main; main()")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


class HealthLog:
    """Every /team/health message (receive time, team key/values, robot states)."""

    def __init__(self, bus: Bus) -> None:
        self.reader = bus.reader(HEALTH, msgs.DiagnosticArray, QosProfile.RELIABLE)
        self.rows: list[tuple[int, dict[str, str], dict[str, tuple[int, str]]]] = []

    def pump(self) -> None:
        for rec in self.reader.take():
            team, robots = health_fields(rec.msg)
            self.rows.append((rec.recv_ns, team, robots))

    def wait_for(self, pred, timeout_s: float):
        deadline = time.monotonic() + timeout_s
        start = len(self.rows)
        while time.monotonic() < deadline:
            self.pump()
            for row in self.rows[start:]:
                if pred(row):
                    return row
            start = len(self.rows)
            time.sleep(0.02)
        return None


@pytest.mark.slow
def test_team_up_faults_standby_takeover_and_ctrl_c(bus_config) -> None:
    args = ["--domain-id", str(bus_config.domain_id), "--network", "loopback",
            "--partition", str(bus_config.partition)]
    up = subprocess.Popen([*COVIS, "team", "up", "--scenario", "default", "--standby", *args],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(iter(up.stderr.readline, "")),
                     daemon=True).start()
    pids: dict[str, int] = {}
    revived = None
    try:
        with Bus(bus_config) as bus:
            health = HealthLog(bus)
            # generous: 8 Python processes start on a shared 2-core machine (a bound that
            # only catches a team that never comes up)
            first = health.wait_for(lambda r: r[1].get("instance") == "team", 180.0)
            assert first is not None, "".join(lines)
            head = next(x for x in lines if x.startswith("covis team up:"))
            pids = {k: int(v) for k, v in re.findall(r"(\w+)=(\d+)", head)}
            assert set(pids) == {"clock", "team", "standby", "ugv0", "mav0", "mav1", "uwb0",
                                 "uwb1"}
            # every robot OK while all run
            ok = health.wait_for(lambda r: all(v[1] == "OK" for v in r[2].values()), 20.0)
            assert ok is not None

            # 1. a MAV process killed: marked lost within 1 s, the team keeps publishing
            t_kill = time.time_ns()
            os.kill(pids["mav0"], signal.SIGKILL)
            lost = health.wait_for(lambda r: r[2].get("mav0", (0, ""))[1] == "LOST", 10.0)
            assert lost is not None
            # the 1 s target is measured and reported, not asserted (no timing assertions on
            # a shared machine); this bound only catches a detector that is stuck
            print(f"mav0 marked lost {(lost[0] - t_kill) * 1e-9:.3f} s after the kill")
            assert (lost[0] - t_kill) * 1e-9 < 5.0, (lost[0] - t_kill) * 1e-9
            # on a starved machine other robots may flap to LOST for an epoch: the record
            # must settle on exactly mav0 lost, the others OK
            only = health.wait_for(lambda r: r[1]["lost"] == "mav0", 10.0)
            assert only is not None
            assert all(v[1] == "OK" for k, v in only[2].items() if k != "mav0")
            # ... and recovers when it comes back
            revived = subprocess.Popen([*COVIS, "node", "--role", "mav", "--id", "mav0",
                                        "--sim", "default", "--clock", "sim", *args])
            back = health.wait_for(lambda r: r[2].get("mav0", (0, ""))[1] == "OK", 120.0)
            assert back is not None

            # 2. the team process killed: the standby publishes within 2 s
            t_kill = time.time_ns()
            os.kill(pids["team"], signal.SIGKILL)
            took = health.wait_for(lambda r: r[1].get("instance") == "standby", 10.0)
            assert took is not None
            print(f"standby published {(took[0] - t_kill) * 1e-9:.3f} s after the team kill")
            assert (took[0] - t_kill) * 1e-9 < 6.0, (took[0] - t_kill) * 1e-9

        # 3. Ctrl-C: exit 130, every child gone
        up.send_signal(signal.SIGINT)
        up.wait(timeout=20)
        assert up.returncode == 130
        assert not [name for name, pid in pids.items() if _alive(pid)]
    finally:
        if revived is not None and revived.poll() is None:
            revived.kill()
            revived.wait()
        if up.poll() is None:            # team up stops its own children on Ctrl-C
            up.send_signal(signal.SIGINT)
            try:
                up.wait(timeout=30)
            except subprocess.TimeoutExpired:
                up.kill()
                up.wait()
        head = next((x for x in lines if x.startswith("covis team up:")), "")
        pids.update({k: int(v) for k, v in re.findall(r"(\w+)=(\d+)", head)})
        for pid in pids.values():
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
