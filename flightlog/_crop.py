"""Cut a window and a topic subset out of a :class:`Flight`, optionally anonymised.

:func:`crop_flight` is a pure function on a ``Flight`` (no file is opened here; ``taqs crop`` reads
and writes). The window ``[start_s, end_s]`` is in the source's ``t_s``; the result is re-based
so that its earliest kept stamp is ``t_s = 0`` and its ``t0_ns`` that stamp, exactly what reading
the written file back gives (``read_flight(write_flight(crop_flight(f)))`` equals
``crop_flight(f)``): every row's stamp is taken as the whole nanoseconds ``rint(t_s * 1e9)``, as
the writer writes it, and the new ``t_s`` is computed from integer nanoseconds.

Metadata values that are times since ``t0`` (:data:`TIME_KEYS`) are shifted with the window;
``duration_s`` becomes the window's; totals that a crop makes wrong (:data:`DROPPED_ON_CROP`) are
dropped. A ``taqs.crop`` record says what was cut (the window in the source's ``t_s``, the topics,
whether anonymised).

Anonymisation (``anonymise=True``) follows one rule, :data:`ANONYMISE_RULE` (docs/crop.md):

- absolute time: ``t0_ns`` becomes :data:`ANON_T0_NS` (2000-01-01T00:00:00Z); only time since
  the first kept stamp survives;
- GNSS position: every fix of a topic with ``lat*``/``lon*`` columns (the profile's
  ``/gnss``; a ``NavSatFix`` topic without them is an error, never copied as it is) is moved rigidly so that the first finite fix sits at :data:`ANON_ORIGIN`
  (0 deg N, 0 deg E, 0 m above the ellipsoid): the track keeps its shape (local east-north-up
  offsets from the first fix are kept exactly, to float rounding), not where it was;
- metadata: an allow-list. Only the keys in :data:`ANON_KEEP` (physical constants of the
  vehicle, the rotor layout, the controller's gains, what was flown) are kept; every other
  key and every other record (serial numbers, vehicle ids, hardware UUIDs, file names, time
  bases, operator strings) is dropped; ``taqs.vehicle`` ``vehicle_id`` becomes ``anonymous``;
- findings are dropped (they name the source's times); the reader finds them again.

Local positions in W (``/position``, ``/state_estimate``) are relative to the take-off point
already and are kept.
"""

from __future__ import annotations

import copy
import fnmatch
from collections.abc import Iterable, Mapping, Sequence

import numpy as np
import pandas as pd

from taqs.flightlog._flight import Flight
from taqs.errors import ConfigError, MissingTopicError

__all__ = ["ANONYMISE_RULE", "ANON_KEEP", "ANON_ORIGIN", "ANON_T0_NS", "DROPPED_ON_CROP",
           "TIME_KEYS", "crop_flight", "shift_gnss"]

#: version of the anonymisation rule, written into the ``taqs.crop`` record
ANONYMISE_RULE = "taqs.anonymise/1"

#: t0 of an anonymised flight: 2000-01-01T00:00:00Z (ns since the Unix epoch)
ANON_T0_NS = 946_684_800 * 10**9

#: where an anonymised GNSS track starts: latitude (deg), longitude (deg), altitude (m, WGS-84)
ANON_ORIGIN = (0.0, 0.0, 0.0)

#: metadata keys (record -> glob patterns) an anonymised flight keeps
ANON_KEEP: Mapping[str, tuple[str, ...]] = {
    "taqs.vehicle": ("mass_kg", "arm_length_m", "frame", "k_f_m", "i??_kg_m2", "thrust_min_n",
                     "thrust_max_n", "f_max_N", "f_max_n", "motor_time_constant_s",
                     "control_units", "rotor_count", "rotor*_x_m", "rotor*_y_m", "rotor*_spin",
                     "hover_thrust_normalised"),
    "taqs.flight": ("case", "controller", "seed", "simulator", "duration_s", "arm_time_s",
                    "excitation", "excitation_start_s", "excitation_end_s", "source",
                    "px4_version", "px4_vehicle", "px4_yaw0_rad", "px4_rates_hz",
                    "px4_source_*"),
    "taqs.controller": ("*",),
    "taqs.crop": ("*",),
}

