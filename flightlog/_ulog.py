"""PX4 ULog import: :func:`import_ulog` turns a ``.ulg`` file into a profile :class:`Flight`.

What goes where (``docs/ulog-import.md`` has the full table, per PX4 release):

==================  ==================================================================
profile topic       PX4 source
==================  ==================================================================
``/imu``            ``sensor_combined`` (else ``sensor_gyro`` + ``sensor_accel``), FRD -> FLU
``/mag``            ``vehicle_magnetometer`` (else 2016 ``sensor_combined.magnetometer_ga``),
                    gauss -> tesla
``/sonar``          a downward ``distance_sensor`` (orientation 25), any sensor type
``/flow``           ``vehicle_optical_flow`` / ``optical_flow`` / ``sensor_optical_flow``,
                    to the profile's sign convention
``/control``        ``vehicle_torque_setpoint`` + ``vehicle_thrust_setpoint`` (else
                    ``actuator_controls_0``), motors from ``actuator_motors`` (else PWM
                    ``actuator_outputs``): normalised units, ``control_units=normalised``
``/position``       GNSS fixes (``sensor_gps`` / ``vehicle_gps_position``) projected into W
``/setpoint``       ``trajectory_setpoint`` (else ``vehicle_local_position_setpoint``)
``/baro``           ``vehicle_air_data.baro_pressure_pa`` (else ``sensor_baro``), Pa
``/gnss``           ``vehicle_gps_position`` (else ``sensor_gps``), WGS-84, kept even when
                    PX4 never set a local reference
``/state_estimate`` ``vehicle_attitude`` + ``vehicle_local_position`` +
                    ``vehicle_angular_velocity``
==================  ==================================================================

The world frame W (z up, x along the initial heading, origin under the vehicle at the start)
is placed in PX4's NED frame by :func:`flightlog._ulog_topics.alignment`; every frame change
goes through :func:`flightlog.px4_frames.px4_to_taqs`. Time: ``t_s = 0`` at the log's start
(the ULog header's ``start_timestamp``); messages stamped before it, or more than 1 s after
its last message, are dropped with a finding (``ulog_stamp_outside_log``); ``t0_ns`` is UTC when the log knows its boot time in UTC
(``boot_time_utc_us``, or a GPS fix), else time since boot (``taqs.flight`` says which).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping

import numpy as np
import pandas as pd
from pyulog import ULog

from taqs.flightlog import _ulog_topics as conv
from taqs.flightlog._columns import PROFILE_TOPICS, PROFILE_TYPES, profile_columns
from taqs.flightlog._flight import Finding, Flight
from taqs.flightlog._px4_vehicle import rotor_geometry_metadata, vehicle_kind
from taqs.flightlog._ulog_source import open_ulog, topic_instances
from taqs.errors import LogUnusableError, UnsupportedVehicleError
from taqs.progress import ProgressCallback

__all__ = ["EXIT_NOT_MULTICOPTER", "NotMulticopterError", "import_ulog"]

#: exit code of a refused non-multicopter log (distinct from taqs.errors' codes 1-6)
EXIT_NOT_MULTICOPTER = UnsupportedVehicleError.exit_code


class NotMulticopterError(UnsupportedVehicleError):
    """The ULog's vehicle is not a multicopter (fixed wing, VTOL, rover ...); ``force`` imports it."""

    exit_code = EXIT_NOT_MULTICOPTER


def _check_vehicle(ulog: ULog, path: str, force: bool) -> tuple[str, list[Finding]]:
    is_mc, desc = vehicle_kind(ulog.initial_parameters)
    vs = topic_instances(ulog, "vehicle_status")
    if vs:
        v = vs[0]
        if v.has("is_vtol") and bool(np.any(v.col("is_vtol") > 0)):
            is_mc, desc = False, f"{desc}, vehicle_status.is_vtol set"
        elif is_mc is None and v.has("is_rotary_wing"):
            is_mc = bool(np.all(v.col("is_rotary_wing") > 0))
            desc = f"{desc}; vehicle_status.is_rotary_wing={int(is_mc)}"
        elif is_mc is None and v.has("vehicle_type"):
            is_mc = bool(np.all(v.col("vehicle_type") == 1))  # VEHICLE_TYPE_ROTARY_WING
            desc = f"{desc}; vehicle_status.vehicle_type={int(v.col('vehicle_type')[0])}"
    if is_mc:
        return desc, []
    if is_mc is None:
        return desc, [Finding("warning", "ulog_vehicle_unknown", None,
                              f"cannot tell the vehicle type ({desc}); imported as a multicopter")]
    if not force:
        raise NotMulticopterError(f"the vehicle is not a multicopter ({desc}); "
                                  "use --force (force=True) to import it anyway", path=path)
    return desc, [Finding("warning", "ulog_not_multicopter", None,
                          f"the vehicle is not a multicopter ({desc}); imported because forced: "
                          "the profile's quadrotor model does not describe it")]


