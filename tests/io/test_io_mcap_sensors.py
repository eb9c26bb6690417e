"""MCAP writer's sensor, /tf and diagnostics messages, read back by two independent readers
(mcap + mcap-ros2-support's decoder, and rosbags' AnyReader with its own typestore)."""

from __future__ import annotations

import math
from itertools import pairwise
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from covis.io.mcap_writer import (
    SIM_START_NS,
    DiagnosticStatusRecord,
    McapRunWriter,
    TransformRecord,
)
from covis.rotations import yaw_to_wxyz


def _write(path: Path, depth: np.ndarray) -> None:
    with McapRunWriter(path, start_ns=SIM_START_NS) as w:
        w.write_range_m("/uwb/tof/n_a/n_b/distance", 0.25, 3.5, radiation_type=2)
        w.write_odometry_pose("/a/odom", 0.3, np.array([1.0, 2.0, 0.5]), yaw_to_wxyz(0.7),
                         frame_id="a/odom", child_frame_id="a/base_link")
        w.write_range_m("/a/rangefinder", 0.3, float("nan"), radiation_type=1)
        w.write_depth("/a/depth/image", "/a/depth/camera_info", 0.4, depth, fx=50.0, fy=51.0,
                      cx=3.5, cy=2.0, frame_id="a/camera")
        w.write_tf(0.5, [TransformRecord("common", "a/base_link", np.array([1.0, 2.0, 3.0]),
                                         yaw_to_wxyz(-0.4))])
        w.write_diagnostics("/team/health", 0.5, [
            DiagnosticStatusRecord("covis/team", 1, "WAIT_RIGID", "team",
                                   {"phase": "localize", "n_nodes": 4}),
            DiagnosticStatusRecord("covis/robot/a", 0, "pose", "a")])
        w.write_marker("/covis/epoch", 0.5)


def test_sensor_messages_decode_with_mcap_ros2(tmp_path: Path) -> None:
    depth = np.arange(24, dtype=float).reshape(4, 6) / 7.0
    path = tmp_path / "s.mcap"
    _write(path, depth)
    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        got = {c.topic: (s.name, m, r) for s, c, m, r in reader.iter_decoded_messages()}
    name, msg, rng = got["/uwb/tof/n_a/n_b/distance"]
    assert name == "sensor_msgs/msg/Range" and math.isclose(rng.range, 3.5)
    # the stamps: the fixed start (2025-06-02T10:00:00Z) plus the run time
    assert msg.log_time == SIM_START_NS + 250_000_000
    assert (rng.header.stamp.sec, rng.header.stamp.nanosec) == (1_748_858_400, 250_000_000)
    _, _, odom = got["/a/odom"]
    assert (odom.pose.pose.position.x, odom.pose.pose.position.z) == (1.0, 0.5)
    assert math.isclose(2 * math.atan2(odom.pose.pose.orientation.z,
                                       odom.pose.pose.orientation.w), 0.7)
    assert odom.child_frame_id == "a/base_link"
    assert math.isnan(got["/a/rangefinder"][2].range)
    _, _, img = got["/a/depth/image"]
    assert (img.height, img.width, img.encoding, img.step) == (4, 6, "32FC1", 24)
    np.testing.assert_allclose(np.frombuffer(bytes(img.data), "<f4").reshape(4, 6), depth,
                               rtol=1e-6)
    info = got["/a/depth/camera_info"][2]
    assert list(info.k) == [50.0, 0.0, 3.5, 0.0, 51.0, 2.0, 0.0, 0.0, 1.0]
    name, _, tf = got["/tf"]
    assert name == "tf2_msgs/msg/TFMessage"
    (tr,) = tf.transforms
    assert tr.header.frame_id == "common" and tr.child_frame_id == "a/base_link"
    assert (tr.transform.translation.x, tr.transform.translation.z) == (1.0, 3.0)
    name, _, diag = got["/team/health"]
    assert name == "diagnostic_msgs/msg/DiagnosticArray"
    team, robot = diag.status
    assert (team.level, team.name, team.message) == (1, "covis/team", "WAIT_RIGID")
    assert {kv.key: kv.value for kv in team.values} == {"phase": "localize", "n_nodes": "4"}
    assert robot.values == [] and robot.hardware_id == "a"
    assert got["/covis/epoch"][0] == "std_msgs/msg/Header"


def test_sensor_messages_read_with_rosbags_in_stream_order(tmp_path: Path) -> None:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    depth = np.ones((3, 5))
    path = tmp_path / "s.mcap"
    _write(path, depth)
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as r:
        types = {c.topic: c.msgtype for c in r.connections}
        rows = [(c.topic, t, r.deserialize(raw, c.msgtype)) for c, t, raw in r.messages()]
    assert types["/team/health"] == "diagnostic_msgs/msg/DiagnosticArray"
    assert types["/tf"] == "tf2_msgs/msg/TFMessage"
    topics = [t for t, _, _ in rows]
    # stream messages keep their write order (strictly increasing log times); the marker
    # comes after the epoch's sensor messages
    stream = [t for t in topics if t not in ("/tf", "/team/health")]
    assert stream == ["/uwb/tof/n_a/n_b/distance", "/a/odom", "/a/rangefinder",
                      "/a/depth/camera_info", "/a/depth/image", "/covis/epoch"]
    times = [t for top, t, _ in rows if top in stream]
    assert all(b > a for a, b in pairwise(times))
    img = next(m for t, _, m in rows if t == "/a/depth/image")
    assert img.width == 5 and bytes(img.data) == np.ones((3, 5), "<f4").tobytes()
