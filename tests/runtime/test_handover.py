"""The team's state hand-over (``covis.runtime.handover``).

Independent truth: the mission that kept running.  A mission stepped on the in-process
simulator (``SimSource``, as ``covis demo`` runs it) for a while is snapshotted; the
installed copy (what a restarted instance holds after the hand-over) then steps the same
epochs as the original, and its phases and estimates must equal the original's; a cold
mission started at the same epoch (a restart without hand-over) is shown not to."""

from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np
import pytest

from covis.errors import PlanningError
from covis.runtime import msgs
from covis.runtime.bus import Bus
from covis.runtime.convert import health_msg
from covis.runtime.handover import (
    HandoverError,
    Snapshot,
    SnapshotAssembler,
    config_digest,
    decode_snapshot,
    encode_snapshot,
    request_msg,
    request_of,
    snapshot_chunks,
)
from covis.runtime.nodes import NodeConfig, TeamNode, team_mission
from covis.runtime.qos import QosProfile
from covis.runtime.topics import HEALTH, SNAPSHOT
from covis.sim.demo_config import QUICK_DRIVER, demo_config
from covis.sim.mission_driver import DriverConfig, SimSource, team_for
from covis.sim.scenario import scenario_by_name

SEED = 3


def _source(scn):
    r = np.random.default_rng(SEED).spawn(6)
    driver = DriverConfig(lidar_points=1500, depth_width=40, depth_height=24, depth_rate_hz=5.0)
    return SimSource(scn, team_for(scn), rng_uwb=r[0], rng_vio=r[1], rng_rf=r[2],
                     rng_lidar=r[3], rng_cam=r[4], driver=driver)


def _positions(out) -> dict[str, np.ndarray]:
    return {r: np.asarray(p.position_xyz, dtype=float)
            for r, p in (out.localization.poses or {}).items()}


def test_an_installed_snapshot_continues_as_the_mission_that_kept_running() -> None:
    scn = scenario_by_name("default", SEED)
    digest = config_digest(demo_config(scn, seed=SEED, driver=QUICK_DRIVER))
    src = _source(scn)
    active = team_mission(scn, SEED)
    epochs = src.epochs()
    for _ in range(45):                       # into calibration: filters, offsets, legs
        epoch = next(epochs)
        out = active.step(epoch)
        src.act(out)
    phase_at_handover = out.phase
    blob = encode_snapshot(active, epoch.t_ns, digest)
    snap = decode_snapshot(blob, digest)
    assert snap.t_ns == epoch.t_ns and snap.mission is not active
    joined = snap.mission
    cold = team_mission(scn, SEED)            # a restart without hand-over
    worst_m, cold_phases, n_est = 0.0, set(), 0
    for _ in range(25):
        epoch = next(epochs)
        a = active.step(epoch)
        j = joined.step(epoch)
        c = cold.step(epoch)
        src.act(a)
        assert j.phase == a.phase
        pa, pj = _positions(a), _positions(j)
        assert pa.keys() == pj.keys()
        for r in pa:
            worst_m = max(worst_m, float(np.linalg.norm(pa[r] - pj[r])))
            n_est += 1
        cold_phases.add(c.phase)
        assert set(j.mav_commands) == set(a.mav_commands)
        for r, cmd in a.mav_commands.items():
            assert j.mav_commands[r].mode == cmd.mode
            if cmd.position_xyz is not None:
                np.testing.assert_allclose(j.mav_commands[r].position_xyz, cmd.position_xyz,
                                           atol=0.02)
    assert n_est >= 25 * 3
    assert worst_m <= 0.02                    # the standby test's bound (measured: 0.0)
    # what the hand-over is for: the cold mission is not where the team is
    assert phase_at_handover not in cold_phases


