"""PX4 topics to the profile's tables, one converter per profile topic.

Each converter takes the parsed log and returns a :class:`Table` (stamps in boot-time
nanoseconds and the profile's columns) or None when the log has no source for it. Every
frame conversion goes through :func:`flightlog.px4_frames.px4_to_taqs`. Which PX4 topic and
which field names feed each column, per PX4 release, is tabulated in ``docs/ulog-import.md``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from pyulog import ULog

from taqs.flightlog._msgdef import MessageType
from taqs.flightlog._toolkit_types import RATES_SETPOINT
from taqs.flightlog._px4_frames import euler_zyx_from_quaternion, px4_to_taqs, wrap_angle
from taqs.flightlog._ulog_source import RELATIVE_INVALID, Topic, topic_instances, vector, vector_of

__all__ = [
    "ROTATION_DOWNWARD_FACING",
    "Alignment",
    "Notes",
    "Table",
    "alignment",
    "baro",
    "control",
    "flow",
    "gnss",
    "imu",
    "mag",
    "position",
    "setpoint",
    "rates_setpoint",
    "RATES_SETPOINT",
    "EXTRA_TOPICS",
    "sonar",
    "state_estimate",
]

#: PX4's ``distance_sensor.orientation`` of a sensor looking down
ROTATION_DOWNWARD_FACING = 25
#: MAVLink ``distance_sensor.type`` names
_RANGE_TYPES = {0: "laser", 1: "ultrasound", 2: "infrared", 3: "radar"}
#: samples older than this (s) are not held onto another topic's time base
_MAX_HOLD_S = 0.5
#: gaps longer than this (s) are not interpolated across
_MAX_GAP_S = 0.5


@dataclass
class Table:
    """A converted topic: ``stamp_ns`` (boot time, int64, sorted) and columns of equal length."""

    stamp_ns: NDArray[np.int64]
    columns: dict[str, NDArray]
    source: str  # the PX4 topic(s) it came from, for the metadata


@dataclass
class Notes:
    """Findings gathered while converting, with times in boot-time ns (made relative later)."""

    items: list[tuple[str, str, str | None, str, int | None, int | None]] = field(
        default_factory=list)

    def add(self, severity: str, code: str, topic: str | None, message: str,
            t0_ns: int | None = None, t1_ns: int | None = None) -> None:
        self.items.append((severity, code, topic, message, t0_ns, t1_ns))


@dataclass(frozen=True)
class Alignment:
    """Where the profile's world frame W sits in PX4's local NED frame.

    Attributes
    ----------
    yaw0_rad : float
        PX4 heading (NED yaw, rad) of the vehicle at the start: the direction of W's x axis.
    origin_ned_m : tuple of 3 floats
        NED position (m) of W's origin.
    t_us : int or None
        Boot time (us) of the samples that defined it.
    """

    yaw0_rad: float = 0.0
    origin_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    t_us: int | None = None


# ---------------------------------------------------------------------------- helpers

def _pick(ulog: ULog, name: str, notes: Notes, topic: str,
          accept: Callable[[Topic], bool] | None = None,
          prefer: Callable[[Topic], bool] | None = None) -> Topic | None:
    """The instance of ``name`` to use: accepted ones, preferred first, then most samples."""
    cands = [t for t in topic_instances(ulog, name) if accept is None or accept(t)]
    if not cands:
        return None
    cands.sort(key=lambda t: (not (prefer(t) if prefer else False), -len(t), t.multi_id))
    chosen = cands[0]
    n_all = len(topic_instances(ulog, name))
    if n_all > 1:
        notes.add("info", "ulog_instance_selected", topic,
                  f"{name} has {n_all} instances; used instance {chosen.multi_id} "
                  f"({len(chosen)} messages)")
    return chosen


def _order(stamp_ns: NDArray[np.int64], notes: Notes, topic: str, name: str) -> NDArray[np.intp]:
    """Stable sort order of stamps; a finding when the log had them out of order."""
    back = np.flatnonzero(np.diff(stamp_ns) < 0)
    if back.size:
        notes.add("warning", "ulog_out_of_order", topic,
                  f"{name}: {back.size} backward time steps in the file (largest "
                  f"{-np.diff(stamp_ns)[back].max() / 1e9:.3g} s); rows sorted by stamp",
                  int(stamp_ns.min()), int(stamp_ns.max()))
    return np.argsort(stamp_ns, kind="stable")


#: a stamp this far (s) from both neighbours, which agree with each other, is corrupt
_SPIKE_S = 1.0


def _stamp_spikes(s: NDArray[np.int64]) -> NDArray[np.bool_]:
    """Isolated corrupt stamps (a flipped bit): far from both neighbours, which are close."""
    bad = np.zeros(s.size, bool)
    if s.size < 3:
        return bad
    lim = int(_SPIKE_S * 1e9)
    d_prev = np.abs(s[1:-1] - s[:-2])
    d_next = np.abs(s[2:] - s[1:-1])
    d_skip = np.abs(s[2:] - s[:-2])
    bad[1:-1] = (d_prev > lim) & (d_next > lim) & (d_skip < lim)
    return bad


def _sorted(t: Topic, notes: Notes, topic: str,
            stamp_ns: NDArray[np.int64] | None = None) -> tuple[NDArray[np.int64], NDArray[np.intp]]:
    """Stamps sorted, and the row order; isolated corrupt stamps are dropped with a finding."""
    s = t.stamps_us() * 1000 if stamp_ns is None else stamp_ns
    bad = _stamp_spikes(s)
    keep = np.flatnonzero(~bad)
    if bad.any():
        notes.add("warning", "ulog_bad_stamp", topic,
                  f"{t.name}: {int(bad.sum())} messages with a corrupt timestamp (far from "
                  "both neighbours): dropped")
    idx = keep[_order(s[keep], notes, topic, t.name)]
    return s[idx], idx


def _hold(src_ns: NDArray[np.int64], vals: NDArray, dst_ns: NDArray[np.int64],
          max_age_s: float = _MAX_HOLD_S) -> NDArray[np.float64]:
    """Zero-order hold of ``vals`` (sorted by ``src_ns``) at ``dst_ns``; NaN where stale."""
    v = np.asarray(vals, dtype=np.float64)
    out = np.full((dst_ns.size,) + v.shape[1:], np.nan)
    if src_ns.size == 0:
        return out
    i = np.searchsorted(src_ns, dst_ns, side="right") - 1
    ok = (i >= 0)
    ok[ok] &= (dst_ns[ok] - src_ns[i[ok]]) <= max_age_s * 1e9
    out[ok] = v[i[ok]]
    return out


def _interp(src_ns: NDArray[np.int64], vals: NDArray, dst_ns: NDArray[np.int64],
            max_gap_s: float = _MAX_GAP_S, angle: bool = False) -> NDArray[np.float64]:
    """Linear interpolation of sorted samples at ``dst_ns``; NaN outside or across gaps."""
    v = np.asarray(vals, dtype=np.float64)
    v2 = v.reshape(v.shape[0], -1)
    out = np.full((dst_ns.size, v2.shape[1]), np.nan)
    if src_ns.size < 2:
        return out.reshape((dst_ns.size,) + v.shape[1:])
    j = np.clip(np.searchsorted(src_ns, dst_ns, side="right"), 1, src_ns.size - 1)
    t0, t1 = src_ns[j - 1], src_ns[j]
    inside = (dst_ns >= src_ns[0]) & (dst_ns <= src_ns[-1]) & ((t1 - t0) <= max_gap_s * 1e9)
    with np.errstate(invalid="ignore", divide="ignore"):
        w = np.where(t1 > t0, (dst_ns - t0) / np.maximum(t1 - t0, 1), 0.0)
    for k in range(v2.shape[1]):
        a, b = v2[j - 1, k], v2[j, k]
        d = wrap_angle(b - a) if angle else b - a
        r = a + w * d
        out[:, k] = np.where(inside, wrap_angle(r) if angle else r, np.nan)
    return out.reshape((dst_ns.size,) + v.shape[1:])


def _rate_hz(stamp_ns: NDArray[np.int64]) -> float:
    if stamp_ns.size < 2 or stamp_ns[-1] <= stamp_ns[0]:
        return 0.0
    return (stamp_ns.size - 1) / ((stamp_ns[-1] - stamp_ns[0]) / 1e9)


# ---------------------------------------------------------------------------- sensors

def imu(ulog: ULog, notes: Notes) -> Table | None:
    """``/imu`` from ``sensor_combined`` (gyro and accel FRD), else ``sensor_gyro``+``sensor_accel``."""
    sc = _pick(ulog, "sensor_combined", notes, "/imu")
    if sc is not None:
        gyro = vector(sc, ("gyro_rad[0]", "gyro_rad[1]", "gyro_rad[2]"),
                      ("gyro_rad_s[0]", "gyro_rad_s[1]", "gyro_rad_s[2]"))
        acc = vector(sc, ("accelerometer_m_s2[0]", "accelerometer_m_s2[1]",
                          "accelerometer_m_s2[2]"))
        if gyro is not None and acc is not None:
            s, idx = _sorted(sc, notes, "/imu")
            gyro, acc = gyro[idx], acc[idx]
            rel = sc.get("accelerometer_timestamp_relative")
            if rel is not None:
                rel = rel[idx]
                bad = rel == RELATIVE_INVALID
                if np.any(rel[~bad] != 0):  # accel sampled at another time: resample at the gyro's
                    ta = s + rel.astype(np.int64) * 1000
                    keep = ~bad
                    o = np.argsort(ta[keep], kind="stable")
                    acc = _interp(ta[keep][o], acc[keep][o], s)
                acc[bad] = np.nan
            return _imu_table(s, gyro, acc, "sensor_combined")
    g = _pick(ulog, "sensor_gyro", notes, "/imu")
    a = _pick(ulog, "sensor_accel", notes, "/imu")
    if g is None or a is None:
        return None
    gv = vector(g, ("x", "y", "z"), ("xyz[0]", "xyz[1]", "xyz[2]"))
    av = vector(a, ("x", "y", "z"), ("xyz[0]", "xyz[1]", "xyz[2]"))
    if gv is None or av is None:
        return None
    sg, ig = _sorted(g, notes, "/imu")
    sa, ia = _sorted(a, notes, "/imu")
    return _imu_table(sg, gv[ig], _interp(sa, av[ia], sg), "sensor_gyro+sensor_accel")


def _imu_table(s: NDArray[np.int64], gyro: NDArray, acc: NDArray, source: str) -> Table:
    gb = px4_to_taqs("body", gyro)
    ab = px4_to_taqs("body", acc)
    cols = {"gyro_x_rad_s": gb[:, 0], "gyro_y_rad_s": gb[:, 1], "gyro_z_rad_s": gb[:, 2],
            "accel_x_m_s2": ab[:, 0], "accel_y_m_s2": ab[:, 1], "accel_z_m_s2": ab[:, 2]}
    return Table(s, cols, source)


def mag(ulog: ULog, notes: Notes) -> Table | None:
    """``/mag`` (tesla, FLU) from ``vehicle_magnetometer`` (gauss, FRD), else the old
    ``sensor_combined.magnetometer_ga`` (2016 logs; one row per new magnetometer sample)."""
    vm = _pick(ulog, "vehicle_magnetometer", notes, "/mag")
    if vm is not None:
        m = vector(vm, ("magnetometer_ga[0]", "magnetometer_ga[1]", "magnetometer_ga[2]"))
        if m is not None:
            s, idx = _sorted(vm, notes, "/mag")
            return _mag_table(s, m[idx], "vehicle_magnetometer")
    sc = _pick(ulog, "sensor_combined", NotesSink(), "/mag")
    if sc is None:
        return None
    m = vector(sc, ("magnetometer_ga[0]", "magnetometer_ga[1]", "magnetometer_ga[2]"))
    rel = sc.get("magnetometer_timestamp_relative")
    if m is None or rel is None:
        return None
    ok = rel != RELATIVE_INVALID
    t = sc.stamps_us()[ok] * 1000 + rel[ok].astype(np.int64) * 1000
    m = m[ok]
    t, first = np.unique(t, return_index=True)  # the value repeats until the next sample
    return _mag_table(t, m[first], "sensor_combined.magnetometer_ga")


class NotesSink(Notes):
    """Notes that are dropped (for look-ups whose instance choice is already reported)."""

    def add(self, *args: object, **kwargs: object) -> None:
        return None


def _mag_table(s: NDArray[np.int64], m_ga: NDArray, source: str) -> Table:
    b = px4_to_taqs("body", m_ga) * 1e-4  # 1 gauss = 1e-4 T
    return Table(s, {"mag_x_t": b[:, 0], "mag_y_t": b[:, 1], "mag_z_t": b[:, 2]}, source)


def sonar(ulog: ULog, notes: Notes) -> Table | None:
    """``/sonar`` from a downward ``distance_sensor`` (orientation 25); any sensor type."""
    def down(t: Topic) -> bool:
        o = t.get("orientation")
        return o is not None and bool(np.all(o == ROTATION_DOWNWARD_FACING))
    ds = _pick(ulog, "distance_sensor", notes, "/sonar", accept=down)
    if ds is None:
        if topic_instances(ulog, "distance_sensor"):
            notes.add("info", "ulog_no_downward_range", "/sonar",
                      "distance_sensor is present but no instance looks down (orientation 25)")
        return None
    r = ds.get("current_distance")
    lo = ds.get("min_distance")
    hi = ds.get("max_distance")
    if r is None or lo is None or hi is None:
        return None
    s, idx = _sorted(ds, notes, "/sonar")
    typ = ds.get("type")
    kinds = sorted({_RANGE_TYPES.get(int(k), f"type {int(k)}") for k in np.unique(typ)}) \
        if typ is not None else ["unknown"]
    if kinds != ["ultrasound"]:
        notes.add("info", "ulog_range_not_sonar", "/sonar",
                  f"the downward range sensor is {', '.join(kinds)}, imported as /sonar")
    return Table(s, {"range_m": r[idx], "min_range_m": lo[idx], "max_range_m": hi[idx]},
                 "distance_sensor")


def _yaw_rotation(rot: int) -> float | None:
    """Yaw (rad) of PX4 sensor rotations 0..7 (ROTATION_YAW_0 .. ROTATION_YAW_315)."""
    return np.deg2rad(45.0 * rot) if 0 <= rot <= 7 else None


def flow(ulog: ULog, params: Mapping[str, float], notes: Notes) -> Table | None:
    """``/flow`` in the profile's convention from ``vehicle_optical_flow``, ``optical_flow``
    (before v1.13) or ``sensor_optical_flow`` (sensor frame, rotated by ``SENS_FLOW_ROT``).

    PX4's flow (all three) is an integrated angle "where a positive value is produced by a
    RH rotation about the body axis" (FRD): ``f = (omega_x - v_y/d, omega_y + v_x/d) dt``.
    Taken into FLU by ``px4_to_taqs("body")`` as a rotation vector ``rho``, the profile's
    ``(flow_x, flow_y) = (rho_y, -rho_x) / dt`` (texture motion in FLU: ``-v_x/d + omega_y``,
    ``-v_y/d - omega_x``). The stamp is the middle of the integration window, as EKF2 takes it.
    """
    for name, fx_f, fy_f, dt_f, body in (
            ("vehicle_optical_flow", "pixel_flow[0]", "pixel_flow[1]", "integration_timespan_us", True),
            ("optical_flow", "pixel_flow_x_integral", "pixel_flow_y_integral", "integration_timespan", True),
            ("sensor_optical_flow", "pixel_flow[0]", "pixel_flow[1]", "integration_timespan_us", False)):
        t = _pick(ulog, name, notes, "/flow")
        if t is None:
            continue
        fx, fy = t.get(fx_f), t.get(fy_f)
        dt_us = t.get(dt_f, "integration_timespan")
        q = t.get("quality")
        if fx is None or fy is None or dt_us is None or q is None:
            notes.add("warning", "ulog_field_missing", "/flow",
                      f"{name} lacks {fx_f}/{fy_f}/{dt_f}/quality; skipped")
            continue
        if not body:
            rot = int(params.get("SENS_FLOW_ROT", 0))
            yaw = _yaw_rotation(rot)
            if yaw is None:
                notes.add("warning", "ulog_flow_rotation", "/flow",
                          f"sensor_optical_flow with SENS_FLOW_ROT={rot} (not a pure yaw): skipped")
                continue
            c, s_ = np.cos(yaw), np.sin(yaw)
            fx, fy = c * fx - s_ * fy, s_ * fx + c * fy
        rho = px4_to_taqs("body", np.column_stack([fx, fy, np.zeros_like(fx)]))
        dt = dt_us * 1e-6
        with np.errstate(invalid="ignore", divide="ignore"):
            flow_x = np.where(dt > 0, rho[:, 1] / dt, np.nan)
            flow_y = np.where(dt > 0, -rho[:, 0] / dt, np.nan)
        stamp = t.stamps_us() * 1000 - (dt_us * 500).astype(np.int64)
        s, idx = _sorted(t, notes, "/flow", stamp)
        cols = {"integration_time_s": dt[idx], "flow_x_rad_s": flow_x[idx],
                "flow_y_rad_s": flow_y[idx],
                "quality": np.clip(q[idx], 0, 255).astype(np.uint8)}
        return Table(s, cols, name)
    return None


# ---------------------------------------------------------------------------- the world frame

def _attitude(ulog: ULog, notes: Notes) -> tuple[Topic | None, NDArray[np.int64], NDArray]:
    va = _pick(ulog, "vehicle_attitude", notes, "/state_estimate")
    if va is None:
        return None, np.zeros(0, np.int64), np.zeros((0, 4))
    q = vector(va, ("q[0]", "q[1]", "q[2]")) if va.has("q[3]") else None
    if q is None:
        return None, np.zeros(0, np.int64), np.zeros((0, 4))
    q = np.column_stack([q, va.col("q[3]")])
    s, idx = _sorted(va, notes, "/state_estimate")
    return va, s, q[idx]


def alignment(ulog: ULog, notes: Notes) -> Alignment:
    """W in PX4's NED frame: origin at the first valid local position, x along the heading there.

    Height: when the vehicle is on the ground at that sample (not armed, or
    ``vehicle_land_detected.landed``), W's z = 0 is its NED height then; a log that starts in
    the air keeps the estimator's z = 0 (its reference height, where it was initialised on the
    ground) and gets a finding.
    """
    lp = _pick(ulog, "vehicle_local_position", NotesSink(), "/state_estimate")
    if lp is not None and not lp.has("x", "y", "z"):
        lp = None
    _, s_att, q = _attitude(ulog, NotesSink())
    if lp is None:
        if s_att.size == 0:
            return Alignment()
        yaw0 = float(euler_zyx_from_quaternion(q[0])[2])
        return Alignment(yaw0, (0.0, 0.0, 0.0), int(s_att[0] // 1000))
    s_lp = lp.stamps_us()
    order = np.argsort(s_lp, kind="stable")
    x, y, z = lp.col("x"), lp.col("y"), lp.col("z")
    # the horizontal and the vertical origin each from the first sample valid on that axis
    vxy = np.isfinite(x) & np.isfinite(y)
    vz = np.isfinite(z)
    if lp.get("xy_valid") is not None:
        vxy &= lp.col("xy_valid") > 0
    if lp.get("z_valid") is not None:
        vz &= lp.col("z_valid") > 0
    good = order[(vxy & vz)[order]]
    good_xy, good_z = order[vxy[order]], order[vz[order]]
    if good.size:
        i0 = int(good[0])
        origin = (float(x[i0]), float(y[i0]), float(z[i0]))
    else:
        i0 = int(good_z[0]) if good_z.size else int(good_xy[0]) if good_xy.size \
            else int(order[0])
        ox, oy = (float(x[good_xy[0]]), float(y[good_xy[0]])) if good_xy.size else (0.0, 0.0)
        oz = float(z[good_z[0]]) if good_z.size else 0.0
        origin = (ox, oy, oz)
        lost = "horizontal position" if good_z.size else "position"
        notes.add("warning", "ulog_no_valid_position", "/state_estimate",
                  f"vehicle_local_position never has a valid {lost}: W's horizontal origin "
                  "is PX4's" + ("" if good_xy.size or not good_z.size else
                                "; its height origin is the first valid height"))
    t0_us = int(s_lp[i0])
    if s_att.size:
        k = int(np.argmin(np.abs(s_att - t0_us * 1000)))
        yaw0 = float(euler_zyx_from_quaternion(q[k])[2])
    else:
        hd = lp.get("heading", "yaw")
        yaw0 = float(hd[i0]) if hd is not None and np.isfinite(hd[i0]) else 0.0
    if not _on_ground(ulog, t0_us):
        notes.add("warning", "ulog_starts_airborne", "/state_estimate",
                  "the log starts with the vehicle in the air: W's height origin is the "
                  "estimator's z = 0 (where it was initialised), not the ground under it",
                  t0_us * 1000, t0_us * 1000)
        origin = (origin[0], origin[1], 0.0)
    return Alignment(yaw0, origin, t0_us)


def _on_ground(ulog: ULog, t_us: int) -> bool:
    ld = _pick(ulog, "vehicle_land_detected", NotesSink(), "")
    if ld is not None and ld.get("landed") is not None:
        s = ld.stamps_us()
        i = max(int(np.searchsorted(s, t_us, side="right")) - 1, 0)
        return bool(ld.col("landed")[i] > 0)
    armed = _armed_series(ulog)
    if armed is None:
        return True
    s, a = armed
    i = int(np.searchsorted(s, t_us * 1000, side="right")) - 1
    return i < 0 or not bool(a[i])


def _armed_series(ulog: ULog) -> tuple[NDArray[np.int64], NDArray[np.bool_]] | None:
    aa = _pick(ulog, "actuator_armed", NotesSink(), "")
    if aa is not None and aa.get("armed") is not None:
        s = aa.stamps_us() * 1000
        o = np.argsort(s, kind="stable")
        return s[o], aa.col("armed")[o] > 0
    vs = _pick(ulog, "vehicle_status", NotesSink(), "")
    if vs is not None and vs.get("arming_state") is not None:
        s = vs.stamps_us() * 1000
        o = np.argsort(s, kind="stable")
        return s[o], vs.col("arming_state")[o] == 2  # ARMING_STATE_ARMED
    return None


#: Earth radius of PX4's map projection (m)
_EARTH_RADIUS_M = 6371000.0


def _project_ned(lat_deg: NDArray, lon_deg: NDArray, ref_lat_deg: float,
                 ref_lon_deg: float) -> tuple[NDArray, NDArray]:
    """North/east (m) of lat/lon from a reference: PX4's azimuthal equidistant projection."""
    lat, lon = np.deg2rad(lat_deg), np.deg2rad(lon_deg)
    rl, rn = np.deg2rad(ref_lat_deg), np.deg2rad(ref_lon_deg)
    dlon = lon - rn
    arg = np.clip(np.sin(rl) * np.sin(lat) + np.cos(rl) * np.cos(lat) * np.cos(dlon), -1.0, 1.0)
    c = np.arccos(arg)
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(np.abs(c) < 1e-12, 1.0, c / np.sin(c))
    north = k * (np.cos(rl) * np.sin(lat) - np.sin(rl) * np.cos(lat) * np.cos(dlon)) * _EARTH_RADIUS_M
    east = k * np.cos(lat) * np.sin(dlon) * _EARTH_RADIUS_M
    return north, east


