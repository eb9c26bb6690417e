"""One pipeline: the message-source protocol, the localization-only mission, one team schema."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from covis.errors import PlanningError
from covis.graph import RangeMeasurement
from covis.io.bag import BagReader
from covis.io.localize_config import load_run_config
from covis.io.recording import RecordingSource
from covis.io.uwb_replay import team_from_config
from covis.localization import CollaborativeLocalizer, LocalizationEpoch
from covis.mission import (
    MessageSource,
    Mission,
    MissionConfig,
    MissionEpoch,
    MissionOutput,
    MissionPhase,
    TeamSpec,
    drive,
)

PATTERN = "/uwb/tof/n_{a}/n_{b}/distance"
# five static nodes: a rigid (complete) graph, exact distances
POS = {"a1": (0.0, 0.0), "a2": (4.0, 0.0), "a3": (1.0, 3.0), "a4": (5.0, 4.0), "a5": (2.5, 6.0)}
T0_NS = 1_700_000_000_123_456_789          # an absolute stamp: float seconds lose ~240 ns


def _write_bag(path: Path, t_end_s: float = 2.0) -> Path:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    names = sorted(POS)
    conns = {}
    with Writer(path, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        for k in range(int(t_end_s * 10)):
            for i, a in enumerate(names):
                for j, b in enumerate(names[i + 1:]):
                    t = T0_NS + k * 100_000_000 + 3_000_000 + 1000 * (7 * i + j)
                    topic = PATTERN.format(a=a, b=b)
                    if topic not in conns:
                        conns[topic] = w.add_connection(topic, "sensor_msgs/msg/Range",
                                                        typestore=ts)
                    hdr = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
                        sec=t // 10**9, nanosec=t % 10**9), frame_id="")
                    msg = T["sensor_msgs/msg/Range"](
                        header=hdr, radiation_type=2, field_of_view=0.0, min_range=0.0,
                        max_range=100.0, range=math.dist(POS[a], POS[b]))
                    w.write(conns[topic], t, ts.serialize_cdr(msg, "sensor_msgs/msg/Range"))
    return path


def _config(tmp: Path, roles: dict[str, str] | None = None) -> Path:
    cfg = {"ranges": {"topic_pattern": PATTERN},
           "nodes": {n: {"role": (roles or {}).get(n, "static")} for n in POS},
           "origin": "a1", "axis": "a2", "epoch_s": 0.1,
           "localizer": {"bias": {"mode": "none"}, "smoothing": {"range_sigma_m": 0.05}}}
    p = tmp / "cfg.yaml"
    p.write_text(yaml.safe_dump(cfg))
    return p


def test_an_all_static_team_is_valid_for_localization_only() -> None:
    team = TeamSpec(ugvs=(), mavs=(), static_nodes=("a", "b", "c"), origin="a", axis="b")
    assert team.nodes == ("a", "b", "c")
    with pytest.raises(PlanningError, match="at least one UGV and one MAV"):
        Mission(team, rng=np.random.default_rng(0))
    Mission(team, config=MissionConfig(mode="localize"), rng=np.random.default_rng(0))


def test_localize_config_roles_map_onto_the_team_schema(tmp_path: Path) -> None:
    cfg = load_run_config(_config(tmp_path, {"a3": "ugv", "a4": "mav", "a5": "anchor"}))
    team = team_from_config(cfg, list(POS))
    assert team.ugv_ids == ("a3",) and team.mav_ids == ("a4",)
    assert team.static_nodes == ("a1", "a2", "a5")
    assert (team.origin, team.axis) == ("a1", "a2")


def test_recording_source_drives_the_localization_only_mission(tmp_path: Path) -> None:
    bag = _write_bag(tmp_path / "bag")
    cfg = load_run_config(_config(tmp_path))
    with BagReader(bag) as reader:
        source = RecordingSource(reader, cfg, source=str(bag))
        assert isinstance(source, MessageSource)
        team = team_from_config(cfg, source.nodes)
        mission = Mission(team, config=MissionConfig(mode="localize"),
                          rng=np.random.default_rng(0))
        outs = list(drive(mission, source))
    assert len(outs) == 20
    # no flight, no lidar, no planning: the phase stops at LOCALIZE, the MAV-less team
    # gets no commands and no heavy sensor is requested
    assert outs[-1].phase is MissionPhase.LOCALIZE
    assert all(not o.request.lidar and not o.request.depth for o in outs)
    assert all(o.plan is None and not o.mav_commands for o in outs)
    # noise-free ranges: the realization is the true layout up to the gauge
    # (a1 at the origin, a2 on +x): distances exact
    last = outs[-1].localization_raw.positions_xy
    for a in POS:
        for b in POS:
            assert math.dist(last[a], last[b]) == pytest.approx(math.dist(POS[a], POS[b]),
                                                                abs=1e-6)
    np.testing.assert_allclose(last["a1"], [0.0, 0.0], atol=1e-9)
    assert abs(last["a2"][1]) < 1e-9 and last["a2"][0] > 0
    # the epoch stamps: integer nanoseconds on the recording's clock, one per 0.1 s
    stamps = [o.t_s for o in outs]
    assert np.allclose(np.diff(stamps), 0.1, atol=1e-6)
    assert abs(stamps[0] - (T0_NS + 3_000_000) * 1e-9 - 0.1) < 1e-6


def test_the_mission_adds_nothing_to_the_localizer_in_localize_mode(tmp_path: Path) -> None:
    """Same messages in, same estimates out: the bare localizer on the same epochs."""
    bag = _write_bag(tmp_path / "bag")
    cfg = load_run_config(_config(tmp_path))
    with BagReader(bag) as reader:
        source = RecordingSource(reader, cfg, source=str(bag))
        epochs = list(source.epochs())
    bare = CollaborativeLocalizer(list(POS), "a1", "a2", config=cfg.localizer)
    mission = Mission(team_from_config(cfg, list(POS)), config=MissionConfig(mode="localize"),
                      rng=np.random.default_rng(0),
                      localizer=CollaborativeLocalizer(list(POS), "a1", "a2",
                                                       config=cfg.localizer))
    for e in epochs:
        a = bare.step(e.localization).positions_xy
        b = mission.step(e).localization_raw.positions_xy
        assert a.keys() == b.keys()
        for n in a:
            np.testing.assert_array_equal(a[n], b[n])


class _ListSource:
    """A minimal source: fixed epochs, records what the mission answered."""

    def __init__(self, epochs: list[MissionEpoch]) -> None:
        self._epochs = epochs
        self.answers: list[MissionOutput] = []

    def epochs(self):  # type: ignore[no-untyped-def]
        yield from self._epochs

    def act(self, output: MissionOutput) -> None:
        self.answers.append(output)


def test_drive_hands_every_output_back_to_the_source() -> None:
    names = sorted(POS)
    epochs = []
    for k in range(5):
        t = 0.1 * (k + 1)
        ranges = tuple(RangeMeasurement(a=a, b=b, range_m=math.dist(POS[a], POS[b]), t_s=t)
                       for i, a in enumerate(names) for b in names[i + 1:])
        epochs.append(MissionEpoch(localization=LocalizationEpoch(t_s=t, ranges=ranges),
                                   t_ns=(k + 1) * 100_000_000))
    team = TeamSpec(ugvs=(), mavs=(), static_nodes=tuple(names), origin="a1", axis="a2")
    src = _ListSource(epochs)
    assert isinstance(src, MessageSource)
    seen: list[float] = []
    outs = list(drive(Mission(team, config=MissionConfig(mode="localize"),
                              rng=np.random.default_rng(0)), src,
                      on_output=lambda o: seen.append(o.t_s)))
    assert src.answers == outs and seen == [e.t_s for e in epochs]
