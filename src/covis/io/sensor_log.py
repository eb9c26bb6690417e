"""Record a mission's sensor messages as a rosbag2 (MCAP) recording, replayable as a source.

``write_sensor_log(path, epochs, team)`` writes every message of every
:class:`MissionEpoch` as the ROS 2 message a real team publishes: UWB ranges
(``sensor_msgs/Range`` on ``/uwb/tof/n_{a}/n_{b}/distance``), VIO (``nav_msgs/Odometry``
on ``/<id>/odom``), the range finder (``sensor_msgs/Range`` on ``/<id>/rangefinder``,
NaN = no reading), UGV lidar (``PointCloud2``, float64 x/y/z, ``/<id>/points``) and MAV
depth (``Image`` 32FC1 + ``CameraInfo`` on ``/<id>/depth/...``), each stamped in its
header with the measurement time in integer nanoseconds, and one epoch marker
(``std_msgs/Header`` on ``/covis/epoch``) after each epoch.  ``sensor_log_config`` is the
localize config that reads it back with :class:`covis.io.recording.RecordingSource`.
Truth is not recorded.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from covis.mission import MissionEpoch, TeamSpec
from covis.stamps import stamp_ns

__all__ = ["EPOCH_TOPIC", "RANGE_PATTERN", "sensor_log_config", "write_sensor_log"]

EPOCH_TOPIC = "/covis/epoch"
RANGE_PATTERN = "/uwb/tof/n_{a}/n_{b}/distance"


def _ns(msg: Any) -> int:
    """A message's stamp in integer ns (its ``t_ns``, else its ``t_s`` rounded)."""
    return stamp_ns(msg.t_ns, msg.t_s)


def sensor_log_config(team: TeamSpec) -> dict[str, Any]:
    """The localize config (as a mapping) of a recording made by ``write_sensor_log``."""
    nodes: dict[str, dict[str, Any]] = {}
    for u in team.ugv_ids:
        nodes[u] = {"role": "ugv", "vio": f"/{u}/odom", "lidar": f"/{u}/points"}
    for m in team.mav_ids:
        nodes[m] = {"role": "mav", "vio": f"/{m}/odom", "rangefinder": f"/{m}/rangefinder",
                    "depth": f"/{m}/depth/image", "camera_info": f"/{m}/depth/camera_info"}
    for s in team.static_nodes:
        nodes[s] = {"role": "static"}
    return {"ranges": {"topic_pattern": RANGE_PATTERN, "stamp": "header",
                       "max_range_m": 1e3, "duplicate_window_s": 0.0},
            "nodes": nodes, "origin": team.origin, "axis": team.axis,
            "epoch_topic": EPOCH_TOPIC}


