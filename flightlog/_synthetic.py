"""Synthetic profile flights for tests and benchmarks (random values, nominal rates).

Not a simulation (``sim`` flies the vehicle): the values are noise around plausible levels, so
that readers, writers and checks can be exercised on any length of log without a file.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from taqs.flightlog._columns import PROFILE_TOPICS, PROFILE_TYPES
from taqs.flightlog._flight import Flight

__all__ = ["NOMINAL_RATES_HZ", "synthetic_flight"]

#: rate used for each topic (the profile's nominal rate; 25 Hz for /position,
#: 100 Hz for /state_estimate and /ground_truth)
NOMINAL_RATES_HZ: dict[str, float] = {
    "/imu": 100.0, "/mag": 50.0, "/sonar": 20.0, "/flow": 25.0, "/position": 25.0,
    "/setpoint": 25.0, "/control": 100.0, "/state_estimate": 100.0, "/ground_truth": 100.0,
    "/baro": 20.0, "/gnss": 5.0,
}


def synthetic_flight(duration_s: float, rng: np.random.Generator,
                     topics: list[str] | None = None, t0_ns: int = 1_708_730_000_000_000_000,
                     rates_hz: dict[str, float] | None = None) -> Flight:
    """A flight of every profile topic at nominal rates, with random values.

    Parameters
    ----------
    duration_s : float
        Length (s); each topic starts at ``t_s = 0``.
    rng : numpy.random.Generator
        Source of the values.
    topics : list of str, optional
        Which profile topics (default: all).
    t0_ns : int
        Epoch of ``t_s = 0`` (ns).
    rates_hz : dict, optional
        Overrides of :data:`NOMINAL_RATES_HZ`.
    """
    if duration_s <= 0:
        raise ValueError(f"duration_s must be > 0, not {duration_s}")
    rates = dict(NOMINAL_RATES_HZ, **(rates_hz or {}))
    frames: dict[str, pd.DataFrame] = {}
    types: dict[str, str] = {}
    for topic in topics or list(PROFILE_TOPICS):
        spec = PROFILE_TOPICS[topic]
        mt = PROFILE_TYPES[spec.type]
        n = int(np.floor(duration_s * rates[topic])) + 1
        # stamps on a whole-nanosecond grid, as a recorder's would be
        t = np.arange(n, dtype=np.int64) * int(round(1e9 / rates[topic])) / 1e9
        cols: dict[str, np.ndarray] = {}
        for c in mt.column_names:
            dt = mt.column_dtype(c)
            if dt == np.dtype(bool):
                cols[c] = rng.random(n) > 0.1
            elif dt.kind in "ui":
                cols[c] = rng.integers(0, 256, n).astype(dt)
            else:
                cols[c] = rng.normal(0.0, 1.0, n)
        if topic == "/sonar":
            cols["min_range_m"] = np.full(n, 0.03, np.float32).astype(np.float64)
            cols["max_range_m"] = np.full(n, 4.0)
            cols["range_m"] = rng.uniform(0.1, 2.0, n).astype(np.float32).astype(np.float64)
        if topic == "/imu":
            cols["accel_z_m_s2"] = 9.81 + 0.05 * rng.normal(size=n)
        frames[topic] = pd.DataFrame(cols, index=pd.Index(t, name="t_s"))
        types[topic] = spec.type
    return Flight(topics=frames, t0_ns=int(t0_ns),
                  metadata={"taqs.vehicle": {"mass_kg": "1.3", "arm_length_m": "0.325",
                                             "frame": "plus"},
                            "taqs.flight": {"case": "hover", "controller": "robust"}},
                  findings=[], types=types, encoding=None, source=None)
