"""MCAP writer: write a small run, read it back with mcap-ros2-support's reader."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from covis.io.mcap_writer import McapRunWriter, stamp_ns, yaw_to_wxyz


class _Msg:
    def __init__(self, schema, channel, message, ros_msg) -> None:  # type: ignore[no-untyped-def]
        self.schema, self.channel, self.ros_msg = schema, channel, ros_msg
        self.log_time_ns = message.log_time


def read_back(path: Path) -> list[_Msg]:
    """Decode every message with mcap-ros2-support's decoder (as Foxglove / ros2 do)."""
    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        return [_Msg(*item) for item in reader.iter_decoded_messages(log_time_order=True)]


def _write_sample(path: Path) -> np.ndarray:
    rng = np.random.default_rng(3)
    cloud = rng.normal(size=(257, 3))
    with McapRunWriter(path) as w:
        w.write_pointcloud("/covis/merged_cloud", 1.5, cloud)
        for k in range(5):
            t = 0.1 * k
            w.write_pose("/mav1/pose/estimated", t, np.array([k, 2.0 * k, 1.0]), yaw_to_wxyz(0.3))
        w.write_path(
            "/mav1/plan", 2.0, np.array([0.0, 0.5, 1.0]),
            np.array([[0, 0, 1], [1, 0, 1], [2, 1, 1.5]], dtype=float), np.array([0.0, 0.1, 0.2]),
        )
        w.write_health(
            "/covis/health", 0.2, n_nodes=5, n_edges=10, connected=True,
            algebraic_connectivity=4.0, rigidity_eigenvalue=0.7, infinitesimally_rigid=True,
            state="TRACKING", crlb_rmse_m=None, phase="fly",
        )
    return cloud


def test_mcap_roundtrip_topics_counts_and_fields(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    cloud = _write_sample(path)
    msgs = read_back(path)
    topics = [m.channel.topic for m in msgs]
    assert topics.count("/mav1/pose/estimated") == 5
    assert topics.count("/covis/merged_cloud") == 1
    assert topics.count("/mav1/plan") == 1
    assert topics.count("/covis/health") == 1
    by_topic = {m.channel.topic: m for m in msgs}
    assert by_topic["/covis/merged_cloud"].schema.name == "sensor_msgs/msg/PointCloud2"
    pc = by_topic["/covis/merged_cloud"].ros_msg
    assert [f.name for f in pc.fields] == ["x", "y", "z"]
    assert pc.width == 257 and pc.point_step == 12 and pc.row_step == 12 * 257
    decoded = np.frombuffer(bytes(pc.data), dtype="<f4").reshape(-1, 3)
    np.testing.assert_allclose(decoded, cloud, atol=1e-6)
    poses = [m for m in msgs if m.channel.topic == "/mav1/pose/estimated"]
    assert [m.log_time_ns for m in poses] == [stamp_ns(0.1 * k) for k in range(5)]
    last = poses[-1].ros_msg.pose
    assert (last.position.x, last.position.y) == (4.0, 8.0)
    assert math.isclose(2 * math.atan2(last.orientation.z, last.orientation.w), 0.3)
    path_msg = by_topic["/mav1/plan"].ros_msg
    assert len(path_msg.poses) == 3
    assert path_msg.poses[2].pose.position.z == 1.5
    assert path_msg.poses[1].header.stamp.sec == 2 and path_msg.poses[1].header.stamp.nanosec == 500_000_000
    health = by_topic["/covis/health"]
    assert health.schema.name == "covis_msgs/msg/Health"
    assert health.ros_msg.state == "TRACKING" and health.ros_msg.n_edges == 10
    assert math.isnan(health.ros_msg.crlb_rmse_m)


def test_mcap_abort_on_error_leaves_no_file(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with pytest.raises(ValueError), McapRunWriter(path) as w:
        w.write_pose("/a", 0.0, np.zeros(3), np.array([1.0, 0, 0, 0]))
        w.write_pose("/a", -1.0, np.zeros(3), np.array([1.0, 0, 0, 0]))  # negative stamp
    assert not path.exists()
    assert list(tmp_path.iterdir()) == []
