"""Turn the arrays of a closed-loop run into a :class:`flightlog.Flight` of the profile."""

from __future__ import annotations

import numpy as np
import pandas as pd

from taqs.sim._closed_loop import LoopLog

__all__ = ["T0_NS", "TOPIC_TYPES", "flight_from_log"]

#: the absolute epoch of t_s = 0 in the simulated logs: 2026-01-01T00:00:00Z
T0_NS = 1_767_225_600 * 1_000_000_000

#: topic -> schema name of the simulated logs (docs/log-profile.md)
TOPIC_TYPES: dict[str, str] = {
    "/imu": "sensor_msgs/msg/Imu",
    "/mag": "sensor_msgs/msg/MagneticField",
    "/sonar": "sensor_msgs/msg/Range",
    "/flow": "taqs_msgs/msg/OpticalFlow",
    "/position": "geometry_msgs/msg/PointStamped",
    "/setpoint": "taqs_msgs/msg/Setpoint",
    "/control": "taqs_msgs/msg/ControlOutput",
    "/state_estimate": "taqs_msgs/msg/VehicleState",
    "/ground_truth": "taqs_msgs/msg/VehicleState",
}

_STATE_COLS = ["x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s", "phi_rad", "theta_rad",
               "psi_rad", "p_rad_s", "q_rad_s", "r_rad_s", "thrust1_n", "thrust2_n",
               "thrust3_n", "thrust4_n"]
#: column names per topic, in the order the loop records them (docs/architecture.md)
COLUMNS: dict[str, list[str]] = {
    "/imu": ["gyro_x_rad_s", "gyro_y_rad_s", "gyro_z_rad_s", "accel_x_m_s2", "accel_y_m_s2",
             "accel_z_m_s2"],
    "/mag": ["mag_x_t", "mag_y_t", "mag_z_t"],
    "/sonar": ["range_m", "min_range_m", "max_range_m"],
    "/flow": ["integration_time_s", "flow_x_rad_s", "flow_y_rad_s", "quality"],
    "/position": ["x_m", "y_m", "z_m"],
    "/setpoint": ["x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s", "ax_m_s2", "ay_m_s2",
                  "az_m_s2", "yaw_rad", "yaw_rate_rad_s", "yaw_acc_rad_s2"],
    "/control": ["thrust1_n", "thrust2_n", "thrust3_n", "thrust4_n", "u1_n", "u2_n", "u3_n",
                 "u4_n", "phi_d_rad", "theta_d_rad", "psi_d_rad", "u_pd1_n", "u_pd2_n",
                 "u_pd3_n", "u_sc1_n", "u_sc2_n", "u_sc3_n", "armed"],
    "/state_estimate": _STATE_COLS,
    "/ground_truth": _STATE_COLS,
}


def _frame(t: np.ndarray, v: np.ndarray, cols: list[str]) -> pd.DataFrame:
    df = pd.DataFrame(v, columns=cols, index=pd.Index(t, name="t_s", dtype="float64"))
    if "quality" in df.columns:
        df["quality"] = df["quality"].astype(np.uint8)
    if "armed" in df.columns:
        df["armed"] = df["armed"].astype(bool)
    return df


def flight_from_log(log: LoopLog, metadata: dict[str, dict[str, str]]):
    """A :class:`flightlog.Flight` of the run: every profile topic, stamps relative to T0_NS.

    Stamps are rounded to whole nanoseconds of ``T0_NS + t`` so that a written and re-read
    log gives the same index.
    """
    from taqs.flightlog import Flight

    parts = {"/imu": log.imu, "/mag": log.mag, "/sonar": log.sonar, "/flow": log.flow,
             "/position": log.position, "/setpoint": log.setpoint, "/control": log.control,
             "/state_estimate": log.state_estimate, "/ground_truth": log.ground_truth}
    topics = {}
    for name, (t, v) in parts.items():
        t_ns = np.round(t * 1e9).astype(np.int64)
        topics[name] = _frame(t_ns / 1e9, v, COLUMNS[name])
    return Flight(topics=topics, t0_ns=T0_NS, metadata=metadata, findings=[],
                  types=dict(TOPIC_TYPES), encoding=None, source=None)
