"""A hardware-style recording of a simulated mission (test helper).

What a team with the paper's hardware records with ``ros2 bag record`` while
``covis driver uwb --record`` runs per module and ``covis driver relay`` per robot: the
existing drivers' own topics, names, types and frames (livox_ros2_driver ``CustomMsg`` in
the lidar's frame, realsense2_camera 16UC1 depth in millimetres + ``CameraInfo`` in the
optical frame, a VIO ``Odometry`` of its sensor, a tilted range finder's ``Range``), the
relay's bus topics made from them by the relay's own conversion functions
(``/ROBOT/lidar/points`` in the base frame, ``/ROBOT/odom`` of the base,
``/ROBOT/rangefinder`` as the base's height), ``/tf_static``, and the UWB ranges as the
UWB driver's recorder writes them; the two files merged by ``covis driver merge``.

The sensor values are the simulator's (its truth stays out of the recording): each raw
message is the simulated measurement expressed through the config's mount, e.g. the tilted
range finder's reading is the one that gives the simulated height over a horizontal surface.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from covis.drivers.config import HardwareConfig
from covis.drivers.rangefinder import base_height_m
from covis.drivers.record import McapRecorder, merge_mcaps
from covis.drivers.relay import (
    base_pose_from_sensor_pose,
    relayed_range_m,
    transform_points,
)
from covis.drivers.uwb.driver import RangeSample
from covis.mission import MissionEpoch
from covis.rotations import wxyz_to_matrix

T0_NS = 1_748_736_000 * 1_000_000_000      # 2025-06-01 00:00:00 UTC: the recording's start
EPOCH_NS = 100_000_000                       # the simulator's 10 Hz epochs
RECEIVE_NS = 50_000_000                      # messages arrive mid-epoch

LIVOX_POINT_MSG = """
uint32 offset_time
float32 x
float32 y
float32 z
uint8 reflectivity
uint8 tag
uint8 line
"""
LIVOX_CUSTOM_MSG = """
std_msgs/Header header
uint64 timebase
uint32 point_num
uint8 lidar_id
uint8[3] rsvd
{pkg}/CustomPoint[] points
"""


def livox_rosbags_types(pkg: str = "livox_interfaces") -> dict[str, Any]:
    """rosbags' own types for ``pkg``'s CustomPoint/CustomMsg, from the drivers' .msg text
    (independent of covis.drivers.livox_msgs)."""
    from rosbags.typesys import get_types_from_msg

    types: dict[str, Any] = {}
    types.update(get_types_from_msg(LIVOX_POINT_MSG, f"{pkg}/msg/CustomPoint"))
    types.update(get_types_from_msg(LIVOX_CUSTOM_MSG.format(pkg=pkg), f"{pkg}/msg/CustomMsg"))
    return types


_POINT = np.dtype({"names": ["offset_time", "x", "y", "z", "reflectivity", "tag", "line"],
                   "formats": ["<u4", "<f4", "<f4", "<f4", "u1", "u1", "u1"],
                   "offsets": [0, 4, 8, 12, 16, 17, 18], "itemsize": 20})
"""One ``CustomPoint`` in CDR: 19 bytes, the next point 4-byte aligned (stride 20)."""


def _pad(buf: bytearray, align: int) -> None:
    body = len(buf) - 4                      # CDR alignment counts from after the 4-byte
    buf += b"\0" * (-body % align)           # encapsulation header


def custom_msg_cdr(t_ns: int, frame_id: str, timebase: int, points_xyz: np.ndarray) -> bytes:
    """A ``livox_interfaces/msg/CustomMsg`` serialized (CDR, little endian) with numpy: a
    scan of thousands of points through rosbags' per-field serializer costs seconds."""
    import struct

    pts = np.zeros(len(points_xyz), dtype=_POINT)
    pts["x"], pts["y"], pts["z"] = (np.asarray(points_xyz, dtype=np.float64)[:, k]
                                    for k in range(3))
    pts["reflectivity"], pts["line"] = 100, np.arange(len(pts)) % 6
    frame = frame_id.encode() + b"\0"
    buf = bytearray(b"\x00\x01\x00\x00")
    buf += struct.pack("<iII", t_ns // 1_000_000_000, t_ns % 1_000_000_000, len(frame)) + frame
    _pad(buf, 8)
    buf += struct.pack("<QIB3x", timebase, len(pts), 0)
    _pad(buf, 4)
    buf += struct.pack("<I", len(pts))
    if len(pts):
        buf += pts.tobytes()[:-1]            # no padding after the last point
    return bytes(buf)


def custom_msg_points(data: bytes) -> np.ndarray:
    """(N, 3) x, y, z of a CDR ``CustomMsg`` (the inverse of :func:`custom_msg_cdr`)."""
    import struct

    n_frame = struct.unpack_from("<I", data, 12)[0]
    off = 16 + n_frame
    off += -(off - 4) % 8 + 8 + 8            # timebase; point_num, lidar_id, rsvd
    off += -(off - 4) % 4
    n = struct.unpack_from("<I", data, off)[0]
    raw = data[off + 4:] + b"\0"
    pts = np.frombuffer(raw, dtype=_POINT, count=n)
    return np.column_stack([pts["x"], pts["y"], pts["z"]]).astype(np.float64)


def sim_team_hardware(scn: Any, *, camera_pitch_rad: float) -> HardwareConfig:
    """The hardware config of the simulated team: the real drivers' topics and frames,
    mounts that match the simulator's sensors (an upside-down Livox at the simulated
    lidar height, a camera pitched down ``camera_pitch_rad``, a VIO sensor ahead of and
    yawed against the base, a range finder behind the base tilted 20 deg backwards)."""
    robots: dict[str, Any] = {}
    for u in scn.ugvs:
        robots[u.id] = {
            "role": "ugv",
            "uwb": {"T_base_antenna": {"xyz_m": [*u.antenna_m[:2],
                                                 u.uwb_height_m + u.antenna_m[2]]}},
            "lidar": {"topic": f"/{u.id}/livox/lidar", "type": "livox_interfaces/msg/CustomMsg",
                      "frame_id": f"{u.id}_livox_frame",
                      "T_base_sensor": {"xyz_m": [0.0, 0.0, u.lidar_height_m],
                                        "rpy_rad": [math.pi, 0.0, 0.0]}},
            "odometry": {"topic": f"/{u.id}/odom"},              # wheel odometry of the base
        }
    for m in scn.mavs:
        robots[m.id] = {
            "role": "mav",
            "uwb": {"T_base_antenna": {"xyz_m": list(m.antenna_m)}},
            "camera": {"image_topic": f"/{m.id}/camera/depth/image_rect_raw",
                       "info_topic": f"/{m.id}/camera/depth/camera_info",
                       "frame_id": f"{m.id}_camera_depth_optical_frame",
                       "T_base_sensor": {"xyz_m": [0.1, 0.0, 0.0],
                                         "rpy_rad": [0.0, camera_pitch_rad, 0.0]}},
            "odometry": {"topic": f"/{m.id}/vio/odom",
                         "T_base_sensor": {"xyz_m": [0.06, 0.01, 0.03],
                                           "rpy_rad": [0.0, 0.0, 0.3]}},
            "rangefinder": {"topic": f"/{m.id}/rangefinder/range",
                            "T_base_sensor": {"xyz_m": [-0.04, 0.0, 0.03],
                                              "rpy_rad": [0.0, math.pi / 2
                                                          + math.radians(20.0), 0.0]}},
        }
    for s in scn.static_nodes:
        robots[s.id] = {"role": "anchor", "uwb": {"T_base_antenna": {"xyz_m": [0.0, 0.0, s.z]}}}
    return HardwareConfig.model_validate({"robots": robots})


def _typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    ts.register(livox_rosbags_types())
    return ts


class _Writer:
    """rosbags' MCAP writer with the ROS 2 message constructors the recording needs."""

    def __init__(self, w: Any, ts: Any) -> None:
        self.w, self.ts, self.T = w, ts, ts.types
        self.conns: dict[str, Any] = {}

    def put(self, topic: str, typ: str, msg: Any, t_ns: int) -> None:
        self.put_cdr(topic, typ, self.ts.serialize_cdr(msg, typ), t_ns)

    def put_cdr(self, topic: str, typ: str, data: bytes, t_ns: int) -> None:
        if topic not in self.conns:
            self.conns[topic] = self.w.add_connection(topic, typ, typestore=self.ts)
        self.w.write(self.conns[topic], t_ns, data)

    def decode(self, msg: Any, typ: str) -> Any:
        """What a subscriber of the topic receives (the CDR round trip: float32 fields)."""
        return self.ts.deserialize_cdr(self.ts.serialize_cdr(msg, typ), typ)

    def header(self, t_ns: int, frame: str) -> Any:
        T = self.T
        return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
            sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000), frame_id=frame)

    def pose(self, p: np.ndarray, q: np.ndarray) -> Any:
        T = self.T
        return T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=float(p[2])),
            orientation=T["geometry_msgs/msg/Quaternion"](x=float(q[1]), y=float(q[2]),
                                                          z=float(q[3]), w=float(q[0])))

    def odometry(self, t_ns: int, frame: str, child: str, p: np.ndarray, q: np.ndarray) -> Any:
        T = self.T
        zero = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
        return T["nav_msgs/msg/Odometry"](
            header=self.header(t_ns, frame), child_frame_id=child,
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=self.pose(p, q),
                                                           covariance=np.zeros(36)),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](
                twist=T["geometry_msgs/msg/Twist"](linear=zero, angular=zero),
                covariance=np.zeros(36)))

    def range(self, t_ns: int, frame: str, r: float, lo: float, hi: float) -> Any:
        return self.T["sensor_msgs/msg/Range"](header=self.header(t_ns, frame), radiation_type=1,
                                               field_of_view=0.05, min_range=lo, max_range=hi,
                                               range=r)

    def cloud(self, t_ns: int, frame: str, pts: np.ndarray) -> Any:
        T = self.T
        data = np.ascontiguousarray(pts, dtype="<f4")
        fields = [T["sensor_msgs/msg/PointField"](name=n, offset=4 * k, datatype=7, count=1)
                  for k, n in enumerate("xyz")]
        return T["sensor_msgs/msg/PointCloud2"](
            header=self.header(t_ns, frame), height=1, width=len(data), fields=fields,
            is_bigendian=False, point_step=12, row_step=12 * len(data),
            data=np.frombuffer(data.tobytes(), dtype=np.uint8), is_dense=True)


