# mypy: ignore-errors
# (cyclonedds IDL annotations such as array[float32, 3] are runtime types mypy cannot read)
"""px4_msgs for PX4 v1.16 as Cyclone DDS IDL types, and their uXRCE-DDS topic names.

No registry package ships px4_msgs, so the messages this driver uses are written here from
PX4's published definitions of the **v1.16** release line (``msg/*.msg`` and
``msg/versioned/*.msg`` of PX4-Autopilot v1.16.x, identical in px4_msgs 1.16.0-1.16.2).  Field
order and types are the wire layout (XCDR1, ``@final``), so they must match exactly.

Type names follow ROS 2's DDS mapping, ``px4_msgs::msg::dds_::<Name>_``; topics are
``rt/<namespace>/{in,out}/<snake_name>``.  From v1.16 on a message whose definition carries
``MESSAGE_VERSION = N > 0`` is bridged under ``<snake_name>_vN`` (PX4's message translation
node keeps older/newer clients interworking); :data:`MESSAGE_VERSIONS_1_16` lists the versions
of v1.16 and :func:`px4_topic` appends the suffix.  In v1.16 only ``VehicleStatus`` (v1) of the
messages used here is above version 0, so the driver subscribes ``fmu/out/vehicle_status_v1``.

``VehicleLocalPosition``: v1.16 (version 0) ends with a single ``hagl_max``; v1.17 split it
into ``hagl_max_z``/``hagl_max_xy`` (version 1).  Only v1.16 is supported.
"""

# No ``from __future__ import annotations``: cyclonedds resolves the field types at runtime.
from dataclasses import dataclass

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.annotations import final
from cyclonedds.idl.types import array, float32, float64, int8, uint8, uint16, uint32, uint64

__all__ = [
    "MESSAGE_VERSIONS_1_16",
    "OffboardControlMode",
    "TrajectorySetpoint",
    "VehicleCommand",
    "VehicleLocalPosition",
    "VehicleOdometry",
    "VehicleStatus",
    "px4_topic",
]

PX4_RELEASE = "1.16"

MESSAGE_VERSIONS_1_16: dict[str, int] = {
    "offboard_control_mode": 0,   # not versioned in 1.16
    "trajectory_setpoint": 0,
    "vehicle_command": 0,
    "vehicle_local_position": 0,
    "vehicle_odometry": 0,
    "vehicle_status": 1,
}


def px4_topic(namespace: str, direction: str, name: str,
              versions: dict[str, int] = MESSAGE_VERSIONS_1_16) -> str:
    """DDS topic of a PX4 uORB topic, e.g. ``rt/fmu/out/vehicle_status_v1``."""
    if direction not in ("in", "out"):
        raise ValueError("direction is 'in' or 'out'")
    v = versions.get(name, 0)
    suffix = f"_v{v}" if v > 0 else ""
    return f"rt/{namespace.strip('/')}/{direction}/{name}{suffix}"


def _t(name: str) -> str:
    return f"px4_msgs::msg::dds_::{name}_"


@dataclass
@final
class OffboardControlMode(IdlStruct, typename=_t("OffboardControlMode")):
    timestamp: uint64
    position: bool
    velocity: bool
    acceleration: bool
    attitude: bool
    body_rate: bool
    thrust_and_torque: bool
    direct_actuator: bool


@dataclass
@final
class TrajectorySetpoint(IdlStruct, typename=_t("TrajectorySetpoint")):
    timestamp: uint64
    position: array[float32, 3]       # NED, m; NaN = not controlled
    velocity: array[float32, 3]       # NED, m/s
    acceleration: array[float32, 3]
    jerk: array[float32, 3]
    yaw: float32                      # rad, from north, clockwise
    yawspeed: float32                 # rad/s about NED z (down)


@dataclass
@final
class VehicleCommand(IdlStruct, typename=_t("VehicleCommand")):
    timestamp: uint64
    param1: float32
    param2: float32
    param3: float32
    param4: float32
    param5: float64
    param6: float64
    param7: float32
    command: uint32
    target_system: uint8
    target_component: uint8
    source_system: uint8
    source_component: uint16
    confirmation: uint8
    from_external: bool