def test_a_snapshot_of_another_config_or_format_is_refused() -> None:
    scn = scenario_by_name("default", SEED)
    digest = config_digest(demo_config(scn, seed=SEED, driver=QUICK_DRIVER))
    other = config_digest(demo_config(scn, seed=SEED + 1, driver=QUICK_DRIVER))
    assert other != digest
    blob = encode_snapshot({"state": 1}, 123, digest)
    with pytest.raises(HandoverError, match="config"):
        decode_snapshot(blob, other)
    with pytest.raises(HandoverError, match="format 2"):
        decode_snapshot(blob.replace(b'"version": 1', b'"version": 2'), digest)
    with pytest.raises(HandoverError, match="not a covis"):
        decode_snapshot(b"garbage", digest)
    assert decode_snapshot(blob, digest).mission == {"state": 1}


def test_chunks_reassemble_in_any_order_and_interleaved() -> None:
    rng = np.random.default_rng(0)
    a, b = rng.bytes(10_001), rng.bytes(3_000)
    ca, cb = snapshot_chunks(a, "a", chunk_bytes=1000), snapshot_chunks(b, "b", chunk_bytes=1000)
    assert len(ca) == 11 and len(cb) == 3
    asm = SnapshotAssembler()
    order = [ca[k] for k in rng.permutation(len(ca))] + [ca[0]]
    got = []
    for k, m in enumerate(order):
        got.append(asm.add(m))
        if k < len(cb):
            got.append(asm.add(cb[k]))
    done = [g for g in got if g is not None]
    assert done == [b, a]
    assert request_of(request_msg("team_primary")) == "team_primary"
    assert request_of(ca[0]) is None and asm.add(request_msg("x")) is None


def test_a_late_reader_gets_every_chunk_of_the_latched_snapshot(bus_config) -> None:
    blob = np.random.default_rng(1).bytes(700_000)          # three chunks of 256 kB
    chunks = snapshot_chunks(blob, "s1", chunk_bytes=256 * 1024)
    assert len(chunks) == 3
    with Bus(bus_config) as bus:
        w = bus.writer(SNAPSHOT, msgs.UInt8MultiArray, QosProfile.LATCHED_DEEP)
        for c in chunks:
            w.write(c)
        # the reader joins after the writes: transient local hands it the history
        r = bus.reader(SNAPSHOT, msgs.UInt8MultiArray, QosProfile.LATCHED_DEEP)
        asm = SnapshotAssembler()
        whole = None
        deadline = time.monotonic() + 120.0           # only catches a hang
        while whole is None and time.monotonic() < deadline:
            for rec in r.take():
                whole = asm.add(rec.msg) or whole
            time.sleep(0.01)
    assert whole == blob


# -- the joining team node's install rules (TeamNode.step), with stand-in missions ---------
class _Steps:
    """A stand-in mission: records the epochs it steps; raises ``fail_at`` (a stamp)."""

    phase = SimpleNamespace(value="stand-in")

    def __init__(self, name: str, fail_at: int | None = None) -> None:
        self.name, self.fail_at, self.stepped = name, fail_at, []

    def step(self, epoch):
        if epoch.t_ns == self.fail_at:
            raise PlanningError(f"{self.name}: orientation timed out")
        self.stepped.append(epoch.t_ns)
        return (self.name, epoch.t_ns)


def _ms(*t):
    return [SimpleNamespace(t_ns=k * 1_000_000) for k in t]


@pytest.fixture
def joining(bus_config):
    """A team node (not a standby) standing by for a snapshot; its last answer ``LAST``."""
    with Bus(bus_config) as bus:
        node = TeamNode(bus, scenario_by_name("default", SEED), seed=SEED,
                        config=NodeConfig(clock="sim", handover_replay_epochs=3,
                                          standby_first_wait_s=3600.0))
        node._joining, node._want_snapshot = False, True
        node._last_out = "LAST"
        node.mission = _Steps("own")
        yield node


