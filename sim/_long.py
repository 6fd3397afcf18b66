"""Long, fast-IMU logs for scale tests: a simulated flight written with its IMU resampled.

The closed loop flies at its 100 Hz rate (the controller, the onboard estimator and every
topic but the IMU stay at their rates). For an IMU of ``imu_rate_hz`` above that, each
100 Hz IMU sample interval is filled by linear interpolation of the recorded samples, and
white noise is added so that the noise density stays the sensor's (its 100 Hz sigma times
``sqrt(imu_rate_hz / 100 - 1)`` on top of the interpolated, band-limited recording). It is
not a 1 kHz simulation of the vehicle -- vibration and dynamics above 50 Hz are absent -- it
is a log of the size and rate a 1 kHz flight computer writes, for memory and speed.

The log is written in parts of :data:`PART_S` seconds through :class:`flightlog.FlightWriter`:
only one part's 1 kHz IMU exists at a time.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any

import numpy as np
import pandas as pd

from taqs.progress import ProgressCallback

__all__ = ["PART_S", "resample_imu", "write_long_simulation"]

#: seconds of log encoded and written at a time
PART_S = 60.0


def resample_imu(imu: pd.DataFrame, rate_hz: float, sigma: np.ndarray,
                 rng: np.random.Generator, t_lo: float, t_hi: float) -> pd.DataFrame:
    """The IMU table at ``rate_hz`` on ``t_lo <= t < t_hi`` (s, whole nanoseconds).

    ``imu`` the recorded table (index ``t_s``), ``sigma`` (6,) the white noise added per
    column (rad/s for the gyro, m/s^2 for the accelerometer).
    """
    step_ns = int(round(1e9 / rate_hz))
    k0 = int(np.ceil(round(t_lo * 1e9) / step_ns))
    k1 = int(np.ceil(round(t_hi * 1e9) / step_ns))
    t_end = float(imu.index[-1])
    t = np.arange(k0, k1, dtype=np.int64) * step_ns / 1e9
    t = t[t <= t_end]
    src_t = imu.index.to_numpy(np.float64)
    cols = {}
    for j, c in enumerate(imu.columns):
        v = np.interp(t, src_t, imu[c].to_numpy(np.float64))
        cols[c] = v + rng.normal(0.0, float(sigma[j]), t.size)
    return pd.DataFrame(cols, index=pd.Index(t, name="t_s", dtype="float64"))


def write_long_simulation(result: Any, path: str | os.PathLike[str], imu_rate_hz: float,
                          encoding: str = "ros2", progress: ProgressCallback | None = None
                          ) -> None:
    """Write ``result`` (a :class:`sim.SimResult`) with its IMU at ``imu_rate_hz``, in parts.

    The truth beside the log is written by the caller (``taqs simulate``): the vehicle is
    the one simulated.
    """
    from taqs.flightlog import FlightWriter

    flight = result.flight
    s = result.sensors
    base_rate = float(s.imu_rate_hz)
    extra = np.sqrt(max(imu_rate_hz / base_rate - 1.0, 0.0))
    sigma = np.array([s.gyro_noise_rad_s] * 3 + [s.accel_noise_m_s2] * 3) * extra
    rng = np.random.default_rng([int(result.seed), int(round(imu_rate_hz))])
    duration = max(float(df.index[-1]) for df in flight.topics.values() if len(df))
    md = {k: dict(v) for k, v in flight.metadata.items()}
    md.setdefault("taqs.flight", {})["imu_resampled_hz"] = repr(float(imu_rate_hz))
    first = dataclasses.replace(flight, metadata=md,
                                topics={t: df.iloc[:0] for t, df in flight.topics.items()})
    n_parts = int(np.floor(duration / PART_S)) + 1
    with FlightWriter(path, first, encoding) as w:
        for i in range(n_parts):
            lo, hi = i * PART_S, (i + 1) * PART_S
            topics = {}
            for t, df in flight.topics.items():
                if t == "/imu":
                    topics[t] = resample_imu(df, imu_rate_hz, sigma, rng, lo, hi)
                else:
                    ix = df.index.to_numpy(np.float64)
                    topics[t] = df.iloc[int(np.searchsorted(ix, lo)):int(np.searchsorted(ix, hi))]
            w.write(dataclasses.replace(first, topics=topics))
            if progress is not None:
                progress(i + 1, n_parts)
