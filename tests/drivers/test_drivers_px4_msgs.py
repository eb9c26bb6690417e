"""px4_msgs IDL vs the PX4 v1.16 .msg definitions: field order and types, wire bytes.

The .msg texts below are the field lists (comments and constants stripped) of the PX4
**v1.16** release, transcribed from the definitions cited in :data:`SOURCES` (each with the
``MESSAGE_VERSION`` v1.16 gives the message).  Two checks per message: the IDL struct's fields
are exactly these, in this order, with these types; and rosbags (a ROS 2 serializer independent
of Cyclone DDS) encodes the same values to the same bytes (field order, types, array sizes,
alignment).  Change a layout only together with its cited source.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("cyclonedds")

from cyclonedds.idl import types as idl
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from covis.drivers.px4 import msgs

SOURCES: dict[str, tuple[int, str]] = {
    # name: (MESSAGE_VERSION in v1.16, where the field list was checked)
    "OffboardControlMode": (0, "docs.px4.io/v1.16/en/msg_docs/OffboardControlMode (msg/ source, "
                               "not versioned)"),
    "TrajectorySetpoint": (0, "docs.px4.io/v1.15 and v1.18 msg_docs/TrajectorySetpoint (the same "
                              "fields; MESSAGE_VERSION 0 in msg/versioned/ since v1.16)"),
    "VehicleCommand": (0, "docs.px4.io/v1.16/en/msg_docs/VehicleCommand (MESSAGE_VERSION = 0); "
                          "fields: VehicleCommandV0 and PX4-Autopilot msg/translation_node/"
                          "translations/translation_vehicle_command_v1.h"),
    "VehicleOdometry": (0, "docs.px4.io/v1.16/en/msg_docs/VehicleOdometry (MESSAGE_VERSION = 0); "
                           "PX4-Autopilot msg/px4_msgs_old/msg/VehicleOdometryV0.msg"),
    "VehicleStatus": (1, "docs.px4.io/v1.16/en/msg_docs/VehicleStatus (MESSAGE_VERSION = 1); "
                         "PX4-Autopilot msg/px4_msgs_old/msg/VehicleStatusV1.msg"),
    "VehicleLocalPosition": (0, "docs.px4.io/v1.16/en/msg_docs/VehicleLocalPosition "
                                "(MESSAGE_VERSION = 0); PX4-Autopilot msg/translation_node/"
                                "translations/translation_vehicle_local_position_v1.h (the v0 "
                                "field list, then v0's single hagl_max)"),
}

MSG = {
    "OffboardControlMode": """
uint64 timestamp
bool position
bool velocity
bool acceleration
bool attitude
bool body_rate
bool thrust_and_torque
bool direct_actuator
""",
    "TrajectorySetpoint": """
uint64 timestamp
float32[3] position
float32[3] velocity
float32[3] acceleration
float32[3] jerk
float32 yaw
float32 yawspeed
""",
    "VehicleCommand": """
uint64 timestamp
float32 param1
float32 param2
float32 param3
float32 param4
float64 param5
float64 param6
float32 param7
uint32 command
uint8 target_system
uint8 target_component
uint8 source_system
uint16 source_component
uint8 confirmation
bool from_external
""",
    "VehicleOdometry": """
uint64 timestamp
uint64 timestamp_sample
uint8 pose_frame
float32[3] position
float32[4] q
uint8 velocity_frame
float32[3] velocity
float32[3] angular_velocity
float32[3] position_variance
float32[3] orientation_variance
float32[3] velocity_variance
uint8 reset_counter
int8 quality
""",
    "VehicleStatus": """
uint64 timestamp
uint64 armed_time
uint64 takeoff_time
uint8 arming_state
uint8 latest_arming_reason
uint8 latest_disarming_reason
uint64 nav_state_timestamp
uint8 nav_state_user_intention
uint8 nav_state
uint8 executor_in_charge
uint32 valid_nav_states_mask
uint32 can_set_nav_states_mask
uint16 failure_detector_status
uint8 hil_state
uint8 vehicle_type
bool failsafe
bool failsafe_and_user_took_over
uint8 failsafe_defer_state
bool gcs_connection_lost
uint8 gcs_connection_lost_counter
bool high_latency_data_link_lost
bool is_vtol
bool is_vtol_tailsitter
bool in_transition_mode
bool in_transition_to_fw
uint8 system_type
uint8 system_id
uint8 component_id
bool safety_button_available
bool safety_off
bool power_input_valid
bool usb_connected
bool open_drone_id_system_present
bool open_drone_id_system_healthy
bool parachute_system_present
bool parachute_system_healthy
bool rc_calibration_in_progress
bool calibration_enabled
bool pre_flight_checks_pass
""",
    "VehicleLocalPosition": """
