"""Data-quality findings: the codes, and the checks run on every flight that is read.

=======================  ========  =============================================================
code                     severity  meaning
=======================  ========  =============================================================
``truncated``            error     the file ends inside a record: "truncated at byte N, data
                                   ends at t = T s" (every complete message before is read)
``corrupt_chunk``        error     a chunk failed decompression or its CRC: skipped, the
                                   log-time range lost is named
``undecodable``          error     messages of a topic that do not decode (short payload, bad
                                   JSON, wrong field type); they are dropped
``non_monotonic_stamp``  error     ``header.stamp`` goes backwards within a topic
``wrong_type``           error     a profile topic carries another schema; the topic is skipped
``truncated_summary``    warning   the file ends inside the summary section, after all the data
``duplicate_stamp``      warning   two consecutive messages of a topic share a stamp
``gap``                  warning   no message for more than 3 median periods (each listed)
``dropout``              warning   single missing messages (1.5 to 3 periods), or a topic that
                                   starts late or stops early relative to the log
``rate``                 warning   measured rate outside the profile's accepted range or more
                                   than 20 % off the nominal rate
``non_physical``         warning   values beyond any vehicle's range (1e300 m/s^2): set to NaN
                                   (bounds per unit: ``flightlog/_physical.py``)
``non_finite``           warning   NaN, inf or JSON null values (info for the thrusts of
                                   ``/state_estimate`` / ``/ground_truth``: NaN = unknown)
``missing_topic``        warning   a required topic of the profile is absent
``orphan_messages``      warning   messages on a channel id never defined (or too short)
``no_profile_topics``    warning   the file has no channel of the profile
``sonar_no_echo``        info      sonar range outside [min_range, max_range], NaN or inf
``flow_quality_zero``    info      optical-flow messages with quality 0 (no information)
``unsupported_encoding`` info      a channel whose message encoding has no decoder: ignored
``ignored_topic``        info      channels of types that are not registered: ignored
``channels_not_decoded`` info      channels beyond the first 256 outside the profile: counted
                                   only (``flightlog._reader.MAX_EXTRA_CHANNELS``)
``multiple_channels``    info      a topic recorded on more than one channel: concatenated
=======================  ========  =============================================================

The PX4 ULog importer's codes (``ulog_*``) are in ``CODES`` too; their meanings are in
``docs/ulog-import.md`` ("Findings").

Time ranges are seconds since the flight's ``t0_ns``.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from taqs.flightlog._columns import PROFILE_TOPICS
from taqs.flightlog._flight import Finding

__all__ = ["CODES", "quality_findings", "time_ranges"]

CODES: dict[str, str] = {
    "truncated": "error", "corrupt_chunk": "error", "undecodable": "error",
    "non_monotonic_stamp": "error", "wrong_type": "error",
    "truncated_summary": "warning", "duplicate_stamp": "warning", "gap": "warning", "dropout": "warning", "rate": "warning",
    "non_finite": "warning", "non_physical": "warning", "missing_topic": "warning", "orphan_messages": "warning",
    "no_profile_topics": "warning",
    "sonar_no_echo": "info", "flow_quality_zero": "info", "unsupported_encoding": "info",
    "ignored_topic": "info", "multiple_channels": "info", "channels_not_decoded": "info",
    # PX4 ULog import (flightlog.ulog; meanings in docs/ulog-import.md, "Findings")
    "ulog_parser_warning": "warning", "ulog_corrupt": "warning", "ulog_appended_data": "info",
    "ulog_dropout": "warning", "ulog_out_of_order": "warning", "ulog_bad_stamp": "warning",
    "ulog_instance_selected": "info", "ulog_not_multicopter": "warning",
    "ulog_vehicle_unknown": "warning", "ulog_starts_airborne": "warning",
    "ulog_no_valid_position": "warning", "ulog_position_reset": "info",
    "ulog_gnss_jump": "warning", "ulog_position_from_gnss": "info", "ulog_no_gnss_fix": "info",
    "ulog_range_not_sonar": "info", "ulog_no_downward_range": "info",
    "ulog_outputs_uavcan": "info", "ulog_outputs_unknown": "info",
    "ulog_flow_rotation": "warning", "ulog_field_missing": "warning",
    "ulog_setpoint_source": "info", "ulog_rate_low": "warning", "ulog_topics_missing": "info",
    "ulog_rotor_geometry": "info",
    "ulog_stamp_outside_log": "warning", "ulog_estimate_invalid": "info",
    "ulog_gnss_without_reference": "info", "ulog_gnss_msl": "info",
    "ulog_baro_from_altitude": "info",
}

MAX_LISTED_GAPS = 10


def time_ranges(t: np.ndarray, mask: np.ndarray) -> list[tuple[float, float]]:
    """Contiguous runs of ``mask`` as (t_first, t_last) pairs."""
    if not mask.any():
        return []
    m = mask.astype(np.int8)
    d = np.diff(np.concatenate([[0], m, [0]]))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return [(float(t[a]), float(t[b])) for a, b in zip(starts, ends)]


def _fmt_ranges(ranges: list[tuple[float, float]], limit: int = 3) -> str:
    parts = [f"{a:.3f}-{b:.3f} s" if b > a else f"{a:.3f} s" for a, b in ranges[:limit]]
    more = f" and {len(ranges) - limit} more" if len(ranges) > limit else ""
    return ", ".join(parts) + more


def _timing(topic: str, t: np.ndarray, t_log: tuple[float, float]) -> list[Finding]:
    out: list[Finding] = []
    n = t.size
    if n < 2:
        return out
    dt = np.diff(t)
    back = dt < 0
    if back.any():
        i = np.flatnonzero(back)
        out.append(Finding("error", "non_monotonic_stamp", topic,
                           f"header.stamp goes backwards {i.size} time(s), first at "
                           f"t = {t[i[0]]:.6f} s -> {t[i[0] + 1]:.6f} s",
                           float(t[i[0] + 1]), float(t[i[-1]])))
    dup = dt == 0
    if dup.any():
        i = np.flatnonzero(dup)
        out.append(Finding("warning", "duplicate_stamp", topic,
                           f"{i.size} message(s) repeat the previous stamp, first at "
                           f"t = {t[i[0]]:.6f} s", float(t[i[0]]), float(t[i[-1]])))
    # gaps and dropouts from the running maximum, so a stamp stepping back is not a gap
    dt = np.diff(np.maximum.accumulate(t))
    pos = dt[dt > 0]
    if pos.size == 0:
        return out
    period = float(np.median(pos))
    span = float(t.max() - t.min())
    rate = (n - 1) / span if span > 0 else float("nan")
    spec = PROFILE_TOPICS.get(topic)
    if spec is not None and np.isfinite(rate):
        lo, hi = spec.rate_range_hz if spec.rate_range_hz else (None, None)
        if lo is not None and hi is not None and not (0.97 * lo <= rate <= 1.03 * hi):
            out.append(Finding("warning", "rate", topic,
                               f"rate {rate:.1f} Hz outside the accepted {lo:g} to {hi:g} Hz",
                               float(t.min()), float(t.max())))
        elif spec.rate_hz is not None and abs(rate / spec.rate_hz - 1) > 0.2 and \
                spec.rate_range_hz is None:
            out.append(Finding("warning", "rate", topic,
                               f"rate {rate:.1f} Hz, nominal {spec.rate_hz:g} Hz",
                               float(t.min()), float(t.max())))
    tmax = np.maximum.accumulate(t)
    gap = dt > 3 * period
    if gap.any():
        idx = np.flatnonzero(gap)
        for i in idx[:MAX_LISTED_GAPS].tolist():
            out.append(Finding("warning", "gap", topic,
                               f"no message for {dt[i]:.3f} s ({dt[i] / period:.0f} periods) "
                               f"from t = {tmax[i]:.3f} s", float(tmax[i]), float(t[i + 1])))
        if idx.size > MAX_LISTED_GAPS:
            rest = idx[MAX_LISTED_GAPS:]
            out.append(Finding("warning", "gap", topic,
                               f"{rest.size} more gaps of up to {dt[rest].max():.3f} s",
                               float(tmax[rest[0]]), float(t[rest[-1] + 1])))
    drop = (dt > 1.5 * period) & ~gap
    if drop.any():
        idx = np.flatnonzero(drop)
        missing = int(np.sum(np.round(dt[idx] / period) - 1))
        out.append(Finding("warning", "dropout", topic,
                           f"{idx.size} dropout(s), about {missing} message(s) missing",
                           float(tmax[idx[0]]), float(t[idx[-1] + 1])))
    edge = max(1.0, 5 * period)
    if t.min() - t_log[0] > edge:
        out.append(Finding("warning", "dropout", topic,
                           f"first message at t = {t.min():.3f} s, the log starts at "
                           f"t = {t_log[0]:.3f} s", t_log[0], float(t.min())))
    if t_log[1] - t.max() > edge:
        out.append(Finding("warning", "dropout", topic,
                           f"no message after t = {t.max():.3f} s, the log ends at "
                           f"t = {t_log[1]:.3f} s", float(t.max()), t_log[1]))
    return out


def _values(topic: str, df: pd.DataFrame) -> list[Finding]:
    out: list[Finding] = []
    t = df.index.to_numpy()
    bad_cols: list[str] = []
    any_bad = np.zeros(len(df), bool)
    unknown_ok = topic in ("/state_estimate", "/ground_truth")
    info_cols: list[str] = []
    info_bad = np.zeros(len(df), bool)
    for c in df.columns:
        v = df[c].to_numpy()
        if v.dtype.kind != "f":
            continue
        bad = ~np.isfinite(v)
        if topic == "/sonar" and c == "range_m":
            continue  # NaN / inf range is "no echo" (sonar_no_echo), not a fault
        if bad.any():
            if unknown_ok and c.startswith("thrust"):
                info_cols.append(f"{c} ({int(bad.sum())})")
                info_bad |= bad
            else:
                bad_cols.append(f"{c} ({int(bad.sum())})")
                any_bad |= bad
    if bad_cols:
        r = time_ranges(t, any_bad)
        out.append(Finding("warning", "non_finite", topic,
                           f"NaN/inf/null in {', '.join(bad_cols)}, at {_fmt_ranges(r)}",
                           r[0][0], r[-1][1]))
    if info_cols:
        r = time_ranges(t, info_bad)
        out.append(Finding("info", "non_finite", topic,
                           f"unknown (NaN) values in {', '.join(info_cols)}", r[0][0], r[-1][1]))
    if topic == "/sonar" and {"range_m", "min_range_m", "max_range_m"} <= set(df.columns):
        rng = df["range_m"].to_numpy()
        with np.errstate(invalid="ignore"):
            no_echo = ~np.isfinite(rng) | (rng < df["min_range_m"].to_numpy()) | \
                (rng > df["max_range_m"].to_numpy())
        if no_echo.any():
            r = time_ranges(t, no_echo)
            out.append(Finding("info", "sonar_no_echo", topic,
                               f"{int(no_echo.sum())} of {len(df)} readings without echo "
                               f"(outside [min_range, max_range], NaN or inf), at "
                               f"{_fmt_ranges(r)}", r[0][0], r[-1][1]))
    if topic == "/flow" and "quality" in df.columns:
        q0 = df["quality"].to_numpy() == 0
        if q0.any():
            r = time_ranges(t, q0)
            out.append(Finding("info", "flow_quality_zero", topic,
                               f"{int(q0.sum())} of {len(df)} messages with quality 0, at "
                               f"{_fmt_ranges(r)}", r[0][0], r[-1][1]))
    return out


def quality_findings(topics: dict[str, pd.DataFrame]) -> list[Finding]:
    """The timing and value checks of every topic (see the module table)."""
    non_empty = [df for df in topics.values() if len(df)]
    if not non_empty:
        return []
    t_log = (min(float(df.index.min()) for df in non_empty),
             max(float(df.index.max()) for df in non_empty))
    out: list[Finding] = []
    for topic, df in topics.items():
        if len(df) == 0:
            continue
        out.extend(_timing(topic, df.index.to_numpy(), t_log))
        out.extend(_values(topic, df))
    return out
