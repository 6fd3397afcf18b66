"""Across flights: parameter jumps between consecutive flights of a vehicle, band failures.

The jump test compares each flight of a vehicle with the vehicle's previous analysed flight
(by t0; flights without a date keep the table's order after the dated ones):

    z = |p2 - p1| / sqrt(s1^2 + s2^2),   a jump when z > k  (k = 2 by default)

with p the estimates and s their standard errors. For two independent Gaussian estimates of
the same true value, z > 2 happens about 4.6 % of the time (two-sided), so over many pairs and
parameters some flags are expected by chance; k = 3 (0.27 %) is the stricter choice for large
fleets. A pair where either standard error is missing or not positive is not tested.

A slow drift (motors wearing, a changed propeller settling) hides from the pairwise test: each
step is small. The drift test fits, per vehicle and parameter, a weighted straight line to the
estimates against flight time (days since the vehicle's first dated flight; weights 1/s^2):

    slope b = sum w (x - xm)(y - ym) / sum w (x - xm)^2,  se(b) = 1 / sqrt(sum w (x - xm)^2)

with se(b) inflated by sqrt(chi2 / (n - 2)) when the scatter about the line exceeds the
standard errors (Birge ratio), and flags a drift when |b| > k se(b). It needs at least three
dated flights spanning more than zero time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from taqs.fleet._table import check_names, parameter_names
from taqs.errors import ConfigError

__all__ = [
    "BandFailure",
    "Drift",
    "Jump",
    "band_failures",
    "jump_z",
    "parameter_drifts",
    "parameter_jumps",
]


@dataclass(frozen=True)
class Jump:
    """A parameter change between two consecutive flights of a vehicle beyond k sigma."""

    vehicle: str
    parameter: str
    log_before: str
    log_after: str
    value_before: float
    std_before: float
    value_after: float
    std_after: float
    z: float
    k: float
    result_before: str = ""
    result_after: str = ""

    @property
    def delta(self) -> float:
        return self.value_after - self.value_before


@dataclass(frozen=True)
class Drift:
    """A weighted linear trend of a parameter over a vehicle's flights beyond k sigma.

    ``slope_per_day`` and ``se_per_day`` are in the parameter's unit per day; ``change`` is the
    fitted change over ``span_days``; ``n`` flights were used.
    """

    vehicle: str
    parameter: str
    slope_per_day: float
    se_per_day: float
    span_days: float
    n: int
    z: float
    k: float

    @property
    def change(self) -> float:
        return self.slope_per_day * self.span_days


@dataclass(frozen=True)
class BandFailure:
    """A flight whose measured figure is outside the paper's band."""

    vehicle: str
    log: str
    check: str
    measured: float
    bound: float
    unit: str
    result: str = ""


def jump_z(p1: float, s1: float, p2: float, s2: float) -> float:
    """``|p2 - p1| / sqrt(s1^2 + s2^2)``; NaN when a standard error is missing or <= 0."""
    if not all(math.isfinite(x) for x in (p1, s1, p2, s2)) or s1 <= 0 or s2 <= 0:
        return math.nan
    return abs(p2 - p1) / math.hypot(s1, s2)


def plain(table: pd.DataFrame) -> pd.DataFrame:
    """``table`` without its ``attrs`` (a shallow copy): pandas deep-copies a frame's attrs
    (the fleet table's parameter and check descriptions) into every result of an operation,
    which made the trend tests' per-group work most of the fleet page's time."""
    out = table.copy(deep=False)
    out.attrs = {}
    return out


def _ordered(group: pd.DataFrame) -> pd.DataFrame:
    key = group["t0_utc"] if "t0_utc" in group.columns else pd.Series(index=group.index,
                                                                      dtype=object)
    return group.assign(_k=key.fillna("~")).sort_values(["_k", "log"], kind="stable")


def _jumps_of(vehicle: str, name: str, vals: np.ndarray, stds: np.ndarray, logs: np.ndarray,
              ids: np.ndarray, k: float) -> list[Jump]:
    """The jumps of one parameter over one vehicle's ordered flights (a flight without a
    value or a standard error is skipped: its neighbours are compared)."""
    keep = np.isfinite(vals) & np.isfinite(stds)
    vals, stds, logs, ids = vals[keep], stds[keep], logs[keep], ids[keep]
    out: list[Jump] = []
    for i in range(1, vals.size):
        z = jump_z(vals[i - 1], stds[i - 1], vals[i], stds[i])
        if math.isfinite(z) and z > k:
            out.append(Jump(vehicle, name, logs[i - 1], logs[i], vals[i - 1], stds[i - 1],
                            vals[i], stds[i], z, k, ids[i - 1], ids[i]))
    return out


