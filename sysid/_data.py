"""Channel data on one uniform time grid, taken from a ``Flight`` (no file is opened here).

The identification needs, per sample: body rates (gyro or a state estimate), commanded
inputs u1..u4 and rotor thrusts, body-frame specific force, and (for height and drag) the
world velocity, attitude and height. :func:`channel_data_from_flight` puts them on the IMU
grid: continuous signals by linear interpolation, commands by zero-order hold (a command holds
until the next one), which is what the flight computer applied.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from taqs.flightlog import STATE_KINEMATIC_COLUMNS
from taqs.flightlog import Flight
from taqs.flightlog import vehicle_record
from taqs.errors import MissingTopicError, NotIdentifiableError, ProfileError

from ._filters import lowpass

__all__ = ["ChannelData", "channel_data_from_arrays", "channel_data_from_flight"]

_STATE_COLS = STATE_KINEMATIC_COLUMNS


@dataclass(frozen=True)
class ChannelData:
    """Signals of one flight on a uniform grid (time on axis 0).

    Attributes
    ----------
    t_s : ndarray, shape (N,)
        Sample times (s since the log's t0), uniform step ``dt_s``.
    rates_rad_s : ndarray, shape (N, 3)
        Body rates p, q, r (rad/s, B).
    u_cmd : ndarray, shape (N, 4)
        Commanded u1..u4 (N, or normalised units for imported PX4 logs).
    thrust_cmd_n : ndarray, shape (N, 4)
        Commanded rotor thrusts f1..f4 (N); NaN where the log has none.
    accel_B_m_s2 : ndarray, shape (N, 3)
        Specific force in B (m/s^2); NaN where no IMU accelerometer.
    v_W_m_s : ndarray, shape (N, 3)
        Velocity in W (m/s); NaN where no state is available.
    euler_rad : ndarray, shape (N, 3)
        phi, theta, psi (rad, ZYX); NaN where unavailable.
    z_m : ndarray, shape (N,)
        Height above ground (m, W z-up); NaN where unavailable.
    armed : ndarray of bool, shape (N,)
    name : str
        Label for reports (the log's path or a given name).
    rate_source, state_source : str
        Which topic or estimate gave the rates and the states.
    thrust_max_n : float or None
        Declared maximum rotor thrust (metadata ``f_max_N``), for saturation checks.
    excitation_n : ndarray, shape (N, 3), or None
        The part of u1..u3 the controller did not compute from the state,
        ``u - u_pd - u_sc`` of ``/control`` (N): an external input, the closed-loop-consistent
        instrument. None when the log has no ``u_pd``/``u_sc``.
    reference : ndarray, shape (N, 9), or None
        External position references of ``/setpoint`` (x, y, z m; vx, vy, vz m/s; ax, ay, az
        m/s^2; W), held; None without ``/setpoint``. The instruments when no excitation.
    """

    t_s: np.ndarray
    rates_rad_s: np.ndarray
    u_cmd: np.ndarray
    thrust_cmd_n: np.ndarray
    accel_B_m_s2: np.ndarray
    v_W_m_s: np.ndarray
    euler_rad: np.ndarray
    z_m: np.ndarray
    armed: np.ndarray
    name: str = "flight"
    rate_source: str = "gyro"
    state_source: str = "none"
    thrust_max_n: float | None = None
    u_known: np.ndarray | None = None  # (N,) bool: u1..u4 all finite in the log (None: all)
    excitation_n: np.ndarray | None = None
    reference: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = self.t_s.shape[0]
        if n < 3:
            raise NotIdentifiableError(f"{self.name}: fewer than 3 samples")
        for name, shape in (("rates_rad_s", (n, 3)), ("u_cmd", (n, 4)),
                            ("thrust_cmd_n", (n, 4)), ("accel_B_m_s2", (n, 3)),
                            ("v_W_m_s", (n, 3)), ("euler_rad", (n, 3)), ("z_m", (n,)),
                            ("armed", (n,))):
            if getattr(self, name).shape != shape:
                raise ValueError(f"{name} must have shape {shape}, "
                                 f"not {getattr(self, name).shape}")
        d = np.diff(self.t_s)
        if not np.all(d > 0) or np.ptp(d) > 1e-6 * max(d.mean(), 1e-12) + 1e-9:
            raise ValueError(f"{self.name}: t_s must be uniform and increasing")

    @property
    def dt_s(self) -> float:
        return float((self.t_s[-1] - self.t_s[0]) / (self.t_s.size - 1))

    @property
    def n(self) -> int:
        return int(self.t_s.size)

    def slice(self, sl: slice) -> ChannelData:
        """The samples ``sl`` (a contiguous slice) as a new ChannelData."""
        kw: dict[str, Any] = {k: getattr(self, k)[sl] for k in
                              ("t_s", "rates_rad_s", "u_cmd", "thrust_cmd_n", "accel_B_m_s2",
                               "v_W_m_s", "euler_rad", "z_m", "armed")}
        return ChannelData(**kw, name=self.name, rate_source=self.rate_source,
                           state_source=self.state_source, thrust_max_n=self.thrust_max_n,
                           u_known=None if self.u_known is None else self.u_known[sl],
                           excitation_n=None if self.excitation_n is None
                           else self.excitation_n[sl],
                           reference=None if self.reference is None else self.reference[sl])


def _zoh(t_src: np.ndarray, x: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Zero-order hold of ``x`` (rows at ``t_src``) onto ``t``; before the first: first row."""
    # a tolerance of a microsecond: the grid ``t0 + dt k`` lands a hair before stamps that
    # are the same instants, and without it the hold picked the previous command (every
    # command one sample late: the delay came out one sample short, issue 12)
    idx = np.searchsorted(t_src, t + 1e-6, side="right") - 1
    return x[np.clip(idx, 0, len(t_src) - 1)]


def _lin(t_src: np.ndarray, x: np.ndarray, t: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.ndim == 1:
        return np.interp(t, t_src, x)
    return np.column_stack([np.interp(t, t_src, x[:, j]) for j in range(x.shape[1])])


def _clean(df: pd.DataFrame) -> pd.DataFrame:
    """Sorted by t_s, duplicate stamps dropped (the profile allows only non-decreasing)."""
    df = df[np.isfinite(df.index.to_numpy(dtype=float))]
    if not df.index.is_monotonic_increasing:
        df = df.sort_index(kind="stable")
    return df[~df.index.duplicated(keep="last")]


def _state_frame(flight: Flight, estimate: Any | None) -> tuple[pd.DataFrame | None, str]:
    if estimate is not None:
        if isinstance(estimate, pd.DataFrame):
            return estimate, "estimate"
        if hasattr(estimate, "states") and hasattr(estimate.states, "to_frame"):
            return estimate.states.to_frame(), "ekf_smoothed" if getattr(
                estimate.states, "smoothed", False) else "ekf"
        frame = getattr(estimate, "to_frame", None)
        if callable(frame):
            return frame(), "estimate"
        raise ProfileError("estimate: expected a DataFrame of /state_estimate columns or an "
                           "object with to_frame()")
    for topic in ("/state_estimate", "/ground_truth"):
        df = flight.topics.get(topic)
        if df is not None and len(df) > 2 and all(c in df.columns for c in _STATE_COLS):
            return df, topic
    return None, "none"


def channel_data_from_flight(flight: Flight, *, estimate: Any | None = None,
                             rate_source: str = "gyro", state_source: str = "auto",
                             name: str | None = None) -> ChannelData:
    """Resample a flight's signals onto its IMU grid (or the /control grid, if slower).

    Parameters
    ----------
    flight : flightlog.Flight
        Needs ``/imu`` and ``/control``; uses a state (``estimate`` if given, else
        ``/state_estimate``, else ``/ground_truth``) for velocity, attitude and height.
    estimate : EstimationResult, DataFrame or object with ``to_frame()``, optional
        A (smoothed) state estimate with the ``/state_estimate`` columns, indexed by t_s
        (``estimation.run_ekf(flight, smooth=True)``'s result is accepted as it is).
    rate_source : {"gyro", "state", "ground_truth"}
        Body rates from the IMU gyro (default), from the state used, or the truth (sim only).
    state_source : {"auto", "/state_estimate", "/ground_truth", "estimate"}
        Override the state choice.
    name : str, optional
        Label for reports; default the flight's source path.

    Raises
    ------
    MissingTopicError
        No ``/imu`` or no ``/control`` (identification needs the commands).
    """
    label = name or getattr(flight, "source", None) or "flight"
    topics: Mapping[str, pd.DataFrame] = flight.topics
    for topic in ("/imu", "/control"):
        if topic not in topics or len(topics[topic]) < 3:
            raise MissingTopicError("needed by identify-params and missing or empty",
                                    path=label, topic=topic)
    imu = _clean(topics["/imu"])
    ctl = _clean(topics["/control"])
    t, dt_imu, anti_alias = _grid(imu, ctl, label)
    t_imu = imu.index.to_numpy(dtype=float)

    def imu_cols(cols: list[str]) -> np.ndarray:
        x = imu[cols].to_numpy(float, copy=True)
        if anti_alias:     # second order, zero phase, at 0.8 of the grid's Nyquist
            dt = float(t[1] - t[0])
            x = lowpass(np.where(np.isfinite(x), x, 0.0), 1.0 / dt_imu, 0.4 / dt, 2)
        return _lin(t_imu, x, t)

    v_W, euler, z, rates_state, sname = _state_signals(flight, estimate, state_source, t)
    if rate_source == "gyro":
        rates, rsrc = imu_cols(["gyro_x_rad_s", "gyro_y_rad_s", "gyro_z_rad_s"]), "/imu"
    else:
        rates, rsrc = _other_rates(topics, rate_source, rates_state, sname, t, label)
    accel = imu_cols(["accel_x_m_s2", "accel_y_m_s2", "accel_z_m_s2"])
    u, thr, armed, exc = _command_signals(ctl, t, label)
    rec = vehicle_record(flight).raw
    fmax = rec.get("f_max_N") or rec.get("f_max_n")
    try:
        thrust_max = float(fmax) if fmax else None
    except ValueError:
        thrust_max = None
    return ChannelData(t_s=t, rates_rad_s=rates, u_cmd=np.nan_to_num(u), thrust_cmd_n=thr,
                       accel_B_m_s2=accel, v_W_m_s=v_W, euler_rad=euler, z_m=z,
                       armed=armed.astype(bool), name=str(label), rate_source=rsrc,
                       state_source=sname, thrust_max_n=thrust_max, excitation_n=exc,
                       reference=_references(topics, t),
                       # NaN commands are zeros for the filters, but never usable samples
                       u_known=np.isfinite(u).all(axis=1))


def _grid(imu: pd.DataFrame, ctl: pd.DataFrame, label: str
          ) -> tuple[np.ndarray, float, bool]:
    """The uniform grid (s), the IMU step (s) and whether the IMU needs anti-aliasing.

    The grid is the slower of the two: commands logged at a lower rate than the IMU (PX4's
    default logging: 50 Hz setpoints, 200 Hz IMU) say nothing between their samples, and a
    held command on a fine grid would be a staircase the vehicle never flew.
    """
    t_imu = imu.index.to_numpy(dtype=float)
    dt_imu = float(np.median(np.diff(t_imu)))
    dt_ctl = float(np.median(np.diff(ctl.index.to_numpy(dtype=float))))
    dt = max(dt_imu, dt_ctl) if dt_ctl > 1.5 * dt_imu else dt_imu
    t0 = max(t_imu[0], ctl.index[0])
    t1 = min(t_imu[-1], ctl.index[-1])
    if not t1 > t0 + 10 * dt:
        raise NotIdentifiableError(f"{label}: /imu and /control do not overlap in time")
    t = t0 + dt * np.arange(int(np.floor((t1 - t0) / dt + 1e-9)) + 1)
    return t, dt_imu, dt > 1.5 * dt_imu


def _state_signals(flight: Flight, estimate: Any | None, state_source: str, t: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None, str]:
    """Velocity (W), Euler angles, height and the state's rates on ``t`` (NaN without a
    state), and the state's name."""
    if state_source == "auto":
        sdf, sname = _state_frame(flight, estimate)
    elif state_source == "estimate":
        sdf, sname = _state_frame(flight, estimate) if estimate is not None else (None, "none")
    else:
        sdf = flight.topics.get(state_source)
        sname = state_source if sdf is not None else "none"
    nan3 = np.full((t.size, 3), np.nan)
    if sdf is None or len(sdf) <= 2:
        return nan3, nan3.copy(), np.full(t.size, np.nan), None, sname
    sdf = _clean(sdf)
    ts = sdf.index.to_numpy(dtype=float)
    v_W = _lin(ts, sdf[["vx_m_s", "vy_m_s", "vz_m_s"]].to_numpy(float), t)
    eul = sdf[["phi_rad", "theta_rad", "psi_rad"]].to_numpy(float, copy=True)
    eul[:, 2] = np.unwrap(eul[:, 2])
    euler = _lin(ts, eul, t)
    z = _lin(ts, sdf["z_m"].to_numpy(float), t)
    rates_state = _lin(ts, sdf[["p_rad_s", "q_rad_s", "r_rad_s"]].to_numpy(float), t)
    return v_W, euler, z, rates_state, sname


def _other_rates(topics: Mapping[str, pd.DataFrame], rate_source: str,
                 rates_state: np.ndarray | None, sname: str, t: np.ndarray, label: str
                 ) -> tuple[np.ndarray, str]:
    """Body rates from the state used or from the simulator's truth, and their source."""
    if rate_source == "ground_truth":
        gt = topics.get("/ground_truth")
        if gt is None:
            raise MissingTopicError(f"{label}: /ground_truth: needed for "
                                    "rate_source='ground_truth'", topic="/ground_truth")
        gt = _clean(gt)
        return _lin(gt.index.to_numpy(float),
                    gt[["p_rad_s", "q_rad_s", "r_rad_s"]].to_numpy(float), t), "/ground_truth"
    if rate_source == "state":
        if rates_state is None:
            raise MissingTopicError(f"{label}: no state estimate for rate_source='state'")
        return rates_state, sname
    raise ValueError(f"rate_source must be 'gyro', 'state' or 'ground_truth', "
                     f"not {rate_source!r}")


def _command_signals(ctl: pd.DataFrame, t: np.ndarray, label: str
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """u1..u4 (N), rotor thrusts (N), armed and the external part ``u - u_pd - u_sc`` (N,
    None without u_pd/u_sc), held on ``t``."""
    tc = ctl.index.to_numpy(dtype=float)
    ucols = ["u1_n", "u2_n", "u3_n", "u4_n"]
    if not all(c in ctl.columns for c in ucols):
        raise ProfileError(f"{label}: /control: columns u1_n..u4_n missing", topic="/control")
    u = _zoh(tc, ctl[ucols].to_numpy(float), t)
    tcols = ["thrust1_n", "thrust2_n", "thrust3_n", "thrust4_n"]
    thr = (_zoh(tc, ctl[tcols].to_numpy(float), t) if all(c in ctl.columns for c in tcols)
           else np.full((t.size, 4), np.nan))
    armed = (_zoh(tc, ctl["armed"].to_numpy(dtype=bool), t) if "armed" in ctl.columns
             else np.ones(t.size, dtype=bool))
    ecols = [f"u_pd{i}_n" for i in (1, 2, 3)] + [f"u_sc{i}_n" for i in (1, 2, 3)]
    exc = None
    if all(c in ctl.columns for c in ecols):
        # the part of the command the controller did not compute from the state
        x = ctl[["u1_n", "u2_n", "u3_n"]].to_numpy(float) \
            - ctl[ecols[:3]].to_numpy(float) - ctl[ecols[3:]].to_numpy(float)
        exc = np.nan_to_num(_zoh(tc, x, t))
    return u, thr, armed, exc


def _references(topics: Mapping[str, pd.DataFrame], t: np.ndarray) -> np.ndarray | None:
    """The ``/setpoint`` position references (9 columns, W) held on ``t``, or None."""
    sp = topics.get("/setpoint")
    rcols = ["x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s", "ax_m_s2", "ay_m_s2", "az_m_s2"]
    if sp is None or len(sp) <= 2 or not all(c in sp.columns for c in rcols):
        return None
    sp = _clean(sp)
    return np.nan_to_num(_zoh(sp.index.to_numpy(float), sp[rcols].to_numpy(float), t))


def channel_data_from_arrays(t_s: np.ndarray, rates_rad_s: np.ndarray, u_cmd: np.ndarray, *,
                             thrust_cmd_n: np.ndarray | None = None,
                             accel_B_m_s2: np.ndarray | None = None,
                             v_W_m_s: np.ndarray | None = None,
                             euler_rad: np.ndarray | None = None,
                             z_m: np.ndarray | None = None, armed: np.ndarray | None = None,
                             name: str = "arrays") -> ChannelData:
    """ChannelData from arrays already on a uniform grid (missing signals become NaN).

    Shapes as in :class:`ChannelData`; ``u_cmd`` may have 3 columns (no u4).
    """
    t = np.asarray(t_s, float)
    n = t.size
    u = np.asarray(u_cmd, float)
    if u.ndim == 2 and u.shape[1] == 3:
        u = np.column_stack([u, np.zeros(n)])

    def opt(x: np.ndarray | None, shape: tuple[int, ...]) -> np.ndarray:
        return np.full(shape, np.nan) if x is None else np.asarray(x, float)

    return ChannelData(t_s=t, rates_rad_s=np.asarray(rates_rad_s, float), u_cmd=u,
                       thrust_cmd_n=opt(thrust_cmd_n, (n, 4)),
                       accel_B_m_s2=opt(accel_B_m_s2, (n, 3)), v_W_m_s=opt(v_W_m_s, (n, 3)),
                       euler_rad=opt(euler_rad, (n, 3)), z_m=opt(z_m, (n,)),
                       armed=np.ones(n, bool) if armed is None else np.asarray(armed, bool),
                       name=name)