#: a multicopter does not move faster than this (m/s): fixes implying more are rejected
_GNSS_MAX_SPEED_M_S = 30.0


def _consistent_fixes(s_ns: NDArray[np.int64], ne_m: NDArray,
                      eph_m: NDArray | None) -> NDArray[np.bool_]:
    """Fixes consistent with the last accepted one: within max speed x dt + 5 eph + 5 m."""
    keep = np.zeros(s_ns.size, bool)
    if s_ns.size == 0:
        return keep
    keep[0] = True
    last = 0
    for i in range(1, s_ns.size):
        dt = (s_ns[i] - s_ns[last]) / 1e9
        tol = _GNSS_MAX_SPEED_M_S * dt + 5.0 + 5.0 * (float(eph_m[i]) if eph_m is not None
                                                       and np.isfinite(eph_m[i]) else 2.0)
        if float(np.hypot(*(ne_m[i] - ne_m[last]))) <= tol:
            keep[i] = True
            last = i
    return keep


def position(ulog: ULog, al: Alignment, notes: Notes) -> Table | None:
    """``/position`` (W) from the GNSS receiver: ``sensor_gps`` (v1.14+: ``latitude_deg``...)
    or ``vehicle_gps_position`` (before: ``lat``/``lon`` in 1e-7 deg, ``alt`` in mm), fixes of
    type 3D or better, projected to NED about ``vehicle_local_position``'s reference as PX4
    does. The profile reads x and y (its camera fix); z is the GNSS height, for reference."""
    lp = _pick(ulog, "vehicle_local_position", NotesSink(), "/position")
    if lp is None or not lp.has("ref_lat", "ref_lon"):
        return None
    rlat, rlon, ralt = lp.col("ref_lat"), lp.col("ref_lon"), lp.get("ref_alt")
    ok_ref = np.flatnonzero(np.isfinite(rlat) & (np.abs(rlat) > 0) & np.isfinite(rlon))
    if ok_ref.size == 0:
        return None
    j = int(ok_ref[0])
    for name in ("sensor_gps", "vehicle_gps_position"):
        g = _pick(ulog, name, notes, "/position")
        if g is None:
            continue
        if g.has("latitude_deg", "longitude_deg"):
            lat, lon = g.col("latitude_deg"), g.col("longitude_deg")
            alt = g.get("altitude_msl_m")
        elif g.has("lat", "lon"):
            lat, lon = g.col("lat") * 1e-7, g.col("lon") * 1e-7
            alt = g.col("alt") * 1e-3 if g.has("alt") else None
        else:
            continue
        fix = g.get("fix_type")
        good = np.isfinite(lat) & np.isfinite(lon) & (np.abs(lat) > 0)
        if fix is not None:
            good &= fix >= 3
        if not np.any(good):
            notes.add("info", "ulog_no_gnss_fix", "/position", f"{name} has no 3D fix")
            return None
        north, east = _project_ned(lat, lon, float(rlat[j]), float(rlon[j]))
        down = -(alt - float(ralt[j])) if alt is not None and ralt is not None \
            else np.full(lat.size, np.nan)
        s, idx = _sorted(g, notes, "/position")
        idx = idx[good[idx]]
        s = g.stamps_us()[idx] * 1000
        ned = np.column_stack([north, east, down])[idx]
        eph = g.get("eph")
        keep = _consistent_fixes(s, ned[:, :2], eph[idx] if eph is not None else None)
        if not keep.all():
            bad = np.flatnonzero(~keep)
            jump = np.hypot(*(ned[bad[0], :2] - ned[np.flatnonzero(keep[:bad[0]])[-1], :2]))
            notes.add("warning", "ulog_gnss_jump", "/position",
                      f"{bad.size} of {keep.size} {name} fixes jump away from the track (first "
                      f"by {jump / 1000:.3g} km; faster than {_GNSS_MAX_SPEED_M_S:.0f} m/s: "
                      "spoofing or a receiver fault): dropped", int(s[bad[0]]), int(s[bad[-1]]))
            s, ned, idx = s[keep], ned[keep], idx[keep]
        pw = px4_to_taqs("position", ned, yaw0_rad=al.yaw0_rad, origin_ned_m=al.origin_ned_m)
        notes.add("info", "ulog_position_from_gnss", "/position",
                  f"/position holds the GNSS fixes of {name} ({idx.size} with a 3D fix), "
                  "projected into W; x and y are the horizontal aiding an EKF without flow needs")
        return Table(s, {"x_m": pw[:, 0], "y_m": pw[:, 1], "z_m": pw[:, 2]}, name)
    return None


