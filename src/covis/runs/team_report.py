"""The demo's run rebuilt from a recording of the bus (``covis team report``).

A lock-stepped team (``covis team up --record``) stamps every message of epoch ``k``
with ``t_k``, and the recording holds every sensor message the team node consumed.
:func:`replay_team_recording` feeds those messages, epoch by epoch and in the bus
source's own order (:class:`~covis.runtime.source.EpochAssembler`), to the mission
exactly as the team node built it (:func:`~covis.runtime.nodes.team_mission`): same
messages, same mission, same outputs, which is checked against the recording's own
``/tf`` (``ReplayedRun.max_tf_diff_m``).  The simulator's true poses
(``/sim/truth/{id}``, recorded for evaluation only) give the ground truth the demo report
scores against, so ``covis.report`` renders the run as ``covis demo`` renders its own.
Nothing of the truth reaches the mission.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from covis.errors import InputError
from covis.localization import VioSample
from covis.mission import MissionEpoch, MissionPhase, drive
from covis.runtime import msgs
from covis.runtime.lockstep import SimState, place_robots
from covis.runtime.source import EpochAssembler, SourceConfig
from covis.runtime.topics import HEALTH, TF

__all__ = ["ReplayedRun", "replay_team_recording"]

TRUTH_PREFIX = "/sim/truth/"


@dataclass(frozen=True, eq=False)
class ReplayedRun:
    run: Any
    """the ``covis.sim.mission_driver.SimRun`` of the recorded mission"""
    log: Any
    """its ``covis.report.epoch_log.EpochLog`` (sensor messages and outputs per epoch)"""
    config: Any
    """the ``DemoConfig`` the team node ran with"""
    epochs: int
    max_tf_diff_m: float
    """largest difference between a replayed estimate and the one the team published on
    ``/tf`` at the same epoch (0 when the replay is the recorded run)"""


def _read(path: Path, sensor_topics: dict[str, str]) -> tuple[
        dict[int, list[tuple[str, Any]]], dict[int, dict[str, SimState]], list[int],
        dict[int, dict[str, np.ndarray]]]:
    """Sensor messages and truths by stamp, the team's epochs (health stamps), /tf."""
    from mcap.reader import make_reader

    from covis.runtime.nodes import _state_from_truth

    if not Path(path).is_file():
        raise InputError("file not found", source=str(path))
    sensors: dict[int, list[tuple[str, Any]]] = {}
    truth: dict[int, dict[str, SimState]] = {}
    epochs: set[int] = set()
    tf: dict[int, dict[str, np.ndarray]] = {}
    with open(path, "rb") as fh:
        try:
            for _, channel, message in make_reader(fh).iter_messages(log_time_order=True):
                topic = channel.topic
                if topic in sensor_topics:
                    msg: Any = msgs.MESSAGE_TYPES[sensor_topics[topic]].deserialize(message.data)
                    t = msgs.ns_from_time(msg.header.stamp)
                    sensors.setdefault(t, []).append((topic, msg))
                elif topic.startswith(TRUTH_PREFIX):
                    ps = msgs.PoseStamped.deserialize(message.data)
                    truth.setdefault(msgs.ns_from_time(ps.header.stamp), {})[
                        topic.removeprefix(TRUTH_PREFIX)] = _state_from_truth(ps)
                elif topic == HEALTH:
                    h = msgs.DiagnosticArray.deserialize(message.data)
                    epochs.add(msgs.ns_from_time(h.header.stamp))
                elif topic == TF:
                    for x in msgs.TFMessage.deserialize(message.data).transforms:
                        p = x.transform.translation
                        tf.setdefault(msgs.ns_from_time(x.header.stamp), {})[
                            x.child_frame_id.removesuffix("/base_link")] = np.array(
                                [p.x, p.y, p.z])
        except Exception as exc:   # mcap raises its own and struct errors on a bad file
            raise InputError(f"not a readable MCAP recording of the bus ({exc})",
                             source=str(path)) from None
    if not epochs:
        raise InputError("no /team/health in the recording (not a `covis team up --record`?)",
                         source=str(path))
    return sensors, truth, sorted(epochs), tf


