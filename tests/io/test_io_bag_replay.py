"""rosbag2 reading (sqlite3 and MCAP) and `covis localize` on synthetic bags, incl. bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from covis.cli import app
from covis.errors import InputError
from covis.io.bag import bag_info, iter_messages

PATTERN = "/uwb/tof/n_{a}/n_{b}/distance"
POS = {"1": (0.0, 0.0), "2": (4.0, 0.0), "3": (1.0, 3.0), "4": (5.0, 4.0)}


def _write_bag(path: Path, ranges: list[tuple[str, int, float, int]],
               poses: list[tuple[str, int, tuple[float, float, float]]] = (),  # type: ignore[assignment]
               storage: str = "sqlite3", extra_range_topics: tuple[str, ...] = ()) -> Path:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    Range = ts.types["sensor_msgs/msg/Range"]
    PoseStamped = ts.types["geometry_msgs/msg/PoseStamped"]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    Pose = ts.types["geometry_msgs/msg/Pose"]
    Point = ts.types["geometry_msgs/msg/Point"]
    Quat = ts.types["geometry_msgs/msg/Quaternion"]
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    conns = {}
    with Writer(path, version=8, storage_plugin=plugin) as w:
        def conn(topic: str, typ: str):  # type: ignore[no-untyped-def]
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=ts)
            return conns[topic]
        for topic in extra_range_topics:
            conn(topic, "sensor_msgs/msg/Range")
        events = [(t, 0, topic, v, st) for topic, t, v, st in ranges]
        events += [(t, 1, topic, xyz, t) for topic, t, xyz in poses]
        for t, kind, topic, v, st in sorted(events, key=lambda e: (e[0], e[1])):
            hdr = Header(stamp=Time(sec=st // 10**9, nanosec=st % 10**9), frame_id="")
            if kind == 0:
                msg = Range(header=hdr, radiation_type=2, field_of_view=0.0, min_range=0.0,
                            max_range=100.0, range=v)
                c = conn(topic, "sensor_msgs/msg/Range")
            else:
                msg = PoseStamped(header=hdr, pose=Pose(position=Point(x=v[0], y=v[1], z=v[2]),
                                                        orientation=Quat(x=0, y=0, z=0, w=1)))
                c = conn(topic, "geometry_msgs/msg/PoseStamped")
            w.write(c, t, ts.serialize_cdr(msg, c.msgtype))
    return path


def _square_ranges(t_end_s: float = 3.0, rate_hz: float = 10.0, noise: float = 0.0,
                   seed: int = 0, bias: float = 0.0) -> list[tuple[str, int, float, int]]:
    rng = np.random.default_rng(seed)
    out = []
    t0 = 1_000_000_000_000_000_000
    names = sorted(POS)
    for k in range(int(t_end_s * rate_hz)):
        for i, a in enumerate(names):
            for b in names[i + 1:]:
                d = math.dist(POS[a], POS[b]) + bias + noise * rng.normal()
                t = t0 + int(k * 1e9 / rate_hz) + 1000 * (i * 7 + names.index(b))
                out.append((PATTERN.format(a=a, b=b), t, d, t))
    return out


def _truth(t_end_s: float = 3.0) -> list[tuple[str, int, tuple[float, float, float]]]:
    t0 = 1_000_000_000_000_000_000
    return [(f"/truth/r{n}", t0 + int(k * 1e8), (*POS[n], 0.0)) for n in POS
            for k in range(int(t_end_s * 10) + 1)]


def _config(tmp: Path, **over: object) -> Path:
    import yaml
    cfg = {"ranges": {"topic_pattern": PATTERN, "offset_m": 0.0},
           "nodes": {n: {"truth": f"/truth/r{n}"} for n in POS},
           "origin": "1", "axis": "2", "epoch_s": 0.1,
           "localizer": {"bias": {"mode": "none"}, "smoothing": {"range_sigma_m": 0.05}}}
    cfg.update(over)
    p = tmp / "cfg.yaml"
    p.write_text(yaml.safe_dump(cfg))
    return p


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_bag_reader_both_storages(tmp_path: Path, storage: str) -> None:
    ranges = _square_ranges(1.0)
    bag = _write_bag(tmp_path / "bag", ranges, storage=storage)
    info = bag_info(bag)
    assert info.message_count == len(ranges)
    msgs = list(iter_messages(bag))
    assert [m.t_ns for m in msgs] == sorted(r[1] for r in ranges)
    got = sorted((m.topic, m.t_ns, round(m.msg.range, 5)) for m in msgs)  # type: ignore[attr-defined]
    assert got == sorted((r[0], r[1], round(r[2], 5)) for r in ranges)


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_localize_cli_exact_square(tmp_path: Path, storage: str) -> None:
    bag = _write_bag(tmp_path / "bag", _square_ranges(), _truth(), storage=storage)
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["localize", str(bag), "--config", str(_config(tmp_path)),
                                   "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    m = json.loads((out / "metrics.json").read_text())
    assert m["rmse_m"] < 1e-6          # noise-free ranges: exact up to the gauge
    lines = (out / "positions.csv").read_text().splitlines()
    assert lines[0] == "t,node,x,y,sigma_x_m,sigma_y_m,frame"
    first = {row.split(",")[1]: row.split(",")[2:4] for row in lines[1:5]}
    assert [float(v) for v in first["1"]] == [0.0, 0.0]
    assert float(first["2"][1]) == 0.0 and float(first["2"][0]) == pytest.approx(4.0, abs=1e-6)
    rig = (out / "rigidity.csv").read_text().splitlines()
    assert rig[0] == ("t,n_nodes,n_edges,connected,algebraic_connectivity,rigidity_eigenvalue,"
                      "infinitesimally_rigid,state")
    assert rig[-1].endswith("LOCALIZED")
    assert (out / "trajectories" / "3.tum").exists() and (out / "config.resolved.yaml").exists()


def test_bag_as_single_file_and_slice(tmp_path: Path) -> None:
    bag = _write_bag(tmp_path / "bag", _square_ranges(3.0), _truth(), storage="mcap")
    mcap = next(bag.glob("*.mcap"))
    (bag / "metadata.yaml").unlink()                 # a bare .mcap file, no metadata
    assert bag_info(mcap).message_count == bag_info(bag).message_count
    res = CliRunner().invoke(app, ["localize", str(mcap), "--config", str(_config(tmp_path)),
                                   "--out", str(tmp_path / "out"), "--quiet",
                                   "--max-duration-s", "1.0"])
    assert res.exit_code == 0, res.output
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert 9 <= m["epochs"] <= 11 and m["rmse_m"] < 1e-6


def _write_mav_bag(path: Path) -> Path:
    """Nodes 1-4 static on the ground, node 5 a MAV circling at 1.5 m with VIO + range finder."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    t0 = 1_000_000_000_000_000_000
    names = [*sorted(POS), "5"]
    with Writer(path, version=8) as w:
        conns: dict[str, object] = {}

        def put(topic: str, typ: str, t_ns: int, msg: object) -> None:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=ts)
            c = conns[topic]
            w.write(c, t_ns, ts.serialize_cdr(msg, typ))  # type: ignore[arg-type]

        for k in range(60):
            t_ns = t0 + k * 100_000_000
            ang = 0.05 * k
            mav = np.array([2.5 + 1.5 * np.cos(ang), 2.0 + 1.5 * np.sin(ang), 1.5])
            pos = {n: np.array([*POS[n], 0.0]) for n in POS} | {"5": mav}
            hdr = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
                sec=t_ns // 10**9, nanosec=t_ns % 10**9), frame_id="")
            for i, a in enumerate(names):
                for b in names[i + 1:]:
                    d = float(np.linalg.norm(pos[a] - pos[b]))
                    put(PATTERN.format(a=a, b=b), "sensor_msgs/msg/Range", t_ns + i,
                        T["sensor_msgs/msg/Range"](header=hdr, radiation_type=2,
                                                   field_of_view=0.0, min_range=0.0,
                                                   max_range=100.0, range=d))
            pose = T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=mav[0], y=mav[1], z=mav[2]),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0, y=0, z=0, w=1))
            ps = T["geometry_msgs/msg/PoseStamped"](header=hdr, pose=pose)
            put("/mav/odom", "geometry_msgs/msg/PoseStamped", t_ns + 50, ps)
            put("/mav/truth", "geometry_msgs/msg/PoseStamped", t_ns + 51, ps)
            put("/mav/tfmini", "sensor_msgs/msg/Range", t_ns + 52,
                T["sensor_msgs/msg/Range"](header=hdr, radiation_type=1, field_of_view=0.0,
                                           min_range=0.0, max_range=12.0, range=1.5))
            for n in POS:
                put(f"/truth/r{n}", "geometry_msgs/msg/PoseStamped", t_ns + 60, T[
                    "geometry_msgs/msg/PoseStamped"](header=hdr, pose=T["geometry_msgs/msg/Pose"](
                        position=T["geometry_msgs/msg/Point"](x=POS[n][0], y=POS[n][1], z=0.0),
                        orientation=T["geometry_msgs/msg/Quaternion"](x=0, y=0, z=0, w=1))))
    return path