# ---------------------------------------------------------------------------- estimates, commands

def setpoint(ulog: ULog, al: Alignment, notes: Notes) -> Table | None:
    """``/setpoint`` (W) from ``trajectory_setpoint`` (v1.13+: ``position[i]``...; before:
    ``x``/``vx``/``acc_x``), else ``vehicle_local_position_setpoint``. NaN (unused) stays NaN."""
    for name in ("trajectory_setpoint", "vehicle_local_position_setpoint"):
        t = _pick(ulog, name, notes, "/setpoint")
        if t is None:
            continue
        p = vector(t, ("position[0]", "position[1]", "position[2]"), ("x", "y", "z"))
        v = vector(t, ("velocity[0]", "velocity[1]", "velocity[2]"), ("vx", "vy", "vz"))
        a = vector(t, ("acceleration[0]", "acceleration[1]", "acceleration[2]"),
                   ("acc_x", "acc_y", "acc_z"))
        yaw, yr = t.get("yaw"), t.get("yawspeed")
        if p is None or v is None or yaw is None:
            notes.add("warning", "ulog_field_missing", "/setpoint",
                      f"{name} lacks position/velocity/yaw fields; skipped")
            continue
        n = len(t)
        a = np.full((n, 3), np.nan) if a is None else a
        yr = np.full(n, np.nan) if yr is None else yr
        s, idx = _sorted(t, notes, "/setpoint")
        pw = px4_to_taqs("position", p[idx], yaw0_rad=al.yaw0_rad, origin_ned_m=al.origin_ned_m)
        vw = px4_to_taqs("world", v[idx], yaw0_rad=al.yaw0_rad)
        aw = px4_to_taqs("world", a[idx], yaw0_rad=al.yaw0_rad)
        cols = {"x_m": pw[:, 0], "y_m": pw[:, 1], "z_m": pw[:, 2],
                "vx_m_s": vw[:, 0], "vy_m_s": vw[:, 1], "vz_m_s": vw[:, 2],
                "ax_m_s2": aw[:, 0], "ay_m_s2": aw[:, 1], "az_m_s2": aw[:, 2],
                "yaw_rad": px4_to_taqs("yaw", yaw[idx], yaw0_rad=al.yaw0_rad),
                "yaw_rate_rad_s": px4_to_taqs("yaw_rate", yr[idx]),
                "yaw_acc_rad_s2": np.full(n, np.nan)}
        if name != "trajectory_setpoint":
            notes.add("info", "ulog_setpoint_source", "/setpoint",
                      f"no trajectory_setpoint: /setpoint is from {name}")
        return Table(s, cols, name)
    return None


