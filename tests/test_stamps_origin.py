"""Time windows computed from integer stamps: the results do not depend on the stamps' origin.

At an absolute clock (1.7e9 s, a recording's or the UWB driver's wall clock) a float in
seconds resolves about 2.4e-7 s, so a window test such as ``|t_b - t_a| <= 10.3 s`` on two
float stamps exactly 10.3 s apart may fail, and a stamp written through float seconds is
off by tens of nanoseconds.  The cases below are checked against their closed forms with
zero-based and with absolute stamps: the depth merge's yaw windows (built at such
a boundary; the test checks that float seconds miss it), the localize metrics'
availability window and truth interpolation, the demo log's depth rate, a published
plan path's pose stamps, and the UWB driver's receive stamps as recorded.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from covis.drivers.record import McapRecorder
from covis.drivers.uwb.driver import RangeSample
from covis.evaluation.localize import _truth_at, localize_metrics
from covis.io.bag import iter_messages
from covis.io.uwb_replay import ReplayRun
from covis.localization import HealthRecord, LocalizationEpoch, LocalizationResult, LocalizerState
from covis.mission import DepthFrame, MissionEpoch, MissionOutput, MissionPhase, SensorRequest
from covis.mission.depth_merge import _yaw_medians
from covis.report.epoch_log import EpochLog

NS = 1_000_000_000
ORIGINS_NS = (0, 1_700_000_000 * NS + 123_456_789)


@pytest.mark.parametrize("t0_ns", ORIGINS_NS)
def test_depth_merge_yaw_windows_use_integer_stamps(t0_ns: int) -> None:
    """Five windows with mids at 0, 2.575, 10.3, 20.6 and 41.2 s and yaws 1..5 (the third
    refused: NaN); window 10.3 s.  Window 0 sees 0, 2.575 and 10.3 s (exactly at the
    boundary): median of 1 and 2; window 2.575 s the same; window 10.3 s sees 0 to
    20.6 s: median of 1, 2 and 4; window 20.6 s sees 10.3 s (exactly) and itself: 4;
    window 41.2 s only itself: 5."""
    mids_s = (0.0, 2.575, 10.3, 20.6, 41.2)
    stamps = [(t0_ns + round(m * NS) - NS // 10, t0_ns + round(m * NS) + NS // 10)
              for m in mids_s]      # each window's first and last frame
    mid2 = np.array([a + b for a, b in stamps], dtype=np.int64)
    yaws = np.array([1.0, 2.0, np.nan, 4.0, 5.0])
    np.testing.assert_allclose(_yaw_medians(yaws, mid2, 10.3), [1.5, 1.5, 2.0, 4.0, 5.0],
                               atol=0.0)
    if t0_ns:   # float seconds miss the 10.3 s between the third and fourth windows
        mid_s = [0.5 * (a * 1e-9 + b * 1e-9) for a, b in stamps]
        assert abs(mid_s[3] - mid_s[2]) > 10.3


def _result(t0_ns: int, k: int, state: LocalizerState) -> LocalizationResult:
    t_ns = t0_ns + k * NS // 10
    pos = {"a": np.zeros(2), "b": np.array([4.0, 0.0]), "c": np.array([0.0, 3.0])}
    h = HealthRecord(t_ns * 1e-9, 3, 3, True, 1.0, 1.0, True, state, None)
    return LocalizationResult(t_s=t_ns * 1e-9, t_ns=t_ns, state=state, health=h,
                              positions_xy=pos, poses={}, orientation_rad=0.0, mirrored=False)


@pytest.mark.parametrize("t0_ns", ORIGINS_NS)
def test_localize_availability_window_uses_integer_stamps(t0_ns: int) -> None:
    """Epochs every 0.1 s, WAIT_RIGID for the first 2 s and at 2.0 s exactly (k = 20),
    LOCALIZED after: the availability after 2 s counts k = 20..39, 19 of 20 localized
    (at 1.7e9 s float seconds happen to get this 2 s exactly: it is a multiple of their
    resolution)."""
    states = [LocalizerState.WAIT_RIGID if k <= 20 else LocalizerState.LOCALIZED
              for k in range(40)]
    results = tuple(_result(t0_ns, k, s) for k, s in enumerate(states))
    run = ReplayRun(out_dir=Path("."), results=results, truth={}, states={},
                    rejected_ranges={}, missing_nodes=[], nodes=["a", "b", "c"],
                    t0_s=t0_ns * 1e-9)
    assert localize_metrics(run)["localized_fraction"] == pytest.approx(19 / 20)


def test_uwb_receive_stamps_are_recorded_to_the_nanosecond(tmp_path: Path) -> None:
    stamps = [1_700_000_000 * NS + 123_456_789 + k * 1_000_003 for k in range(50)]
    assert any(round((t * 1e-9) * 1e9) != t for t in stamps)       # float seconds lose them
    rec = McapRecorder(tmp_path / "u.mcap")
    for k, t in enumerate(stamps):
        rec.write_range(RangeSample(node="1", peer="2", distance_m=1.0 + k, t_receive_ns=t))
    rec.close()
    msgs = list(iter_messages(tmp_path / "u.mcap"))
    assert [m.t_ns for m in msgs] == stamps
    header = [m.msg.header.stamp for m in msgs]  # type: ignore[union-attr]
    assert [s.sec * NS + s.nanosec for s in header] == stamps


@pytest.mark.parametrize("t0_ns", ORIGINS_NS)
def test_truth_interpolation_uses_integer_stamps(t0_ns: int) -> None:
    """Truth x = 0 at t0 and x = 1e6 m at t0 + 1 s (a slope that turns a weight error into
    metres): at t0 + 0.3 s + 7 ns it is 300000.007 m (weight from integer differences;
    float seconds at 1.7e9 s are off by up to 1.2e-7 s, 0.12 m here).  A query exactly
    0.5 s past the last sample is still answered, 1 ns later not."""
    samples = [(t0_ns, np.array([0.0, 0, 0, 1, 0])), (t0_ns + NS, np.array([1e6, 0, 0, 1, 0]))]
    q_ns = t0_ns + 3 * NS // 10 + 7
    got = _truth_at(samples, q_ns)
    assert got is not None
    assert got[0] == pytest.approx(300_000.007, abs=1e-6)
    assert _truth_at(samples, t0_ns + NS + NS // 2) is not None
    assert _truth_at(samples, t0_ns + NS + NS // 2 + 1) is None
    if t0_ns:
        w = (q_ns * 1e-9 - t0_ns * 1e-9) / ((t0_ns + NS) * 1e-9 - t0_ns * 1e-9)
        assert abs(1e6 * w - 300_000.007) > 1e-3          # float seconds miss it


def _loc_result(t_ns: int) -> LocalizationResult:
    h = HealthRecord(t_ns * 1e-9, 3, 3, True, 1.0, 1.0, True, LocalizerState.LOCALIZED, None)
    return LocalizationResult(t_s=t_ns * 1e-9, t_ns=t_ns, state=LocalizerState.LOCALIZED,
                              health=h, positions_xy={}, poses={}, orientation_rad=0.0,
                              mirrored=False)


@pytest.mark.parametrize("t0_ns", ORIGINS_NS)
def test_demo_log_depth_rate_uses_integer_stamps(t0_ns: int) -> None:
    """A depth frame every 0.1 s, kept at most every 0.3 s: kept at 0, 0.3, 0.6 and 0.9 s
    after the first, whatever the origin (0.3 s is 3 ticks exactly)."""
    log = EpochLog(depth_period_s=0.3)
    for k in range(11):
        t_ns = t0_ns + k * NS // 10
        frame = DepthFrame(mav="m", t_s=t_ns * 1e-9, depth_m=np.zeros((2, 2)), fx=1.0,
                           fy=1.0, cx=1.0, cy=1.0, t_ns=t_ns)
        loc = LocalizationEpoch(t_s=t_ns * 1e-9, ranges=(), t_ns=t_ns)
        res = _loc_result(t_ns)
        out = MissionOutput(t_s=t_ns * 1e-9, phase=MissionPhase.FLY, localization=res,
                            localization_raw=res, mav_commands={}, ugv_commands={},
                            request=SensorRequest(), t_ns=t_ns)
        log(MissionEpoch(localization=loc, depth=(frame,), t_ns=t_ns), out)
    kept = [f.t_ns - t0_ns for e in log for f in e.epoch.depth if f.t_ns is not None]
    assert kept == [0, 3 * NS // 10, 6 * NS // 10, 9 * NS // 10]


def test_plan_path_poses_are_stamped_to_the_nanosecond() -> None:
    """A plan published at an absolute start: pose k at start + t_k exactly."""
    pytest.importorskip("cyclonedds", reason="the DDS runtime (cyclonedds) is not installed")
    from covis.runtime.convert import path_msg

    t0_ns = ORIGINS_NS[1]
    rows = np.array([[0.0, 0, 0, 1, 0], [0.5, 1, 0, 1, 0], [1.25, 2, 0, 1, 0]])
    msg = path_msg(rows, t0_ns, t0_ns=t0_ns)
    stamps = [p.header.stamp.sec * NS + p.header.stamp.nanosec for p in msg.poses]
    assert stamps == [t0_ns, t0_ns + NS // 2, t0_ns + 5 * NS // 4]
    assert round((t0_ns * 1e-9 + 1.25) * 1e9) != t0_ns + 5 * NS // 4   # float seconds miss it