def test_replay_feeds_vio_and_rangefinder(tmp_path: Path) -> None:
    bag = _write_mav_bag(tmp_path / "bag")
    base = {n: {"truth": f"/truth/r{n}"} for n in POS}
    mav = {"truth": "/mav/truth", "role": "mav", "vio": "/mav/odom", "rangefinder": "/mav/tfmini"}
    res = _run(tmp_path, bag, _config(tmp_path, nodes=base | {"5": mav}))
    assert res.exit_code == 0, res.output
    with_alt = json.loads((tmp_path / "out" / "metrics.json").read_text())
    res = _run(tmp_path, bag, _config(tmp_path, nodes=base | {"5": {"truth": "/mav/truth"}}))
    assert res.exit_code == 0, res.output
    flat = json.loads((tmp_path / "out" / "metrics.json").read_text())
    # the 1.5 m height gap is projected out (the rest: the moving MAV's lag within an epoch;
    # its messages sit 0-52 ns after the epoch boundaries, in the epoch they start, now that
    # the boundaries are integer ns and not floats of 1e9 s, 120 ns apart)
    assert with_alt["rmse_m"] < 0.06 and flat["rmse_m"] > 0.3
    mav_bad = mav | {"vio": "/nope"}
    res = _run(tmp_path, bag, _config(tmp_path, nodes=base | {"5": mav_bad}))
    assert res.exit_code == 2 and "nodes.5.vio" in res.output


