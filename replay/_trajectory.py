"""Trajectories and references as arrays: what replay, the claims and the report compare.

A :class:`Trajectory` is a vehicle state over time (a recording's estimate, the ground truth or
a replay); :class:`References` are what the flight computer was asked to follow (``/setpoint``)
and what it commanded the attitude loop (the attitude setpoint and ``armed`` of ``/control``).
References are sampled by zero-order hold, as the controller sees them between updates.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from taqs.flightlog import STATE_KINEMATIC_COLUMNS
from taqs.flightlog import Flight
from taqs.errors import MissingTopicError, ProfileError

__all__ = ["STATE_COLUMNS", "References", "Trajectory", "zoh"]

#: columns of a VehicleState table (``/state_estimate``, ``/ground_truth``) in Trajectory order
STATE_COLUMNS: tuple[str, ...] = STATE_KINEMATIC_COLUMNS


def zoh(t_new: np.ndarray, t: np.ndarray, y: np.ndarray, *,
        idx: np.ndarray | None = None) -> np.ndarray:
    """Zero-order hold of ``y`` (shape (m, ...)) sampled at ``t`` onto ``t_new``; NaN before t[0].
    ``idx``: ``searchsorted(t, t_new, side="right") - 1`` when already computed."""
    t_new = np.asarray(t_new, dtype=float)
    y = np.asarray(y)
    if idx is None:
        idx = np.searchsorted(t, t_new, side="right") - 1
    out = y[np.clip(idx, 0, max(len(t) - 1, 0))].astype(float) if len(t) else \
        np.full((t_new.size, *y.shape[1:]), np.nan)
    if len(t):
        out[idx < 0] = np.nan
    return out


def _frame(flight: Flight, topic: str) -> pd.DataFrame | None:
    df = flight.topics.get(topic) if hasattr(flight, "topics") else None
    return df if df is not None and len(df) else None


@dataclass(frozen=True)
class Trajectory:
    """A vehicle state over time.

    Attributes
    ----------
    t_s : ndarray, shape (n,)
        Time (s since the log's t0), increasing.
    position_m_W, velocity_m_s_W : ndarray, shape (n, 3)
        Position (m) and velocity (m/s) in W (z up).
    euler_rad : ndarray, shape (n, 3)
        ZYX Euler angles (phi, theta, psi), rad.
    body_rates_rad_s : ndarray, shape (n, 3)
        Body rates (p, q, r) in B (FLU), rad/s.
    thrust_n : ndarray, shape (n, 4) or None
        Rotor thrusts f1..f4 (N) where known.
    label : str
        Where it comes from ("EKF (smoothed)", "replay", ...).
    """

    t_s: np.ndarray
    position_m_W: np.ndarray
    velocity_m_s_W: np.ndarray
    euler_rad: np.ndarray
    body_rates_rad_s: np.ndarray
    thrust_n: np.ndarray | None = field(default=None, repr=False)
    label: str = ""

    def __post_init__(self) -> None:
        n = np.asarray(self.t_s).shape[0]
        for name in ("position_m_W", "velocity_m_s_W", "euler_rad", "body_rates_rad_s"):
            a = np.asarray(getattr(self, name))
            if a.shape != (n, 3):
                raise ProfileError(f"Trajectory.{name} has shape {a.shape}, expected ({n}, 3)")

    @property
    def states(self) -> np.ndarray:
        """(n, 12): position, velocity, Euler angles, body rates (the STATE_COLUMNS order)."""
        return np.hstack([self.position_m_W, self.velocity_m_s_W, self.euler_rad,
                          self.body_rates_rad_s])

    @classmethod
    def from_states(cls, t_s: np.ndarray, states: np.ndarray, *, thrust_n: np.ndarray | None = None,
                    label: str = "") -> Trajectory:
        """From an (n, 12) array in the :data:`STATE_COLUMNS` order."""
        s = np.asarray(states, dtype=float)
        return cls(np.asarray(t_s, dtype=float), s[:, 0:3], s[:, 3:6], s[:, 6:9], s[:, 9:12],
                   thrust_n, label)

    @classmethod
    def from_frame(cls, df: pd.DataFrame, *, label: str = "", topic: str = "") -> Trajectory:
        """From a VehicleState table (``/state_estimate``, ``/ground_truth``) indexed by t_s."""
        missing = [c for c in STATE_COLUMNS if c not in df.columns]
        if missing:
            raise ProfileError(f"{topic or 'state table'}: missing column {missing[0]}",
                               topic=topic or None, field=missing[0])
        df = df[~df.index.duplicated(keep="last")].sort_index()
        thr = None
        cols = [f"thrust{i}_n" for i in range(1, 5)]
        if all(c in df.columns for c in cols):
            thr = df[cols].to_numpy(float)
        return cls.from_states(df.index.to_numpy(float), df[list(STATE_COLUMNS)].to_numpy(float),
                               thrust_n=thr, label=label or topic)

    @classmethod
    def from_flight(cls, flight: Flight, topic: str = "/state_estimate") -> Trajectory:
        """The trajectory recorded on ``topic`` of a :class:`flightlog.Flight`."""
        df = _frame(flight, topic)
        if df is None:
            raise MissingTopicError(f"topic {topic} is missing or empty", topic=topic)
        return cls.from_frame(df, topic=topic)

    def finite_filled(self) -> Trajectory:
        """This trajectory with NaN states (an estimator's invalid stretches) interpolated
        linearly from the finite samples around them (held at the ends); the yaw is
        interpolated unwrapped. Returned as it is when every state is finite."""
        st = self.states
        if np.all(np.isfinite(st)):
            return self
        out = st.copy()
        t = np.asarray(self.t_s, float)
        for j in range(12):
            ok = np.isfinite(st[:, j])
            if ok.all() or not ok.any():
                continue
            y = np.unwrap(st[ok, j]) if j == 8 else st[ok, j]
            v = np.interp(t, t[ok], y)
            out[:, j] = (v + np.pi) % (2 * np.pi) - np.pi if j == 8 else v
            out[ok, j] = st[ok, j]
        return Trajectory.from_states(t, out, thrust_n=self.thrust_n, label=self.label)

    def window(self, t_start_s: float, t_end_s: float) -> Trajectory:
        """The samples with ``t_start_s <= t_s <= t_end_s``."""
        k = (self.t_s >= t_start_s) & (self.t_s <= t_end_s)
        return Trajectory(self.t_s[k], self.position_m_W[k], self.velocity_m_s_W[k],
                          self.euler_rad[k], self.body_rates_rad_s[k],
                          None if self.thrust_n is None else self.thrust_n[k], self.label)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) if self.t_s.size > 1 else 0.0


@dataclass(frozen=True)
class References:
    """The references of a flight.

    Attributes
    ----------
    t_s : ndarray, shape (m,)
        Setpoint stamps (s).
    position_m_W, velocity_m_s_W, acceleration_m_s2_W : ndarray, shape (m, 3)
        Position, velocity and acceleration references in W.
    yaw_rad, yaw_rate_rad_s, yaw_acc_rad_s2 : ndarray, shape (m,)
        Yaw reference and its derivatives.
    t_control_s : ndarray, shape (k,)
        ``/control`` stamps (s); empty when the log has none.
    attitude_setpoint_rad : ndarray, shape (k, 3)
        (phi_d, theta_d, psi_d) the position loop commanded, rad.
    armed : ndarray of bool, shape (k,)
    """

    t_s: np.ndarray
    position_m_W: np.ndarray
    velocity_m_s_W: np.ndarray
    acceleration_m_s2_W: np.ndarray
    yaw_rad: np.ndarray
    yaw_rate_rad_s: np.ndarray
    yaw_acc_rad_s2: np.ndarray
    t_control_s: np.ndarray = field(default_factory=lambda: np.empty(0))
    attitude_setpoint_rad: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    armed: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=bool))

    @classmethod
    def from_flight(cls, flight: Flight) -> References:
        """From ``/setpoint`` (required) and ``/control`` (optional) of a Flight."""
        sp = _frame(flight, "/setpoint")
        if sp is None:
            raise MissingTopicError("topic /setpoint is missing or empty (needed by replay and "
                                    "the paper's figures)", topic="/setpoint")
        sp = sp[~sp.index.duplicated(keep="last")].sort_index()

        def cols(names: list[str]) -> np.ndarray:
            return np.column_stack([sp[c].to_numpy(float) if c in sp.columns
                                    else np.zeros(len(sp)) for c in names])

        t = sp.index.to_numpy(float)
        pos = cols(["x_m", "y_m", "z_m"])
        vel = cols(["vx_m_s", "vy_m_s", "vz_m_s"])
        acc = cols(["ax_m_s2", "ay_m_s2", "az_m_s2"])
        yaw = cols(["yaw_rad", "yaw_rate_rad_s", "yaw_acc_rad_s2"])
        ctl = _frame(flight, "/control")
        if ctl is not None:
            ctl = ctl[~ctl.index.duplicated(keep="last")].sort_index()
            tc = ctl.index.to_numpy(float)
            att = np.column_stack([ctl[c].to_numpy(float) if c in ctl.columns
                                   else np.full(len(ctl), np.nan)
                                   for c in ("phi_d_rad", "theta_d_rad", "psi_d_rad")])
            armed = ctl["armed"].to_numpy(bool) if "armed" in ctl.columns else \
                np.ones(len(ctl), dtype=bool)
        else:
            tc, att, armed = np.empty(0), np.empty((0, 3)), np.empty(0, dtype=bool)
        return cls(t, pos, vel, acc, yaw[:, 0], yaw[:, 1], yaw[:, 2], tc, att, armed)

    def velocity_only_filled(self, recorded: Trajectory) -> References:
        """These references with PX4's unused axes (NaN) given values the paper's controller
        can track.

        PX4 leaves the position setpoint NaN where it flies by velocity (take-off, land,
        failsafe descent). There the position reference is the velocity setpoint integrated
        from the recorded position at the start of the stretch (per axis, trapezoidal); a NaN
        velocity is zero, a NaN acceleration zero, a NaN yaw the last finite one (else the
        recorded heading). Finite values are kept, so a log without NaN is returned as it is.

        Parameters
        ----------
        recorded : Trajectory
            The recorded trajectory (the position the integration starts from), W.
        """
        t = self.t_s
        pos = self.position_m_W.copy()
        vel = np.nan_to_num(self.velocity_m_s_W, nan=0.0)
        if not (np.isnan(self.position_m_W).any() or np.isnan(self.velocity_m_s_W).any()
                or np.isnan(self.yaw_rad).any() or np.isnan(self.acceleration_m_s2_W).any()):
            return self
        for j in range(3):
            bad = ~np.isfinite(pos[:, j])
            k = 0
            while k < t.size:
                if not bad[k]:
                    k += 1
                    continue
                start = k
                while k < t.size and bad[k]:
                    k += 1
                x0 = float(np.interp(t[start], recorded.t_s, recorded.position_m_W[:, j]))
                seg = slice(start, k)
                steps = np.diff(t[seg]) * 0.5 * (vel[seg][1:, j] + vel[seg][:-1, j])
                pos[seg, j] = x0 + np.concatenate([[0.0], np.cumsum(steps)])
        yaw = self.yaw_rad.copy()
        last = float(recorded.euler_rad[0, 2]) if recorded.t_s.size else 0.0
        for k in range(yaw.size):
            if np.isfinite(yaw[k]):
                last = float(yaw[k])
            else:
                yaw[k] = last
        return References(t, pos, vel, np.nan_to_num(self.acceleration_m_s2_W, nan=0.0), yaw,
                          np.nan_to_num(self.yaw_rate_rad_s, nan=0.0),
                          np.nan_to_num(self.yaw_acc_rad_s2, nan=0.0), self.t_control_s,
                          self.attitude_setpoint_rad, self.armed)

    def setpoint_on(self, t_s: np.ndarray) -> dict[str, np.ndarray]:
        """The references held onto ``t_s``: keys position, velocity, acceleration (n, 3), yaw,
        yaw_rate, yaw_acc (n,)."""
        t_s = np.asarray(t_s, dtype=float)
        idx = np.searchsorted(self.t_s, t_s, side="right") - 1     # one search for the six
        return {
            "position": zoh(t_s, self.t_s, self.position_m_W, idx=idx),
            "velocity": zoh(t_s, self.t_s, self.velocity_m_s_W, idx=idx),
            "acceleration": zoh(t_s, self.t_s, self.acceleration_m_s2_W, idx=idx),
            "yaw": zoh(t_s, self.t_s, self.yaw_rad, idx=idx),
            "yaw_rate": zoh(t_s, self.t_s, self.yaw_rate_rad_s, idx=idx),
            "yaw_acc": zoh(t_s, self.t_s, self.yaw_acc_rad_s2, idx=idx),
        }

    def attitude_setpoint_on(self, t_s: np.ndarray) -> np.ndarray:
        """(n, 3) attitude setpoint held onto ``t_s``; zeros where the log has no /control."""
        if self.t_control_s.size == 0:
            return np.zeros((np.asarray(t_s).size, 3))
        out = zoh(t_s, self.t_control_s, self.attitude_setpoint_rad)
        return np.where(np.isfinite(out), out, 0.0)

    def armed_on(self, t_s: np.ndarray) -> np.ndarray:
        """(n,) bool: armed at ``t_s`` (True everywhere when the log has no /control)."""
        t_s = np.asarray(t_s, dtype=float)
        if self.t_control_s.size == 0:
            return np.ones(t_s.size, dtype=bool)
        a = zoh(t_s, self.t_control_s, self.armed.astype(float))
        return np.nan_to_num(a, nan=0.0) > 0.5
