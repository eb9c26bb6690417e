"""What a demo keeps of every epoch for its outputs: the sensor messages and the outputs.

:class:`EpochLog` is handed to the simulated mission as its ``on_epoch`` recorder
(``covis.sim.mission_driver.run_mission``) and keeps, per epoch, the messages the
mission consumed (UWB ranges, VIO, range finder; lidar scans and depth frames at a
reduced rate, so the demo stays fast and the file small) and the mission's output.
``write_sensor_streams`` writes them to the MCAP as a robot team publishes them (the
runtime's topic layout, ``covis.runtime.topics``), each epoch closed by a marker, so that
``covis localize`` replays the file epoch for epoch (``replay_config``).  Beside the raw
streams it writes what the mission gave its localizer, as a real mission logs it: the
range-finder height it used (over mapped terrain: above the ground plane) on
``/{mav}/localizer/rangefinder`` and, on :data:`LOCALIZER_INPUT_TOPIC`
(``diagnostic_msgs/DiagnosticArray``, values as exact decimal strings), each robot's
odometry-frame yaw offset handed to the localizer after the epoch (``covis/frame/{id}``:
``yaw_rad``), the sigma of every range it weighted down (``covis/range/{a}/{b}``:
``sigma_m``, in the epoch's order) and the MAVs in view of each lidar scan it was shown
(``covis/lidar/{ugv}``: ``visible_mavs``).  The ground truth is not in here.
"""

from __future__ import annotations

from collections.abc import Collection, Iterator
from dataclasses import dataclass, replace
from typing import Any

from covis.io.mcap_writer import DiagnosticStatusRecord, McapRunWriter
from covis.localization import LocalizerConfig, LocalizerState
from covis.localization.frames import LidarRefineConfig
from covis.mission import MissionEpoch, MissionOutput, TeamSpec
from covis.stamps import ns_from_s, stamp_ns

__all__ = ["EPOCH_TOPIC", "LOCALIZER_INPUT_TOPIC", "RANGE_PATTERN", "EpochLog",
           "localizer_height_topic", "replay_config", "robot_topics", "write_sensor_streams"]

EPOCH_TOPIC = "/covis/epoch"
LOCALIZER_INPUT_TOPIC = "/covis/localizer/input"
RANGE_PATTERN = "/uwb/tof/n_{a}/n_{b}/distance"
_RADIATION_UWB = 2        # sensor_msgs/Range has no UWB type: "other"
_RADIATION_INFRARED = 1   # the MAVs' downward range finder


def robot_topics(robot: str) -> dict[str, str]:
    """The per-robot sensor topics (``covis.runtime.topics`` layout)."""
    return {"vio": f"/{robot}/odom", "rangefinder": f"/{robot}/rangefinder",
            "lidar": f"/{robot}/lidar/points", "depth": f"/{robot}/depth/image",
            "camera_info": f"/{robot}/depth/camera_info"}


def localizer_height_topic(mav: str) -> str:
    """The range-finder height the mission gave its localizer (``sensor_msgs/Range``)."""
    return f"/{mav}/localizer/rangefinder"


@dataclass(frozen=True, eq=False)
class LoggedEpoch:
    epoch: MissionEpoch      # lidar and depth already thinned to the logged ones
    output: MissionOutput


