"""Sensor relay: existing drivers' topics -> the bus layout (bus parts need covis.runtime)."""

from __future__ import annotations

import importlib.util
import itertools
import math
import os
import time
from types import SimpleNamespace

import numpy as np
import pytest

from covis.drivers.config import HardwareConfig
from covis.drivers.relay import livox_points_xyz, transform_points

HAS_BUS = importlib.util.find_spec("covis.runtime.bus") is not None
_n = itertools.count()

T_LIDAR = {"xyz_m": [0.18, 0.0, 0.41], "rpy_rad": [0.0, 0.0, math.pi / 2]}


def test_transform_points_by_hand() -> None:
    hw = HardwareConfig.model_validate({"robots": {"ugv1": {"role": "ugv", "lidar": {
        "topic": "/ugv1/livox/lidar", "T_base_sensor": T_LIDAR}}}})
    T = hw.robots["ugv1"].lidar.T_base_sensor.matrix()  # type: ignore[union-attr]
    got = transform_points(T, np.array([[1.0, 0.0, 0.0], [0.0, 2.0, -1.0]]))
    np.testing.assert_allclose(got, [[0.18, 1.0, 0.41], [0.18 - 2.0, 0.0, -0.59]], atol=1e-12)


def test_base_pose_from_a_mounted_sensors_odometry_by_hand() -> None:
    from covis.drivers.relay import base_pose_from_sensor_pose

    c45 = math.cos(math.pi / 4)
    # sensor 0.1 m ahead of and 0.05 m above the base; the sensor at (1, 2, 0), yaw 90 deg:
    # the base is 0.1 m behind it along the sensor's heading (world -y) and 0.05 m lower
    T = np.eye(4)
    T[:3, 3] = [0.1, 0.0, 0.05]
    p, q = base_pose_from_sensor_pose(T, np.array([1.0, 2.0, 0.0]), np.array([c45, 0, 0, c45]))
    np.testing.assert_allclose(p, [1.0, 1.9, -0.05], atol=1e-12)
    np.testing.assert_allclose(q, [c45, 0.0, 0.0, c45], atol=1e-12)
    # sensor mounted facing left (yaw +90 deg) 0.2 m to the left: sensor yaw 90 deg in the
    # world means the base faces yaw 0, and the base is 0.2 m behind the sensor (world -y)
    T = np.eye(4)
    T[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = [0.0, 0.2, 0.0]
    p, q = base_pose_from_sensor_pose(T, np.array([1.0, 2.0, 0.0]), np.array([c45, 0, 0, c45]))
    np.testing.assert_allclose(p, [1.0, 1.8, 0.0], atol=1e-12)
    np.testing.assert_allclose(q, [1.0, 0.0, 0.0, 0.0], atol=1e-12)
    p, q = base_pose_from_sensor_pose(np.eye(4), np.array([3.0, 4.0, 5.0]),
                                      np.array([0.0, 1.0, 0.0, 0.0]))
    np.testing.assert_allclose(p, [3.0, 4.0, 5.0])
    assert abs(abs(q[1]) - 1.0) < 1e-12                       # identity mount: unchanged


def test_livox_points_drop_non_finite() -> None:
    msg = SimpleNamespace(points=[SimpleNamespace(x=1.0, y=2.0, z=3.0),
                                  SimpleNamespace(x=math.nan, y=0.0, z=0.0)])
    np.testing.assert_array_equal(livox_points_xyz(msg), [[1.0, 2.0, 3.0]])




@pytest.mark.skipif(not HAS_BUS, reason="covis.runtime is not in this build")
@pytest.mark.parametrize("pkg", ["livox_interfaces", "livox_ros_driver2"])
def test_livox_idl_bytes_equal_rosbags_cdr(pkg: str) -> None:
    from hw_recording import livox_rosbags_types
    from rosbags.typesys import Stores, get_typestore

    from covis.drivers.livox_msgs import TYPES
    from covis.runtime import msgs

    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(livox_rosbags_types(pkg))
    Pt, Msg = store.types[f"{pkg}/msg/CustomPoint"], store.types[f"{pkg}/msg/CustomMsg"]
    Hdr, Tm = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    pts = [(7, 1.5, -2.25, 0.5, 200, 16, 3), (9, 0.0, 4.0, -1.0, 1, 0, 5)]
    ref = store.serialize_cdr(Msg(
        header=Hdr(stamp=Tm(sec=12, nanosec=34), frame_id="livox_frame"), timebase=99,
        point_num=2, lidar_id=1, rsvd=np.array([0, 0, 0], dtype=np.uint8),
        points=[Pt(*p) for p in pts]), f"{pkg}/msg/CustomMsg")
    cls, pcls = TYPES[f"{pkg}/msg/CustomMsg"], TYPES[f"{pkg}/msg/CustomPoint"]
    ours = cls(header=msgs.Header(stamp=msgs.Time(sec=12, nanosec=34), frame_id="livox_frame"),
               timebase=99, point_num=2, lidar_id=1, rsvd=[0, 0, 0],
               points=[pcls(*p) for p in pts]).serialize()
    assert bytes(ours) == bytes(ref)
    assert cls.__idl_typename__ == f"{pkg}::msg::dds_::CustomMsg_"  # type: ignore[attr-defined]


@pytest.mark.skipif(not HAS_BUS, reason="covis.runtime is not in this build")
def test_relay_livox_cloud_to_base_frame_and_pose_to_odometry() -> None:
    from covis.drivers.bus import open_bus
    from covis.drivers.livox_msgs import TYPES
    from covis.drivers.relay import SensorRelay
    from covis.runtime import convert, msgs, qos

    hw = HardwareConfig.model_validate({"robots": {"ugv1": {
        "role": "ugv",
        "lidar": {"topic": "/ugv1/livox/lidar", "type": "livox_ros_driver2/msg/CustomMsg",
                  "T_base_sensor": T_LIDAR},
        "odometry": {"topic": "/ugv1/slam/pose", "type": "geometry_msgs/msg/PoseStamped"},
    }}})
    domain = 100 + (os.getpid() + next(_n)) % 100
    part = f"relay{os.getpid()}_{next(_n)}"
    drivers, team = (open_bus("loopback", domain_id=domain, partition=part) for _ in range(2))
    relay_bus = open_bus("loopback", domain_id=domain, partition=part)
    try:
        relay = SensorRelay(relay_bus, hw, "ugv1")
        sensor = qos.QosProfile.SENSOR
        w_lidar = drivers.writer("/ugv1/livox/lidar", TYPES["livox_ros_driver2/msg/CustomMsg"],
                                 sensor)
        w_pose = drivers.writer("/ugv1/slam/pose", msgs.PoseStamped, sensor)
        r_cloud = team.reader("/ugv1/lidar/points", msgs.PointCloud2, sensor)
        r_odom = team.reader("/ugv1/odom", msgs.Odometry, sensor)
        P = TYPES["livox_ros_driver2/msg/CustomPoint"]
        cloud = TYPES["livox_ros_driver2/msg/CustomMsg"](
            header=msgs.header(5_000_000_123, "livox_frame"), timebase=0, point_num=2,
            lidar_id=0, rsvd=[0, 0, 0], points=[P(0, 1.0, 0.0, 0.0, 0, 0, 0),
                                                P(0, 0.0, 2.0, -1.0, 0, 0, 0)])
        pose = msgs.PoseStamped(header=msgs.header(6_000_000_000, "map"), pose=msgs.Pose(
            position=msgs.Point(x=1.0, y=2.0, z=0.0),
            orientation=msgs.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)))
        clouds, odoms = [], []
        t_end = time.monotonic() + 10.0
        while (not clouds or not odoms) and time.monotonic() < t_end:
            w_lidar.write(cloud)
            w_pose.write(pose)
            time.sleep(0.05)
            relay.step()
            clouds += r_cloud.take()
            odoms += r_odom.take()
        assert clouds and odoms
        c = clouds[0].msg
        assert c.header.frame_id == "ugv1/base_link"
        assert msgs.ns_from_time(c.header.stamp) == 5_000_000_123
        np.testing.assert_allclose(convert.points_from_cloud(c),
                                   [[0.18, 1.0, 0.41], [-1.82, 0.0, -0.59]], atol=1e-6)
        p, _q = convert.pose_from_odom(odoms[0].msg)
        np.testing.assert_allclose(p, [1.0, 2.0, 0.0])
        assert not relay.dropped
    finally:
        for b in (drivers, team, relay_bus):
            b.close()


