"""From the Flight's tables to the arrays the filter runs on: IMU, measurement events, start.

Each measurement becomes an *event* at the IMU sample nearest its stamp (the filter's time
grid). What can be decided without the state is decided here and counted: sonar "no echo"
(outside ``[min_range, max_range]``, NaN, inf), flow of quality below the minimum, magnetometer
samples spent learning the field. The landed zero-velocity events come from the sonar (near
the landed height) and a quiet IMU around it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from taqs.estimation._config import EkfConfig
from taqs.estimation._kernels import (
    BARO, DRAG, FAKE_POSITION, FLOW, GNSS, GNSS_Z, LEVEL, MAG, MAG_VECTOR, POSITION, POSITION_Z,
    SONAR, ZUPT,
)
from taqs.estimation._models import BA, BG, E_ATT, E_BA, E_BG, E_POS, E_VEL, QUAT
from taqs.estimation._rotation import R_from_euler_zyx, quat_from_R, quat_to_R
from taqs.errors import MissingFieldError, ProfileError

__all__ = [
    "BARO_COLUMNS",
    "GNSS_COLUMNS",
    "IMU_COLUMNS",
    "EventData",
    "ImuData",
    "InitialState",
    "build_events",
    "imu_from_table",
    "initial_state",
]

IMU_COLUMNS = ("gyro_x_rad_s", "gyro_y_rad_s", "gyro_z_rad_s",
               "accel_x_m_s2", "accel_y_m_s2", "accel_z_m_s2")
BARO_COLUMNS = ("pressure_pa",)
GNSS_COLUMNS = ("status", "latitude_deg", "longitude_deg", "altitude_m", "cov_north_m2",
                "cov_up_m2")
#: mean Earth radius (m) of the local tangent plane's small-area projection
EARTH_RADIUS_M = 6371000.0


@dataclass(frozen=True)
class ImuData:
    """IMU samples: ``t_s`` (N,), ``gyro_rad_s`` (N, 3, B), ``accel_m_s2`` (N, 3, B), and
    ``q_shock`` (N,): extra velocity variance (m^2/s^2) of the interval ending at each sample
    where the specific force exceeds ``shock_accel_m_s2`` (an impact the 100 Hz samples
    cannot integrate: touch-down on the gear)."""

    t_s: np.ndarray
    gyro_rad_s: np.ndarray
    accel_m_s2: np.ndarray
    q_shock: np.ndarray


@dataclass(frozen=True)
class EventData:
    """Measurement events sorted by IMU index (then stamp, then sensor).

    ``k`` (M,) IMU index, ``kind`` (M,) sensor code, ``t_s`` (M,) stamp, ``z`` (M, 3) value
    (sonar range m; flow rad/s; mag tesla B; position m W; zero), ``aux`` (M, 3) the gyro mean
    over the flow window (rad/s, B), ``row`` (M,) row in its topic table. ``skipped`` counts
    per sensor what never became an event and why.
    """

    k: np.ndarray
    kind: np.ndarray
    t_s: np.ndarray
    z: np.ndarray
    aux: np.ndarray
    row: np.ndarray
    skipped: dict[str, dict[str, int]] = field(default_factory=dict)


@dataclass(frozen=True)
class InitialState:
    """Start of the filter: ``x0`` (16,), ``P0`` (15, 15), ``declination_rad`` of the field in
    W, ``static`` whether the first samples were at rest, a ``message``, the IMU noise
    densities used (the config's, raised to the noise measured at rest), and the learned
    field vector in W (T; zero without /mag)."""

    x0: np.ndarray
    P0: np.ndarray
    declination_rad: float
    static: bool
    message: str
    gyro_nsd_rad_s_rt_hz: float
    accel_nsd_m_s2_rt_hz: float
    mag_field_W_t: np.ndarray = field(default_factory=lambda: np.zeros(3))  #: (3,) T, W


def _cols(df: pd.DataFrame, topic: str, cols: tuple[str, ...]) -> np.ndarray:
    missing = [c for c in cols if c not in df.columns]
    if missing:
        raise MissingFieldError(f"column {missing[0]!r} missing (needed by ekf-replay)",
                                topic=topic, field=missing[0])
    return df.loc[:, list(cols)].to_numpy(dtype=float)


def imu_from_table(imu: pd.DataFrame, cfg: EkfConfig | None = None) -> ImuData:
    """Check and convert the ``/imu`` table (finite, increasing stamps, >= 2 samples)."""
    cfg = cfg or EkfConfig()
    a = _cols(imu, "/imu", IMU_COLUMNS)
    t = imu.index.to_numpy(dtype=float)
    good = np.isfinite(a).all(axis=1) & np.isfinite(t)
    a, t = a[good], t[good]
    if t.size >= 2:
        keep = np.concatenate([[True], np.diff(t) > 0])  # drop repeated / backward stamps
        a, t = a[keep], t[keep]
    if t.size < 2:
        raise ProfileError("fewer than 2 usable IMU samples: the EKF cannot run", topic="/imu")
    shock = np.linalg.norm(a[:, 3:], axis=1) > cfg.shock_accel_m_s2
    hit = shock.copy()
    hit[1:] |= shock[:-1]  # the interval ending at k uses samples k-1 and k
    q_shock = np.where(hit, cfg.shock_velocity_sigma_m_s ** 2, 0.0)
    return ImuData(t, np.ascontiguousarray(a[:, :3]), np.ascontiguousarray(a[:, 3:]), q_shock)


def _nearest(t_imu: np.ndarray, t: np.ndarray) -> np.ndarray:
    j = np.clip(np.searchsorted(t_imu, t), 1, t_imu.size - 1)
    left = t - t_imu[j - 1] <= t_imu[j] - t
    return np.where(left, j - 1, j)


def _window_mean(t_imu: np.ndarray, x: np.ndarray, t0: np.ndarray, t1: np.ndarray) -> np.ndarray:
    """Mean of the piecewise-linear signal ``x`` (N, 3) over [t0, t1] (trapezoid integral)."""
    cum = np.concatenate([np.zeros((1, x.shape[1])),
                          np.cumsum(0.5 * (x[1:] + x[:-1]) * np.diff(t_imu)[:, None], axis=0)])
    out = np.empty((t0.size, x.shape[1]))
    for i in range(x.shape[1]):
        def integral(tt: np.ndarray, i: int = i) -> np.ndarray:
            tt = np.clip(tt, t_imu[0], t_imu[-1])
            j = np.clip(np.searchsorted(t_imu, tt, side="right") - 1, 0, t_imu.size - 2)
            frac = tt - t_imu[j]
            slope = (x[j + 1, i] - x[j, i]) / (t_imu[j + 1] - t_imu[j])
            return cum[j, i] + x[j, i] * frac + 0.5 * slope * frac * frac
        span = np.maximum(t1 - t0, 1e-12)
        out[:, i] = (integral(t1) - integral(t0)) / span
    zero = t1 - t0 <= 0
    if zero.any():
        for i in range(x.shape[1]):
            out[zero, i] = np.interp(t0[zero], t_imu, x[:, i])
    return out


def _stationary(imu: ImuData, t: np.ndarray, cfg: EkfConfig) -> np.ndarray:
    """Whether the IMU is quiet within ``stationary_window_s`` of each time in ``t``."""
    wn = np.linalg.norm(imu.gyro_rad_s, axis=1)
    an = np.abs(np.linalg.norm(imu.accel_m_s2, axis=1) - cfg.gravity_m_s2)
    quiet = (wn < cfg.stationary_gyro_rad_s) & (an < cfg.stationary_accel_m_s2)
    # a sample is stationary if no loud IMU sample lies within the window
    loud_cum = np.concatenate([[0], np.cumsum(~quiet)])
    lo = np.searchsorted(imu.t_s, t - cfg.stationary_window_s, side="left")
    hi = np.searchsorted(imu.t_s, t + cfg.stationary_window_s, side="right")
    return (loud_cum[hi] - loud_cum[lo] == 0) & (hi > lo)


def _in_flight(pos: pd.DataFrame | None, min_height_m: float) -> tuple[float, float]:
    """The flight's airborne span (s): from the first to the last position fix at least
    ``min_height_m`` above W's origin (GNSS height; no sonar in such logs). Without fixes with
    a height, the whole log (the model is then the user's choice)."""
    if pos is None or "z_m" not in pos.columns:
        return -np.inf, np.inf
    z = pos["z_m"].to_numpy(dtype=float)
    up = np.flatnonzero(np.isfinite(z) & (z >= min_height_m))
    if up.size == 0:
        return np.inf, -np.inf
    t = pos.index.to_numpy(dtype=float)
    return float(t[up[0]]), float(t[up[-1]])


def _baro_airborne(t_b: np.ndarray, h_b: np.ndarray) -> pd.DataFrame:
    """The barometric height (m above the start, 1 s running median: rotor wash spikes the
    raw samples by metres) as a ``z_m`` table for :func:`_in_flight` when there are no fixes."""
    med = pd.Series(h_b, index=pd.to_timedelta(t_b, unit="s")).rolling("1s").median()
    return pd.DataFrame({"z_m": med.to_numpy()}, index=pd.Index(t_b, name="t_s"))


def _near_fix(pos: pd.DataFrame | None, t: np.ndarray, gap_s: float) -> np.ndarray:
    """Whether a horizontal position fix lies within ``gap_s`` of each time in ``t``."""
    if pos is None or not len(pos):
        return np.zeros(t.size, bool)
    ok = np.isfinite(pos[["x_m", "y_m"]].to_numpy(dtype=float)).all(axis=1)
    tf = np.sort(pos.index.to_numpy(dtype=float)[ok])
    if tf.size == 0:
        return np.zeros(t.size, bool)
    j = np.searchsorted(tf, t)
    before = np.abs(t - tf[np.clip(j - 1, 0, tf.size - 1)])
    after = np.abs(tf[np.clip(j, 0, tf.size - 1)] - t)
    return np.minimum(before, after) <= gap_s


def _drag_windows(imu: ImuData, window_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Rotor-drag events: the accelerometer's x, y mean over consecutive windows.

    Returns the IMU index of each window's centre sample (M,) and (M, 3): the mean specific
    force x, y (m/s^2, B) and a noise factor 1 (the sigma is the config's, or the learned
    fit's scatter). The mean of ``n`` samples averages the rotors' vibration down.
    """
    t = imu.t_s
    dt = float(np.median(np.diff(t)))
    n = max(1, round(window_s / dt))
    m = t.size // n
    if m == 0:
        return np.zeros(0, np.int64), np.zeros((0, 3))
    a = imu.accel_m_s2[: m * n, :2].reshape(m, n, 2).mean(axis=1)
    k = np.arange(m) * n + n // 2
    return k.astype(np.int64), np.column_stack([a, np.ones(m)])


def baro_height_m(pressure_pa: np.ndarray, reference_pa: float) -> np.ndarray:
    """Height (m) above the level of ``reference_pa`` by the ISA troposphere formula."""
    return 44330.77 * (1.0 - np.power(pressure_pa / reference_pa, 0.190263))


def gnss_in_w(gnss: pd.DataFrame, heading_rad: float) -> pd.DataFrame:
    """The good fixes of a ``/gnss`` table in W: the local tangent plane at the first good fix
    (north, east by a small-area projection), rotated into W by ``heading_rad``, the NED yaw of
    W's x axis (``v_W = Rz(heading) diag(1, -1, -1) v_NED``). Columns ``x_m``, ``y_m``, ``up_m``
    (altitude above the first fix's), ``eph_m``, ``epv_m``, ``row``; index the stamps."""
    a = _cols(gnss, "/gnss", GNSS_COLUMNS)
    t = gnss.index.to_numpy(dtype=float)
    good = (a[:, 0] >= 0) & np.isfinite(a[:, 1:3]).all(axis=1)
    rows = np.flatnonzero(good)
    if rows.size == 0:
        return pd.DataFrame({c: np.zeros(0) for c in ("x_m", "y_m", "up_m", "eph_m",
                                                      "epv_m", "row")})
    lat, lon, alt = a[rows, 1], a[rows, 2], a[rows, 3]
    lat0, lon0 = lat[0], lon[0]
    north = np.deg2rad(lat - lat0) * EARTH_RADIUS_M
    east = np.deg2rad(lon - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    alt_ok = np.flatnonzero(np.isfinite(alt))
    up = alt - alt[alt_ok[0]] if alt_ok.size else np.full(rows.size, np.nan)
    with np.errstate(invalid="ignore"):
        eph = np.sqrt(np.where(np.isfinite(a[rows, 4]), a[rows, 4], 0.0))
        epv = np.sqrt(np.where(np.isfinite(a[rows, 5]), a[rows, 5], 0.0))
    return pd.DataFrame({"x_m": c * north + s * east, "y_m": s * north - c * east, "up_m": up,
                         "eph_m": eph, "epv_m": epv, "row": rows},
                        index=pd.Index(t[rows], name="t_s"))


def _baro_offset(t_b: np.ndarray, h_b: np.ndarray, fixes: pd.DataFrame | None,
                 cfg: EkfConfig) -> tuple[np.ndarray, np.ndarray]:
    """The barometric height's offset (m) and its variance (m^2) at the baro stamps.

    The offset is zero at the start (the reference pressure is the first samples') and drifts
    as a random walk (``baro_offset_rw_m_rt_s``). With GNSS heights it is tracked by a scalar
    Kalman filter of ``h_baro - h_gnss`` (noise ``epv``, gated at 3 sigma), as EKF2's baro bias
    estimator does: a separate one-state filter instead of a 16th error state."""
    q = cfg.baro_offset_rw_m_rt_s ** 2
    p0 = 0.1 ** 2
    if fixes is None or not len(fixes) or not np.isfinite(fixes["up_m"]).any():
        return np.zeros(t_b.size), p0 + q * np.maximum(t_b - t_b[0], 0.0)
    tg = fixes.index.to_numpy(dtype=float)
    ok = np.isfinite(fixes["up_m"].to_numpy()) & (tg >= t_b[0]) & (tg <= t_b[-1])
    tg = tg[ok]
    up = fixes["up_m"].to_numpy()[ok]
    epv = np.maximum(fixes["epv_m"].to_numpy()[ok], cfg.gnss_sigma_v_m)
    m = np.interp(tg, t_b, h_b) - (up + h_b[0])
    b, P, tl = 0.0, p0, float(t_b[0])
    bs, Ps = np.zeros(tg.size), np.zeros(tg.size)
    for i in range(tg.size):
        P += q * (tg[i] - tl)
        tl = float(tg[i])
        r = epv[i] ** 2
        innov = m[i] - b
        if innov * innov <= 9.0 * (P + r):
            k = P / (P + r)
            b += k * innov
            P *= 1.0 - k
        bs[i], Ps[i] = b, P
    if tg.size == 0:
        return np.zeros(t_b.size), p0 + q * np.maximum(t_b - t_b[0], 0.0)
    j = np.searchsorted(tg, t_b, side="right") - 1
    off = np.where(j >= 0, bs[np.maximum(j, 0)], 0.0)
    var = np.where(j >= 0, Ps[np.maximum(j, 0)], p0) + q * (t_b - np.where(
        j >= 0, tg[np.maximum(j, 0)], t_b[0]))
    return off, var


def build_events(topics: dict[str, pd.DataFrame], imu: ImuData, cfg: EkfConfig, *,
                 gnss_heading_rad: float = 0.0, z0_m: float = 0.0) -> EventData:
    """The measurement events of a flight's tables (see the module docstring).

    ``gnss_heading_rad`` is the NED yaw of W's x axis (the GNSS tangent plane is rotated into
    W by it); ``z0_m`` the filter's start height (the barometric height's zero).
    """
    col = _Collector(imu.t_s)
    fixes = _gnss_fixes(col, topics.get("/gnss"), cfg, gnss_heading_rad)
    aid_pos = topics.get("/position")
    if fixes is not None:
        # the fixes as the horizontal aid (drag windows, fake position); a /position made
        # of the same receiver's fixes (the ULog importer's) is not fused a second time
        aid_pos = pd.DataFrame({"x_m": fixes["x_m"].to_numpy(),
                                "y_m": fixes["y_m"].to_numpy(),
                                "z_m": fixes["up_m"].to_numpy() + z0_m}, index=fixes.index)
    _sonar_events(col, topics.get("/sonar"), imu, cfg)
    _flow_events(col, topics.get("/flow"), imu, cfg)
    _mag_events(col, topics.get("/mag"), aid_pos, cfg)
    pos = topics.get("/position")
    if fixes is not None and pos is not None and len(pos):
        col.skipped["position"] = {"replaced_by_gnss": len(pos)}
        pos = None
    height_aid, baro_up = _baro_events(col, topics.get("/baro"), fixes, cfg, z0_m)
    if fixes is not None:
        _gnss_events(col, fixes, topics.get("/gnss"), height_aid, z0_m)
    if pos is not None and len(pos):
        _position_events(col, pos, cfg, height_aid)
    if cfg.fake_position_when_unaided:
        _fake_position_events(col, topics.get("/flow"), aid_pos, baro_up, cfg)
    if cfg.drag_aiding:
        _drag_events(col, imu, aid_pos, cfg)
    return col.events()


class _Collector:
    """The events of :func:`build_events` as they are made, and the skip counts."""

    def __init__(self, t_imu: np.ndarray) -> None:
        self.t_imu = t_imu
        self.parts: list[tuple[np.ndarray, ...]] = []
        self.skipped: dict[str, dict[str, int]] = {}

    def inside(self, t: np.ndarray) -> np.ndarray:
        return (t >= self.t_imu[0]) & (t <= self.t_imu[-1])

    def add(self, kind: int, t: np.ndarray, z: np.ndarray, aux: np.ndarray | None,
            rows: np.ndarray) -> None:
        zz = np.zeros((t.size, 3))
        zz[:, : z.shape[1]] = z
        self.parts.append((np.full(t.size, kind), t, zz,
                           np.zeros((t.size, 3)) if aux is None else aux, rows))

    def events(self) -> EventData:
        """The events sorted by IMU index, then stamp, then sensor."""
        parts, skipped = self.parts, self.skipped
        if not parts:
            return EventData(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0),
                             np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, np.int64), skipped)
        kind = np.concatenate([p[0] for p in parts]).astype(np.int64)
        t = np.concatenate([p[1] for p in parts])
        z = np.concatenate([p[2] for p in parts])
        aux = np.concatenate([p[3] for p in parts])
        rows = np.concatenate([p[4] for p in parts]).astype(np.int64)
        k = _nearest(self.t_imu, t).astype(np.int64)
        order = np.lexsort((kind, t, k))
        return EventData(k[order], kind[order], t[order], np.ascontiguousarray(z[order]),
                         np.ascontiguousarray(aux[order]), rows[order], skipped)


def _gnss_fixes(col: _Collector, g: pd.DataFrame | None, cfg: EkfConfig,
                heading_rad: float) -> pd.DataFrame | None:
    """The good GNSS fixes in W at their measurement time (stamp less the latency)."""
    if not (cfg.gnss_aiding and g is not None and len(g)):
        return None
    fixes = gnss_in_w(g, heading_rad)
    fixes.index = fixes.index - cfg.gnss_latency_s  # the fix's time, not its arrival
    if not len(fixes):
        col.skipped["gnss"] = {"no_fix": len(g)}
        return None
    return fixes


def _sonar_events(col: _Collector, son: pd.DataFrame | None, imu: ImuData,
                  cfg: EkfConfig) -> None:
    """Sonar ranges with an echo; landed zero velocity (and level) near the landed height."""
    if son is None or not len(son):
        return
    a = _cols(son, "/sonar", ("range_m", "min_range_m", "max_range_m"))
    t = son.index.to_numpy(dtype=float)
    r, lo, hi = a[:, 0], a[:, 1], a[:, 2]
    with np.errstate(invalid="ignore"):
        lo = np.where(np.isfinite(lo), lo, 0.0)
        hi = np.where(np.isfinite(hi), hi, np.inf)
        echo = np.isfinite(r) & (r >= lo) & (r <= hi)
    ok = echo & col.inside(t)
    rows = np.flatnonzero(ok)
    col.skipped["sonar"] = {"no_echo": int((~echo).sum()), "outside_imu": int((echo & ~col.inside(t)).sum())}
    col.add(SONAR, t[ok], r[ok, None], None, rows)
    # landed: near the landed height with a quiet IMU -> horizontal zero velocity
    near = ok & (np.abs(r - cfg.landed_height_m) <= cfg.landed_tolerance_m)
    if near.any():
        landed = np.zeros_like(near)
        landed[near] = _stationary(imu, t[near], cfg)
        col.add(ZUPT, t[landed], np.zeros((int(landed.sum()), 2)), None, np.flatnonzero(landed))
        if cfg.level_when_landed:
            col.add(LEVEL, t[landed], np.zeros((int(landed.sum()), 2)), None,
                np.flatnonzero(landed))


def _flow_events(col: _Collector, flow: pd.DataFrame | None, imu: ImuData,
                 cfg: EkfConfig) -> None:
    """Optical flow of good quality, with the gyro mean over its integration window."""
    if flow is None or not len(flow):
        return
    a = _cols(flow, "/flow", ("integration_time_s", "flow_x_rad_s", "flow_y_rad_s"))
    if "quality" not in flow.columns:
        raise MissingFieldError("column 'quality' missing (needed by ekf-replay)",
                                topic="/flow", field="quality")
    q = flow["quality"].to_numpy()
    t = flow.index.to_numpy(dtype=float)
    finite = np.isfinite(a[:, 1:]).all(axis=1)
    good_q = q >= max(cfg.flow_min_quality, 1)
    ok = finite & good_q & col.inside(t)
    T = np.where(np.isfinite(a[:, 0]) & (a[:, 0] > 0), a[:, 0], 0.0)
    gm = _window_mean(col.t_imu, imu.gyro_rad_s, t[ok] - 0.5 * T[ok], t[ok] + 0.5 * T[ok])
    col.skipped["flow"] = {"low_quality": int((~good_q).sum()),
                       "not_finite": int((good_q & ~finite).sum()),
                       "outside_imu": int((good_q & finite & ~col.inside(t)).sum())}
    scale = np.maximum(1.0, cfg.flow_good_quality / np.maximum(q[ok].astype(float), 1.0))
    col.add(FLOW, t[ok], np.column_stack([a[ok, 1:3], scale]), gm, np.flatnonzero(ok))


def _mag_events(col: _Collector, mag: pd.DataFrame | None, aid_pos: pd.DataFrame | None,
                cfg: EkfConfig) -> None:
    """The magnetometer: heading, or 3 axes away from position fixes (``mag_vector``)."""
    if mag is None or not len(mag):
        return
    a = _cols(mag, "/mag", ("mag_x_t", "mag_y_t", "mag_z_t"))
    t = mag.index.to_numpy(dtype=float)
    ok = np.isfinite(a).all(axis=1) & col.inside(t) & (np.linalg.norm(a, axis=1) > 0)
    learn = ok & (t <= t[ok][0] + cfg.mag_learn_s) if ok.any() else ok
    use = ok & ~learn
    col.skipped["mag"] = {"learning_field": int(learn.sum()), "invalid": int((~ok).sum())}
    if cfg.mag_vector:
        vec = use.copy()
        if cfg.mag_vector_unaided_only:
            vec &= ~_near_fix(aid_pos, t, cfg.unaided_gap_s)
        col.add(MAG_VECTOR, t[vec], a[vec], None, np.flatnonzero(vec))
        use &= ~vec
        if not use.any():  # all 3-axis: the counts go with the events
            col.skipped["mag_vector"] = col.skipped.pop("mag")
    col.add(MAG, t[use], a[use], None, np.flatnonzero(use))


def _baro_events(col: _Collector, b: pd.DataFrame | None, fixes: pd.DataFrame | None,
                 cfg: EkfConfig, z0_m: float) -> tuple[bool, pd.DataFrame | None]:
    """Barometric height less its tracked offset; returns whether it aids the height and the
    smoothed barometric height (for the airborne span without fixes)."""
    height_aid = False
    baro_up: pd.DataFrame | None = None
    if cfg.baro_aiding and b is not None and len(b):
        pr = _cols(b, "/baro", BARO_COLUMNS)[:, 0]
        t = b.index.to_numpy(dtype=float)
        ok = np.isfinite(pr) & (pr > 0) & col.inside(t)
        if ok.sum() >= 2:
            tb = t[ok]
            ref = float(np.median(pr[ok][tb <= tb[0] + cfg.init_window_s]))
            hb = baro_height_m(pr[ok], ref) + z0_m
            off, var = _baro_offset(tb, hb, fixes, cfg)
            col.add(BARO, tb, np.column_stack([hb - off, var]), None, np.flatnonzero(ok))
            height_aid = True
            baro_up = _baro_airborne(tb, hb - z0_m)
        col.skipped["baro"] = {"invalid": int((~(np.isfinite(pr) & (pr > 0))).sum()),
                               "outside_imu": int((np.isfinite(pr) & ~col.inside(t)).sum())}
    return height_aid, baro_up


def _gnss_events(col: _Collector, fixes: pd.DataFrame, g: pd.DataFrame | None,
                 height_aid: bool, z0_m: float) -> None:
    """GNSS x, y (and the height when there is no barometer)."""
    t = fixes.index.to_numpy(dtype=float)
    ok = col.inside(t)
    rows = fixes["row"].to_numpy().astype(np.int64)
    n_msgs = len(g) if g is not None else 0
    col.skipped["gnss"] = {"no_fix": n_msgs - len(fixes), "outside_imu": int((~ok).sum())}
    col.add(GNSS, t[ok], fixes[["x_m", "y_m", "eph_m"]].to_numpy()[ok], None, rows[ok])
    up = fixes["up_m"].to_numpy()
    okz = ok & np.isfinite(up)
    if not height_aid and okz.any():  # the GNSS height only without a barometer
        col.add(GNSS_Z, t[okz],
                np.column_stack([up[okz] + z0_m, fixes["epv_m"].to_numpy()[okz]]), None,
                rows[okz])


def _position_events(col: _Collector, pos: pd.DataFrame, cfg: EkfConfig,
                     height_aid: bool) -> None:
    """Camera (or GNSS) ``/position`` x, y, and z with ``position_use_z`` without a baro."""
    a = _cols(pos, "/position", ("x_m", "y_m"))
    t = pos.index.to_numpy(dtype=float)
    ok = np.isfinite(a).all(axis=1) & col.inside(t)
    col.skipped["position"] = {"invalid": int((~ok).sum())}
    col.add(POSITION, t[ok], a[ok], None, np.flatnonzero(ok))
    if cfg.position_use_z and "z_m" in pos.columns and not height_aid:
        zz = pos["z_m"].to_numpy(dtype=float)
        okz = np.isfinite(zz) & col.inside(t)
        col.skipped["position_z"] = {"invalid": int((~okz).sum())}
        col.add(POSITION_Z, t[okz], zz[okz, None], None, np.flatnonzero(okz))


def _fake_position_events(col: _Collector, fl: pd.DataFrame | None,
                          aid_pos: pd.DataFrame | None, baro_up: pd.DataFrame | None,
                          cfg: EkfConfig) -> None:
    """EKF2's fake position wherever there is no horizontal aid (fixes or flow)."""
    grid = np.arange(col.t_imu[0], col.t_imu[-1], cfg.fake_position_period_s)
    aided = _near_fix(aid_pos, grid, cfg.unaided_gap_s)
    if fl is not None and len(fl):  # optical flow aids the horizontal velocity
        aided |= _near_fix(pd.DataFrame({"x_m": 0.0, "y_m": 0.0}, index=fl.index),
                           grid, cfg.unaided_gap_s)
    held = np.zeros((grid.size, 2))
    if aid_pos is not None and len(aid_pos):
        xy = aid_pos[["x_m", "y_m"]].to_numpy(dtype=float)
        okp = np.isfinite(xy).all(axis=1)
        tp = aid_pos.index.to_numpy(dtype=float)[okp]
        if tp.size:
            j = np.searchsorted(tp, grid, side="right") - 1
            held = np.where((j >= 0)[:, None], xy[okp][np.maximum(j, 0)], 0.0)
    un = ~aided
    # EKF2: the fake position's noise is EKF2_NOAID_NOISE in the air, 0.5 m on the ground
    t0, t1 = _in_flight(aid_pos if aid_pos is not None else baro_up, cfg.drag_min_height_m)
    ground = (grid < t0) | (grid > t1)
    sig = np.where(ground, cfg.noaid_ground_sigma_m, 0.0)
    col.add(FAKE_POSITION, grid[un], np.column_stack([held, sig])[un], None, np.flatnonzero(un))


def _drag_events(col: _Collector, imu: ImuData, aid_pos: pd.DataFrame | None,
                 cfg: EkfConfig) -> None:
    """Rotor-drag windows in flight: fused away from fixes, learned near them."""
    k_ev, z_ev = _drag_windows(imu, cfg.drag_window_s)
    t0, t1 = _in_flight(aid_pos, cfg.drag_min_height_m)
    te = col.t_imu[k_ev]
    fly = (te >= t0) & (te <= t1)
    aided = _near_fix(aid_pos, te, cfg.unaided_gap_s) & fly
    col.skipped["drag"] = {"not_in_flight": int((~fly).sum())}
    use = fly & ~aided
    learn = fly & aided  # in flight with fixes: where the model is learned
    col.add(DRAG, te[use | learn], np.column_stack([z_ev[use | learn, :2],
        np.where(learn[use | learn], -1.0, 1.0)]), None, k_ev[use | learn])


def initial_state(imu: ImuData, mag: pd.DataFrame | None, sonar: pd.DataFrame | None,
                  cfg: EkfConfig) -> InitialState:
    """The filter's start: at rest on the ground if the first ``init_window_s`` are static.

    Static start: gyro bias = the mean gyro; with ``assume_level_start`` (the profile: roll =
    pitch = 0 on a level floor) the attitude is level with yaw 0 and the accelerometer bias is
    the mean specific force minus ``g e_z``; otherwise roll and pitch come from the mean
    specific force. Height: the first valid sonar reading (tilt-corrected) or the landed
    height. The field's declination in W is learned from the first ``mag_learn_s`` of /mag.
    """
    t = imu.t_s
    n = max(2, int(np.searchsorted(t, t[0] + cfg.init_window_s)))
    g_mean = imu.gyro_rad_s[:n].mean(axis=0)
    a_mean = imu.accel_m_s2[:n].mean(axis=0)
    # at rest (motors may spin: vibration is noise, not motion): a quiet mean gyro and a
    # specific force of g on average, with moderate spread
    anorm = np.linalg.norm(imu.accel_m_s2[:n], axis=1)
    static = bool(np.linalg.norm(imu.gyro_rad_s[:n] - g_mean, axis=1).mean()
                  < 0.5 * cfg.stationary_gyro_rad_s
                  and abs(anorm.mean() - cfg.gravity_m_s2) < 0.5 * cfg.stationary_accel_m_s2
                  and anorm.std() < 2.0 * cfg.stationary_accel_m_s2)
    x0 = np.zeros(16)
    sig = np.empty(15)
    if static and cfg.assume_level_start:
        R0 = np.eye(3)
        ba = a_mean - np.array([0.0, 0.0, cfg.gravity_m_s2])
        bg = g_mean
        att_sig = cfg.init_sigma_attitude_rad
        msg = f"static level start ({n} IMU samples set the biases)"
    else:
        f = a_mean if static else imu.accel_m_s2[0]
        phi = math.atan2(f[1], f[2])
        theta = math.atan2(-f[0], math.hypot(f[1], f[2]))
        R0 = R_from_euler_zyx(phi, theta, 0.0)
        ba = np.zeros(3)
        bg = g_mean if static else np.zeros(3)
        att_sig = cfg.init_sigma_attitude_rad if static else math.radians(5.0)
        msg = ("static start, tilt from the accelerometer" if static
               else "moving start: attitude from the first accelerometer sample")
    x0[QUAT] = quat_from_R(R0)
    x0[BG] = bg
    x0[BA] = ba
    z0 = cfg.landed_height_m
    if sonar is not None and len(sonar) and "range_m" in sonar.columns:
        r = sonar["range_m"].to_numpy(dtype=float)
        lo = sonar["min_range_m"].to_numpy(dtype=float) if "min_range_m" in sonar else 0 * r
        hi = sonar["max_range_m"].to_numpy(dtype=float) if "max_range_m" in sonar else 0 * r + np.inf
        with np.errstate(invalid="ignore"):
            ok = np.flatnonzero(np.isfinite(r) & (r >= lo) & (r <= hi))
        if ok.size:
            z0 = float(r[ok[0]] * R0[2, 2]) if static else float(r[ok[0]])
            if static and abs(z0 - cfg.landed_height_m) <= cfg.landed_tolerance_m:
                z0 = cfg.landed_height_m  # on the ground: the profile's landed height exactly
    x0[2] = z0
    landed = static and z0 == cfg.landed_height_m
    sig[E_POS] = cfg.init_sigma_position_landed_m if landed else cfg.init_sigma_position_m
    sig[E_VEL] = cfg.init_sigma_velocity_m_s if static else 0.5
    sig[E_ATT] = att_sig
    sig[8] = cfg.init_sigma_yaw_rad  # W's x axis is the start heading: yaw 0 by definition
    sig[E_BG] = cfg.init_sigma_gyro_bias_rad_s
    if static:  # the mean of n samples at rest: 3 standard errors, at least 0.5 mrad/s
        se = imu.gyro_rad_s[:n].std(axis=0) / math.sqrt(n)
        sig[E_BG] = np.minimum(sig[E_BG], np.maximum(3.0 * se, 5e-4))
    sig[E_BA] = cfg.init_sigma_accel_bias_m_s2
    P0 = np.diag(sig ** 2)
    decl = 0.0
    mW = np.zeros(3)
    if mag is not None and len(mag):
        m = mag.loc[:, ["mag_x_t", "mag_y_t", "mag_z_t"]].to_numpy(dtype=float)
        tm = mag.index.to_numpy(dtype=float)
        ok = np.isfinite(m).all(axis=1) & (np.linalg.norm(m, axis=1) > 0) & (tm >= t[0])
        if ok.any():
            m = m[ok & (tm <= tm[ok][0] + cfg.mag_learn_s)]
            mW = quat_to_R(x0[QUAT]) @ m.mean(axis=0)
            decl = math.atan2(mW[1], mW[0])
    gyro_nsd, accel_nsd = cfg.gyro_nsd_rad_s_rt_hz, cfg.accel_nsd_m_s2_rt_hz
    if static and cfg.imu_noise_from_static and n >= 10:
        dt = float(np.median(np.diff(t[:n])))
        gyro_nsd = max(gyro_nsd, float(imu.gyro_rad_s[:n].std(axis=0).mean()) * math.sqrt(dt))
        accel_nsd = max(accel_nsd, float(imu.accel_m_s2[:n].std(axis=0).mean()) * math.sqrt(dt))
    return InitialState(x0, P0, decl, static, msg, gyro_nsd, accel_nsd, mW)
