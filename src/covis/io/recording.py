"""A rosbag2 / MCAP recording as a message source for :class:`covis.mission.Mission`.

Reads the topics the ``covis localize`` config names: UWB ranges (``sensor_msgs/Range``,
one topic per pair), odometry/VIO (``nav_msgs/Odometry`` or ``PoseStamped``), the
downward range finder (``sensor_msgs/Range``), UGV lidar (``PointCloud2``) and MAV depth
images (``Image`` 16UC1/32FC1 with ``CameraInfo``), and groups them into epochs of
``epoch_s`` on the recording clock.  Message stamps stay integer nanoseconds; the epoch
boundaries are still accumulated in float seconds (``t0 + epoch_s + epoch_s + ...``) as
the replay always did, which keeps every result of existing recordings identical (an
exact integer grid moves messages that sit within a microsecond of a boundary to the
neighbouring epoch).  Ground-truth topics are read into ``truth`` beside the stream (for
the evaluation); they never enter a ``MissionEpoch``.
"""

from __future__ import annotations

import logging
import math
import re
from collections import Counter, defaultdict
from collections.abc import Callable, Iterator
from dataclasses import replace

import numpy as np

from covis.errors import InputError
from covis.graph import RangeMeasurement
from covis.io.bag import BagReader
from covis.io.localize_config import LocalizeRunConfig
from covis.io.ros_msgs import (
    camera_intrinsics,
    depth_image_m,
    pointcloud2_xyz,
    pose_of,
    stamp_ns_of,
)
from covis.localization import LidarScan, LocalizationEpoch, VioSample
from covis.mission import DepthFrame, MissionEpoch, MissionOutput
from covis.rotations import wxyz_to_yaw

__all__ = ["RecordingSource"]

log = logging.getLogger(__name__)


