"""Turn the arrays of a closed-loop run into a :class:`flightlog.Flight` of the profile."""

from __future__ import annotations

import numpy as np
import pandas as pd

from taqs.flightlog import PROFILE_TOPICS, profile_columns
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

#: column names per topic, in the order the loop records them: the profile's (one place,
#: ``flightlog.columns``)
COLUMNS: dict[str, list[str]] = {t: profile_columns(t) for t in PROFILE_TOPICS}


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
