"""`covis record` (a separate process) -> MCAP -> `covis localize`, and `covis echo`."""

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
from covis.runtime.topics import range_topic

ANCHORS = {"a0": (0.0, 0.0), "a1": (6.0, 0.0), "a2": (5.0, 4.0), "a3": (-1.0, 5.0),
           "a4": (2.5, 2.0)}


COVIS = (sys.executable, "-c", "from covis.cli import main; main()")


def _covis(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([*COVIS, *args], **kw)


def _bus_args(cfg) -> list[str]:
    return ["--domain-id", str(cfg.domain_id), "--network", "loopback",
            "--partition", str(cfg.partition)]


def _publish_static_ranges(cfg, seconds: float, start_matched: int = 1) -> int:
    """10 Hz noise-free ranges between all anchor pairs (each pair on one topic)."""
    pairs = list(itertools.combinations(ANCHORS, 2))
    n = 0
    with Bus(cfg) as bus:
        writers = {p: bus.writer(range_topic(*p), msgs.Range) for p in pairs}
        # the recorder is a fresh Python process: on a loaded machine it starts slowly
        deadline = time.monotonic() + 120.0
        while (any(w.matched() < start_matched for w in writers.values())
               and time.monotonic() < deadline):
            time.sleep(0.02)
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            t_ns = time.time_ns()
            for (a, b), w in writers.items():
                d = float(np.hypot(*np.subtract(ANCHORS[a], ANCHORS[b])))
                w.write(range_msg(a, b, d, t_ns))
                n += 1
            time.sleep(0.1)
    return n


def test_record_then_localize_recovers_the_anchor_layout(bus_config, tmp_path: Path) -> None:
    out = tmp_path / "bus.mcap"
    robots = ",".join(f"{a}:anchor" for a in ANCHORS)
    rec = _covis("record", str(out), "--robots", robots, *_bus_args(bus_config),
                 stdout=subprocess.PIPE, text=True)
    try:
        sent = _publish_static_ranges(bus_config, seconds=3.0)
        time.sleep(0.3)
        rec.send_signal(2)                       # Ctrl-C: the file is closed, exit 130
        stdout, _ = rec.communicate(timeout=20)
    finally:
        if rec.poll() is None:
            rec.kill()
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
    echo = _covis("echo", range_topic("a0", "a1"), "--count", "3", "--timeout-s", "20",
                  *_bus_args(bus_config), stdout=subprocess.PIPE, text=True, env=env)
    try:
        with Bus(bus_config) as bus:
            w = bus.writer(range_topic("a0", "a1"), msgs.Range)
            deadline = time.monotonic() + 20.0
            while w.matched() == 0 and time.monotonic() < deadline:
                time.sleep(0.02)
            for k in range(3):
                w.write(range_msg("a0", "a1", 1.5 + k, 1_700_000_000 * 10**9 + k))
            stdout, _ = echo.communicate(timeout=20)
    finally:
        if echo.poll() is None:
            echo.kill()
    assert echo.returncode == 0
    docs = [d for d in yaml.safe_load_all(stdout) if d]
    assert [d["range"] for d in docs] == [1.5, 2.5, 3.5]
    assert docs[2]["header"]["stamp"] == {"sec": 1_700_000_000, "nanosec": 2}
