"""`covis record` (a separate process) -> MCAP -> `covis localize`, and `covis echo`.

No fixed sleeps: the publishers wait until the other process's reader matched (a fresh
Python process starts slowly on a loaded machine: generous deadlines, failing loudly), the
recorder subscribes reliably so the test knows (acknowledgements) that every message
reached it before stopping it, and every child is killed if the test fails."""

from __future__ import annotations

import csv
import itertools
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from covis.io.bag import BagReader
from covis.runtime import msgs
from covis.runtime.bus import Bus
from covis.runtime.convert import range_msg
from covis.runtime.qos import QosProfile
from covis.runtime.topics import range_topic

START_S = 180.0   # a fresh covis process on a shared 2-core machine (only catches a hang)

ANCHORS = {"a0": (0.0, 0.0), "a1": (6.0, 0.0), "a2": (5.0, 4.0), "a3": (-1.0, 5.0),
           "a4": (2.5, 2.0)}


COVIS = (sys.executable, "-c", "from covis.cli import main; main()")
T0 = 1_700_000_000 * 10**9


def _covis(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([*COVIS, *args], **kw)


def _bus_args(cfg) -> list[str]:
    return ["--domain-id", str(cfg.domain_id), "--network", "loopback",
            "--partition", str(cfg.partition)]


def _publish_static_ranges(cfg, rounds: int) -> int:
    """``rounds`` of noise-free ranges between all anchor pairs (each pair on one topic,
    10 Hz), reliably, once the recorder matched every topic; returns when the recorder
    acknowledged them all (they are in its reader's history)."""
    pairs = list(itertools.combinations(ANCHORS, 2))
    n = 0
    with Bus(cfg) as bus:
        writers = {p: bus.writer(range_topic(*p), msgs.Range, QosProfile.RELIABLE_DEEP)
                   for p in pairs}
        for p, w in writers.items():
            assert w.wait_matched(1, START_S), f"the recorder never subscribed to {p}"
        t0 = T0
        for k in range(rounds):
            for (a, b), w in writers.items():
                d = float(np.hypot(*np.subtract(ANCHORS[a], ANCHORS[b])))
                w.write(range_msg(a, b, d, t0 + k * 100_000_000))
                n += 1
            time.sleep(0.1)
        for p, w in writers.items():
            assert w.wait_acked(START_S), f"the recorder did not acknowledge {p}"
    return n


def test_record_then_localize_recovers_the_anchor_layout(bus_config, tmp_path: Path) -> None:
    out = tmp_path / "bus.mcap"
    robots = ",".join(f"{a}:anchor" for a in ANCHORS)
    rec = _covis("record", str(out), "--robots", robots, "--reliable", "--time", "header",
                 *_bus_args(bus_config), stdout=subprocess.PIPE, text=True)
    try:
        sent = _publish_static_ranges(bus_config, rounds=30)
        rec.send_signal(2)                       # Ctrl-C: the file is closed, exit 130
        stdout, _ = rec.communicate(timeout=START_S)
    finally:
        if rec.poll() is None:
            rec.kill()
            rec.wait()
    assert rec.returncode == 130
    summary = json.loads(stdout)
    assert summary["messages"] == sent           # loopback, nothing lost
    with BagReader(out) as bag:
        info = bag.info
        used = {t for t, c in info.counts.items() if c}
        assert {info.topics[t] for t in used} == {"sensor_msgs/msg/Range"}
        assert len(used) == len(ANCHORS) * (len(ANCHORS) - 1) // 2
        first = next(bag.messages(set(info.topics)))
        assert first.msg is not None and first.msg.header.frame_id.startswith("n_a")

    cfg = {"ranges": {"topic_pattern": "/uwb/tof/n_{a}/n_{b}/distance", "stamp": "bag"},
           "nodes": {a: {"role": "static"} for a in ANCHORS}, "origin": "a0", "axis": "a1",
           "epoch_s": 0.1}
    (tmp_path / "cfg.yaml").write_text(yaml.safe_dump(cfg))
    loc = subprocess.run([*COVIS, "localize", str(out),
                          "--config", str(tmp_path / "cfg.yaml"), "--out", str(tmp_path / "loc"),
                          "--quiet"], capture_output=True, text=True, timeout=120)
    assert loc.returncode == 0, loc.stderr
    with open(tmp_path / "loc" / "positions.csv") as fh:
        rows = list(csv.DictReader(fh))
    last_t = rows[-1][next(iter(rows[0]))]
    final = [r for r in rows if r[next(iter(rows[0]))] == last_t]
    est = {r["node"]: (float(r["x"]), float(r["y"])) for r in final}
    assert set(est) == set(ANCHORS)
    for a, b in itertools.combinations(ANCHORS, 2):   # layout up to the gauge: distances
        d_true = np.hypot(*np.subtract(ANCHORS[a], ANCHORS[b]))
        d_est = np.hypot(*np.subtract(est[a], est[b]))
        assert abs(d_est - d_true) < 0.01, (a, b, d_est, d_true)


def test_echo_prints_the_messages_of_a_topic(bus_config) -> None:
    env = {**os.environ}
    echo = _covis("echo", range_topic("a0", "a1"), "--count", "3", "--timeout-s", str(START_S),
                  *_bus_args(bus_config), stdout=subprocess.PIPE, text=True, env=env)
    try:
        with Bus(bus_config) as bus:
            w = bus.writer(range_topic("a0", "a1"), msgs.Range)
            assert w.wait_matched(1, START_S), "covis echo never subscribed"
            # echo reads best effort (a sensor stream): its side of the match may lag, so
            # keep sending numbered messages until it has printed three
            k, deadline = 0, time.monotonic() + START_S
            while echo.poll() is None and time.monotonic() < deadline:
                w.write(range_msg("a0", "a1", 1.5 + k, T0 + k))
                k += 1
                time.sleep(0.05)
            stdout, _ = echo.communicate(timeout=START_S)
    finally:
        if echo.poll() is None:
            echo.kill()
            echo.wait()
    assert echo.returncode == 0
    docs = [d for d in yaml.safe_load_all(stdout) if d]
    assert len(docs) == 3
    # each printed message is one that was sent (range 1.5 + k at stamp T0 + k), in order
    ks = [d["header"]["stamp"]["nanosec"] for d in docs]
    assert all(d["header"]["stamp"]["sec"] == 1_700_000_000 for d in docs)
    assert [d["range"] for d in docs] == [1.5 + k for k in ks] and ks == sorted(set(ks))