def state_estimate(ulog: ULog, al: Alignment, notes: Notes) -> Table | None:
    """``/state_estimate`` on ``vehicle_attitude``'s stamps: attitude from ``q``; position and
    velocity of ``vehicle_local_position`` and body rates of ``vehicle_angular_velocity``
    (or the old ``vehicle_attitude.rollspeed``...) interpolated there (NaN across gaps > 0.5 s)."""
    va, s, q = _attitude(ulog, notes)
    if va is None or s.size == 0:
        return None
    n = s.size
    q_wb = px4_to_taqs("quaternion", q, yaw0_rad=al.yaw0_rad)
    eul = euler_zyx_from_quaternion(q_wb)
    pos = np.full((n, 3), np.nan)
    vel = np.full((n, 3), np.nan)
    lp = _pick(ulog, "vehicle_local_position", notes, "/state_estimate")
    if lp is not None and lp.has("x", "y", "z", "vx", "vy", "vz"):
        sl, il = _sorted(lp, notes, "/state_estimate")
        p = vector_of(lp, ("x", "y", "z"))[il]
        v = vector_of(lp, ("vx", "vy", "vz"))[il]
        # each axis by its own flag: an invalid horizontal estimate keeps a valid height,
        # and the velocity has flags of its own (v_xy_valid, v_z_valid)
        for arr, f, cols_ in ((p, "xy_valid", [0, 1]), (p, "z_valid", [2]),
                              (v, "v_xy_valid", [0, 1]), (v, "v_z_valid", [2])):
            ok = lp.get(f)
            if ok is not None:
                arr[np.ix_(~(ok[il] > 0), np.array(cols_))] = np.nan
        for f, what in (("xy_valid", "horizontal position"), ("v_xy_valid", "horizontal velocity"),
                        ("z_valid", "height"), ("v_z_valid", "vertical velocity")):
            ok = lp.get(f)
            if ok is not None and not np.any(ok > 0):
                notes.add("info", "ulog_estimate_invalid", "/state_estimate",
                          f"vehicle_local_position.{f} is never set: PX4's {what} is NaN "
                          "throughout (the other axes are kept)")
        for f, what in (("xy_reset_counter", "horizontal position"),
                        ("z_reset_counter", "height")):
            rc = lp.get(f)
            if rc is not None:
                jumps = np.flatnonzero(np.diff(rc[il]) != 0)
                if jumps.size:
                    notes.add("info", "ulog_position_reset", "/state_estimate",
                              f"PX4's estimator reset its {what} {jumps.size} times "
                              f"({f}); the estimate steps there",
                              int(sl[jumps[0] + 1]), int(sl[jumps[-1] + 1]))
        pos = px4_to_taqs("position", _interp(sl, p, s), yaw0_rad=al.yaw0_rad,
                          origin_ned_m=al.origin_ned_m)
        vel = px4_to_taqs("world", _interp(sl, v, s), yaw0_rad=al.yaw0_rad)
    rates = None
    rate_src = "vehicle_angular_velocity"
    av = _pick(ulog, "vehicle_angular_velocity", notes, "/state_estimate")
    if av is not None:
        w = vector(av, ("xyz[0]", "xyz[1]", "xyz[2]"))
        if w is not None:
            sa, ia = _sorted(av, notes, "/state_estimate")
            rates = _interp(sa, w[ia], s)
    if rates is None:
        w = vector(va, ("rollspeed", "pitchspeed", "yawspeed"))
        if w is not None:
            rates = w[np.argsort(va.stamps_us() * 1000, kind="stable")]
            rate_src = "vehicle_attitude.rollspeed"
    rates_b = px4_to_taqs("body", rates) if rates is not None else np.full((n, 3), np.nan)
    cols = {"x_m": pos[:, 0], "y_m": pos[:, 1], "z_m": pos[:, 2],
            "vx_m_s": vel[:, 0], "vy_m_s": vel[:, 1], "vz_m_s": vel[:, 2],
            "phi_rad": eul[:, 0], "theta_rad": eul[:, 1], "psi_rad": eul[:, 2],
            "p_rad_s": rates_b[:, 0], "q_rad_s": rates_b[:, 1], "r_rad_s": rates_b[:, 2]}
    for i in range(4):
        cols[f"thrust{i + 1}_n"] = np.full(n, np.nan)
    return Table(s, cols, f"vehicle_attitude+vehicle_local_position+{rate_src}")


