"""Recording driver output as a rosbag2-compatible MCAP (``covis localize`` and rosbags read it).

- ``sensor_msgs/msg/Range`` on ``/uwb/tof/n_{node}/n_{peer}/distance``: header stamp = log
  time = receive time; ``frame_id`` ``n_{node}``; ``radiation_type`` 0 (Range has no radio
  constant; the TIERS recordings and the covis bus both write 0); ``min_range`` 0,
  ``max_range`` as configured.
- ``nav_msgs/msg/Odometry`` for a vehicle's odometry (PX4 driver), in the team's ENU frame.

The file is written under a temporary name and moved into place by :meth:`close`, so a reader
never sees a half-written MCAP; the drivers ``close`` it on every way out (Ctrl-C, SIGTERM,
an error), so what was recorded is kept; ``abort`` drops it.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from covis.drivers.uwb.driver import RangeSample
from covis.io.atomic import temp_beside
from covis.io.mcap_writer import McapRunWriter, _header_ns, _pose

__all__ = ["RANGE_RADIATION_TYPE_UWB", "McapRecorder", "merge_mcaps"]

RANGE_RADIATION_TYPE_UWB = 0
_RECORDED_TYPES = ("sensor_msgs/msg/Range", "nav_msgs/msg/Odometry")


class McapRecorder(McapRunWriter):
    """Streaming MCAP writer of ranges and odometry (ROS 2 Humble definitions, CDR).

    The run writer (:class:`covis.io.mcap_writer.McapRunWriter`) with the two message types
    the drivers record registered beside its own: the temporary file, the per-topic
    sequence numbers, ``close`` (atomic move into place) and ``abort`` are the writer's.
    """

    def __init__(self, path: Path, *, max_range_m: float = 100.0) -> None:
        from rosbags.typesys import Stores, get_typestore

        super().__init__(path)
        self.max_range_m = float(max_range_m)
        store = get_typestore(Stores.ROS2_HUMBLE)
        for name in _RECORDED_TYPES:
            self._schemas[name] = self._writer.register_msgdef(
                name, store.generate_msgdef(name, ros_version=2)[0])

    def write_range(self, sample: RangeSample) -> None:
        self._write_ns(sample.topic, "sensor_msgs/msg/Range", sample.t_receive_ns, {
            "header": _header_ns(sample.t_receive_ns, f"n_{sample.node}"),
            "radiation_type": RANGE_RADIATION_TYPE_UWB,
            "field_of_view": 0.0,
            "min_range": 0.0,
            "max_range": self.max_range_m,
            "range": float(sample.distance_m),
        })

    def write_odometry(
        self, topic: str, t_ns: int, *, frame_id: str, child_frame_id: str,
        position_xyz: np.ndarray, orientation_wxyz: np.ndarray,
        velocity_xyz: np.ndarray | None = None,
    ) -> None:
        v = (np.zeros(3) if velocity_xyz is None
             else np.nan_to_num(np.asarray(velocity_xyz, dtype=np.float64).reshape(3)))
        cov = [0.0] * 36
        self._write_ns(topic, "nav_msgs/msg/Odometry", t_ns, {
            "header": _header_ns(t_ns, frame_id),
            "child_frame_id": child_frame_id,
            "pose": {"pose": _pose(position_xyz, orientation_wxyz), "covariance": cov},
            "twist": {"twist": {
                "linear": {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])},
                "angular": {"x": 0.0, "y": 0.0, "z": 0.0}},
                "covariance": cov},
        })


def _keyed(it: Any, k: int) -> Any:
    """(log_time, input index, schema, channel, message) per message of one input."""
    for schema, channel, msg in it:
        yield msg.log_time, k, schema, channel, msg


def merge_mcaps(inputs: list[Path], output: Path) -> dict[str, int]:
    """One MCAP of several (one per module / per robot computer), messages in log-time order.

    Schemas and channels are copied as they are (any message type); a topic recorded in two
    inputs must carry the same type.  Receive-time stamps from different computers are only
    comparable when their clocks are synchronised (chrony / PTP).  Returns messages per topic.
    """
    import heapq

    from mcap.reader import make_reader
    from mcap.writer import Writer

    from covis.errors import InputError

    if not inputs:
        raise InputError("nothing to merge", field="inputs")
    handles = []
    try:
        streams: list[Any] = []
        for p in inputs:
            if Path(p).is_dir():
                raise InputError("is a folder, not an MCAP file", source=str(p))
            try:
                fh = Path(p).open("rb")
            except OSError as exc:
                raise InputError(f"cannot read: {exc.strerror or exc}", source=str(p)) from None
            handles.append(fh)
            try:
                reader = make_reader(fh)
                reader.get_summary()
            except Exception as exc:  # mcap raises several types for a bad file
                raise InputError(f"not a readable MCAP: {str(exc).strip() or type(exc).__name__}",
                                 source=str(p)) from None
            streams.append(_keyed(reader.iter_messages(), len(streams)))
        fd, tmp = temp_beside(Path(output))
        counts: dict[str, int] = {}
        try:
            with os.fdopen(fd, "wb") as out:
                w: Any = Writer(out)
                w.start(profile="ros2")
                schema_ids: dict[tuple[str, bytes], int] = {}
                channels: dict[str, tuple[int, str]] = {}
                for _, _k, schema, channel, msg in heapq.merge(*streams,
                                                               key=lambda x: (x[0], x[1])):
                    sname = schema.name if schema is not None else ""
                    if channel.topic not in channels:
                        key = (sname, schema.data if schema is not None else b"")
                        if key not in schema_ids:
                            schema_ids[key] = w.register_schema(
                                sname, schema.encoding if schema is not None else "", key[1])
                        cid = w.register_channel(channel.topic, channel.message_encoding,
                                                 schema_ids[key])
                        channels[channel.topic] = (cid, sname)
                    cid, known = channels[channel.topic]
                    if known != sname:
                        raise InputError(f"topic {channel.topic} is {known} in one input and "
                                         f"{sname} in another", field="inputs")
                    seq = counts.get(channel.topic, 0)
                    w.add_message(cid, msg.log_time, msg.data, msg.publish_time, sequence=seq)
                    counts[channel.topic] = seq + 1
                w.finish()
                out.flush()
                os.fsync(out.fileno())
            os.replace(tmp, output)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return counts
    finally:
        for fh in handles:
            fh.close()
