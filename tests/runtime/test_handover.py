"""The team's state hand-over (``covis.runtime.handover``).

Independent truth: the mission that kept running.  A mission stepped on the in-process
simulator (``SimSource``, as ``covis demo`` runs it) for a while is snapshotted; the
installed copy (what a restarted instance holds after the hand-over) then steps the same
epochs as the original, and its phases and estimates must equal the original's; a cold
mission started at the same epoch (a restart without hand-over) is shown not to."""

from __future__ import annotations

import time

import numpy as np
import pytest

from covis.runtime import msgs
from covis.runtime.bus import Bus
from covis.runtime.handover import (
    HandoverError,
    SnapshotAssembler,
    config_digest,
    decode_snapshot,
    encode_snapshot,
    request_msg,
    request_of,
    snapshot_chunks,
)
from covis.runtime.nodes import team_mission
from covis.runtime.qos import QosProfile
from covis.runtime.topics import SNAPSHOT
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