def _utc_offset_us(ulog: ULog) -> tuple[int, str]:
    """(offset to add to boot time to get UTC, in us; "utc" or "boot")."""
    boot = ulog.msg_info_dict.get("boot_time_utc_us")
    if isinstance(boot, (int, np.integer)) and int(boot) > 10**15:
        return int(boot), "utc (boot_time_utc_us)"
    for name in ("sensor_gps", "vehicle_gps_position"):
        for t in topic_instances(ulog, name):
            utc = t.get("time_utc_usec")
            if utc is None:
                continue
            ok = utc > 1e15
            if np.any(ok):
                off = np.median(utc[ok] - np.asarray(t.data["timestamp"], np.float64)[ok])
                return round(float(off)), f"utc ({name}.time_utc_usec)"
    return 0, "boot (time since the flight computer booted; no UTC reference in the log)"


#: a message stamped more than this (s) after the log's last message is outside its span
_SPAN_TOLERANCE_S = 1.0


def _log_span_ns(ulog: ULog, present: Mapping[str, conv.Table]) -> tuple[int, int]:
    """The log's span (boot ns): from the ULog header's start (``start_timestamp``) to its
    last message. A header start of 0 (some logs) is replaced by the median first stamp of
    the imported topics less 5 s, so one stale message cannot stretch the flight."""
    end = int(ulog.last_timestamp) * 1000
    if ulog.start_timestamp > 0:
        return int(ulog.start_timestamp) * 1000, end
    firsts = np.array([int(t.stamp_ns[0]) for t in present.values()], dtype=np.int64)
    return max(int(np.median(firsts)) - 5_000_000_000, 0), end


def _drop_outside_span(present: Mapping[str, conv.Table], start_ns: int, end_ns: int,
                       notes: conv.Notes) -> dict[str, conv.Table]:
    """Rows stamped before the log's start or more than ``_SPAN_TOLERANCE_S`` after its end
    are dropped with a finding (a stale message published before logging began would else
    move t = 0); a table with nothing left is dropped."""
    out: dict[str, conv.Table] = {}
    lim = end_ns + int(_SPAN_TOLERANCE_S * 1e9)
    for k, t in present.items():
        keep = (t.stamp_ns >= start_ns) & (t.stamp_ns <= lim)
        if not keep.all():
            early, late = t.stamp_ns < start_ns, t.stamp_ns > lim
            parts = []
            if early.any():
                parts.append(f"{int(early.sum())} stamped before the log's start (up to "
                             f"{(start_ns - int(t.stamp_ns[early].min())) / 1e9:.3g} s early)")
            if late.any():
                parts.append(f"{int(late.sum())} stamped after its end (up to "
                             f"{(int(t.stamp_ns[late].max()) - end_ns) / 1e9:.3g} s late)")
            stale = (start_ns - int(t.stamp_ns.min())) > _SPAN_TOLERANCE_S * 1e9 or late.any()
            notes.add("warning" if stale else "info", "ulog_stamp_outside_log", k,
                      f"{t.source}: {' and '.join(parts)}: dropped (t = 0 is the log's start)")
        if keep.any():
            out[k] = t if keep.all() else conv.Table(
                t.stamp_ns[keep], {c: np.asarray(v)[keep] for c, v in t.columns.items()},
                t.source)
    return out


def _frame(table: conv.Table, topic: str, t0_boot_ns: int) -> pd.DataFrame:
    t_s = (table.stamp_ns - t0_boot_ns).astype(np.int64) / 1e9
    extra = conv.EXTRA_TOPICS.get(topic)
    mt = extra if extra is not None else PROFILE_TYPES[PROFILE_TOPICS[topic].type]
    cols: dict[str, np.ndarray] = {}
    for c in (mt.column_names if extra is not None else profile_columns(topic)):
        cols[c] = np.asarray(table.columns[c], dtype=mt.column_dtype(c))
    return pd.DataFrame(cols, index=pd.Index(t_s, name="t_s", dtype=np.float64))


def _version(ulog: ULog) -> str:
    """``v1.17.0 (RC)``; development builds as ``v1.11.2 (dev)``; ``unknown`` without a tag."""
    v = ulog.get_version_info()
    if v is None:
        tag = ulog.msg_info_dict.get("ver_sw")
        return f"unknown (git {tag})" if isinstance(tag, str) and tag else "unknown"
    kind = ulog.get_version_info_str()
    return kind if kind else f"v{v[0]}.{v[1]}.{v[2]} (dev)"


