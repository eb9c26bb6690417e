"""Wire compatibility with ROS 2: covis' IDL structs produce the bytes rosbags produces.

Truth is rosbags (an independent CDR implementation with the ROS 2 Humble message
definitions): random messages are generated from rosbags' field definitions.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from _runtime_wire import TYPESTORE, plain, random_ros, ros_cdr, strip_padding, to_covis
from _wire_publisher import BUS_TYPES, wire_messages, wire_topic

from covis.runtime import msgs
from covis.runtime.bus import Bus, BusError, dds_topic, domain_id_from_env, ros_topic
from covis.runtime.qos import QosProfile

HERE = Path(__file__).resolve().parent
START_S = 180.0   # child processes on a shared 2-core machine (only catches a hang)


@pytest.mark.parametrize("msgtype", sorted(msgs.MESSAGE_TYPES))
def test_serialization_equals_rosbags_cdr(msgtype: str) -> None:
    rng = np.random.default_rng(abs(hash(msgtype)) % (1 << 32))
    for _ in range(10):
        ros_msg = random_ros(msgtype, rng)
        ours = to_covis(ros_msg).serialize()
        assert ours == ros_cdr(ros_msg)
        back = type(to_covis(ros_msg)).deserialize(ours)
        assert plain(TYPESTORE.deserialize_cdr(back.serialize(), msgtype)) == plain(ros_msg)


@pytest.mark.parametrize("msgtype", sorted(msgs.MESSAGE_TYPES))
def test_type_names_and_fields_follow_ros2_humble(msgtype: str) -> None:
    cls = msgs.MESSAGE_TYPES[msgtype]
    pkg, kind, name = msgtype.split("/")
    assert cls.__idl_typename__ == f"{pkg}::{kind}::dds_::{name}_"
    _, fields = TYPESTORE.fielddefs[msgtype]
    assert list(cls.__dataclass_fields__) == [f for f, _ in fields]
    assert cls.__idl_annotations__.get("extensibility") == "final"


def test_range_is_the_humble_layout_without_variance() -> None:
    assert "variance" not in msgs.Range.__dataclass_fields__
    assert len(msgs.Range().serialize()) == len(ros_cdr(TYPESTORE.types["sensor_msgs/msg/Range"](
        header=TYPESTORE.types["std_msgs/msg/Header"](
            stamp=TYPESTORE.types["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id=""),
        radiation_type=0, field_of_view=0.0, min_range=0.0, max_range=0.0, range=0.0)))


def test_time_helpers_roundtrip_absolute_stamps() -> None:
    for t_ns in (0, 1, 999_999_999, 1_700_000_000_123_456_789, -1):
        t = msgs.time_from_ns(t_ns)
        assert 0 <= t.nanosec < 1_000_000_000
        assert msgs.ns_from_time(t) == t_ns


def test_topic_names_use_the_rt_prefix() -> None:
    assert dds_topic("/uwb/tof/n_1/n_2/distance") == "rt/uwb/tof/n_1/n_2/distance"
    assert ros_topic("rt/team/health") == "/team/health"
    assert ros_topic("DCPSParticipant") is None
    for bad in ("relative", "/trailing/", "/a//b", "/"):
        with pytest.raises(BusError):
            dds_topic(bad)


def test_ros_domain_id_is_honoured(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    assert domain_id_from_env() == 0
    monkeypatch.setenv("ROS_DOMAIN_ID", "42")
    assert domain_id_from_env() == 42
    for bad in ("x", "-1", "231"):
        monkeypatch.setenv("ROS_DOMAIN_ID", bad)
        with pytest.raises(BusError):
            domain_id_from_env()


def _can_sniff() -> bool:
    try:
        socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(3)).close()
        return True
    except (PermissionError, OSError, AttributeError):
        return False


@pytest.mark.skipif(not _can_sniff(), reason="capturing packets on lo needs root (AF_PACKET)")
def test_bytes_on_the_wire_decode_with_rosbags_in_a_separate_process(bus_config, tmp_path):
    """Writer process -> (lo, UDP) -> reader here; a third process captures the packets.

    The capturing process knows only ROS 2 type names and rosbags: it learns topic and type
    names from the discovery traffic and decodes the samples it sees on the wire.
    """
    env = {**os.environ, "PYTHONPATH": str(HERE) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    out = tmp_path / "wire.json"
    sniffer = subprocess.Popen(
        # it captures until told to stop (SIGTERM), however long the others take to start
        [sys.executable, str(HERE / "_rtps_sniffer.py"), str(bus_config.domain_id), "900",
         str(out)],
        stdout=subprocess.PIPE, text=True, env=env)
    publisher = None
    try:
        assert sniffer.stdout is not None and sniffer.stdout.readline().strip() == "ready"
        expected = wire_messages(seed=7)
        with Bus(bus_config) as bus:
            readers = {t: bus.reader(wire_topic(t), type(to_covis(m)), QosProfile.RELIABLE)
                       for t, m in expected.items()}
            publisher = subprocess.Popen(
                [sys.executable, str(HERE / "_wire_publisher.py"), str(bus_config.domain_id),
                 str(bus_config.partition), "7"],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
            got: dict[str, object] = {}
            # the publisher writes once every reader here matched (its handshake); the
            # deadline only catches a hang on a loaded machine
            deadline = time.monotonic() + START_S
            while (len(got) < len(readers) and time.monotonic() < deadline
                   and publisher.poll() is None):
                for t, r in readers.items():
                    for rec in r.take():
                        got[t] = rec.msg
                time.sleep(0.02)
            assert set(got) == set(expected)
            for t, m in got.items():   # what our reader got is the message sent
                assert m.serialize() == ros_cdr(expected[t])
            publisher.stdin.close()
            publisher.wait(timeout=START_S)
        # every packet our readers got was queued on the sniffer's socket when it was sent
        sniffer.terminate()
        sniffer.wait(timeout=START_S)
        rows = json.loads(out.read_text())
    finally:
        for p in (publisher, sniffer):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    seen = {r["topic"]: r for r in rows if r["topic"].startswith("rt/covis_wire_test/")}
    assert set(seen) == {dds_topic(wire_topic(t)) for t in BUS_TYPES}
    for t in BUS_TYPES:
        row = seen[dds_topic(wire_topic(t))]
        pkg, kind, name = t.split("/")
        assert row["dds_type"] == f"{pkg}::{kind}::dds_::{name}_"
        # RTPS pads a serialized payload to a multiple of 4 with zero bytes (the header's
        # option bits may or may not count them); beyond that, the bytes are rosbags' bytes.
        wire = strip_padding(bytes.fromhex(row["payload_hex"]))
        ref = ros_cdr(expected[t])
        assert wire[: len(ref)] == ref, t
        assert wire[len(ref):] == bytes(len(wire) - len(ref)) and len(wire) - len(ref) < 4, t
        assert row["decoded"] == plain(expected[t])