class RecordingSource:
    """Epochs of a recording (a :class:`covis.mission.MessageSource`; ignores commands).

    Construction checks the topics against the config (``InputError`` naming the bag and
    the field); ``nodes`` are the configured nodes that appear in a range topic,
    ``missing_nodes`` the others.  While ``epochs()`` runs, ``rejected`` counts the
    messages dropped before the mission (undecodable, out of order, duplicates) and
    ``truth`` collects node -> [(t_ns, [x, y, z, cos yaw, sin yaw])] (bag stamps, integer ns).
    """

    def __init__(self, reader: BagReader, cfg: LocalizeRunConfig, *, source: str,
                 max_duration_s: float | None = None,
                 progress: Callable[[float], None] | None = None) -> None:
        self._reader, self._cfg, self._progress = reader, cfg, progress
        self._max_duration_s = max_duration_s
        info = reader.info
        if info.message_count == 0:
            raise InputError("the bag holds no messages", source=source)
        self._source = source

        def lacks(field: str, value: str, problem: str) -> InputError:
            """A config field the bag does not have: the config file and field named
            (the bag when the config was built in code), the bag as what was checked."""
            return self._config_error(field, f"{value!r}: {problem}")

        rx = _pattern_regex(cfg.ranges.topic_pattern)
        self._range_topics: dict[str, tuple[str, str]] = {}
        unmatched: list[str] = []
        for topic, typ in info.topics.items():
            m = rx.match(topic)
            if m and typ == "sensor_msgs/msg/Range":
                self._range_topics[topic] = (m["a"], m["b"])
            elif typ == "sensor_msgs/msg/Range" or m:
                unmatched.append(topic)
        pattern = cfg.ranges.topic_pattern
        if unmatched and cfg.ranges.unmatched_topics == "error":
            raise lacks("ranges.topic_pattern", pattern,
                        f"range topic {unmatched[0]!r} of the bag {source} does not match it "
                        "(or is not sensor_msgs/msg/Range)")
        if not self._range_topics:
            raise lacks("ranges.topic_pattern", pattern,
                        f"matches no sensor_msgs/msg/Range topic of the bag {source}")
        seen_nodes = {n for ab in self._range_topics.values() for n in ab}
        missing = [n for n in cfg.nodes if n not in seen_nodes]
        for name in ("origin", "axis"):
            if getattr(cfg, name) in missing:
                raise lacks(name, getattr(cfg, name),
                            f"the node never appears in a range topic of the bag {source}")
        truth_topics = {n: c.truth for n, c in cfg.nodes.items() if c.truth and n not in missing}
        for n, topic in truth_topics.items():
            if topic not in info.topics:
                raise lacks(f"nodes.{n}.truth", topic, f"not a topic of the bag {source}")
        self._truth_by_topic = {topic: n for n, topic in truth_topics.items()}
        if cfg.epoch_topic is not None and cfg.epoch_topic not in info.topics:
            raise lacks("epoch_topic", cfg.epoch_topic, f"not a topic of the bag {source}")
        if cfg.localizer_inputs is not None and cfg.localizer_inputs not in info.topics:
            raise lacks("localizer_inputs", cfg.localizer_inputs,
                        f"not a topic of the bag {source}")
        # topic -> (node, "vio" | "rangefinder" | "lidar" | "depth" | "camera_info")
        self._sensor_topics: dict[str, tuple[str, str]] = {}
        for n, c in cfg.nodes.items():
            for kind in ("vio", "rangefinder", "lidar", "depth", "camera_info"):
                topic = getattr(c, kind)
                if topic and n not in missing:
                    if topic not in info.topics:
                        raise lacks(f"nodes.{n}.{kind}", topic,
                                    f"not a topic of the bag {source}")
                    self._sensor_topics[topic] = (n, kind)
        for n in missing:
            log.warning("node %s is in the config but never appears in a range topic", n)
        self.missing_nodes = missing
        self.nodes = [n for n in cfg.nodes if n not in missing]
        self.start_ns, self.end_ns = int(info.start_ns), int(info.end_ns)
        self.rejected: Counter[str] = Counter()
        self.truth: dict[str, list[tuple[int, np.ndarray]]] = defaultdict(list)

    def _config_error(self, field: str, message: str) -> InputError:
        """``CONFIG.yaml: field: message`` (``BAG: field: ...`` for a config built in code)."""
        return InputError(message, source=self._cfg.source_path or self._source, field=field)

    @property
    def t0_s(self) -> float:
        return self.start_ns * 1e-9

    def act(self, output: MissionOutput) -> None:
        """A recording does not move: the commands are not acted on."""

    def epochs(self) -> Iterator[MissionEpoch]:
        cfg = self._cfg
        t0_ns = self.start_ns
        span_s = max((self.end_ns - self.start_ns) * 1e-9, 1e-9)
        epoch_ns = round(cfg.epoch_s * 1e9)       # the epochs' clock: integer ns
        epoch_end = t0_ns + epoch_ns
        pending: list[RangeMeasurement] = []
        vio_new: dict[str, VioSample] = {}
        rf_new: dict[str, float | None] = {}
        scans: list[LidarScan] = []
        frames: list[DepthFrame] = []
        intrinsics: dict[str, tuple[float, float, float, float]] = {}
        last_pair: dict[tuple[str, str], tuple[int, float, str]] = {}
        last_stamp: dict[str, int] = {}
        header_first: tuple[float, float] | None = None   # (header t, bag t), first dropped
        n_header_unusable = accepted = 0
        latency_ns = round(cfg.ranges.max_latency_s * 1e9)   # a late range's allowance
        mav_ids = [n for n in self.nodes
                   if cfg.nodes[n].role == "mav" and cfg.nodes[n].rangefinder]
        rejected, truth = self.rejected, self.truth

        given = _GivenInputs()   # a recorded mission's localizer inputs (localizer_inputs)

        def epoch(end_ns: int) -> MissionEpoch:
            rf = {m: rf_new.get(m) for m in mav_ids}   # None: no reading this epoch (dropout)
            loc = LocalizationEpoch(t_s=end_ns / 1e9, ranges=given.ranges(pending),
                                    vio=dict(vio_new), rangefinder_m=rf,
                                    lidar=given.scans(scans), t_ns=end_ns)
            out = MissionEpoch(localization=loc, depth=tuple(frames), t_ns=end_ns,
                               localizer_yaw_offsets_rad=dict(given.yaw_offsets_rad))
            given.clear()
            pending.clear()
            vio_new.clear()
            rf_new.clear()
            scans.clear()
            frames.clear()
            return out

        topics = set(self._range_topics) | set(self._truth_by_topic) | set(self._sensor_topics)
        markers = cfg.epoch_topic
        if markers is not None:
            topics.add(markers)
        if cfg.localizer_inputs is not None:
            topics.add(cfg.localizer_inputs)
        for bm in self._reader.messages(topics):
            t_bag_ns, t_bag = bm.t_ns, bm.t_ns * 1e-9
            if (self._max_duration_s is not None
                    and (t_bag_ns - t0_ns) * 1e-9 > self._max_duration_s):
                break
            if markers is not None:
                # marker mode: the header stamps are the times (int ns / 1e9 is exact)
                if bm.topic == markers:    # a std_msgs/Header: its own stamp
                    st = getattr(bm.msg, "stamp", None)
                    stamp_ns = (None if st is None
                                else int(st.sec) * 1_000_000_000 + int(st.nanosec))
                else:
                    stamp_ns = stamp_ns_of(bm.msg) if bm.msg is not None else None
                if stamp_ns is not None:
                    t_bag_ns, t_bag = stamp_ns, stamp_ns / 1e9
                if bm.topic == markers:
                    if stamp_ns is not None:
                        yield epoch(stamp_ns)
                        if self._progress is not None:
                            self._progress(min((bm.t_ns - t0_ns) * 1e-9 / span_s, 1.0))
                    continue
            while markers is None and t_bag_ns >= epoch_end:
                yield epoch(epoch_end)
                epoch_end += epoch_ns
                if self._progress is not None:
                    self._progress(min((epoch_end - t0_ns) * 1e-9 / span_s, 1.0))
            if bm.msg is None:
                rejected["undecodable"] += 1
                continue
            if bm.topic == cfg.localizer_inputs:
                given.read(bm.msg)
                continue
            if bm.topic in self._truth_by_topic:
                p = _position(bm.msg)
                if p is not None and np.all(np.isfinite(p[:3])):
                    truth[self._truth_by_topic[bm.topic]].append((t_bag_ns, p))
                continue
            if bm.topic in self._sensor_topics:
                node, kind = self._sensor_topics[bm.topic]
                if kind == "rangefinder":
                    rf_new[node] = _rangefinder_m(bm.msg)
                    continue
                if kind in ("lidar", "depth", "camera_info"):
                    try:
                        where = f"{self._source}: {bm.topic}"
                        if kind == "lidar":
                            scans.append(LidarScan(ugv=node, t_s=t_bag, t_ns=t_bag_ns,
                                                   visible_mavs=(),
                                                   points_xyz=pointcloud2_xyz(bm.msg,
                                                                              source=where)))
                        elif kind == "camera_info":
                            intrinsics[node] = camera_intrinsics(bm.msg, source=where)
                        elif node not in intrinsics:
                            rejected["depth_before_camera_info"] += 1
                        else:
                            fx, fy, cx, cy = intrinsics[node]
                            frames.append(DepthFrame(mav=node, t_s=t_bag, t_ns=t_bag_ns,
                                                     fx=fx, fy=fy,
                                                     cx=cx, cy=cy, depth_m=depth_image_m(
                                                         bm.msg, source=where)))
                    except InputError as exc:
                        log.warning("%s", exc)
                        rejected[f"{kind}_invalid"] += 1
                    continue
                pose = pose_of(bm.msg)
                if pose is None or not (np.all(np.isfinite(pose[0]))
                                        and np.all(np.isfinite(pose[1]))):
                    rejected["vio_invalid"] += 1
                    continue
                vio_new[node] = VioSample(t_bag, pose[0], pose[1], t_ns=t_bag_ns)
                continue
            a, b = self._range_topics[bm.topic]
            stamp = stamp_ns_of(bm.msg)
            r = float(getattr(bm.msg, "range", math.nan))
            t_meas_ns = bm.t_ns if cfg.ranges.stamp == "bag" or stamp is None else stamp
            t_meas = t_bag if markers is not None else t_meas_ns * 1e-9
            if markers is not None:
                t_meas_ns = t_bag_ns
            if stamp is not None:
                if stamp < last_stamp.get(bm.topic, -1):
                    rejected["out_of_order"] += 1
                    continue
                if stamp == last_stamp.get(bm.topic):
                    rejected["duplicate"] += 1
                    continue
                last_stamp[bm.topic] = stamp
                pair = (min(a, b), max(a, b))
                prev = last_pair.get(pair)
                # the same two-way ranging result published on both n_a/n_b and n_b/n_a
                if (prev is not None and prev[2] != bm.topic and prev[1] == r
                        and abs(prev[0] - stamp) <= cfg.ranges.duplicate_window_s * 1e9):
                    rejected["duplicate"] += 1
                    continue
                last_pair[pair] = (stamp, r, bm.topic)
            if (markers is None and cfg.ranges.stamp == "header"
                    and t_meas_ns < epoch_end - epoch_ns - latency_ns):
                rejected["out_of_order"] += 1
                header_first = header_first or (t_meas_ns * 1e-9, t_bag)
                n_header_unusable += 1
                continue
            accepted += 1
            pending.append(RangeMeasurement(a=a, b=b, range_m=r, t_s=t_meas,
                                            t_ns=t_meas_ns))
        if pending and markers is None:
            yield epoch(epoch_end)
        if header_first is not None and not accepted:
            raise self._config_error("ranges.stamp", _unusable_header_message(
                header_first, n_header_unusable, self._source))