VEHICLE_CMD_DO_SET_MODE = 176
VEHICLE_CMD_COMPONENT_ARM_DISARM = 400
PX4_CUSTOM_MAIN_MODE_OFFBOARD = 6.0
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1.0


@dataclass
@final
class VehicleOdometry(IdlStruct, typename=_t("VehicleOdometry")):
    timestamp: uint64
    timestamp_sample: uint64
    pose_frame: uint8                 # 1 NED, 2 FRD
    position: array[float32, 3]
    q: array[float32, 4]              # FRD body -> reference frame, (w, x, y, z)
    velocity_frame: uint8             # 1 NED, 2 FRD, 3 body FRD
    velocity: array[float32, 3]
    angular_velocity: array[float32, 3]
    position_variance: array[float32, 3]
    orientation_variance: array[float32, 3]
    velocity_variance: array[float32, 3]
    reset_counter: uint8
    quality: int8


POSE_FRAME_NED = 1
VELOCITY_FRAME_NED = 1


@dataclass
@final
class VehicleLocalPosition(IdlStruct, typename=_t("VehicleLocalPosition")):
    timestamp: uint64
    timestamp_sample: uint64
    xy_valid: bool
    z_valid: bool
    v_xy_valid: bool
    v_z_valid: bool
    x: float32
    y: float32
    z: float32
    delta_xy: array[float32, 2]
    xy_reset_counter: uint8
    delta_z: float32
    z_reset_counter: uint8
    vx: float32
    vy: float32
    vz: float32
    z_deriv: float32
    delta_vxy: array[float32, 2]
    vxy_reset_counter: uint8
    delta_vz: float32
    vz_reset_counter: uint8
    ax: float32
    ay: float32
    az: float32
    heading: float32
    heading_var: float32
    unaided_heading: float32
    delta_heading: float32
    heading_reset_counter: uint8
    heading_good_for_control: bool
    tilt_var: float32
    xy_global: bool
    z_global: bool
    ref_timestamp: uint64
    ref_lat: float64
    ref_lon: float64
    ref_alt: float32
    dist_bottom_valid: bool
    dist_bottom: float32
    dist_bottom_var: float32
    delta_dist_bottom: float32
    dist_bottom_reset_counter: uint8
    dist_bottom_sensor_bitfield: uint8
    eph: float32
    epv: float32
    evh: float32
    evv: float32
    dead_reckoning: bool
    vxy_max: float32
    vz_max: float32
    hagl_min: float32
    hagl_max: float32


@dataclass
@final
class VehicleStatus(IdlStruct, typename=_t("VehicleStatus")):
    timestamp: uint64
    armed_time: uint64
    takeoff_time: uint64
    arming_state: uint8
    latest_arming_reason: uint8
    latest_disarming_reason: uint8
    nav_state_timestamp: uint64
    nav_state_user_intention: uint8
    nav_state: uint8
    executor_in_charge: uint8
    valid_nav_states_mask: uint32
    can_set_nav_states_mask: uint32
    failure_detector_status: uint16
    hil_state: uint8
    vehicle_type: uint8
    failsafe: bool
    failsafe_and_user_took_over: bool
    failsafe_defer_state: uint8
    gcs_connection_lost: bool
    gcs_connection_lost_counter: uint8
    high_latency_data_link_lost: bool
    is_vtol: bool
    is_vtol_tailsitter: bool
    in_transition_mode: bool
    in_transition_to_fw: bool
    system_type: uint8
    system_id: uint8
    component_id: uint8
    safety_button_available: bool
    safety_off: bool
    power_input_valid: bool
    usb_connected: bool
    open_drone_id_system_present: bool
    open_drone_id_system_healthy: bool
    parachute_system_present: bool
    parachute_system_healthy: bool
    rc_calibration_in_progress: bool
    calibration_enabled: bool
    pre_flight_checks_pass: bool


ARMING_STATE_DISARMED = 1
ARMING_STATE_ARMED = 2
NAVIGATION_STATE_POSCTL = 2
NAVIGATION_STATE_AUTO_LOITER = 4
NAVIGATION_STATE_OFFBOARD = 14
