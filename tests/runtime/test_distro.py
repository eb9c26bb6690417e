"""`--distro jazzy`: sensor_msgs/Range with Jazzy's `variance` on the wire.

Independent truth: rosbags' own Jazzy message definitions (its Jazzy type store)."""

from __future__ import annotations

import time

import pytest
from rosbags.typesys import Stores, get_typestore

from covis.runtime import msgs
from covis.runtime.bus import Bus, BusConfig
from covis.runtime.convert import range_msg
from covis.runtime.topics import range_topic

START_S = 120.0   # a deadline that only catches a hang on a loaded machine


def test_jazzy_range_bytes_equal_rosbags_jazzy_cdr() -> None:
    store = get_typestore(Stores.ROS2_JAZZY)
    Range = store.types["sensor_msgs/msg/Range"]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    ours = msgs.range_to_jazzy(range_msg("a", "b", 3.25, 1_700_000_000_123_456_789))
    theirs = Range(header=Header(stamp=Time(sec=1_700_000_000, nanosec=123_456_789),
                                 frame_id="n_a"),
                   radiation_type=0, field_of_view=0.0, min_range=0.0, max_range=100.0,
                   range=3.25, variance=0.0)
    assert ours.serialize() == bytes(store.serialize_cdr(theirs, "sensor_msgs/msg/Range"))
    # and the Humble layout is the Jazzy one without the trailing float32
    assert msgs.range_from_jazzy(ours).serialize() == bytes(
        get_typestore(Stores.ROS2_HUMBLE).serialize_cdr(
            get_typestore(Stores.ROS2_HUMBLE).types["sensor_msgs/msg/Range"](
                header=theirs.header, radiation_type=0, field_of_view=0.0, min_range=0.0,
                max_range=100.0, range=3.25), "sensor_msgs/msg/Range"))


def test_a_jazzy_bus_writes_jazzy_ranges_and_hands_covis_humble_ones(bus_config) -> None:
    jazzy = BusConfig(**{**bus_config.model_dump(), "distro": "jazzy"})
    topic = range_topic("a", "b")
    with Bus(jazzy) as bus:
        w = bus.writer(topic, msgs.Range)
        r = bus.reader(topic, msgs.Range)
        assert w.wait_matched(1, START_S)
        got: list = []
        deadline = time.monotonic() + START_S
        while not got and time.monotonic() < deadline:   # best effort: until one arrives
            w.write(range_msg("a", "b", 2.5, 10**9))
            got = r.take()
            time.sleep(0.02)
    assert len(got) >= 1 and isinstance(got[0].msg, msgs.Range)
    assert got[0].msg.range == pytest.approx(2.5)
    # a plain bus reading the topic with Jazzy's class: the wire layout is Jazzy's
    with Bus(jazzy) as bus:
        w = bus.writer(topic, msgs.Range)
        with Bus(bus_config) as plain:
            rj = plain.reader(topic, msgs.RangeJazzy)
            assert w.wait_matched(1, START_S)
            seen: list = []
            deadline = time.monotonic() + START_S
            while not seen and time.monotonic() < deadline:
                w.write(range_msg("a", "b", 1.5, 2 * 10**9))
                seen = rj.take()
                time.sleep(0.02)
    assert len(seen) >= 1 and isinstance(seen[0].msg, msgs.RangeJazzy)
    assert seen[0].msg.variance == 0.0 and seen[0].msg.range == pytest.approx(1.5)