def test_a_snapshot_ahead_of_the_joining_node_is_installed_at_once(joining) -> None:
    own, snap = joining.mission, _Steps("snap")
    e = _ms(100, 200, 300, 400, 500, 600)
    assert joining.step(e[0]) == ("own", e[0].t_ns)
    joining._snapshot = Snapshot(400_000_000, "d", snap)
    # 200..400 are in the snapshot: answered with the last output, stepped by nobody
    assert [joining.step(x) for x in e[1:4]] == ["LAST"] * 3
    assert joining._covered and joining.installed_ns == 400_000_000
    assert joining.step(e[4]) == ("snap", e[4].t_ns) and not joining._covered
    joining.step(e[5])
    assert own.stepped == [e[0].t_ns] and snap.stepped == [e[4].t_ns, e[5].t_ns]
    assert joining.mission is snap and not joining._want_snapshot


def test_a_snapshot_behind_replays_the_epochs_stepped_since_or_is_refused(joining) -> None:
    own, snap = joining.mission, _Steps("snap")
    e = _ms(100, 200, 300, 400, 500, 600, 700)
    for x in e[:3]:
        joining.step(x)
    joining._snapshot = Snapshot(200_000_000, "d", snap)     # 300 was stepped since
    assert joining.step(e[3]) == ("snap", e[3].t_ns)
    assert snap.stepped == [e[2].t_ns, e[3].t_ns] and own.stepped == [x.t_ns for x in e[:3]]
    # a second node: the epochs it kept (3) no longer reach back to the snapshot's
    joining.mission, joining._want_snapshot, joining.installed_ns = own, True, None
    for x in e[4:]:
        joining.step(x)
    stale = _Steps("stale")
    joining._snapshot = Snapshot(200_000_000, "d", stale)
    joining._requested_ns = 123
    assert joining.step(SimpleNamespace(t_ns=800_000_000)) == ("own", 800_000_000)
    assert stale.stepped == [] and joining._requested_ns == 0 and joining._snapshot is None


def test_the_own_mission_failing_while_waiting_is_raised_only_without_a_snapshot(
        joining) -> None:
    own = _Steps("own", fail_at=200_000_000)
    joining.mission = own
    e = _ms(100, 200, 300, 400)
    assert joining.step(e[0]) == ("own", e[0].t_ns)
    assert joining.step(e[1]) == "LAST" and joining.step(e[2]) == "LAST"   # waits on
    assert own.stepped == [e[0].t_ns]
    snap = _Steps("snap")
    joining._snapshot = Snapshot(250_000_000, "d", snap)
    assert joining.step(e[3]) == ("snap", e[3].t_ns)
    assert snap.stepped == [e[2].t_ns, e[3].t_ns]          # 300 replayed on the snapshot
    # without a snapshot (it took over: nobody is left to answer) the error is raised
    joining.mission, joining._want_snapshot = _Steps("own2", fail_at=500_000_000), True
    joining.step(SimpleNamespace(t_ns=500_000_000))
    joining._want_snapshot = False
    with pytest.raises(PlanningError, match="own2"):
        joining.step(SimpleNamespace(t_ns=600_000_000))


def test_a_joining_node_stops_waiting_when_the_active_mission_failed(bus_config) -> None:
    with Bus(bus_config) as bus:
        node = TeamNode(bus, scenario_by_name("default", SEED), seed=SEED,
                        config=NodeConfig(clock="sim"))
        w = bus.writer(HEALTH, msgs.DiagnosticArray, QosProfile.RELIABLE)
        assert w.wait_matched(1, 60.0)                 # the node's reader
        w.write(health_msg(1, {"instance": "standby", "state": "FAILED", "error": "boom"}))
        deadline = time.monotonic() + 60.0             # its heartbeat thread reads it
        while node._joining and time.monotonic() < deadline:
            time.sleep(0.01)
        assert not node._joining and not node.active   # another one is active: stands by
        assert not node._want_snapshot                 # ... and asks for nothing