def _motor_commands(ulog: ULog, params: Mapping[str, float],
                    notes: Notes) -> tuple[NDArray[np.int64], NDArray, str] | None:
    """Per-motor commands 0..1: ``actuator_motors.control[i]``, else PWM ``actuator_outputs``
    scaled by PWM_MIN/PWM_MAX."""
    am = _pick(ulog, "actuator_motors", notes, "/control")
    if am is not None and am.has("control[0]"):
        n = sum(1 for i in range(12) if am.has(f"control[{i}]"))
        m = np.column_stack([am.col(f"control[{i}]") for i in range(n)])
        s, idx = _sorted(am, notes, "/control")
        return s, m[idx], "actuator_motors"
    def varying(t: Topic) -> bool:  # motor outputs change; aux/gimbal outputs stay put
        cols = [t.col(f"output[{i}]") for i in range(4) if t.has(f"output[{i}]")]
        def spread(c: NDArray) -> bool:  # more than 5 % of its level: 1 us PWM jitter is not
            f = c[np.isfinite(c)]
            return f.size > 1 and float(np.ptp(f)) > 0.05 * float(np.max(np.abs(f)))
        return any(spread(c) for c in cols)
    ao = _pick(ulog, "actuator_outputs", notes, "/control", accept=varying)
    if ao is None:
        return None
    m = np.column_stack([ao.col(f"output[{i}]") for i in range(16) if ao.has(f"output[{i}]")])
    finite = m[np.isfinite(m)]
    top = float(finite.max()) if finite.size else 0.0
    lo = float(params.get("PWM_MIN", params.get("PWM_MAIN_MIN1", 1000)))
    hi = float(params.get("PWM_MAX", params.get("PWM_MAIN_MAX1", 2000)))
    s, idx = _sorted(ao, notes, "/control")
    if 500 <= top <= 2500 and 0 < lo < hi:
        return s, np.clip((m[idx] - lo) / (hi - lo), 0.0, 1.0), \
            f"actuator_outputs[{ao.multi_id}] (PWM {lo:.0f}..{hi:.0f} us)"
    if 2500 < top <= 8191:
        notes.add("info", "ulog_outputs_uavcan", "/control",
                  f"actuator_outputs instance {ao.multi_id} holds raw UAVCAN ESC commands "
                  "(0..8191): thrust columns are output/8191")
        return s, np.clip(m[idx] / 8191.0, 0.0, 1.0), f"actuator_outputs[{ao.multi_id}] (UAVCAN raw)"
    notes.add("info", "ulog_outputs_unknown", "/control",
              f"actuator_outputs instance {ao.multi_id} is neither PWM nor UAVCAN (max "
              f"{top:.0f}): thrust columns left NaN")
    return None


