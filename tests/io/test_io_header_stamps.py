"""``stamp: header``: unusable header stamps are an error only when no range is usable;
a recording where some are unusable runs, those ranges counted as out of order."""

from __future__ import annotations

import json
from pathlib import Path

import yaml
from typer.testing import CliRunner

from covis.cli import app

PATTERN = "/uwb/tof/n_{a}/n_{b}/distance"
T0_NS = 1_700_000_000_000_000_000
XY = {"1": (0.0, 0.0), "2": (4.0, 0.0), "3": (4.0, 3.0), "4": (0.0, 3.0)}


def _bag(tmp: Path) -> tuple[Path, int]:
    """2 s of ranges at 10 Hz on a square; pair 1-3's header stamps a day early."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    Range, Header = ts.types["sensor_msgs/msg/Range"], ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    path, bad = tmp / "bag", 0
    with Writer(path, version=8) as w:
        conns: dict[str, object] = {}
        for k in range(20):
            for a in sorted(XY):
                for b in sorted(XY):
                    if a >= b:
                        continue
                    topic = PATTERN.format(a=a, b=b)
                    if topic not in conns:
                        conns[topic] = w.add_connection(topic, "sensor_msgs/msg/Range",
                                                        typestore=ts)
                    t = T0_NS + k * 100_000_000 + 1000 * len(conns)
                    st = t - 86_400 * 10**9 if (a, b) == ("1", "3") else t
                    bad += (a, b) == ("1", "3")
                    d = ((XY[a][0] - XY[b][0]) ** 2 + (XY[a][1] - XY[b][1]) ** 2) ** 0.5
                    msg = Range(header=Header(stamp=Time(sec=st // 10**9, nanosec=st % 10**9),
                                              frame_id=""), radiation_type=2,
                                field_of_view=0.0, min_range=0.0, max_range=100.0, range=d)
                    w.write(conns[topic], t, bytes(ts.serialize_cdr(msg, Range.__msgtype__)))  # type: ignore[arg-type]
    return path, bad


def test_some_unusable_header_stamps_are_counted_not_fatal(tmp_path: Path) -> None:
    bag, bad = _bag(tmp_path)
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(yaml.safe_dump({"ranges": {"topic_pattern": PATTERN, "stamp": "header"},
                                   "nodes": {k: {} for k in XY}, "origin": "1", "axis": "2",
                                   "localizer": {"bias": {"mode": "none"}}}))
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["localize", str(bag), "-c", str(cfg), "-o", str(out), "-q"])
    assert res.exit_code == 0, res.output
    m = json.loads((out / "metrics.json").read_text())
    assert m["rejected_ranges"]["out_of_order"] == bad == 20
    assert m["localized_epochs"] > 0
