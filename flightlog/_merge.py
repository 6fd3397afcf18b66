"""One table of every topic aligned on a base time (the IMU's): what ``taqs export`` writes.

Each topic is brought onto the base topic's ``t_s`` by one of two rules, never extrapolating:

- **linear**: linear interpolation between the two samples around each base time, for the
  continuous signals (``/mag``, ``/sonar``, ``/flow`` rates, ``/position``,
  ``/state_estimate``, ``/ground_truth``, and any float column not listed below). NaN outside
  the topic's first..last stamp and where the two samples are more than
  :data:`MAX_GAP_PERIODS` median periods apart (no bridging of dropouts). A NaN neighbour gives
  NaN (sonar "no echo" stays no echo).
- **hold**: the previous sample's value (zero-order hold), for what is piecewise constant by
  nature: ``/setpoint`` (references), ``/control`` (the actuators hold the commanded value),
  ``/flow`` ``quality`` and every integer or bool column (``armed``). Missing before the
  topic's first stamp and more than :data:`MAX_GAP_PERIODS` periods after the sample held.

Columns are named ``<topic>.<column>`` with the leading slash dropped (``sonar.range_m``);
the base topic's own columns keep the same scheme (``imu.gyro_x_rad_s``). Integer and bool
columns become pandas nullable types (``UInt8``, ``boolean``) so that "missing" is possible.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from taqs.flightlog._flight import Flight

__all__ = ["HOLD_TOPICS", "MAX_GAP_PERIODS", "align_flight", "alignment_rule"]

#: topics aligned by previous-value hold (all their columns)
HOLD_TOPICS = frozenset({"/setpoint", "/control"})
#: no interpolation or hold across more than this many median periods of the topic
MAX_GAP_PERIODS = 3.0


def alignment_rule(topic: str, column: str, dtype: np.dtype) -> str:
    """``"linear"`` or ``"hold"`` for a column (see the module docstring)."""
    if topic in HOLD_TOPICS or dtype.kind in "biu" or column == "quality":
        return "hold"
    return "linear" if dtype.kind == "f" else "hold"


def _prepared(df: pd.DataFrame) -> tuple[np.ndarray, pd.DataFrame]:
    """Sorted by stamp (stable), duplicates keep the last message."""
    t = df.index.to_numpy(dtype=np.float64)
    if t.size > 1 and np.any(np.diff(t) <= 0):
        order = np.argsort(t, kind="stable")
        t = t[order]
        df = df.iloc[order]
        keep = np.ones(t.size, bool)
        keep[:-1] = t[1:] != t[:-1]
        t = t[keep]
        df = df.iloc[keep]
    return t, df


def align_flight(flight: Flight, base: str = "/imu", topics: list[str] | None = None) -> pd.DataFrame:
    """All topics on the base topic's time stamps.

    Parameters
    ----------
    flight : Flight
    base : str
        Topic whose ``t_s`` is the time base (``flight.require`` checks it).
    topics : list of str, optional
        Topics to include (default: all, base first).

    Returns
    -------
    DataFrame
        Index ``t_s`` (the base topic's, in its order), columns ``<topic>.<column>``.
    """
    base_df = flight.require(base, needed_by="the merged table")
    tq = base_df.index.to_numpy(dtype=np.float64)
    names = [base] + [t for t in (topics or list(flight.topics)) if t != base]
    out: dict[str, object] = {}
    for topic in names:
        df = flight.topics.get(topic)
        if df is None:
            continue
        prefix = topic.strip("/").replace("/", "_")
        if topic == base:
            for c in df.columns:
                out[f"{prefix}.{c}"] = df[c].to_numpy()
            continue
        t, df = _prepared(df)
        if t.size == 0:
            continue
        period = float(np.median(np.diff(t))) if t.size > 1 else np.inf
        max_gap = MAX_GAP_PERIODS * period
        # index of the sample at or before each query time
        j = np.searchsorted(t, tq, side="right") - 1
        inside = (j >= 0) & (tq <= t[-1])
        jc = np.clip(j, 0, t.size - 1)
        jn = np.clip(j + 1, 0, t.size - 1)
        gap = t[jn] - t[jc]
        exact = inside & (t[jc] == tq)
        lin_ok = inside & (exact | (gap <= max_gap))
        hold_ok = (j >= 0) & (tq - t[jc] <= max_gap)
        with np.errstate(invalid="ignore", divide="ignore"):
            w = np.where(gap > 0, (tq - t[jc]) / np.where(gap > 0, gap, 1.0), 0.0)
        for c in df.columns:
            v = df[c].to_numpy()
            rule = alignment_rule(topic, c, v.dtype)
            name = f"{prefix}.{c}"
            if rule == "linear":
                vf = v.astype(np.float64)
                with np.errstate(invalid="ignore", over="ignore"):
                    res = vf[jc] + w * (vf[jn] - vf[jc])
                res = np.where(exact, vf[jc], res)
                res[~lin_ok] = np.nan
                out[name] = res
            else:
                held = v[jc]
                if v.dtype.kind == "f":
                    held = held.astype(np.float64)
                    held[~hold_ok] = np.nan
                    out[name] = held
                else:
                    kind = "boolean" if v.dtype.kind == "b" else str(v.dtype).capitalize()
                    if kind.startswith("Uint"):
                        kind = "U" + kind[1:].capitalize()
                    s = pd.array(held, dtype=kind)
                    s[~hold_ok] = pd.NA
                    out[name] = s
    return pd.DataFrame(out, index=pd.Index(tq, name="t_s"))