def control(ulog: ULog, al: Alignment, params: Mapping[str, float],
            notes: Notes) -> Table | None:
    """``/control`` in normalised units (``control_units=normalised``).

    u1..u3 are the roll, pitch, yaw torque commands about +x, +y, +z of FLU (PX4's
    ``vehicle_torque_setpoint`` FRD, -1..1, through ``px4_to_taqs("body")``; before v1.13
    ``actuator_controls_0`` control[0..2]); u4 is the collective thrust along +z_B
    (``-vehicle_thrust_setpoint.xyz[2]`` or ``actuator_controls_0`` control[3], 0..1).
    thrust1..4 are the first four motor commands (0..1) held at these stamps;
    phi_d..psi_d are ``vehicle_attitude_setpoint`` held likewise; u_pd/u_sc are NaN (PX4 has
    no such split); armed is ``actuator_armed.armed`` (or ``vehicle_status.arming_state``).
    """
    ts = _pick(ulog, "vehicle_torque_setpoint", notes, "/control")
    if ts is not None and ts.has("xyz[0]", "xyz[1]", "xyz[2]"):
        s, idx = _sorted(ts, notes, "/control")
        tau = px4_to_taqs("body", vector_of(ts, ("xyz[0]", "xyz[1]", "xyz[2]"))[idx])
        th = _pick(ulog, "vehicle_thrust_setpoint", notes, "/control")
        if th is not None and th.has("xyz[0]", "xyz[1]", "xyz[2]"):
            st, it = _sorted(th, notes, "/control")
            thrust_b = px4_to_taqs("body", vector_of(th, ("xyz[0]", "xyz[1]", "xyz[2]"))[it])
            u4 = _hold(st, thrust_b[:, 2], s)
        else:
            u4 = np.full(s.size, np.nan)
        u = np.column_stack([tau, u4])
        source = "vehicle_torque_setpoint+vehicle_thrust_setpoint"
    else:
        ac = _pick(ulog, "actuator_controls_0", notes, "/control")
        if ac is None or not ac.has("control[0]", "control[1]", "control[2]", "control[3]"):
            return None
        s, idx = _sorted(ac, notes, "/control")
        c = np.column_stack([ac.col(f"control[{i}]") for i in range(4)])[idx]
        tau = px4_to_taqs("body", c[:, :3])
        u = np.column_stack([tau, c[:, 3]])  # thrust 0..1 along -z FRD = +z FLU
        source = "actuator_controls_0"
    n = s.size
    cols: dict[str, NDArray] = {}
    motors = _motor_commands(ulog, params, notes)
    thrust = np.full((n, 4), np.nan)
    if motors is not None:
        sm, m, msrc = motors
        held = _hold(sm, m, s)
        k = min(4, held.shape[1])
        thrust[:, :k] = held[:, :k]
        source += f"+{msrc}"
    for i in range(4):
        cols[f"thrust{i + 1}_n"] = thrust[:, i]
    for i in range(4):
        cols[f"u{i + 1}_n"] = u[:, i]
    att = np.full((n, 3), np.nan)
    vas = _pick(ulog, "vehicle_attitude_setpoint", notes, "/control")
    if vas is not None:
        sa, ia = _sorted(vas, notes, "/control")
        if vas.has("q_d[0]", "q_d[1]", "q_d[2]", "q_d[3]"):
            qd = np.column_stack([vas.col(f"q_d[{i}]") for i in range(4)])[ia]
            e = euler_zyx_from_quaternion(px4_to_taqs("quaternion", qd, yaw0_rad=al.yaw0_rad))
        elif vas.has("roll_body", "pitch_body", "yaw_body"):
            e = px4_to_taqs("euler", vector_of(vas, ("roll_body", "pitch_body", "yaw_body"))[ia],
                            yaw0_rad=al.yaw0_rad)
        else:
            e = None
        if e is not None:
            att = _hold(sa, e, s)
    cols["phi_d_rad"], cols["theta_d_rad"], cols["psi_d_rad"] = att[:, 0], att[:, 1], att[:, 2]
    for part in ("pd", "sc"):
        for i in range(3):
            cols[f"u_{part}{i + 1}_n"] = np.full(n, np.nan)
    armed = _armed_series(ulog)
    if armed is not None:
        sa, a = armed
        j = np.searchsorted(sa, s, side="right") - 1
        cols["armed"] = np.where(j >= 0, a[np.maximum(j, 0)], False).astype(bool)
    else:
        cols["armed"] = np.zeros(n, bool)
    return Table(s, cols, source)