def parameter_jumps(table: pd.DataFrame, k: float = 2.0) -> list[Jump]:
    """Every jump beyond ``k`` standard errors of the difference, per vehicle and parameter.

    Parameters
    ----------
    table : DataFrame
        The fleet table (:func:`fleet.build_fleet_table`).
    k : float
        Threshold in standard errors of the difference (> 0).
    """
    if not (k > 0):
        raise ConfigError(f"jump threshold k must be > 0, not {k!r}")
    jumps: list[Jump] = []
    if table.empty or "vehicle" not in table.columns:
        return jumps
    names = parameter_names(table)
    table = plain(table)
    ok = table[table["status"].isin(("ok", "partial"))] if "status" in table.columns else table
    # each vehicle's flights ordered once (not once per parameter: the per-group pandas work
    # was most of the fleet page's time), then every parameter on plain arrays
    by_name: dict[str, list[Jump]] = {}
    for vehicle, group in ok.groupby("vehicle", sort=True):
        g = _ordered(group)
        logs = g["log"].astype(str).to_numpy()
        ids = (g["result"] if "result" in g.columns else g["log"]).astype(str).to_numpy()
        for name in names:
            by_name.setdefault(name, []).extend(_jumps_of(
                str(vehicle), name, g[name].astype(float).to_numpy(),
                g[f"{name}_std"].astype(float).to_numpy(), logs, ids, k))
    for name in names:  # parameter-major, vehicles in order: the order of the report
        jumps.extend(by_name.get(name, []))
    return jumps


def _drift_of(vehicle: str, name: str, x: np.ndarray, y: np.ndarray, s: np.ndarray,
              k: float) -> Drift | None:
    """The weighted straight line of one parameter over one vehicle's dated flights (``x`` in
    days), a :class:`Drift` when its slope is beyond ``k`` standard errors."""
    w = 1.0 / s**2
    xm, ym = np.sum(w * x) / np.sum(w), np.sum(w * y) / np.sum(w)
    sxx = np.sum(w * (x - xm) ** 2)
    if not (sxx > 0):
        return None
    b = np.sum(w * (x - xm) * (y - ym)) / sxx
    chi2 = np.sum(w * (y - ym - b * (x - xm)) ** 2)
    se = (1.0 / np.sqrt(sxx)) * max(1.0, np.sqrt(chi2 / (len(x) - 2)))
    z = abs(b) / se
    if z > k:
        return Drift(vehicle, name, float(b), float(se), float(x.max() - x.min()), len(x),
                     float(z), k)
    return None


def parameter_drifts(table: pd.DataFrame, k: float = 2.0) -> list[Drift]:
    """Every weighted linear trend beyond ``k`` standard errors, per vehicle and parameter."""
    if not (k > 0):
        raise ConfigError(f"drift threshold k must be > 0, not {k!r}")
    drifts: list[Drift] = []
    if table.empty or "t0_utc" not in table.columns:
        return drifts
    names = parameter_names(table)
    table = plain(table)
    ok = table[table["status"].isin(("ok", "partial"))] if "status" in table.columns else table
    t0 = pd.to_datetime(ok["t0_utc"], utc=True, errors="coerce", format="ISO8601")
    by_name: dict[str, list[Drift]] = {}
    for vehicle, group in ok.groupby("vehicle", sort=True):  # each vehicle once
        tg = t0.loc[group.index]
        dated = tg.notna().to_numpy()
        for name in names:
            y = group[name].astype(float).to_numpy()
            s = group[f"{name}_std"].astype(float).to_numpy()
            keep = np.isfinite(y) & np.isfinite(s) & (s > 0) & dated
            if keep.sum() < 3:
                continue
            x = ((tg[keep] - tg[keep].min()).dt.total_seconds() / 86_400.0).to_numpy()
            d = _drift_of(str(vehicle), name, x, y[keep], s[keep], k)
            if d is not None:
                by_name.setdefault(name, []).append(d)
    for name in names:  # parameter-major, vehicles in order
        drifts.extend(by_name.get(name, []))
    return drifts


def band_failures(table: pd.DataFrame) -> list[BandFailure]:
    """Every (flight, figure) outside the paper's band, in table order."""
    fails: list[BandFailure] = []
    checks = table.attrs.get("checks", {})
    for name in check_names(table):
        info = checks.get(name, {})
        col = table[f"{name}_pass"]
        for idx in table.index[col.fillna(True).eq(False).to_numpy()]:
            r = table.loc[idx]
            fails.append(BandFailure(str(r["vehicle"]), str(r["log"]), name, float(r[name]),
                                     float(info.get("bound", math.nan) or math.nan),
                                     str(info.get("unit", "")),
                                     str(r["result"]) if "result" in r.index else str(r["log"])))
    fails.sort(key=lambda f: (f.vehicle, f.log, f.check))
    return fails
