"""The toolkit's own message types (its outputs), beside the profile's (:mod:`flightlog.columns`).

``taqs ekf-replay`` writes ``/ekf/status`` (:data:`EKF_STATUS`) and ``/ekf/innovation/<sensor>``
(:data:`EKF_INNOVATION`). They are defined here, in the reader's layer, so that
:func:`flightlog.read_flight` decodes them whatever the caller imported:
:func:`default_message_types` (its default ``types``) is the profile's and these, a fixed set.
A type registered with :func:`flightlog.register_message_type` is written by ``write_flight``;
``read_flight`` decodes it only when it is passed in ``types=`` (so what a read returns never
depends on what some module registered earlier in the process).
"""

from __future__ import annotations

from taqs.flightlog._columns import PROFILE_TYPES
from taqs.flightlog._msgdef import MessageType, register_message_type

__all__ = ["EKF_INNOVATION", "EKF_STATUS", "INNOVATION_COLUMNS", "RATES_SETPOINT", "STATUS_COLUMNS",
           "TOOLKIT_TYPES", "default_message_types"]

_INNOVATION_DEF = (
    "std_msgs/Header header\n"
    "uint8 dof                 # dimension of the measurement\n"
    "float64[3] innovation     # measured - predicted, sensor units; NaN past dof\n"
    "float64 nis               # y^T S^-1 y; NaN when out of the working range\n"
    "float64 nis_lower         # two-sided 95 % bounds of one NIS sample\n"
    "float64 nis_upper\n"
    "float64 gate              # NIS above: rejected\n"
    "uint8 status              # 0 used, 1 rejected, 2 out of range, 3 re-acquired\n")
INNOVATION_COLUMNS = [("dof", "dof"), ("innovation_0", "innovation[0]"),
                      ("innovation_1", "innovation[1]"), ("innovation_2", "innovation[2]"),
                      ("nis", "nis"), ("nis_lower", "nis_lower"), ("nis_upper", "nis_upper"),
                      ("gate", "gate"), ("status", "status")]

_STATUS_DEF = (
    "std_msgs/Header header\n"
    "geometry_msgs/Vector3 gyro_bias        # rad/s, B\n"
    "geometry_msgs/Vector3 accel_bias       # m/s^2, B\n"
    "geometry_msgs/Vector3 position_sigma   # m, W\n"
    "geometry_msgs/Vector3 velocity_sigma   # m/s, W\n"
    "geometry_msgs/Vector3 attitude_sigma   # rad, body-side rotation vector\n"
    "bool smoothed\n")
STATUS_COLUMNS = ([(f"bg_{a}_rad_s", f"gyro_bias.{a}") for a in "xyz"]
                  + [(f"ba_{a}_m_s2", f"accel_bias.{a}") for a in "xyz"]
                  + [(f"sigma_{a}_m", f"position_sigma.{a}") for a in "xyz"]
                  + [(f"sigma_v{a}_m_s", f"velocity_sigma.{a}") for a in "xyz"]
                  + [(f"sigma_att_{a}_rad", f"attitude_sigma.{a}") for a in "xyz"]
                  + [("smoothed", "smoothed")])

EKF_INNOVATION: MessageType = register_message_type(
    "taqs_msgs/msg/EkfInnovation", _INNOVATION_DEF, INNOVATION_COLUMNS, frame_id="ekf")
EKF_STATUS: MessageType = register_message_type(
    "taqs_msgs/msg/EkfStatus", _STATUS_DEF, STATUS_COLUMNS, frame_id="ekf")

#: ``/rates_setpoint``: PX4's body-rate setpoint (the attitude loop's output, the rate loop's
#: input). The profile (docs/log-profile.md) has no place for it (the paper's controller has no
#: rate reference): an extra topic, which profile readers ignore (docs/deviations.md).
RATES_SETPOINT: MessageType = register_message_type(
    "taqs_msgs/msg/RatesSetpoint",
    "std_msgs/Header header\n"
    "geometry_msgs/Vector3 body_rates   # p_d, q_d, r_d, rad/s, B (FLU)\n"
    "float64 thrust                     # collective thrust command along +z_B, 0..1\n",
    [("p_d_rad_s", "body_rates.x"), ("q_d_rad_s", "body_rates.y"), ("r_d_rad_s", "body_rates.z"),
     ("thrust_normalised", "thrust")], frame_id="base_link")

#: the toolkit's own types by schema name (its outputs, and what its importers write beyond the
#: profile)
TOOLKIT_TYPES: dict[str, MessageType] = {
    mt.name: mt for mt in (EKF_INNOVATION, EKF_STATUS, RATES_SETPOINT)}


def default_message_types() -> dict[str, MessageType]:
    """What ``read_flight`` decodes by default (a fixed set, a new dict each call): the
    profile's types and the toolkit's own (:data:`TOOLKIT_TYPES`). Not those registered with
    ``register_message_type``: pass ``types={**default_message_types(), mt.name: mt}``.

    >>> sorted(t for t in default_message_types() if t.startswith("taqs_msgs"))[:2]
    ['taqs_msgs/msg/ControlOutput', 'taqs_msgs/msg/EkfInnovation']
    """
    return {**PROFILE_TYPES, **TOOLKIT_TYPES}
