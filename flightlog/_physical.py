"""Physical plausibility of decoded values: what no quadrotor log can hold becomes NaN.

A value is *non-physical* when its magnitude exceeds the bound of its column's unit (the unit
is in the column name, ``docs/log-columns.md``): 1e300 m/s^2 is not a measurement, and letting
it through makes the EKF's covariance overflow (``LinAlgError``) and the identification's
least squares meaningless. :func:`mask_non_physical` sets such values to NaN (NaN is "not
measured" everywhere downstream: the EKF skips the sample, the identification's segments
exclude it) and returns one ``non_physical`` finding per topic naming the columns.

The bounds are generous, many orders of magnitude above any real vehicle (a gyro saturates
near 35 rad/s, an accelerometer near 160 m/s^2), so they never touch real or synthetic data;
what they catch (1e300, 1e308) would overflow a covariance (1e12 squared is still finite).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from taqs.flightlog._flight import Finding

__all__ = ["UNIT_BOUNDS", "bound_of", "mask_columns", "mask_non_physical"]

#: |value| bound per unit suffix of a column name (longest suffix first)
UNIT_BOUNDS: dict[str, float] = {
    "_rad_s2": 1e9,    # angular acceleration
    "_rad_s": 1e7,     # rates (a gyro saturates at ~35), flow
    "_m_s2": 1e8,      # acceleration
    "_m_s": 1e8,       # velocity
    "_rad": 1e9,       # angles (an unwrapped yaw may grow)
    "_m": 1e12,        # position, range
    "_t": 1e4,         # magnetic field, tesla (earth: 5e-5; synthetic logs use unit scale)
    "_n": 1e9,         # force, newton (or normalised commands)
    "_s": 1e9,         # durations (flow integration time)
}


def bound_of(column: str) -> float | None:
    """The magnitude bound of a column by its unit suffix, or None (no unit: not checked)."""
    for suffix, b in UNIT_BOUNDS.items():
        if column.endswith(suffix):
            return b
    return None


def _fmt(t: np.ndarray) -> str:
    return f"{t.min():.3f} to {t.max():.3f} s" if t.size else "-"


def mask_columns(topic: str, t_s: np.ndarray, cols: dict[str, np.ndarray]) -> Finding | None:
    """Set non-physical float values of ``cols`` to NaN (replacing the arrays in the dict);
    a warning finding naming the columns, or None. ``t_s``: the rows' times (s)."""
    hits: list[str] = []
    rows: np.ndarray | None = None
    for col, v in cols.items():
        b = bound_of(str(col))
        if b is None or v.dtype.kind != "f":
            continue
        # finite but huge; inf keeps its meaning (a sonar's +inf: no echo; non_finite)
        with np.errstate(invalid="ignore"):
            bad = np.isfinite(v) & (np.abs(v) > b)
        if bad.any():
            hits.append(f"{col} ({int(bad.sum())} beyond +/-{b:g})")
            rows = bad if rows is None else rows | bad
            v = v.copy()
            v[bad] = np.nan
            cols[col] = v
    if not hits or rows is None:
        return None
    t = np.asarray(t_s, dtype=float)[rows]
    return Finding("warning", "non_physical", topic,
                   f"values beyond any vehicle's physical range set to NaN (not measured): "
                   f"{', '.join(hits)}, at {_fmt(t)}", float(t.min()), float(t.max()))


def mask_non_physical(frames: dict[str, pd.DataFrame]) -> list[Finding]:
    """:func:`mask_columns` over every frame, in place; one warning finding per topic."""
    out: list[Finding] = []
    for topic, df in frames.items():
        cols = {str(c): df[c].to_numpy() for c in df.columns}
        f = mask_columns(topic, df.index.to_numpy(dtype=float), cols)
        if f is not None:
            for c, v in cols.items():
                if v is not df[c].to_numpy():
                    df[c] = v
            out.append(f)
    return out