class _GivenInputs:
    """One epoch's ``localizer_inputs`` message (``covis.report.epoch_log`` writes it):
    statuses ``covis/frame/{id}`` (``yaw_rad``), ``covis/range/{a}/{b}`` (``sigma_m``, in
    the epoch's range order) and ``covis/lidar/{ugv}`` (``visible_mavs``)."""

    def __init__(self) -> None:
        self.yaw_offsets_rad: dict[str, float] = {}
        self._sigmas: dict[tuple[str, str], list[float]] = defaultdict(list)
        self._visible: dict[str, tuple[str, ...]] = {}

    def read(self, msg: object) -> None:
        for st in getattr(msg, "status", None) or ():
            values = {str(kv.key): str(kv.value) for kv in getattr(st, "values", ())}
            kind, _, rest = str(st.name).removeprefix("covis/").partition("/")
            try:
                if kind == "frame" and "yaw_rad" in values:
                    self.yaw_offsets_rad[rest] = float(values["yaw_rad"])
                elif kind == "range" and "sigma_m" in values and rest.count("/") == 1:
                    a, b = rest.split("/")
                    self._sigmas[(a, b)].append(float(values["sigma_m"]))
                elif kind == "lidar" and "visible_mavs" in values:
                    self._visible[rest] = tuple(v for v in values["visible_mavs"].split(",")
                                                if v)
            except ValueError:
                log.warning("localizer input %s: not a number (%s)", st.name, values)

    def ranges(self, pending: list[RangeMeasurement]) -> tuple[RangeMeasurement, ...]:
        """The epoch's ranges with the sigmas the mission gave (pair by pair, in order)."""
        if not self._sigmas:
            return tuple(pending)
        out = []
        for r in pending:
            queue = self._sigmas.get((r.a, r.b))
            out.append(replace(r, sigma_m=queue.pop(0)) if queue else r)
        return tuple(out)

    def scans(self, scans: list[LidarScan]) -> tuple[LidarScan, ...]:
        return tuple(replace(s, visible_mavs=self._visible[s.ugv]) if s.ugv in self._visible
                     else s for s in scans)

    def clear(self) -> None:
        self.yaw_offsets_rad.clear()
        self._sigmas.clear()
        self._visible.clear()