def _run(tmp_path: Path, bag: Path, cfg: Path):  # type: ignore[no-untyped-def]
    return CliRunner().invoke(app, ["localize", str(bag), "--config", str(cfg),
                                    "--out", str(tmp_path / "out"), "--quiet"])


def test_bad_range_values_are_counted(tmp_path: Path) -> None:
    ranges = _square_ranges()
    t = ranges[-1][1] + 10**6
    bad = [(PATTERN.format(a="1", b="3"), t + k, v, t + k)
           for k, v in enumerate([math.nan, math.inf, -1.0, 0.0, 1e6])]
    bag = _write_bag(tmp_path / "bag", ranges + bad, _truth())
    res = _run(tmp_path, bag, _config(tmp_path))
    assert res.exit_code == 0, res.output
    rej = json.loads((tmp_path / "out" / "metrics.json").read_text())["rejected_ranges"]
    assert rej.get("non_finite") == 2, rej
    assert rej["non_positive"] == 2 and rej["beyond_max"] == 1


def test_unmatched_topic_skip_or_error(tmp_path: Path) -> None:
    bag = _write_bag(tmp_path / "bag", _square_ranges(), _truth(),
                     extra_range_topics=("/uwb/other/1_2",))
    assert _run(tmp_path, bag, _config(tmp_path)).exit_code == 0
    cfg = _config(tmp_path, ranges={"topic_pattern": PATTERN, "unmatched_topics": "error"})
    res = _run(tmp_path, bag, cfg)
    assert res.exit_code == 2
    assert (f"{cfg}: ranges.topic_pattern: '{PATTERN}': range topic '/uwb/other/1_2' of the "
            f"bag {bag} does not match it") in " ".join(res.output.split())
    assert "Traceback" not in res.output


def test_missing_node_and_missing_truth(tmp_path: Path) -> None:
    bag = _write_bag(tmp_path / "bag", _square_ranges(), _truth())
    nodes = {n: {"truth": f"/truth/r{n}"} for n in POS} | {"9": {}}
    res = _run(tmp_path, bag, _config(tmp_path, nodes=nodes))
    assert res.exit_code == 0, res.output
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert m["missing_nodes"] == ["9"] and m["rmse_m"] < 1e-6
    res = _run(tmp_path, bag, _config(tmp_path, nodes=nodes, origin="9"))
    assert res.exit_code == 2 and "never appears" in res.output
    nodes = {n: {"truth": f"/truth/r{n}"} for n in POS} | {"4": {"truth": "/nope"}}
    res = _run(tmp_path, bag, _config(tmp_path, nodes=nodes))
    assert res.exit_code == 2 and "nodes.4.truth" in res.output and "/nope" in res.output


def test_out_of_order_and_duplicate_stamps(tmp_path: Path) -> None:
    ranges = _square_ranges()
    topic = PATTERN.format(a="1", b="2")
    t = ranges[-1][1] + 10**6
    extra = [(topic, t, 4.0, t), (topic, t + 1, 4.0, t),            # duplicate stamp
             (topic, t + 2, 4.0, t - 10**9),                         # stamp goes back
             (PATTERN.format(a="2", b="1"), t + 3, 4.0, t)]          # reverse-topic copy
    bag = _write_bag(tmp_path / "bag", ranges + extra, _truth())
    res = _run(tmp_path, bag, _config(tmp_path))
    assert res.exit_code == 0, res.output
    rej = json.loads((tmp_path / "out" / "metrics.json").read_text())["rejected_ranges"]
    assert rej["duplicate"] == 2 and rej["out_of_order"] == 1


