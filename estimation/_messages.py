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
rotor-drag model ``drag``. The types are the toolkit's own, defined in
:mod:`flightlog.toolkit_types`: ``read_flight`` decodes them whatever the caller imported.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from taqs.estimation._result import EstimationResult
from taqs.flightlog import VEHICLE_STATE_COLUMNS
from taqs.flightlog import EKF_INNOVATION, EKF_STATUS, INNOVATION_COLUMNS, STATUS_COLUMNS

__all__ = [
    "INNOVATION_COLUMNS",
    "INNOVATION_TYPE",
    "STATUS_COLUMNS",
    "STATUS_TYPE",
    "result_topics",
]

INNOVATION_TYPE = EKF_INNOVATION.name
STATUS_TYPE = EKF_STATUS.name

_VEHICLE_STATE_COLUMNS = list(VEHICLE_STATE_COLUMNS)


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
    nan = np.full(st.t_s.size, np.nan, st.position_m_W.dtype)  # one array for the four
    for c in _VEHICLE_STATE_COLUMNS[12:16]:
        vs[c] = nan
    idx = pd.Index(st.t_s, name="t_s")
    # columns are views of the trajectory arrays (copy=False: no table-sized copy)
    topics: dict[str, pd.DataFrame] = {"/state_estimate": pd.DataFrame(vs, index=idx, copy=False)}
    types = {"/state_estimate": "taqs_msgs/msg/VehicleState"}
    sc: dict[str, np.ndarray] = {}
    for i, a in enumerate("xyz"):
        sc[f"bg_{a}_rad_s"] = st.gyro_bias_rad_s[:, i]
    for i, a in enumerate("xyz"):
        sc[f"ba_{a}_m_s2"] = st.accel_bias_m_s2[:, i]
    for i, a in enumerate("xyz"):
        sc[f"sigma_{a}_m"] = st.sigma[:, i]
    for i, a in enumerate("xyz"):
        sc[f"sigma_v{a}_m_s"] = st.sigma[:, 3 + i]
    for i, a in enumerate("xyz"):
        sc[f"sigma_att_{a}_rad"] = st.sigma[:, 6 + i]
    sc["smoothed"] = np.full(st.t_s.size, bool(st.smoothed))
    status = pd.DataFrame(sc, index=idx, copy=False)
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
