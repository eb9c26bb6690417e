"""The recording source reads every sensor the mission uses: PointCloud2 lidar and depth
images (16UC1 / 32FC1 with CameraInfo), decoded back to what was written."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from covis.errors import InputError
from covis.io.bag import BagReader
from covis.io.localize_config import load_run_config
from covis.io.recording import RecordingSource

PATTERN = "/uwb/tof/n_{a}/n_{b}/distance"
POS = {"u1": (0.0, 0.0), "s2": (4.0, 0.0), "s3": (1.0, 3.0), "m4": (5.0, 4.0)}
T0 = 1_700_000_000_000_000_000
K = (300.0, 0.0, 52.5, 0.0, 310.0, 29.5, 0.0, 0.0, 1.0)


def _cloud(ts, pts: np.ndarray, dtype: str, *, big: bool = False, pad: int = 4,
           drop_z: bool = False):  # type: ignore[no-untyped-def]
    T = ts.types
    item = np.dtype(dtype).itemsize
    step = 3 * item + pad
    names = ["x", "y"] if drop_z else ["x", "y", "z"]
    fields = [T["sensor_msgs/msg/PointField"](name=n, offset=k * item,
                                              datatype=7 if dtype == "f4" else 8, count=1)
              for k, n in enumerate(names)]
    order = ">" if big else "<"
    rec = np.zeros(len(pts), dtype=np.dtype({"names": ["x", "y", "z"],
                                             "formats": [order + dtype] * 3,
                                             "offsets": [0, item, 2 * item],
                                             "itemsize": step}))
    rec["x"], rec["y"], rec["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
    data = np.frombuffer(rec.tobytes(), dtype=np.uint8)
    return T["sensor_msgs/msg/PointCloud2"](
        header=_hdr(ts, 0), height=1, width=len(pts), fields=fields, is_bigendian=big,
        point_step=step, row_step=step * len(pts), data=data, is_dense=True)


def _hdr(ts, t: int):  # type: ignore[no-untyped-def]
    T = ts.types
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
        sec=t // 10**9, nanosec=t % 10**9), frame_id="")


def _image(ts, img: np.ndarray, encoding: str, pad: int = 6):  # type: ignore[no-untyped-def]
    h, w = img.shape
    raw = img.astype("<u2" if encoding == "16UC1" else "<f4")
    row = raw.itemsize * w
    buf = np.zeros((h, row + pad), dtype=np.uint8)
    buf[:, :row] = np.frombuffer(raw.tobytes(), dtype=np.uint8).reshape(h, row)
    return ts.types["sensor_msgs/msg/Image"](header=_hdr(ts, 0), height=h, width=w,
                                             encoding=encoding, is_bigendian=0,
                                             step=row + pad, data=buf.reshape(-1))


def _camera_info(ts):  # type: ignore[no-untyped-def]
    T = ts.types
    return T["sensor_msgs/msg/CameraInfo"](
        header=_hdr(ts, 0), height=6, width=8, distortion_model="plumb_bob",
        d=np.zeros(5), k=np.array(K), r=np.eye(3).reshape(-1), p=np.zeros(12),
        binning_x=0, binning_y=0,
        roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                  do_rectify=False))


def _write(path: Path, pts32: np.ndarray, pts64: np.ndarray, mm: np.ndarray,
           metres: np.ndarray) -> Path:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    conns: dict[str, object] = {}
    names = sorted(POS)
    with Writer(path, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        def put(topic: str, typ: str, t: int, msg: object) -> None:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=ts)
            w.write(conns[topic], t, ts.serialize_cdr(msg, typ))  # type: ignore[arg-type]

        for k in range(10):
            t = T0 + k * 100_000_000 + 1_000_000
            for i, a in enumerate(names):
                for b in names[i + 1:]:
                    put(PATTERN.format(a=a, b=b), "sensor_msgs/msg/Range", t, ts.types[
                        "sensor_msgs/msg/Range"](header=_hdr(ts, t), radiation_type=2,
                                                 field_of_view=0.0, min_range=0.0,
                                                 max_range=100.0,
                                                 range=math.dist(POS[a], POS[b])))
            if k == 2:   # a depth image before any CameraInfo: not usable yet
                put("/m4/depth", "sensor_msgs/msg/Image", t + 10, _image(ts, mm, "16UC1"))
            if k == 3:
                put("/u1/points", "sensor_msgs/msg/PointCloud2", t + 20,
                    _cloud(ts, pts32, "f4"))
                put("/m4/camera_info", "sensor_msgs/msg/CameraInfo", t + 30, _camera_info(ts))
                put("/m4/depth", "sensor_msgs/msg/Image", t + 40, _image(ts, mm, "16UC1"))
            if k == 5:
                put("/u1/points", "sensor_msgs/msg/PointCloud2", t + 20,
                    _cloud(ts, pts64, "f8", big=True, pad=0))
                put("/m4/depth", "sensor_msgs/msg/Image", t + 40, _image(ts, metres, "32FC1"))
            if k == 7:   # no z field: counted, not fatal
                put("/u1/points", "sensor_msgs/msg/PointCloud2", t + 20,
                    _cloud(ts, pts32, "f4", drop_z=True))
    return path


def _config(tmp: Path, **node_over: dict[str, object]) -> Path:
    nodes: dict[str, dict[str, object]] = {
        "u1": {"role": "ugv", "lidar": "/u1/points"}, "s2": {}, "s3": {},
        "m4": {"role": "mav", "depth": "/m4/depth", "camera_info": "/m4/camera_info"}}
    nodes.update(node_over)
    cfg = {"ranges": {"topic_pattern": PATTERN}, "nodes": nodes, "origin": "u1", "axis": "s2",
           "localizer": {"bias": {"mode": "none"}}}
    p = tmp / "cfg.yaml"
    p.write_text(yaml.safe_dump(cfg))
    return p


def test_lidar_and_depth_decoded_back_to_what_was_written(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    pts32 = rng.uniform(-5, 5, (40, 3)).astype(np.float32).astype(np.float64)
    pts64 = rng.uniform(-5, 5, (30, 3))
    pts64[4] = np.nan                                  # a non-finite point is dropped
    mm = rng.integers(0, 9000, (6, 8)).astype(np.uint16)
    metres = rng.uniform(0.2, 7.0, (6, 8)).astype(np.float32)
    metres[1, 2] = np.nan                              # no return
    bag = _write(tmp_path / "bag", pts32, pts64, mm, metres)
    cfg = load_run_config(_config(tmp_path))
    with BagReader(bag) as reader:
        src = RecordingSource(reader, cfg, source=str(bag))
        epochs = list(src.epochs())
    scans = [(e.t_s, s) for e in epochs for s in e.localization.lidar]
    frames = [(e.t_s, f) for e in epochs for f in e.depth]
    assert len(scans) == 2 and len(frames) == 2
    assert all(s.ugv == "u1" for _, s in scans) and all(f.mav == "m4" for _, f in frames)
    np.testing.assert_array_equal(scans[0][1].points_xyz, pts32)
    np.testing.assert_array_equal(scans[1][1].points_xyz, np.delete(pts64, 4, axis=0))
    np.testing.assert_allclose(frames[0][1].depth_m, mm * 1e-3, rtol=0, atol=1e-15)
    expect = np.nan_to_num(metres.astype(np.float64), nan=0.0)
    np.testing.assert_array_equal(frames[1][1].depth_m, expect)
    f = frames[0][1]
    assert (f.fx, f.fy, f.cx, f.cy) == (300.0, 310.0, 52.5, 29.5)
    # each message lands in the epoch of its bag time (epoch k ends at t0 + (k + 1) 0.1 s)
    t_first = (T0 + 1_000_000) * 1e-9
    assert scans[0][0] == pytest.approx(t_first + 0.4, abs=1e-6)
    assert frames[1][0] == pytest.approx(t_first + 0.6, abs=1e-6)
    assert src.rejected["depth_before_camera_info"] == 1
    assert src.rejected["lidar_invalid"] == 1


def test_sensor_topics_must_fit_the_role(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="role ugv"):
        load_run_config(_config(tmp_path, s2={"lidar": "/s2/points"}))
    with pytest.raises(InputError, match="role mav"):
        load_run_config(_config(tmp_path, s3={"depth": "/d", "camera_info": "/c"}))
    with pytest.raises(InputError, match="go together"):
        load_run_config(_config(tmp_path, m4={"role": "mav", "depth": "/m4/depth"}))