#: ``taqs.flight`` keys that are times since t0 (s): shifted by the window's start
TIME_KEYS = ("arm_time_s", "excitation_start_s", "excitation_end_s")

#: ``taqs.flight`` keys that a crop makes wrong (totals over the whole log): dropped
DROPPED_ON_CROP = ("armed_s",)

_WGS84_A = 6378137.0
_WGS84_E2 = 6.69437999014e-3


def _ecef(lat_deg: np.ndarray, lon_deg: np.ndarray, alt_m: np.ndarray) -> np.ndarray:
    """WGS-84 geodetic -> ECEF (m), shape (N, 3)."""
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    n = _WGS84_A / np.sqrt(1.0 - _WGS84_E2 * np.sin(lat) ** 2)
    return np.column_stack([(n + alt_m) * np.cos(lat) * np.cos(lon),
                            (n + alt_m) * np.cos(lat) * np.sin(lon),
                            (n * (1.0 - _WGS84_E2) + alt_m) * np.sin(lat)])


def _geodetic(xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ECEF (m) -> WGS-84 latitude, longitude (deg), altitude (m); Bowring, then 3 iterations."""
    x, y, z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    p = np.hypot(x, y)
    lon = np.arctan2(y, x)
    lat = np.arctan2(z, p * (1.0 - _WGS84_E2))
    for _ in range(5):
        n = _WGS84_A / np.sqrt(1.0 - _WGS84_E2 * np.sin(lat) ** 2)
        alt = p / np.cos(lat) - n
        lat = np.arctan2(z, p * (1.0 - _WGS84_E2 * n / (n + alt)))
    n = _WGS84_A / np.sqrt(1.0 - _WGS84_E2 * np.sin(lat) ** 2)
    alt = p / np.cos(lat) - n
    return np.degrees(lat), np.degrees(lon), alt


def _R_enu_from_ecef(lat_deg: float, lon_deg: float) -> np.ndarray:
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    return np.array([[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]])


def shift_gnss(lat_deg: np.ndarray, lon_deg: np.ndarray, alt_m: np.ndarray,
               origin: tuple[float, float, float] = ANON_ORIGIN
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Move a GNSS track rigidly so that its first finite fix is at ``origin``.

    The east-north-up offsets of every fix from the first one (in the first fix's tangent
    plane) are kept and put in ``origin``'s tangent plane: distances, headings and heights
    along the track are unchanged (exactly for the offsets; the conversion rounds at ~1e-9 m).

    Parameters
    ----------
    lat_deg, lon_deg : ndarray, shape (N,)
        WGS-84 latitude and longitude (deg); NaN where no fix.
    alt_m : ndarray, shape (N,)
        Altitude above the ellipsoid (m); NaN is taken as 0 for the conversion and kept NaN.
    origin : (lat_deg, lon_deg, alt_m)
        Where the first fix goes.

    Returns
    -------
    lat_deg, lon_deg, alt_m : ndarray, shape (N,)
    """
    lat = np.asarray(lat_deg, float)
    lon = np.asarray(lon_deg, float)
    alt = np.asarray(alt_m, float)
    ok = np.isfinite(lat) & np.isfinite(lon)
    out_lat, out_lon, out_alt = np.full_like(lat, np.nan), np.full_like(lon, np.nan), alt.copy()
    if not ok.any():
        return out_lat, out_lon, out_alt
    alt0 = np.where(np.isfinite(alt), alt, 0.0)
    i0 = int(np.flatnonzero(ok)[0])
    xyz = _ecef(lat[ok], lon[ok], alt0[ok])
    ref = _ecef(lat[i0:i0 + 1], lon[i0:i0 + 1], alt0[i0:i0 + 1])
    enu = (xyz - ref) @ _R_enu_from_ecef(lat[i0], lon[i0]).T
    new_ref = _ecef(np.array([origin[0]]), np.array([origin[1]]), np.array([origin[2]]))
    new_xyz = new_ref + enu @ _R_enu_from_ecef(origin[0], origin[1])
    la, lo, al = _geodetic(new_xyz)
    out_lat[ok], out_lon[ok] = la, lo
    out_alt[ok] = np.where(np.isfinite(alt[ok]), al, np.nan)
    return out_lat, out_lon, out_alt


def _gnss_columns(df: pd.DataFrame) -> tuple[str, str, str | None] | None:
    """The latitude, longitude (and altitude) columns: names starting ``lat``/``lon``/``alt``
    (``latitude_deg``, ``lat_deg``, ...)."""
    cols = [str(c) for c in df.columns]
    lat = next((c for c in cols if c.startswith("lat")), None)
    lon = next((c for c in cols if c.startswith("lon")), None)
    alt = next((c for c in cols if c.startswith("alt")), None)
    return (lat, lon, alt) if lat and lon else None


def _keep(record: str, key: str) -> bool:
    return any(fnmatch.fnmatchcase(key, pat) for pat in ANON_KEEP.get(record, ()))


def _fmt(x: float) -> str:
    return repr(round(float(x), 9))


def crop_flight(flight: Flight, start_s: float | None = None, end_s: float | None = None, *,
                topics: Sequence[str] | None = None, anonymise: bool = False) -> Flight:
    """A copy of ``flight`` cut to ``start_s <= t_s <= end_s`` and to ``topics``, re-based.

    Parameters
    ----------
    flight : Flight
        Not modified.
    start_s, end_s : float or None
        The window in ``flight``'s ``t_s`` (s since its ``t0_ns``); None: from the first /
        to the last message. ``end_s > start_s``.
    topics : sequence of str, optional
        Keep only these (each must be in the flight and have a message in the window); default
        every topic. Topics without a message in the window are dropped.
    anonymise : bool
        Apply :data:`ANONYMISE_RULE` (module docstring, docs/crop.md).

    Returns
    -------
    Flight
        Earliest kept stamp at ``t_s = 0``; ``t0_ns`` that stamp (:data:`ANON_T0_NS` when
        anonymised); metadata shifted (and scrubbed); no findings; ``source`` None.

    Raises
    ------
    ConfigError
        A non-finite or empty window, or no message in it.
    MissingTopicError
        A topic of ``topics`` is not in the flight or has no message in the window.
    """
    lo = -np.inf if start_s is None else float(start_s)
    hi = np.inf if end_s is None else float(end_s)
    if np.isnan(lo) or np.isnan(hi) or (start_s is not None and not np.isfinite(lo)) \
            or (end_s is not None and not np.isfinite(hi)):
        raise ConfigError(f"crop: start_s and end_s must be finite, not {start_s!r}, {end_s!r}")
    if not hi > lo:
        raise ConfigError(f"crop: end_s ({end_s}) must be after start_s ({start_s})")
    chosen, stamps = _in_window(flight, lo, hi, topics)
    if not chosen:
        raise ConfigError(f"crop: no message between {lo:g} s and {hi:g} s "
                          f"(the log spans {flight.duration_s:.3f} s)")
    first_ns = min(int(s.min()) for s in stamps.values())
    last_ns = max(int(s.max()) for s in stamps.values())
    out_topics: dict[str, pd.DataFrame] = {}
    for name, df in chosen.items():
        new = df.copy()
        new.index = pd.Index((stamps[name] - first_ns) / 1e9, name="t_s", dtype=np.float64)
        out_topics[name] = new
    metadata = _shifted_metadata(flight, first_ns, last_ns)
    metadata["taqs.crop"] = {
        "start_s": _fmt(first_ns / 1e9), "end_s": _fmt(last_ns / 1e9),
        "topics": ",".join(out_topics), "anonymised": "true" if anonymise else "false"}
    t0 = int(flight.t0_ns) + first_ns
    if anonymise:
        t0 = ANON_T0_NS
        metadata = _anonymised(flight, metadata, out_topics)
    out = copy.copy(flight)
    out.topics = out_topics
    out.t0_ns = t0
    out.metadata = metadata
    out.findings = []
    out.types = {k: v for k, v in flight.types.items() if k in out_topics}
    out.source = None
    return out


def _in_window(flight: Flight, lo: float, hi: float, topics: Sequence[str] | None
               ) -> tuple[dict[str, pd.DataFrame], dict[str, np.ndarray]]:
    """The chosen topics' rows in ``lo <= t_s <= hi`` and their stamps (ns since ``t0_ns``)."""
    names: Iterable[str] = flight.topics if topics is None else topics
    chosen: dict[str, pd.DataFrame] = {}
    stamps: dict[str, np.ndarray] = {}
    for name in names:
        df = flight.topics.get(name)
        if df is None:
            raise MissingTopicError("asked for by crop --topics and not in the log",
                                    path=flight.source, topic=name)
        t = np.asarray(df.index, dtype=np.float64)
        sel = (t >= lo) & (t <= hi)
        if not sel.any():
            if topics is not None:
                raise MissingTopicError(f"no message in the window {lo:g} s to {hi:g} s",
                                        path=flight.source, topic=name)
            continue
        chosen[name] = df[sel]
        stamps[name] = np.rint(t[sel] * 1e9).astype(np.int64)
    return chosen, stamps


def _shifted_metadata(flight: Flight, first_ns: int, last_ns: int) -> dict[str, dict[str, str]]:
    """A copy of the metadata with its times re-based to ``first_ns`` and crop-dropped keys
    removed."""
    shift_s = first_ns / 1e9
    metadata = {k: dict(v) for k, v in flight.metadata.items()}
    fl = metadata.get("taqs.flight")
    if fl is not None:
        for key in TIME_KEYS:
            if key in fl:
                try:
                    fl[key] = _fmt(float(fl[key]) - shift_s)
                except ValueError:
                    del fl[key]
        for key in DROPPED_ON_CROP:
            fl.pop(key, None)
        if "duration_s" in fl:
            fl["duration_s"] = _fmt((last_ns - first_ns) / 1e9)
    return metadata


def _anonymised(flight: Flight, metadata: dict[str, dict[str, str]],
                out_topics: dict[str, pd.DataFrame]) -> dict[str, dict[str, str]]:
    """:data:`ANONYMISE_RULE`: the metadata scrubbed; GNSS columns of ``out_topics`` moved
    in place."""
    metadata = {rec: {k: v for k, v in md.items() if _keep(rec, k)}
                for rec, md in metadata.items() if rec in ANON_KEEP}
    metadata.setdefault("taqs.vehicle", {})["vehicle_id"] = "anonymous"
    metadata["taqs.crop"]["rule"] = ANONYMISE_RULE
    for name, df in out_topics.items():
        cols = _gnss_columns(df)
        if cols is None:
            if flight.types.get(name) == "sensor_msgs/msg/NavSatFix":  # never leak a fix
                raise ConfigError(f"crop --anonymise: {name}: a NavSatFix topic without "
                                  "latitude/longitude columns; cannot move it")
            continue
        lat_c, lon_c, alt_c = cols
        alt = df[alt_c].to_numpy(float) if alt_c else np.zeros(len(df))
        la, lo_, al = shift_gnss(df[lat_c].to_numpy(float), df[lon_c].to_numpy(float), alt)
        df[lat_c], df[lon_c] = la, lo_
        if alt_c:
            df[alt_c] = al
    metadata = {k: v for k, v in metadata.items() if v}
    return metadata