class _Clock:
    """Receive times within one epoch: 1 us apart, in the order the messages arrive."""

    def __init__(self, t0_ns: int) -> None:
        self.t_ns = t0_ns

    def __call__(self) -> int:
        self.t_ns += 1_000
        return self.t_ns


def _tf_static(wr: _Writer, hw: HardwareConfig, t_ns: int) -> Any:
    from scipy.spatial.transform import Rotation

    T = wr.T
    out = []
    for name, r in hw.robots.items():
        mounts = [(getattr(r, k).frame_id or f"{name}_{k}", getattr(r, k).T_base_sensor)
                  for k in ("lidar", "camera") if getattr(r, k) is not None]
        for child, tf in mounts:
            M = tf.matrix()
            x, y, z, w = Rotation.from_matrix(M[:3, :3]).as_quat()
            out.append(T["geometry_msgs/msg/TransformStamped"](
                header=wr.header(t_ns, f"{name}/base_link"), child_frame_id=child,
                transform=T["geometry_msgs/msg/Transform"](
                    translation=T["geometry_msgs/msg/Vector3"](x=M[0, 3], y=M[1, 3], z=M[2, 3]),
                    rotation=T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w))))
    return T["tf2_msgs/msg/TFMessage"](transforms=out)


def write_hardware_recording(path: Path, epochs: list[MissionEpoch], hw: HardwareConfig,
                             work: Path) -> Path:
    """The merged MCAP of ``epochs`` (simulated epoch ``k`` at ``T0_NS + k * EPOCH_NS``,
    received ``RECEIVE_NS`` later); ``work`` holds the per-computer files."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = _typestore()
    uwb = McapRecorder(work / "uwb.mcap", max_range_m=hw.uwb.max_range_m)
    robots_dir = work / "robots"
    attitude: dict[str, np.ndarray] = {}
    with Writer(robots_dir, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        wr = _Writer(w, ts)
        wr.put("/tf_static", "tf2_msgs/msg/TFMessage", _tf_static(wr, hw, T0_NS), T0_NS)
        for k, ep in enumerate(epochs):
            t_meas = T0_NS + k * EPOCH_NS
            _epoch(wr, uwb, hw, ep, t_meas, _Clock(t_meas + RECEIVE_NS), attitude)
    uwb.close()
    mcaps = sorted(robots_dir.glob("*.mcap"))
    merge_mcaps([work / "uwb.mcap", *mcaps], path)
    return path


def _epoch(wr: _Writer, uwb: McapRecorder, hw: HardwareConfig, ep: MissionEpoch,
           t_meas: int, rx: _Clock, attitude: dict[str, np.ndarray]) -> None:
    loc = ep.localization
    for r in loc.ranges:          # the UWB driver's recorder: header = log = receive time
        t = rx()
        uwb.write_range(RangeSample(node=r.a, peer=r.b, distance_m=float(r.range_m),
                                    t_receive_ns=t))
    for rid, v in loc.vio.items():
        rc = hw.robots[rid]
        assert rc.odometry is not None
        T_bs = rc.odometry.T_base_sensor.matrix()
        p_b, q_b = np.asarray(v.position_xyz, float), np.asarray(v.orientation_wxyz, float)
        T_wb = np.eye(4)
        T_wb[:3, :3], T_wb[:3, 3] = wxyz_to_matrix(q_b), p_b
        T_ws = T_wb @ T_bs                                   # what the estimator reports
        from scipy.spatial.transform import Rotation

        x, y, z, w = Rotation.from_matrix(T_ws[:3, :3]).as_quat()
        raw = wr.odometry(t_meas, f"{rid}/odom", f"{rid}/vio_sensor", T_ws[:3, 3],
                          np.array([w, x, y, z]))
        wr.put(rc.odometry.topic, "nav_msgs/msg/Odometry", raw, rx())
        if rc.odometry.T_base_sensor.matrix().tolist() != np.eye(4).tolist():
            got = wr.decode(raw, "nav_msgs/msg/Odometry").pose.pose   # the relay's input
            p, q = base_pose_from_sensor_pose(
                T_bs, np.array([got.position.x, got.position.y, got.position.z]),
                np.array([got.orientation.w, got.orientation.x, got.orientation.y,
                          got.orientation.z]))
            attitude[rid] = q
            wr.put(f"/{rid}/odom", "nav_msgs/msg/Odometry",
                   wr.odometry(t_meas, f"{rid}/odom", f"{rid}/base_link", p, q), rx())
    for m, h in loc.rangefinder_m.items():
        rf = hw.robots[m].rangefinder
        assert rf is not None
        T_bs = rf.T_base_sensor.matrix()
        q = attitude.get(m)
        if h is None:
            r = math.nan
        else:   # the reading that gives the simulated height over a horizontal surface
            h0 = base_height_m(0.0, T_bs, q)                 # the height is affine in r
            r = (h - h0) / (base_height_m(1.0, T_bs, q) - h0)
        raw = wr.range(t_meas, f"{m}_rangefinder", r, 0.0, 12.0)
        wr.put(rf.topic, "sensor_msgs/msg/Range", raw, rx())
        got = wr.decode(raw, "sensor_msgs/msg/Range")
        wr.put(f"/{m}/rangefinder", "sensor_msgs/msg/Range",
               wr.range(t_meas, f"{m}/base_link", relayed_range_m(got, T_bs, q), 0.0,
                        12.0 + float(np.linalg.norm(T_bs[:3, 3]))), rx())
    for scan in loc.lidar:
        lc = hw.robots[scan.ugv].lidar
        assert lc is not None
        T_bl = lc.T_base_sensor.matrix()
        pts_l = transform_points(np.linalg.inv(T_bl), np.asarray(scan.points_xyz, float))
        raw = custom_msg_cdr(t_meas, lc.frame_id or "", t_meas, pts_l)
        wr.put_cdr(lc.topic, "livox_interfaces/msg/CustomMsg", raw, rx())
        wr.put(f"/{scan.ugv}/lidar/points", "sensor_msgs/msg/PointCloud2",   # the relay's
               wr.cloud(t_meas, f"{scan.ugv}/base_link",
                        transform_points(T_bl, custom_msg_points(raw))), rx())
    for f in ep.depth:
        cam = hw.robots[f.mav].camera
        assert cam is not None
        frame = cam.frame_id or ""
        h, wd = f.depth_m.shape
        mm = np.round(np.nan_to_num(np.asarray(f.depth_m, float)) / cam.depth_scale_m)
        img = np.ascontiguousarray(np.clip(mm, 0, 65535).astype("<u2"))
        T = wr.T
        info = T["sensor_msgs/msg/CameraInfo"](
            header=wr.header(t_meas, frame), height=h, width=wd, distortion_model="plumb_bob",
            d=np.zeros(5), k=np.array([f.fx, 0.0, f.cx, 0.0, f.fy, f.cy, 0.0, 0.0, 1.0]),
            r=np.eye(3).reshape(-1),
            p=np.array([f.fx, 0.0, f.cx, 0.0, 0.0, f.fy, f.cy, 0.0, 0.0, 0.0, 1.0, 0.0]),
            binning_x=0, binning_y=0,
            roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0,
                                                      width=0, do_rectify=False))
        wr.put(cam.info_topic, "sensor_msgs/msg/CameraInfo", info, rx())
        image = T["sensor_msgs/msg/Image"](
            header=wr.header(t_meas, frame), height=h, width=wd, encoding="16UC1",
            is_bigendian=0, step=2 * wd, data=np.frombuffer(img.tobytes(), dtype=np.uint8))
        wr.put(cam.image_topic, "sensor_msgs/msg/Image", image, rx())