def test_empty_and_corrupted_bags(tmp_path: Path) -> None:
    cfg = _config(tmp_path)
    empty = _write_bag(tmp_path / "empty", [])
    res = _run(tmp_path, empty, cfg)
    assert res.exit_code == 2 and "no messages" in res.output
    bag = _write_bag(tmp_path / "bag", _square_ranges(), _truth())
    db = next(bag.glob("*.db3"))
    data = bytearray(db.read_bytes())
    data[100:4000] = b"\x00" * 3900
    db.write_bytes(bytes(data))
    res = _run(tmp_path, bag, cfg)
    assert res.exit_code == 2 and "Traceback" not in res.output
    res = _run(tmp_path, tmp_path / "nowhere", cfg)
    assert res.exit_code == 2 and "no such bag" in res.output
    with pytest.raises(InputError):
        bag_info(tmp_path / "cfg.yaml")


def test_truncated_mcap_is_a_clean_error(tmp_path: Path) -> None:
    bag = _write_bag(tmp_path / "bag", _square_ranges(3.0), _truth(), storage="mcap")
    f = next(bag.glob("*.mcap"))
    data = f.read_bytes()
    f.write_bytes(data[: int(len(data) * 0.6)])
    res = _run(tmp_path, bag, _config(tmp_path))
    assert res.exit_code == 2 and "cannot read bag" in res.output
    assert "Traceback" not in res.output


def test_undecodable_message_is_counted(tmp_path: Path) -> None:
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    bag = _write_bag(tmp_path / "good", _square_ranges(), _truth())
    ts = get_typestore(Stores.ROS2_HUMBLE)
    out = tmp_path / "bag"
    with Writer(out, version=8) as w:   # copy + one garbage payload on a range topic
        conns = {}
        from rosbags.highlevel import AnyReader
        with AnyReader([bag], default_typestore=ts) as r:
            for c, t, raw in r.messages():
                if c.topic not in conns:
                    conns[c.topic] = w.add_connection(c.topic, c.msgtype, typestore=ts)
                w.write(conns[c.topic], t, raw)
                if c.topic == PATTERN.format(a="1", b="4") and "garbage" not in conns:
                    conns["garbage"] = conns[c.topic]
                    w.write(conns[c.topic], t + 1, b"\x00\x01\x00\x00\xff")
    res = _run(tmp_path, out, _config(tmp_path))
    assert res.exit_code == 0, res.output
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert m["rejected_ranges"]["undecodable"] == 1 and m["rmse_m"] < 1e-6


def test_error_mid_bag_keeps_partial_outputs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                             ) -> None:
    from covis.io.bag import BagReader

    bag = _write_bag(tmp_path / "bag", _square_ranges(3.0), _truth())
    real = BagReader.messages

    def failing(self, topics=None):  # type: ignore[no-untyped-def]
        for k, m in enumerate(real(self, topics)):
            if k == 150:
                raise InputError("cannot read bag (empty or corrupted?): page 7", source="bag")
            yield m

    monkeypatch.setattr(BagReader, "messages", failing)
    res = _run(tmp_path, bag, _config(tmp_path))
    assert res.exit_code == 2 and "page 7" in res.output and "outputs up to" in res.output
    rows = [r.split(",") for r in (tmp_path / "out" / "positions.csv").read_text().splitlines()]
    assert rows[0] == ["t", "node", "x", "y", "sigma_x_m", "sigma_y_m", "frame"]
    assert len(rows) > 4 and all(len(r) == 7 for r in rows)
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert m["epochs"] > 0 and m["rmse_m"] < 1e-6


def test_bad_config(tmp_path: Path) -> None:
    bag = _write_bag(tmp_path / "bag", _square_ranges(1.0))
    p = tmp_path / "bad.yaml"
    p.write_text("nodes: [1, 2\n")
    res = _run(tmp_path, bag, p)
    assert res.exit_code == 2 and "invalid YAML" in res.output
    res = _run(tmp_path, bag, _config(tmp_path, epoch_s=-1))
    assert res.exit_code == 2 and "epoch_s" in res.output
    res = _run(tmp_path, bag, _config(tmp_path, origin="7"))
    assert res.exit_code == 2 and "origin" in res.output
    res = _run(tmp_path, bag, _config(tmp_path, ranges={"topic_pattern": "/uwb/{a}"}))
    assert res.exit_code == 2 and "topic_pattern" in res.output
    assert len(res.output.strip().splitlines()) == 1