def _hover_thrust(ulog: ULog, params: Mapping[str, float]) -> float | None:
    for t in topic_instances(ulog, "hover_thrust_estimate"):
        h, ok = t.get("hover_thrust"), t.get("valid")
        if h is not None:
            sel = (ok > 0) if ok is not None else np.isfinite(h)
            if np.any(sel):
                return float(np.median(h[sel]))
    v = params.get("MPC_THR_HOVER")
    return float(v) if v is not None else None


def import_ulog(path: str | os.PathLike[str], force: bool = False, *,
                progress: ProgressCallback | None = None) -> Flight:
    """Read a PX4 ULog into a :class:`Flight` of the TAQS profile.

    Parameters
    ----------
    path : path-like
        The ``.ulg`` file; opened read-only.
    force : bool
        Import a vehicle that is not a multicopter (fixed wing, VTOL) instead of refusing it.
    progress : callable, optional
        ``progress(done, total)`` over the conversion steps.

    Returns
    -------
    Flight
        Topics ``/imu``, ``/mag``, ``/sonar``, ``/flow``, ``/control``, ``/setpoint``,
        ``/state_estimate`` where the log has a source for them; ``taqs.vehicle`` with the
        rotor geometry (from ``CA_ROTOR*``) and ``control_units=normalised``; ``taqs.flight``
        with the PX4 version, the time base and the world-frame alignment; findings for
        corruption, appended data, dropouts, out-of-order stamps, instance choices.

    Raises
    ------
    LogUnusableError
        Not a readable ULog, or nothing of the profile in it (exit 2).
    NotMulticopterError
        The vehicle is not a multicopter and ``force`` is False (exit 7).
    """
    p = os.fspath(path)
    ulog, findings = open_ulog(p)
    params = ulog.initial_parameters
    vehicle_desc, vf = _check_vehicle(ulog, p, force)
    findings += vf
    notes = conv.Notes()
    al, tables = _convert_topics(ulog, params, notes, progress)
    present = {k: v for k, v in tables.items() if v is not None and v.stamp_ns.size}
    if not present:
        raise LogUnusableError("no topic of the profile can be made from this ULog (no "
                               "sensor_combined, vehicle_attitude, setpoints ...)", path=p)
    start_ns, end_ns = _log_span_ns(ulog, present)
    present = _drop_outside_span(present, start_ns, end_ns, notes)
    if not present:
        raise LogUnusableError("every message of the profile's topics is stamped outside the "
                               "log's span", path=p)
    t0_boot_ns = start_ns if ulog.start_timestamp > 0 else \
        min(int(t.stamp_ns[0]) for t in present.values())
    offset_us, time_base = _utc_offset_us(ulog)
    findings += _findings(ulog, notes, present, t0_boot_ns)
    frames = {k: _frame(t, k, t0_boot_ns) for k, t in present.items()}
    vehicle, geo_notes = _vehicle_metadata(ulog, params)
    findings += [Finding("info", "ulog_rotor_geometry", None, n) for n in geo_notes]
    flight_md = _flight_metadata(ulog, params, vehicle_desc, al, present, frames,
                                 (t0_boot_ns, end_ns), time_base)
    return Flight(topics=frames, t0_ns=int(t0_boot_ns + offset_us * 1000),
                  metadata={"taqs.vehicle": vehicle, "taqs.flight": flight_md},
                  findings=findings,
                  types={k: conv.EXTRA_TOPICS[k].name if k in conv.EXTRA_TOPICS
                         else PROFILE_TOPICS[k].type for k in frames},
                  encoding=None, source=p)


def _convert_topics(ulog: ULog, params: Mapping[str, float], notes: conv.Notes,
                    progress: ProgressCallback | None
                    ) -> tuple[conv.Alignment, dict[str, conv.Table | None]]:
    """W's alignment and every topic's converter (``flightlog._ulog_topics``), with
    progress per step (the alignment is step 1)."""
    al = conv.alignment(ulog, notes)
    steps: list[tuple[str, Callable[[], conv.Table | None]]] = [
        ("/imu", lambda: conv.imu(ulog, notes)),
        ("/mag", lambda: conv.mag(ulog, notes)),
        ("/sonar", lambda: conv.sonar(ulog, notes)),
        ("/flow", lambda: conv.flow(ulog, params, notes)),
        ("/position", lambda: conv.position(ulog, al, notes)),
        ("/setpoint", lambda: conv.setpoint(ulog, al, notes)),
        ("/control", lambda: conv.control(ulog, al, params, notes)),
        ("/state_estimate", lambda: conv.state_estimate(ulog, al, notes)),
        ("/baro", lambda: conv.baro(ulog, notes)),
        ("/gnss", lambda: conv.gnss(ulog, notes)),
        ("/rates_setpoint", lambda: conv.rates_setpoint(ulog, notes)),
    ]
    total = len(steps) + 1
    if progress is not None:
        progress(1, total)
    tables: dict[str, conv.Table | None] = {}
    for done, (topic, fn) in enumerate(steps, start=2):
        tables[topic] = fn()
        if progress is not None:
            progress(done, total)
    gnss = tables["/gnss"]
    if tables["/position"] is None and gnss is not None:
        notes.add("info", "ulog_gnss_without_reference", "/position",
                  "PX4's estimator never set a local reference (vehicle_local_position.ref_lat "
                  f"= 0): no /position, the fixes are in /gnss ({gnss.source})")
    return al, tables