def replay_team_recording(path: Path, scenario: Any, seed: int, *,
                          until_ns: int | None = None, driver: Any = None) -> ReplayedRun:
    """Rebuild the recorded run of ``scenario`` / ``seed`` (see the module docstring),
    up to the epoch stamped ``until_ns`` (default: all); ``driver``: the simulator's
    settings the team ran with (default: ``covis demo --quick``'s sensor sizes)."""
    from covis.report.epoch_log import EpochLog
    from covis.runtime.nodes import team_layout_of, team_mission
    from covis.sim.demo_config import QUICK_DRIVER, demo_config
    from covis.sim.mission_driver import sim_run_of

    wall0 = time.perf_counter()
    layout = team_layout_of(scenario)
    sensors, truth, epochs, tf = _read(path, layout.sensor_topics())
    if until_ns is not None:
        epochs = [t for t in epochs if t <= until_ns]
    cfg = demo_config(scenario, seed=seed, driver=QUICK_DRIVER if driver is None else driver)
    mission = team_mission(scenario, seed)
    dummy = np.random.default_rng(0)        # the recorded run's noise is in its messages
    source = _recorded_source_class()(
        scenario, mission.team, rng_uwb=dummy, rng_vio=dummy, rng_rf=dummy, rng_lidar=dummy,
        rng_cam=dummy, driver=cfg.driver)
    source.recorded(layout, sensors, truth, epochs)
    log = EpochLog()
    worst = 0.0
    for out in drive(mission, source):
        epoch = source.current
        log(epoch, out)
        published = tf.get(int(epoch.t_ns or 0), {})
        for rid, pose in (out.localization.poses or {}).items():
            if rid in published:
                worst = max(worst, float(np.linalg.norm(
                    np.asarray(pose.position_xyz) - published[rid])))
    run = sim_run_of(source, mission, cfg.mission, wall_s=time.perf_counter() - wall0)
    return ReplayedRun(run=run, log=log, config=cfg, epochs=len(run.t_s), max_tf_diff_m=worst)


def _recorded_source_class() -> Any:
    from covis.sim.mission_driver import SimSource

    class RecordedSource(SimSource):
        """The recorded epochs as the simulator's source: the truth placed from
        ``/sim/truth``, the mission's outputs recorded by ``SimSource.act``."""

        current: MissionEpoch | None = None

        def recorded(self, layout: Any, sensors: dict[int, list[tuple[str, Any]]],
                     truth: dict[int, dict[str, SimState]], epochs: list[int]) -> None:
            self._layout, self._sensors, self._truth, self._epoch_ns = (
                layout, sensors, truth, epochs)

        def epochs(self) -> Iterator[MissionEpoch]:
            asm = EpochAssembler(self._layout, SourceConfig(stamps="sim"))
            vio: dict[str, VioSample] = {}
            for t_ns in self._epoch_ns:
                for topic, msg in self._sensors.get(t_ns, []):
                    asm.add(topic, msg, t_ns)
                epoch = asm.flush(t_ns)
                place_robots(self.robots, self._truth.get(t_ns, {}))
                vio.update(epoch.localization.vio)        # a robot silent: its last
                self._vio_now = {r: vio[r] for r in self._robot_ids if r in vio}
                self._scans = list(epoch.localization.lidar)
                for frame in epoch.depth:
                    p, yaw = self.robots.pose(frame.mav)
                    T_wb = np.eye(4)
                    c, s = math.cos(yaw), math.sin(yaw)
                    T_wb[:2, :2] = [[c, -s], [s, c]]
                    T_wb[:3, 3] = p
                    self.cams_true[(frame.mav, frame.t_s)] = T_wb @ self._T_body_cam
                self.current = epoch
                yield epoch
                out = self._last
                if out is not None and out.phase is MissionPhase.DONE:
                    return
                self._last = None

    return RecordedSource
