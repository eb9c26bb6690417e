"""`covis team up`'s summary: how each child ended, honestly (a child the launcher stops at
the mission's end is not reported as interrupted)."""

from __future__ import annotations

import subprocess
import sys

from covis.cli.team import _stop_all, child_endings

# a node's signal handling: SIGTERM/SIGINT end the loop with exit 130 (covis.cli.bus)
_NODE = ("import signal, sys, time\n"
         "signal.signal(signal.SIGTERM, lambda *a: sys.exit(130))\n"
         "print('ready', flush=True)\n"
         "time.sleep(60)\n")


def _children() -> list[subprocess.Popen[bytes]]:
    done = subprocess.Popen([sys.executable, "-c", "pass"])
    done.wait()                        # the clock: exits 0 on its own at the mission's end
    node = subprocess.Popen([sys.executable, "-c", _NODE], stdout=subprocess.PIPE)
    assert node.stdout is not None and node.stdout.readline() == b"ready\n"
    return [done, node]


def test_a_child_stopped_after_the_mission_end_reads_0() -> None:
    children = _children()
    stopped, killed = _stop_all(children, timeout_s=30.0)
    assert (stopped, killed) == ({1}, set())
    assert [c.returncode for c in children] == [0, 130]   # what the processes returned
    codes, ended = child_endings(["clock", "team"], [c.returncode for c in children],
                                 stopped, killed, "mission end")
    assert codes == {"clock": 0, "team": 0}
    assert ended == {"clock": "exited", "team": "stopped after mission end"}


def test_a_real_interrupt_keeps_130() -> None:
    children = _children()
    stopped, killed = _stop_all(children, timeout_s=30.0)
    codes, ended = child_endings(["clock", "team"], [c.returncode for c in children],
                                 stopped, killed, None)
    assert codes == {"clock": 0, "team": 130}
    assert ended["team"] == "interrupted"


def test_failures_and_kills_keep_their_codes() -> None:
    codes, ended = child_endings(["a", "b", "c"], [1, -9, 2], stopped={1, 2}, killed={1},
                                 why="mission end")
    assert codes == {"a": 1, "b": -9, "c": 2}
    assert ended["a"] == "exited with 1" and ended["b"].startswith("killed")
    assert ended["c"] == "exited with 2 when stopped"