class EpochLog:
    """``on_epoch`` recorder: keeps every epoch (every lidar scan until the localizer is
    oriented, then every ``lidar_every``-th scan per UGV and every scan the localizer's
    frame refinement may use: per UGV, the first scan at least ``refine_period_s`` after
    the previous one so kept, in an oriented or tracking epoch, the rule of
    :meth:`covis.localization.frames.FrameTracker.refine`, so that a replay refines from
    the same scans; depth at most one frame per MAV every ``depth_period_s``)."""

    def __init__(self, *, lidar_every: int = 10, depth_period_s: float = 2.0,
                 refine_period_s: float = LidarRefineConfig().period_s) -> None:
        if lidar_every < 1 or depth_period_s <= 0 or refine_period_s <= 0:
            raise ValueError("lidar_every >= 1, depth_period_s > 0 and refine_period_s > 0")
        self.lidar_every, self.depth_period_s = lidar_every, depth_period_s
        self._refine_period_ns = round(refine_period_s * 1e9)
        self._refine_last_ns: dict[str, int] = {}
        self._epochs: list[LoggedEpoch] = []
        self._n_scans: dict[str, int] = {}
        self._next_depth_ns: dict[str, int] = {}   # the rate's clock: integer ns
        self._oriented = False

    def __call__(self, epoch: MissionEpoch, output: MissionOutput) -> None:
        loc = epoch.localization
        scans = []
        oriented = output.localization_raw.orientation_rad is not None
        refining = oriented and output.localization_raw.state in (LocalizerState.ORIENTED,
                                                                   LocalizerState.TRACKING)
        for scan in loc.lidar:
            n = self._n_scans.get(scan.ugv, 0)
            self._n_scans[scan.ugv] = n + 1
            # the scans the orientation may have used are all kept (a replay orients the same)
            keep = not self._oriented or n % self.lidar_every == 0
            if refining:   # and those the frame refinement may use
                t_ns = stamp_ns(scan.t_ns, scan.t_s)
                last = self._refine_last_ns.get(scan.ugv)
                if last is None or t_ns - last >= self._refine_period_ns - 1_000_000:
                    self._refine_last_ns[scan.ugv] = t_ns
                    keep = True
            if keep:
                scans.append(scan)
        self._oriented = self._oriented or oriented
        frames = []
        for f in epoch.depth:
            t_ns = stamp_ns(f.t_ns, f.t_s)
            if f.mav not in self._next_depth_ns or t_ns >= self._next_depth_ns[f.mav]:
                self._next_depth_ns[f.mav] = t_ns + ns_from_s(self.depth_period_s)
                frames.append(f)
        kept = replace(epoch, localization=replace(loc, lidar=tuple(scans)), depth=tuple(frames))
        self._epochs.append(LoggedEpoch(kept, output))

    def __iter__(self) -> Iterator[LoggedEpoch]:
        return iter(self._epochs)

    def __len__(self) -> int:
        return len(self._epochs)


def write_sensor_streams(w: McapRunWriter, log: EpochLog, team: TeamSpec) -> None:
    """Every logged epoch's messages, stamped with their measurement times, then the
    epoch marker (``std_msgs/Header`` on :data:`EPOCH_TOPIC`, the epoch's time)."""
    mavs = set(team.mav_ids)
    for item in log:
        ep = item.epoch
        loc = ep.localization
        for r in loc.ranges:
            w.write_range_m(RANGE_PATTERN.format(a=r.a, b=r.b), float(r.t_s), float(r.range_m),
                          radiation_type=_RADIATION_UWB, frame_id=f"{r.a}/uwb")
        for rid, v in loc.vio.items():
            w.write_odometry_pose(robot_topics(rid)["vio"], float(v.t_s), v.position_xyz,
                             v.orientation_wxyz, frame_id=f"{rid}/odom",
                             child_frame_id=f"{rid}/base_link")
        for m, h in loc.rangefinder_m.items():
            if m in mavs:
                w.write_range_m(robot_topics(m)["rangefinder"], ep.t_s,
                              float("nan") if h is None else float(h),
                              radiation_type=_RADIATION_INFRARED, frame_id=f"{m}/rangefinder")
        for scan in loc.lidar:
            w.write_pointcloud(robot_topics(scan.ugv)["lidar"], float(scan.t_s),
                               scan.points_xyz, frame_id=f"{scan.ugv}/base_link", stream=True)
        for f in ep.depth:
            t = robot_topics(f.mav)
            w.write_depth(t["depth"], t["camera_info"], float(f.t_s), f.depth_m, fx=f.fx,
                          fy=f.fy, cx=f.cx, cy=f.cy, frame_id=f"{f.mav}/camera")
        _write_localizer_input(w, item, mavs)
        w.write_marker(EPOCH_TOPIC, ep.t_s)


