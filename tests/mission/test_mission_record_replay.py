"""Same messages in, same results out: the simulator's sensor streams recorded to MCAP
and replayed through the same Mission give the same estimates."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml
from _mission_scan import default_scan_run

from covis.io.bag import BagReader
from covis.io.localize_config import load_run_config
from covis.io.recording import RecordingSource
from covis.io.sensor_log import sensor_log_config, write_sensor_log
from covis.mission import MissionEpoch, MissionOutput, MissionPhase, drive


def _as_float32(e: MissionEpoch) -> MissionEpoch:
    loc = e.localization
    f32 = {k: (None if v is None else float(np.float32(v))) for k, v in loc.rangefinder_m.items()}
    ranges = tuple(replace(r, range_m=float(np.float32(r.range_m))) for r in loc.ranges)
    return replace(e, localization=replace(loc, ranges=ranges, rangefinder_m=f32))


def _positions(out: MissionOutput) -> dict[str, np.ndarray]:
    return {n: np.asarray(p.position_xyz) for n, p in out.localization.poses.items()}


def test_demo_streams_recorded_to_mcap_replay_to_the_same_estimates(tmp_path: Path) -> None:
    team, fresh_mission, live = default_scan_run()
    outs_live = list(drive(fresh_mission(), live))
    assert outs_live[-1].phase is MissionPhase.UGV_SCAN     # through orientation (lidar)
    assert sum(len(e.localization.lidar) for e in live.epochs_seen) > 0

    bag = write_sensor_log(tmp_path / "log", live.epochs_seen, team)
    cfg_path = tmp_path / "log.yaml"
    cfg_path.write_text(yaml.safe_dump(sensor_log_config(team)))
    cfg = load_run_config(cfg_path)
    with BagReader(bag) as reader:
        assert reader.info.topics["/ugv0/points"] == "sensor_msgs/msg/PointCloud2"
        replay = RecordingSource(reader, cfg, source=str(bag))
        outs_replay = list(drive(fresh_mission(), replay))

    assert [o.t_s for o in outs_replay] == [o.t_s for o in outs_live]
    assert [o.phase for o in outs_replay] == [o.phase for o in outs_live]
    worst = 0.0
    for a, b in zip(outs_live, outs_replay, strict=True):
        pa, pb = _positions(a), _positions(b)
        assert pa.keys() == pb.keys()
        for n in pa:
            worst = max(worst, float(np.max(np.abs(pa[n] - pb[n]))))
    assert any(_positions(o) for o in outs_live)
    # sensor_msgs/Range carries float32: the recording moves the ranges and range-finder
    # readings by < 1e-7 relative, the estimates by < 1e-6 m
    assert worst < 1e-6
    # the same messages in, the same results out: the live epochs with their ranges and
    # range-finder readings rounded to float32 (what the recording holds) give exactly
    # the replay's estimates
    mission_q = fresh_mission()
    outs_q = [mission_q.step(_as_float32(e)) for e in live.epochs_seen]
    worst_q = 0.0
    for a, b in zip(outs_q, outs_replay, strict=True):
        pa, pb = _positions(a), _positions(b)
        assert pa.keys() == pb.keys()
        for n in pa:
            worst_q = max(worst_q, float(np.max(np.abs(pa[n] - pb[n]))))
    assert worst_q == 0.0