def write_sensor_log(path: Path, epochs: Iterable[MissionEpoch], team: TeamSpec) -> Path:
    """Write the epochs' messages to a rosbag2 directory with MCAP storage at ``path``."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    conns: dict[str, Any] = {}
    rangefinder = set(team.mav_ids)

    def hdr(t_ns: int, frame: str = "") -> Any:
        return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
            sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000), frame_id=frame)

    def rng_msg(t_ns: int, value: float, kind: int) -> Any:
        return T["sensor_msgs/msg/Range"](header=hdr(t_ns), radiation_type=kind,
                                          field_of_view=0.0, min_range=0.0,
                                          max_range=1e3, range=value)

    with Writer(Path(path), version=8, storage_plugin=StoragePlugin.MCAP) as w:
        log_ns = [0]

        def put(topic: str, typ: str, msg: Any, t_ns: int) -> None:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=ts)
            log_ns[0] = max(log_ns[0] + 1, t_ns)   # strictly increasing: order is kept
            w.write(conns[topic], log_ns[0], ts.serialize_cdr(msg, typ))

        # every sensor topic of the team is declared, even if it never publishes
        kinds = {"vio": "nav_msgs/msg/Odometry", "rangefinder": "sensor_msgs/msg/Range",
                 "lidar": "sensor_msgs/msg/PointCloud2", "depth": "sensor_msgs/msg/Image",
                 "camera_info": "sensor_msgs/msg/CameraInfo"}
        conns[EPOCH_TOPIC] = w.add_connection(EPOCH_TOPIC, "std_msgs/msg/Header", typestore=ts)
        for node in sensor_log_config(team)["nodes"].values():
            for kind, typ in kinds.items():
                if kind in node:
                    conns[node[kind]] = w.add_connection(node[kind], typ, typestore=ts)

        for ep in epochs:
            loc = ep.localization
            t_ep = ep.stamp_ns
            for r in loc.ranges:
                put(RANGE_PATTERN.format(a=r.a, b=r.b), "sensor_msgs/msg/Range",
                    rng_msg(_ns(r), float(r.range_m), 2), t_ep)
            for rid, v in loc.vio.items():
                p, q = np.asarray(v.position_xyz, float), np.asarray(v.orientation_wxyz, float)
                pose = T["geometry_msgs/msg/Pose"](
                    position=T["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
                    orientation=T["geometry_msgs/msg/Quaternion"](x=q[1], y=q[2], z=q[3],
                                                                  w=q[0]))
                odom = T["nav_msgs/msg/Odometry"](
                    header=hdr(_ns(v), f"{rid}/odom"), child_frame_id=rid,
                    pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose,
                                                                   covariance=np.zeros(36)),
                    twist=T["geometry_msgs/msg/TwistWithCovariance"](
                        twist=T["geometry_msgs/msg/Twist"](
                            linear=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                            angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)),
                        covariance=np.zeros(36)))
                put(f"/{rid}/odom", "nav_msgs/msg/Odometry", odom, t_ep)
            for m, h in loc.rangefinder_m.items():
                if m in rangefinder:
                    put(f"/{m}/rangefinder", "sensor_msgs/msg/Range",
                        rng_msg(t_ep, float("nan") if h is None else float(h), 1), t_ep)
            for scan in loc.lidar:
                pts = np.ascontiguousarray(np.asarray(scan.points_xyz, dtype="<f8"))
                fields = [T["sensor_msgs/msg/PointField"](name=n, offset=8 * k, datatype=8,
                                                          count=1)
                          for k, n in enumerate("xyz")]
                cloud = T["sensor_msgs/msg/PointCloud2"](
                    header=hdr(_ns(scan), scan.ugv), height=1, width=len(pts),
                    fields=fields, is_bigendian=False, point_step=24, row_step=24 * len(pts),
                    data=np.frombuffer(pts.tobytes(), dtype=np.uint8), is_dense=True)
                put(f"/{scan.ugv}/points", "sensor_msgs/msg/PointCloud2", cloud, t_ep)
            for f in ep.depth:
                img = np.ascontiguousarray(np.asarray(f.depth_m, dtype="<f4"))
                h, wd = img.shape
                info = T["sensor_msgs/msg/CameraInfo"](
                    header=hdr(_ns(f), f"{f.mav}/camera"), height=h, width=wd,
                    distortion_model="plumb_bob", d=np.zeros(5),
                    k=np.array([f.fx, 0.0, f.cx, 0.0, f.fy, f.cy, 0.0, 0.0, 1.0]),
                    r=np.eye(3).reshape(-1), p=np.zeros(12), binning_x=0, binning_y=0,
                    roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0,
                                                              height=0, width=0,
                                                              do_rectify=False))
                put(f"/{f.mav}/depth/camera_info", "sensor_msgs/msg/CameraInfo", info, t_ep)
                image = T["sensor_msgs/msg/Image"](
                    header=hdr(_ns(f), f"{f.mav}/camera"), height=h, width=wd,
                    encoding="32FC1", is_bigendian=0, step=4 * wd,
                    data=np.frombuffer(img.tobytes(), dtype=np.uint8))
                put(f"/{f.mav}/depth/image", "sensor_msgs/msg/Image", image, t_ep)
            put(EPOCH_TOPIC, "std_msgs/msg/Header", hdr(t_ep, "epoch"), t_ep)
    return Path(path)