def _unusable_header_message(first: tuple[float, float], n: int, bag: str) -> str:
    t_header, t_bag = first
    return (f"header: the header stamps are unusable: all {n} ranges of the bag {bag} carry a "
            "stamp more than ranges.max_latency_s before the epoch they arrived in "
            f"(first: header {t_header:.3f} s, bag "
            f"{t_bag:.3f} s, {t_bag - t_header:.3f} s apart; another clock?); "
            "use stamp: bag")


def _pattern_regex(pattern: str) -> re.Pattern[str]:
    rx = re.escape(pattern).replace(r"\{a\}", "(?P<a>[^/]+)").replace(r"\{b\}", "(?P<b>[^/]+)")
    return re.compile(f"^{rx}$")


def _position(msg: object) -> np.ndarray | None:
    """Truth sample [x, y, z, cos yaw, sin yaw] (yaw NaN when there is no orientation)."""
    pose = getattr(msg, "pose", None)
    if pose is not None and hasattr(pose, "pose"):
        pose = pose.pose
    pos = getattr(pose, "position", None)
    if pos is None:
        return None
    q = getattr(pose, "orientation", None)
    yaw = math.nan
    if q is not None:
        w, x, y, z = (float(getattr(q, k, math.nan)) for k in ("w", "x", "y", "z"))
        if math.isfinite(w + x + y + z) and w * w + x * x + y * y + z * z > 1e-12:
            yaw = wxyz_to_yaw(np.array([w, x, y, z]))
    return np.array([pos.x, pos.y, pos.z, math.cos(yaw), math.sin(yaw)], dtype=float)


def _rangefinder_m(msg: object) -> float | None:
    """A range-finder reading in metres, None outside [min_range, max_range] or not finite
    (a zero reading is valid when the sensor's min_range is 0: the MAV on the ground)."""
    h = float(getattr(msg, "range", math.nan))
    lo = float(getattr(msg, "min_range", 0.0))
    hi = float(getattr(msg, "max_range", math.inf))
    lo = max(lo, 0.0) if math.isfinite(lo) else 0.0
    if not math.isfinite(h) or h < lo or (math.isfinite(hi) and hi > 0 and h > hi):
        return None
    return h