@pytest.mark.skipif(not HAS_BUS, reason="covis.runtime is not in this build")
def test_relay_range_finder_to_the_bases_height_with_its_attitude() -> None:
    from covis.drivers.bus import open_bus
    from covis.drivers.relay import SensorRelay
    from covis.runtime import msgs, qos

    hw = HardwareConfig.model_validate({"robots": {"mav1": {
        "role": "mav",
        "odometry": {"topic": "/mav1/vio/odom"},
        # 0.1 m to the left of the base, looking straight down (beam = the frame's x axis)
        "rangefinder": {"topic": "/mav1/distance", "T_base_sensor": {
            "xyz_m": [0.0, 0.1, 0.0], "rpy_rad": [0.0, math.pi / 2, 0.0]}},
    }}})
    domain = 100 + (os.getpid() + next(_n)) % 100
    part = f"relay{os.getpid()}_{next(_n)}"
    drivers, team, relay_bus = (open_bus("loopback", domain_id=domain, partition=part)
                                for _ in range(3))
    try:
        relay = SensorRelay(relay_bus, hw, "mav1")
        sensor = qos.QosProfile.SENSOR
        w_odom = drivers.writer("/mav1/vio/odom", msgs.Odometry, sensor)
        w_range = drivers.writer("/mav1/distance", msgs.Range, sensor)
        r_height = team.reader("/mav1/rangefinder", msgs.Range, sensor)
        roll = math.radians(10.0)          # left side up
        odom = msgs.Odometry(header=msgs.header(7_000_000_000, "odom"), pose=msgs.PoseWithCovariance(
            pose=msgs.Pose(position=msgs.Point(x=0.0, y=0.0, z=1.0), orientation=msgs.Quaternion(
                x=math.sin(roll / 2), y=0.0, z=0.0, w=math.cos(roll / 2)))))
        rng = msgs.Range(header=msgs.header(7_100_000_000, "mav1_range"), radiation_type=1,
                         field_of_view=0.05, min_range=0.05, max_range=8.0, range=1.0)
        t_end = time.monotonic() + 10.0
        while relay.attitude_wxyz is None and time.monotonic() < t_end:
            w_odom.write(odom)
            time.sleep(0.05)
            relay.step()
        assert relay.attitude_wxyz is not None
        heights = []
        while not heights and time.monotonic() < t_end:
            w_range.write(rng)
            time.sleep(0.05)
            relay.step()
            heights += r_height.take()
        assert heights
        h = heights[0].msg
        # the return at (0, 0.1, -1) in the base frame is cos 10 - 0.1 sin 10 below the base
        assert h.range == pytest.approx(math.cos(roll) - 0.1 * math.sin(roll), abs=1e-6)
        assert h.header.frame_id == "mav1/base_link"
        assert msgs.ns_from_time(h.header.stamp) == 7_100_000_000
        assert not relay.dropped
    finally:
        for b in (drivers, team, relay_bus):
            b.close()
