"""The profile's topics and the column table, as data (the one place they are defined).

:data:`PROFILE_TOPICS` lists each topic of ``docs/log-profile.md`` with its schema name, nominal
rate and whether it is required. Each profile type is registered with
:func:`flightlog.register_message_type` (the same mechanism other packages use for their
own types): its definition as the profile writes it and ``(column, field path)`` pairs.

Column names carry the unit: ``<quantity>_<unit>`` with ``rad_s`` for rad/s, ``m_s2`` for
m/s^2, ``t`` for tesla, ``n`` for newton; frames follow the profile (``/imu`` B, ``/position``
W). See ``docs/log-columns.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

from taqs.flightlog._msgdef import MessageType, register_message_type

__all__ = [
    "CONTROL_OUTPUT",
    "FLUID_PRESSURE",
    "IMU",
    "MAG",
    "NAV_SAT_FIX",
    "OPTICAL_FLOW",
    "POINT_STAMPED",
    "PROFILE_TOPICS",
    "PROFILE_TYPES",
    "RANGE",
    "SETPOINT",
    "STATE_KINEMATIC_COLUMNS",
    "VEHICLE_STATE",
    "VEHICLE_STATE_COLUMNS",
    "TopicSpec",
    "profile_columns",
    "topic_spec",
]


@dataclass(frozen=True)
class TopicSpec:
    """A topic of the profile: schema name, nominal rate (Hz), accepted range, required."""

    topic: str
    type: str
    rate_hz: float | None
    rate_range_hz: tuple[float, float] | None
    required: bool
    frame_id: str


_V3 = ("x", "y", "z")


def _vec(prefix_cols: tuple[str, str, str], field: str) -> list[tuple[str, str]]:
    return [(c, f"{field}.{a}") for c, a in zip(prefix_cols, _V3)]


IMU: MessageType = register_message_type(
    "sensor_msgs/msg/Imu",
    "std_msgs/Header header\n"
    "geometry_msgs/Quaternion orientation\n"
    "float64[9] orientation_covariance\n"
    "geometry_msgs/Vector3 angular_velocity\n"
    "float64[9] angular_velocity_covariance\n"
    "geometry_msgs/Vector3 linear_acceleration\n"
    "float64[9] linear_acceleration_covariance\n",
    _vec(("gyro_x_rad_s", "gyro_y_rad_s", "gyro_z_rad_s"), "angular_velocity")
    + _vec(("accel_x_m_s2", "accel_y_m_s2", "accel_z_m_s2"), "linear_acceleration"),
    frame_id="base_link",
    defaults={"orientation_covariance[0]": -1.0},  # ROS: -1 = orientation not provided
)

MAG: MessageType = register_message_type(
    "sensor_msgs/msg/MagneticField",
    "std_msgs/Header header\n"
    "geometry_msgs/Vector3 magnetic_field\n"
    "float64[9] magnetic_field_covariance\n",
    _vec(("mag_x_t", "mag_y_t", "mag_z_t"), "magnetic_field"),
    frame_id="base_link",
)

RANGE: MessageType = register_message_type(
    "sensor_msgs/msg/Range",
    "uint8 ULTRASOUND=0\n"
    "uint8 INFRARED=1\n"
    "std_msgs/Header header\n"
    "uint8 radiation_type\n"
    "float32 field_of_view\n"
    "float32 min_range\n"
    "float32 max_range\n"
    "float32 range\n",
    [("range_m", "range"), ("min_range_m", "min_range"), ("max_range_m", "max_range")],
    frame_id="sonar",
)

OPTICAL_FLOW: MessageType = register_message_type(
    "taqs_msgs/msg/OpticalFlow",
    "std_msgs/Header header\n"
    "float64 integration_time\n"
    "float64 flow_x\n"
    "float64 flow_y\n"
    "uint8 quality\n",
    [("integration_time_s", "integration_time"), ("flow_x_rad_s", "flow_x"),
     ("flow_y_rad_s", "flow_y"), ("quality", "quality")],
    frame_id="flow",
)

POINT_STAMPED: MessageType = register_message_type(
    "geometry_msgs/msg/PointStamped",
    "std_msgs/Header header\n"
    "geometry_msgs/Point point\n",
    _vec(("x_m", "y_m", "z_m"), "point"),
    frame_id="world",
)

SETPOINT: MessageType = register_message_type(
    "taqs_msgs/msg/Setpoint",
    "std_msgs/Header header\n"
    "geometry_msgs/Vector3 position\n"
    "geometry_msgs/Vector3 velocity\n"
    "geometry_msgs/Vector3 acceleration\n"
    "float64 yaw\n"
    "float64 yaw_rate\n"
    "float64 yaw_acceleration\n",
    _vec(("x_m", "y_m", "z_m"), "position")
    + _vec(("vx_m_s", "vy_m_s", "vz_m_s"), "velocity")
    + _vec(("ax_m_s2", "ay_m_s2", "az_m_s2"), "acceleration")
    + [("yaw_rad", "yaw"), ("yaw_rate_rad_s", "yaw_rate"),
       ("yaw_acc_rad_s2", "yaw_acceleration")],
    frame_id="world",
)

CONTROL_OUTPUT: MessageType = register_message_type(
    "taqs_msgs/msg/ControlOutput",
    "std_msgs/Header header\n"
    "float64[4] thrust\n"
    "float64[4] u\n"
    "geometry_msgs/Vector3 attitude_setpoint\n"
    "geometry_msgs/Vector3 u_pd\n"
    "geometry_msgs/Vector3 u_sc\n"
    "bool armed\n",
    [(f"thrust{i + 1}_n", f"thrust[{i}]") for i in range(4)]
    + [(f"u{i + 1}_n", f"u[{i}]") for i in range(4)]
    + _vec(("phi_d_rad", "theta_d_rad", "psi_d_rad"), "attitude_setpoint")
    + _vec(("u_pd1_n", "u_pd2_n", "u_pd3_n"), "u_pd")
    + _vec(("u_sc1_n", "u_sc2_n", "u_sc3_n"), "u_sc")
    + [("armed", "armed")],
    frame_id="base_link",
)

VEHICLE_STATE: MessageType = register_message_type(
    "taqs_msgs/msg/VehicleState",
    "std_msgs/Header header\n"
    "geometry_msgs/Vector3 position\n"
    "geometry_msgs/Vector3 velocity\n"
    "geometry_msgs/Vector3 euler\n"
    "geometry_msgs/Vector3 body_rates\n"
    "float64[4] thrust\n",
    _vec(("x_m", "y_m", "z_m"), "position")
    + _vec(("vx_m_s", "vy_m_s", "vz_m_s"), "velocity")
    + _vec(("phi_rad", "theta_rad", "psi_rad"), "euler")
    + _vec(("p_rad_s", "q_rad_s", "r_rad_s"), "body_rates")
    + [(f"thrust{i + 1}_n", f"thrust[{i}]") for i in range(4)],
    frame_id="world",
)

#: columns of a VehicleState table (``/state_estimate``, ``/ground_truth``), message order
VEHICLE_STATE_COLUMNS: tuple[str, ...] = tuple(VEHICLE_STATE.column_names)
#: its kinematic part (position W, velocity W, ZYX Euler, body rates B), without the thrusts
STATE_KINEMATIC_COLUMNS: tuple[str, ...] = VEHICLE_STATE_COLUMNS[:12]

# profile version 1.1: the barometer and the GNSS receiver (imported, outdoor flights)
FLUID_PRESSURE: MessageType = register_message_type(
    "sensor_msgs/msg/FluidPressure",
    "std_msgs/Header header\n"
    "float64 fluid_pressure\n"
    "float64 variance\n",
    [("pressure_pa", "fluid_pressure"), ("variance_pa2", "variance")],
    frame_id="base_link",
)

NAV_SAT_FIX: MessageType = register_message_type(
    "sensor_msgs/msg/NavSatFix",
    "uint8 COVARIANCE_TYPE_UNKNOWN=0\n"
    "uint8 COVARIANCE_TYPE_APPROXIMATED=1\n"
    "uint8 COVARIANCE_TYPE_DIAGONAL_KNOWN=2\n"
    "uint8 COVARIANCE_TYPE_KNOWN=3\n"
    "std_msgs/Header header\n"
    "sensor_msgs/NavSatStatus status\n"
    "float64 latitude\n"
    "float64 longitude\n"
    "float64 altitude\n"
    "float64[9] position_covariance\n"
    "uint8 position_covariance_type\n",
    [("status", "status.status"), ("latitude_deg", "latitude"),
     ("longitude_deg", "longitude"), ("altitude_m", "altitude"),
     ("cov_east_m2", "position_covariance[0]"), ("cov_north_m2", "position_covariance[4]"),
     ("cov_up_m2", "position_covariance[8]"), ("covariance_type", "position_covariance_type")],
    frame_id="gnss",
)

PROFILE_TYPES: dict[str, MessageType] = {mt.name: mt for mt in (
    IMU, MAG, RANGE, OPTICAL_FLOW, POINT_STAMPED, SETPOINT, CONTROL_OUTPUT, VEHICLE_STATE,
    FLUID_PRESSURE, NAV_SAT_FIX)}

#: the profile's topics, in the profile's order
PROFILE_TOPICS: dict[str, TopicSpec] = {s.topic: s for s in (
    TopicSpec("/imu", IMU.name, 100.0, (50.0, 1000.0), True, "base_link"),
    TopicSpec("/mag", MAG.name, 50.0, None, False, "base_link"),
    TopicSpec("/sonar", RANGE.name, 20.0, None, True, "sonar"),
    TopicSpec("/flow", OPTICAL_FLOW.name, 25.0, None, True, "flow"),
    TopicSpec("/position", POINT_STAMPED.name, None, (10.0, 25.0), False, "world"),
    TopicSpec("/setpoint", SETPOINT.name, 25.0, None, False, "world"),
    TopicSpec("/control", CONTROL_OUTPUT.name, 100.0, None, False, "base_link"),
    TopicSpec("/state_estimate", VEHICLE_STATE.name, None, None, False, "world"),
    TopicSpec("/ground_truth", VEHICLE_STATE.name, 100.0, (100.0, float("inf")), False, "world"),
    TopicSpec("/baro", FLUID_PRESSURE.name, None, (10.0, 100.0), False, "base_link"),
    TopicSpec("/gnss", NAV_SAT_FIX.name, None, (1.0, 10.0), False, "gnss"),
)}


def topic_spec(topic: str) -> TopicSpec | None:
    """The profile's spec of ``topic``, or None for a topic outside the profile."""
    return PROFILE_TOPICS.get(topic)


def profile_columns(topic: str) -> list[str]:
    """The column names of a profile topic (``/imu`` -> ``gyro_x_rad_s``, ...)."""
    spec = PROFILE_TOPICS[topic]
    return PROFILE_TYPES[spec.type].column_names