def _findings(ulog: ULog, notes: conv.Notes, present: Mapping[str, conv.Table],
              t0_boot_ns: int) -> list[Finding]:
    """The converters' notes, the logger's dropouts, the missing topics and a slow IMU as
    findings, times relative to ``t0_boot_ns``."""
    def rel(ns: int | None) -> float | None:
        return None if ns is None else (ns - t0_boot_ns) / 1e9

    out = [Finding(sev, code, topic or None, msg, rel(a), rel(b))  # type: ignore[arg-type]
           for sev, code, topic, msg, a, b in notes.items]
    for d in ulog.dropouts:
        a = int(d.timestamp) * 1000
        if a < t0_boot_ns:  # before the log's start: not in the flight
            continue
        out.append(Finding("warning", "ulog_dropout", None,
                           f"the logger dropped {int(d.duration)} ms of data",
                           rel(a), rel(a + int(d.duration) * 1_000_000)))
    missing = [k for k in PROFILE_TOPICS if k not in present and k != "/ground_truth"]
    if missing:
        out.append(Finding("info", "ulog_topics_missing", None,
                           "no PX4 source in this log for " + ", ".join(missing)))
    imu = present.get("/imu")
    if imu is not None and conv._rate_hz(imu.stamp_ns) < 50.0:
        out.append(Finding("warning", "ulog_rate_low", "/imu",
                           f"IMU logged at {conv._rate_hz(imu.stamp_ns):.1f} Hz, below "
                           "the profile's 50 Hz minimum (a low-rate SDLOG_PROFILE)"))
    return out


def _vehicle_metadata(ulog: ULog, params: Mapping[str, float]) -> tuple[dict[str, str],
                                                                         list[str]]:
    """``taqs.vehicle``: rotor geometry, units, the hardware id, the hover thrust; and the
    geometry's notes."""
    vehicle, geo_notes = rotor_geometry_metadata(params)
    vehicle["control_units"] = "normalised"
    uuid = ulog.msg_info_dict.get("sys_uuid")
    if isinstance(uuid, str) and uuid.strip():  # the flight computer's hardware id: stable
        vehicle["vehicle_id"] = f"px4-{ulog.msg_info_dict.get('ver_hw', 'unknown')}-{uuid.strip()}"
    hover = _hover_thrust(ulog, params)
    if hover is not None:
        vehicle["hover_thrust_normalised"] = repr(hover)
    return vehicle, geo_notes


def _flight_metadata(ulog: ULog, params: Mapping[str, float], vehicle_desc: str,
                     al: conv.Alignment, present: Mapping[str, conv.Table],
                     frames: Mapping[str, pd.DataFrame], span_ns: tuple[int, int],
                     time_base: str) -> dict[str, str]:
    """``taqs.flight``: the PX4 version and hardware, the time base and span, W's alignment,
    the rates and sources of the topics, the armed time."""
    t0_boot_ns, end_ns = span_ns
    flight_md = {
        "source": "px4_ulog",
        "px4_version": _version(ulog),
        "px4_hardware": str(ulog.msg_info_dict.get("ver_hw", "unknown")),
        "px4_vehicle": vehicle_desc,
        "px4_sys_autostart": str(int(params.get("SYS_AUTOSTART", -1))),
        "time_base": time_base,
        "log_duration_s": f"{(end_ns - t0_boot_ns) / 1e9:.3f}",
        "px4_yaw0_rad": repr(al.yaw0_rad),
        # the low-pass of PX4's rate loop input (vehicle_angular_velocity), Hz
        "px4_gyro_cutoff_hz": repr(float(params.get("IMU_GYRO_CUTOFF", 30.0))),
        "px4_origin_ned_m": ",".join(repr(v) for v in al.origin_ned_m),
        "px4_rates_hz": ",".join(f"{k}={conv._rate_hz(t.stamp_ns):.1f}"
                                 for k, t in present.items()),
    }
    for k, t in present.items():
        flight_md[f"px4_source{k.replace('/', '_')}"] = t.source
    ctrl = frames.get("/control")
    if ctrl is not None and len(ctrl) > 1:
        dt = np.diff(ctrl.index.to_numpy())
        armed = ctrl["armed"].to_numpy()[:-1]
        flight_md["armed_s"] = f"{float(np.sum(dt[armed])):.3f}"
    return flight_md