# ---------------------------------------------------------------------------- profile 1.1

#: ISA sea-level pressure (Pa) and the barometric formula's constants (troposphere)
_P0_PA, _H_SCALE_M, _EXP = 101325.0, 44330.77, 5.255876


def baro(ulog: ULog, notes: Notes) -> Table | None:
    """``/baro`` (static pressure, Pa) from ``vehicle_air_data.baro_pressure_pa`` (the
    pressure PX4's estimator used), else ``sensor_baro.pressure`` (Pa since v1.13, millibar
    before: a median below 2000 is read as millibar), else the 2016 layout's
    ``sensor_combined.baro_alt_meter`` turned back into pressure by the ISA formula."""
    for name, fld in (("vehicle_air_data", "baro_pressure_pa"), ("sensor_baro", "pressure")):
        t = _pick(ulog, name, notes, "/baro")
        if t is None or t.get(fld) is None:
            continue
        p = t.col(fld)
        finite = p[np.isfinite(p)]
        if finite.size == 0:
            continue
        if float(np.median(finite)) < 2000.0:  # millibar (PX4 before v1.13)
            p = p * 100.0
        s, idx = _sorted(t, notes, "/baro")
        return Table(s, {"pressure_pa": p[idx], "variance_pa2": np.full(s.size, np.nan)},
                     f"{name}.{fld}")
    sc = _pick(ulog, "sensor_combined", NotesSink(), "/baro")
    if sc is not None and sc.get("baro_alt_meter") is not None:
        s, idx = _sorted(sc, NotesSink(), "/baro")
        h = sc.col("baro_alt_meter")[idx]
        p = _P0_PA * np.power(np.clip(1.0 - h / _H_SCALE_M, 1e-6, None), _EXP)
        notes.add("info", "ulog_baro_from_altitude", "/baro",
                  "/baro is sensor_combined.baro_alt_meter turned into pressure (ISA)")
        return Table(s, {"pressure_pa": p, "variance_pa2": np.full(s.size, np.nan)},
                     "sensor_combined.baro_alt_meter")
    return None