uint64 timestamp
uint64 timestamp_sample
bool xy_valid
bool z_valid
bool v_xy_valid
bool v_z_valid
float32 x
float32 y
float32 z
float32[2] delta_xy
uint8 xy_reset_counter
float32 delta_z
uint8 z_reset_counter
float32 vx
float32 vy
float32 vz
float32 z_deriv
float32[2] delta_vxy
uint8 vxy_reset_counter
float32 delta_vz
uint8 vz_reset_counter
float32 ax
float32 ay
float32 az
float32 heading
float32 heading_var
float32 unaided_heading
float32 delta_heading
uint8 heading_reset_counter
bool heading_good_for_control
float32 tilt_var
bool xy_global
bool z_global
uint64 ref_timestamp
float64 ref_lat
float64 ref_lon
float32 ref_alt
bool dist_bottom_valid
float32 dist_bottom
float32 dist_bottom_var
float32 delta_dist_bottom
uint8 dist_bottom_reset_counter
uint8 dist_bottom_sensor_bitfield
float32 eph
float32 epv
float32 evh
float32 evv
bool dead_reckoning
float32 vxy_max
float32 vz_max
float32 hagl_min
float32 hagl_max
""",
}


@pytest.fixture(scope="module")
def store():  # type: ignore[no-untyped-def]
    ts = get_typestore(Stores.EMPTY)
    types = {}
    for name, text in MSG.items():
        types.update(get_types_from_msg(text, f"px4_msgs/msg/{name}"))
    ts.register(types)
    return ts


_IDL_TYPE_NAMES = {
    "bool": bool, "int8": idl.int8, "uint8": idl.uint8, "uint16": idl.uint16,
    "uint32": idl.uint32, "uint64": idl.uint64, "float32": idl.float32, "float64": idl.float64,
}


def _msg_fields(name: str) -> list[tuple[str, str]]:
    return [(f, t) for t, f in (line.split() for line in MSG[name].strip().splitlines())]


def _idl_type(typ: str) -> object:
    """The cyclonedds annotation a ``.msg`` type becomes (``float32[3]`` -> array)."""
    if "[" in typ:
        base, n = typ.rstrip("]").split("[")
        return idl.array[_IDL_TYPE_NAMES[base], int(n)]
    return _IDL_TYPE_NAMES[typ]


@pytest.mark.parametrize("name", list(MSG))
def test_idl_fields_are_the_cited_definition_in_order(name: str) -> None:
    cls = getattr(msgs, name)
    got = [(f.name, f.type) for f in dataclasses.fields(cls)]
    want = [(f, _idl_type(t)) for f, t in _msg_fields(name)]
    assert [g[0] for g in got] == [w[0] for w in want]
    for (field_name, got_t), (_, want_t) in zip(got, want, strict=True):
        assert got_t == want_t, f"{name}.{field_name}: {got_t} != {want_t}"


def test_cited_versions_are_the_topic_table() -> None:
    """The versions cited per message are the ones the topic names are built from."""
    snake = {"OffboardControlMode": "offboard_control_mode",
             "TrajectorySetpoint": "trajectory_setpoint", "VehicleCommand": "vehicle_command",
             "VehicleOdometry": "vehicle_odometry", "VehicleStatus": "vehicle_status",
             "VehicleLocalPosition": "vehicle_local_position"}
    assert set(SOURCES) == set(MSG) == set(snake)
    assert {snake[n]: v for n, (v, _src) in SOURCES.items()} == msgs.MESSAGE_VERSIONS_1_16


def test_local_position_is_the_v0_layout_not_v1() -> None:
    """v1.17's version 1 replaced ``hagl_max`` by ``hagl_max_z`` / ``hagl_max_xy``; a v1.16
    client must carry the single ``hagl_max`` last (52 fields)."""
    names = [f.name for f in dataclasses.fields(msgs.VehicleLocalPosition)]
    assert names[-2:] == ["hagl_min", "hagl_max"] and len(names) == 52
    assert "hagl_max_z" not in names and "hagl_max_xy" not in names


def _values(name: str, rng: np.random.Generator) -> dict[str, object]:
    """Distinct values per field, typed by the .msg line."""
    out: dict[str, object] = {}
    for line in MSG[name].strip().splitlines():
        typ, field = line.split()
        n = int(typ.split("[")[1].rstrip("]")) if "[" in typ else 0
        base = typ.split("[")[0]
        if base == "bool":
            val: object = bool(rng.integers(0, 2))
        elif base.startswith("float"):
            val = float(np.float32(rng.normal() * 100)) if not n else \
                [float(np.float32(x)) for x in rng.normal(size=n)]
        else:
            hi = {"uint8": 255, "int8": 127, "uint16": 65535, "uint32": 2**32 - 1,
                  "uint64": 2**63}[base]
            val = int(rng.integers(0, hi))
        out[field] = val
    return out


@pytest.mark.parametrize("name", list(MSG))
def test_idl_bytes_equal_rosbags_cdr(store, name: str) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(len(name))
    vals = _values(name, rng)
    idl = getattr(msgs, name)(**vals)
    wire = idl.serialize()
    cls = store.types[f"px4_msgs/msg/{name}"]
    ros_vals = {k: (np.array(v, dtype=np.float32) if isinstance(v, list) else v)
                for k, v in vals.items()}
    ref = store.serialize_cdr(cls(**ros_vals), f"px4_msgs/msg/{name}")
    assert bytes(wire) == bytes(ref)
    assert type(idl).__idl_typename__ == f"px4_msgs::msg::dds_::{name}_"  # type: ignore[attr-defined]


def test_versioned_topic_names_of_1_16() -> None:
    assert msgs.px4_topic("/fmu", "out", "vehicle_status") == "rt/fmu/out/vehicle_status_v1"
    assert msgs.px4_topic("/px4_1/fmu", "in", "vehicle_command") == \
        "rt/px4_1/fmu/in/vehicle_command"
    assert msgs.px4_topic("fmu", "in", "offboard_control_mode") == \
        "rt/fmu/in/offboard_control_mode"
