"""The EKF replay's output as profile-style tables and its message types.

:func:`result_topics` turns an :class:`~estimation.EstimationResult` into DataFrames
ready for ``flightlog.write_flight`` (pure conversion; writing is the CLI's job):

=========================  ===============================  =====================================
topic                      type                             content
=========================  ===============================  =====================================
``/state_estimate``        ``taqs_msgs/msg/VehicleState``   position, velocity, Euler, body rates
``/ekf/status``            ``taqs_msgs/msg/EkfStatus``      biases and one-sigma of the states
``/ekf/innovation/<s>``    ``taqs_msgs/msg/EkfInnovation``  per sensor: innovation, NIS, bounds,
                                                            gate, outcome
=========================  ===============================  =====================================

Sensors ``<s>``: ``sonar``, ``flow``, ``mag`` (heading), ``mag_vector`` (3 axes),
``position``, ``position_z``, the landed pseudo-measurements ``zupt``, ``level`` and the
rotor-drag model ``drag``. The types are registered with ``flightlog.register_message_type`` when
this module is imported, so ``read_flight`` decodes them in any process that imports
``estimation``.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from taqs.estimation._result import EstimationResult

__all__ = [
    "INNOVATION_COLUMNS",
    "INNOVATION_TYPE",
    "STATUS_COLUMNS",
    "STATUS_TYPE",
    "register_types",
    "result_topics",
]

INNOVATION_TYPE = "taqs_msgs/msg/EkfInnovation"
STATUS_TYPE = "taqs_msgs/msg/EkfStatus"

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

_VEHICLE_STATE_COLUMNS = ["x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s", "phi_rad",
                          "theta_rad", "psi_rad", "p_rad_s", "q_rad_s", "r_rad_s",
                          "thrust1_n", "thrust2_n", "thrust3_n", "thrust4_n"]


def register_types() -> None:
    """Register the two message types with flightlog (idempotent)."""
    from taqs.flightlog import register_message_type

    register_message_type(INNOVATION_TYPE, _INNOVATION_DEF, INNOVATION_COLUMNS,
                          frame_id="ekf")
    register_message_type(STATUS_TYPE, _STATUS_DEF, STATUS_COLUMNS, frame_id="ekf")


def result_topics(result: EstimationResult) -> tuple[dict[str, pd.DataFrame], dict[str, str]]:
    """``(topics, types)`` of the result: the tables above, index ``t_s``."""
    st = result.states
    # the /state_estimate columns straight from the arrays (StateTrajectory.to_frame's table
    # of every column would be a transient copy of 45 columns per IMU sample)
    vs: dict[str, np.ndarray] = {}
    for block, names in ((st.position_m_W, _VEHICLE_STATE_COLUMNS[0:3]),
                         (st.velocity_m_s_W, _VEHICLE_STATE_COLUMNS[3:6]),
                         (st.euler_rad, _VEHICLE_STATE_COLUMNS[6:9]),
                         (st.body_rates_rad_s, _VEHICLE_STATE_COLUMNS[9:12])):
        for i, c in enumerate(names):
            vs[c] = block[:, i]
    for c in _VEHICLE_STATE_COLUMNS[12:16]:
        vs[c] = np.full(st.t_s.size, np.nan)
    topics: dict[str, pd.DataFrame] = {
        "/state_estimate": pd.DataFrame(vs, index=pd.Index(st.t_s, name="t_s"))}
    types = {"/state_estimate": "taqs_msgs/msg/VehicleState"}
    idx = pd.Index(st.t_s, name="t_s")
    status = pd.DataFrame(index=idx)
    for i, a in enumerate("xyz"):
        status[f"bg_{a}_rad_s"] = st.gyro_bias_rad_s[:, i]
    for i, a in enumerate("xyz"):
        status[f"ba_{a}_m_s2"] = st.accel_bias_m_s2[:, i]
    for i, a in enumerate("xyz"):
        status[f"sigma_{a}_m"] = st.sigma[:, i]
    for i, a in enumerate("xyz"):
        status[f"sigma_v{a}_m_s"] = st.sigma[:, 3 + i]
    for i, a in enumerate("xyz"):
        status[f"sigma_att_{a}_rad"] = st.sigma[:, 6 + i]
    status["smoothed"] = np.full(st.t_s.size, bool(st.smoothed))
    topics["/ekf/status"] = status
    types["/ekf/status"] = STATUS_TYPE
    for name, tr in result.innovations.items():
        m = tr.t_s.size
        df = pd.DataFrame(index=pd.Index(tr.t_s.astype(float), name="t_s"))
        df["dof"] = np.full(m, tr.dof, dtype=np.uint8)
        for i in range(3):
            df[f"innovation_{i}"] = tr.innovation[:, i] if i < tr.dof else np.full(m, np.nan)
        df["nis"] = tr.nis
        df["nis_lower"] = np.full(m, tr.bounds[0])
        df["nis_upper"] = np.full(m, tr.bounds[1])
        df["gate"] = np.full(m, tr.gate)
        df["status"] = tr.status.astype(np.uint8)
        topic = f"/ekf/innovation/{name}"
        topics[topic] = df
        types[topic] = INNOVATION_TYPE
    return topics, types