def _fix_status(fix: NDArray[np.float64] | None, n: int) -> NDArray[np.int8]:
    """NavSatStatus from PX4's ``fix_type``: below 3 (no 3D fix) -1, 3 (3D) 0 (FIX),
    4 (DGPS) 1 (SBAS_FIX), 5/6 (RTK float/fixed) 2 (GBAS_FIX)."""
    if fix is None:
        return np.zeros(n, np.int8)
    f = np.nan_to_num(fix, nan=0.0)
    return np.select([f < 3, f < 4, f < 5], [-1, 0, 1], 2).astype(np.int8)


def gnss(ulog: ULog, notes: Notes) -> Table | None:
    """``/gnss`` (WGS-84 fixes) from ``vehicle_gps_position`` (the receiver PX4 used), else
    ``sensor_gps``; kept whether or not PX4's estimator ever set a local reference.

    Latitude/longitude in 1e-7 deg (``lat``/``lon``) or degrees (``latitude_deg``...);
    altitude above the ellipsoid from ``alt_ellipsoid`` (mm) or ``altitude_ellipsoid_m``,
    else the MSL altitude (a finding says so). The covariance is diagonal, approximated
    from ``eph`` (per horizontal axis) and ``epv`` (m): ``position_covariance_type`` 1.
    A fix below 3D has status -1 (the profile's "no fix") and its altitude NaN.
    """
    for name in ("vehicle_gps_position", "sensor_gps"):
        g = _pick(ulog, name, notes, "/gnss")
        if g is None:
            continue
        if g.has("latitude_deg", "longitude_deg"):
            lat, lon = g.col("latitude_deg"), g.col("longitude_deg")
        elif g.has("lat", "lon"):
            lat, lon = g.col("lat") * 1e-7, g.col("lon") * 1e-7
        else:
            continue
        alt = g.get("altitude_ellipsoid_m")
        if alt is None and g.has("alt_ellipsoid"):
            alt = g.col("alt_ellipsoid") * 1e-3
        if alt is None or not np.any(np.abs(alt) > 0):
            msl = g.get("altitude_msl_m")
            alt = msl if msl is not None else (g.col("alt") * 1e-3 if g.has("alt")
                                               else np.full(lat.size, np.nan))
            notes.add("info", "ulog_gnss_msl", "/gnss",
                      f"{name} has no ellipsoid height: /gnss altitude is above mean sea level")
        status = _fix_status(g.get("fix_type"), lat.size)
        bad = (status < 0) | ~np.isfinite(lat) | ~np.isfinite(lon) | \
            ((np.abs(lat) < 1e-9) & (np.abs(lon) < 1e-9))
        status = np.where(bad, -1, status).astype(np.int8)
        if not np.any(status >= 0):
            notes.add("info", "ulog_no_gnss_fix", "/gnss", f"{name} has no 3D fix")
        eph, epv = g.get("eph"), g.get("epv")
        n = lat.size
        eph = np.full(n, np.nan) if eph is None else eph
        epv = np.full(n, np.nan) if epv is None else epv
        s, idx = _sorted(g, notes, "/gnss")
        cols: dict[str, NDArray] = {"status": status[idx], "latitude_deg": lat[idx], "longitude_deg": lon[idx],
                "altitude_m": np.where(status[idx] >= 0, alt[idx], np.nan),
                "cov_east_m2": eph[idx] ** 2, "cov_north_m2": eph[idx] ** 2,
                "cov_up_m2": epv[idx] ** 2, "covariance_type": np.ones(s.size, np.uint8)}
        return Table(s, cols, name)
    return None


# ------------------------------------------------------------------- outside the profile

#: topics the importer writes beyond the profile's: topic -> message type
EXTRA_TOPICS: dict[str, MessageType] = {"/rates_setpoint": RATES_SETPOINT}


def rates_setpoint(ulog: ULog, notes: Notes) -> Table | None:
    """``/rates_setpoint`` from ``vehicle_rates_setpoint`` (``roll pitch yaw`` rad/s FRD ->
    FLU through ``px4_to_taqs("body")``; thrust ``-thrust_body[2]``, else NaN)."""
    t = _pick(ulog, "vehicle_rates_setpoint", notes, "/rates_setpoint")
    if t is None or not t.has("roll", "pitch", "yaw"):
        return None
    s, idx = _sorted(t, notes, "/rates_setpoint")
    w = px4_to_taqs("body", vector_of(t, ("roll", "pitch", "yaw"))[idx])
    thr = -t.col("thrust_body[2]")[idx] if t.has("thrust_body[2]") else np.full(s.size, np.nan)
    return Table(s, {"p_d_rad_s": w[:, 0], "q_d_rad_s": w[:, 1], "r_d_rad_s": w[:, 2],
                     "thrust_normalised": thr}, "vehicle_rates_setpoint")