def _write_localizer_input(w: McapRunWriter, item: LoggedEpoch, mavs: set[str]) -> None:
    """What the localizer got beyond the raw streams (module doc), before the marker."""
    given, ep = item.output.localizer_input, item.epoch
    if given is None:
        return
    for m, h in given.rangefinder_m.items():
        if m in mavs:
            w.write_range_m(localizer_height_topic(m), ep.t_s,
                            float("nan") if h is None else float(h),
                            radiation_type=_RADIATION_INFRARED, frame_id=f"{m}/rangefinder")
    statuses = [DiagnosticStatusRecord(name=f"covis/frame/{r}", values={"yaw_rad": repr(float(y))})
                for r, y in item.output.localizer_yaw_offsets_rad.items()]
    statuses += [DiagnosticStatusRecord(name=f"covis/range/{r.a}/{r.b}",
                                        values={"sigma_m": repr(float(r.sigma_m))})
                 for r in given.ranges if r.sigma_m is not None]
    shown = {scan.ugv: scan.visible_mavs for scan in given.lidar}
    statuses += [DiagnosticStatusRecord(name=f"covis/lidar/{scan.ugv}",
                                        values={"visible_mavs": ",".join(shown[scan.ugv])})
                 for scan in ep.localization.lidar if scan.ugv in shown]
    if statuses:
        w.write_diagnostics(LOCALIZER_INPUT_TOPIC, ep.t_s, statuses)


def replay_config(team: TeamSpec, localizer: LocalizerConfig, topics: Collection[str], *,
                  truth_topic: str | None = "/{id}/pose/true",
                  antenna_m: dict[str, tuple[float, float, float]] | None = None
                  ) -> dict[str, Any]:
    """The ``covis localize`` config (as a mapping) of the MCAP ``write_sensor_streams``
    wrote: the team's sensor topics that are in the file (``topics``), the epoch markers,
    the truth topics (for the evaluation) and the run's own localizer config."""
    nodes: dict[str, dict[str, Any]] = {}
    for rid in team.nodes:
        t = robot_topics(rid)
        kinds = (("vio", "lidar") if rid in team.ugv_ids else
                 ("vio", "rangefinder", "depth", "camera_info") if rid in team.mav_ids else ())
        role = "ugv" if rid in team.ugv_ids else "mav" if rid in team.mav_ids else "static"
        node: dict[str, Any] = {"role": role}
        node.update({k: t[k] for k in kinds if t[k] in topics})
        if localizer_height_topic(rid) in topics:
            # the heights the mission's localizer got (over mapped terrain corrected)
            node["rangefinder"] = localizer_height_topic(rid)
        if ("depth" in node) != ("camera_info" in node):
            node.pop("depth", None)
            node.pop("camera_info", None)
        if truth_topic is not None and truth_topic.format(id=rid) in topics:
            node["truth"] = truth_topic.format(id=rid)
        if antenna_m and rid in antenna_m:
            node["antenna_m"] = [float(x) for x in antenna_m[rid]]
        nodes[rid] = node
    inputs = LOCALIZER_INPUT_TOPIC in topics
    return {
        "notes": "covis localize config of this demo's mission.mcap (written by covis demo)",
        "ranges": {"topic_pattern": RANGE_PATTERN, "stamp": "header",
                   "max_range_m": localizer.smoothing.max_range_m, "duplicate_window_s": 0.0},
        "nodes": nodes, "origin": team.origin, "axis": team.axis,
        "epoch_topic": EPOCH_TOPIC,
        **({"localizer_inputs": LOCALIZER_INPUT_TOPIC} if inputs else {}),
        "localizer": localizer.model_dump(mode="json"),
        # the scans in the file start with the MAVs airborne: orient from them as the demo did
        "mission": {"mode": "localize", "localize_lidar": True},
    }

