"""The mission driven by a hand-made message source (no simulator): phases and commands."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np

from covis.graph import RangeMeasurement
from covis.localization import (
    CollaborativeLocalizer,
    LocalizationEpoch,
    LocalizationResult,
    LocalizerState,
    VioSample,
)
from covis.mission import (
    MavMode,
    Mission,
    MissionConfig,
    MissionEpoch,
    MissionPhase,
    TeamMav,
    TeamSpec,
    TeamUgv,
)

POS = {"ugv0": (0.0, 0.0, 0.0), "mav0": (3.5, 1.2, 0.0), "mav1": (3.5, -1.2, 0.0),
       "uwb0": (1.0, 3.5, 0.0), "uwb1": (1.5, -3.5, 0.0)}
TEAM = TeamSpec(ugvs=(TeamUgv(id="ugv0"),),
                mavs=(TeamMav(id="mav0", start_in_view_of="ugv0"),
                      TeamMav(id="mav1", start_in_view_of="ugv0")),
                static_nodes=("uwb0", "uwb1"), origin="ugv0", axis="uwb0")


def _epoch(t: float, rng: np.random.Generator, *, pairs_without: str | None = None,
           heights: dict[str, float] | None = None) -> MissionEpoch:
    ranges = []
    for a, b in itertools.combinations(POS, 2):
        if pairs_without in (a, b):
            continue
        d = math.dist(POS[a], POS[b])
        ranges.append(RangeMeasurement(a, b, d + float(rng.normal(0, 0.05)), 0.05, t))
    vio = {r: VioSample(t, np.zeros(3), np.array([1.0, 0, 0, 0])) for r in ("ugv0", "mav0", "mav1")}
    h = heights or {"mav0": 0.0, "mav1": 0.0}
    return MissionEpoch(LocalizationEpoch(t_s=t, ranges=tuple(ranges), vio=vio,
                                          rangefinder_m=dict(h)))


def test_phases_follow_the_messages_and_commands_follow_the_phases() -> None:
    rng = np.random.default_rng(0)
    cfg = MissionConfig(localize_settle_s=0.5)
    mission = Mission(TEAM, config=cfg, rng=np.random.default_rng(1))
    # mav1 unheard: the graph is not connected, the MAVs stay on the ground.
    out = mission.step(_epoch(0.0, rng, pairs_without="mav1"))
    assert out.phase is MissionPhase.WAIT_CONNECTED
    assert all(c.mode is MavMode.GROUND for c in out.mav_commands.values())
    assert not out.request.lidar and not out.request.depth
    # Every pair heard: connected and rigid -> localize, still on the ground.
    out = mission.step(_epoch(0.1, rng))
    assert out.phase is MissionPhase.LOCALIZE
    assert all(c.mode is MavMode.GROUND for c in out.mav_commands.values())
    # After the settle time: take off, every second MAV higher.
    t = 0.2
    while out.phase is MissionPhase.LOCALIZE:
        out = mission.step(_epoch(t, rng))
        t += 0.1
        assert t < 2.0
    assert out.phase is MissionPhase.TAKE_OFF
    alts = {m: c.altitude_m for m, c in out.mav_commands.items()}
    assert alts == {"mav0": cfg.takeoff_altitude_for(0), "mav1": cfg.takeoff_altitude_for(1)}
    assert math.isclose(alts["mav1"] - alts["mav0"], cfg.takeoff_stagger_m)
    # One MAV still low: keep taking off.
    out = mission.step(_epoch(t, rng, heights={"mav0": alts["mav0"], "mav1": 0.3}))
    assert out.phase is MissionPhase.TAKE_OFF
    # Both at altitude: orientation, and the mission asks for lidar scans.
    out = mission.step(_epoch(t + 0.1, rng, heights={m: float(a) for m, a in alts.items()
                                                     if a is not None}))
    assert out.phase is MissionPhase.ORIENT
    assert out.request.lidar
    # The localization result is the localizer's, estimates in the gauge frame.
    assert set(out.localization.positions_xy) == set(POS)
    res = mission.result()
    assert list(res.phase_starts_s) == ["wait_connected", "wait_rigid", "localize", "take_off",
                                        "orient"]


class _ScriptedState:
    """The real localizer, its state overridden on given time windows (the localizer's
    own graph check decides AMBIGUOUS / INCONSISTENT; here the mission's reaction is
    tested)."""

    def __init__(self, windows: list[tuple[float, float, LocalizerState]]) -> None:
        self.inner = CollaborativeLocalizer(TEAM.nodes, TEAM.origin, TEAM.axis,
                                            ugvs=TEAM.ugv_ids, mavs=TEAM.mav_ids)
        self.windows = windows

    def step(self, epoch: LocalizationEpoch) -> LocalizationResult:
        res = self.inner.step(epoch)
        for t0, t1, state in self.windows:
            if t0 <= epoch.t_s < t1:
                nodes = ("mav1",)
                return replace(res, state=state,
                               ambiguous_nodes=nodes if state is LocalizerState.AMBIGUOUS else (),
                               inconsistent_nodes=nodes if state is LocalizerState.INCONSISTENT
                               else ())
        return res


def test_take_off_waits_on_ambiguous_and_inconsistent_as_on_wait_rigid() -> None:
    rng = np.random.default_rng(0)
    cfg = MissionConfig(localize_settle_s=0.5)
    A, INC = LocalizerState.AMBIGUOUS, LocalizerState.INCONSISTENT
    # AMBIGUOUS, then INCONSISTENT, then realized; AMBIGUOUS again during the settle time.
    loc = _ScriptedState([(0.0, 1.0, A), (1.0, 2.0, INC), (2.3, 2.45, A)])
    mission = Mission(TEAM, config=cfg, rng=np.random.default_rng(1), localizer=loc)
    phases: list[tuple[float, MissionPhase]] = []
    for k in range(40):
        t = round(0.1 * k, 3)
        out = mission.step(_epoch(t, rng))
        phases.append((t, out.phase))
        if t < 3.0:   # 2.4 s (last AMBIGUOUS epoch) + 0.5 s settle: still on the ground
            assert all(c.mode is MavMode.GROUND for c in out.mav_commands.values()), t
            assert out.phase in (MissionPhase.WAIT_RIGID, MissionPhase.LOCALIZE), (t, out.phase)
        if t < 2.0 or 2.3 <= t < 2.45:
            assert out.phase is MissionPhase.WAIT_RIGID, (t, out.phase)
    take_off = [t for t, p in phases if p is MissionPhase.TAKE_OFF]
    assert take_off, phases
    # Take-off after exactly the settle time from the last realized (re-)entry at 2.5 s.
    assert math.isclose(take_off[0], 3.0), take_off[0]
    # Without the scripted states the same messages take off after the settle time alone.
    plain = Mission(TEAM, config=cfg, rng=np.random.default_rng(1))
    rng = np.random.default_rng(0)
    t_plain = next(round(0.1 * k, 3) for k in range(40)
                   if plain.step(_epoch(round(0.1 * k, 3), rng)).phase is MissionPhase.TAKE_OFF)
    assert t_plain < 1.0


def test_ranges_through_a_mapped_obstacle_are_weighted_down() -> None:
    """Once the sweep has mapped an obstacle, a range whose path between the estimated
    node positions crosses it reaches the localizer with ``nlos_range_sigma_m``; the
    others are passed unchanged (the localizer's own sigma)."""
    from types import SimpleNamespace

    from covis.localization import Pose
    from covis.mission.geometry import ObstacleBox

    rng = np.random.default_rng(0)
    mission = Mission(TEAM, config=MissionConfig(nlos_range_sigma_m=0.7),
                      rng=np.random.default_rng(1))
    res = mission.step(_epoch(0.0, rng)).localization
    # The team oriented, mav0 flying at 0.8 m; a 0.6 m box between uwb0 and mav0 only.
    xy = {k: np.array(v[:2]) for k, v in POS.items()}
    poses = {r: Pose(np.array([*xy[r], 0.8 if r.startswith("mav") else 0.0]),
                     np.array([1.0, 0, 0, 0])) for r in ("ugv0", "mav0", "mav1")}
    mission._last = replace(res, state=LocalizerState.ORIENTED, positions_xy=xy, poses=poses)
    mission._blind = SimpleNamespace(elevation=None,  # type: ignore[assignment]
                                     obstacles=(ObstacleBox((2.0, 2.2, 0.0),
                                                            (2.5, 2.6, 0.6)),))
    given = mission._localization_input(_epoch(0.1, rng).localization)
    sig = {frozenset((m.a, m.b)): m.sigma_m for m in given.ranges}
    # uwb0 (1, 3.5, 0) -> mav0 (3.5, 1.2, 0.8): at x = 2.25 the path is at y = 2.35,
    # z = 0.4, inside the box; every other pair passes beside it.
    assert sig.pop(frozenset(("uwb0", "mav0"))) == 0.7
    assert set(sig.values()) == {0.05}
    assert mission.nlos_flagged == 1
