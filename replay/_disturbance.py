"""The recorded equivalent disturbance: what the identified model does not explain.

The paper writes each attitude channel as ``eta_i'' = b_i^N u_i + q_i`` with ``q_i`` the
*equivalent disturbance* (model error, gusts, trim). Given the identified model, the part of the
recorded body angular acceleration that the model does not produce from the recorded inputs is
the disturbance the vehicle actually met:

    d(t) = omega'_recorded(t) - omega'_model(x_recorded(t), f_motor(t))      (B, rad/s^2)

``omega'_model`` is the simulator plant's own derivative (``sim._plant.derivative``) at the
recorded state with the motor states the recorded commands produce through the model's lag and
delay, so the identified trim, the gyroscopic coupling and the ground effect are already in the
model and not in ``d``. ``omega'_recorded`` is the derivative of the recorded body rates by a
Savitzky-Golay filter (quadratic, ``smooth_s`` wide): differentiation amplifies the estimate's
noise, and the filter trades bandwidth for it. On the ground (not armed, or within
``airborne_margin_m`` of the resting height) the gear holds the vehicle and ``d`` is zero.

Replaying the flight with ``d`` injected (``ReplayConfig`` ``disturbance``) makes the replayed
vehicle meet the recorded disturbances; the what-if cases then answer "what would PD alone have
done *in this flight's air*".
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from taqs.replay._model import IdentifiedModel
from taqs.replay._noise import GaussMarkov, fit_gauss_markov, realise_gauss_markov
from taqs.replay._open_loop import motor_history
from taqs.replay._trajectory import Trajectory, zoh
from taqs.sim import S_POS, S_QUAT, S_RATE, S_THRUST, S_VEL
from taqs.errors import ConfigError, MissingTopicError

__all__ = ["Disturbance", "DisturbanceProcess", "equivalent_disturbance",
           "fit_disturbance_process"]


@dataclass(frozen=True)
class Disturbance:
    """An angular-acceleration disturbance in B over time.

    Attributes
    ----------
    t_s : ndarray, shape (n,)
        Uniform time base, s.
    accel_rad_s2_B : ndarray, shape (n, 3)
        Disturbance angular acceleration about x_B, y_B, z_B, rad/s^2 (zero on the ground).
    smooth_s : float
        Width of the differentiating filter, s.
    """

    t_s: np.ndarray = field(repr=False)
    accel_rad_s2_B: np.ndarray = field(repr=False)
    smooth_s: float = 0.0
    accel_m_s2_W: np.ndarray | None = field(default=None, repr=False)
    airborne: np.ndarray | None = field(default=None, repr=False)
    kind: str = "recorded"

    def __post_init__(self) -> None:
        a = np.asarray(self.accel_rad_s2_B)
        if a.shape != (np.size(self.t_s), 3):
            raise ConfigError(f"Disturbance.accel_rad_s2_B has shape {a.shape}, expected "
                              f"({np.size(self.t_s)}, 3)")

    def on(self, t_s: np.ndarray) -> np.ndarray:
        """(n, 3) disturbance held onto ``t_s``; zero outside its span."""
        out = zoh(t_s, self.t_s, self.accel_rad_s2_B)
        out[np.asarray(t_s) > self.t_s[-1] + 1e-9] = 0.0
        return np.nan_to_num(out, nan=0.0)

    def force_on(self, t_s: np.ndarray) -> np.ndarray:
        """(n, 3) force disturbance (specific, m/s^2, W) held onto ``t_s``; zero outside."""
        if self.accel_m_s2_W is None:
            return np.zeros((np.size(t_s), 3))
        out = zoh(t_s, self.t_s, self.accel_m_s2_W)
        out[np.asarray(t_s) > self.t_s[-1] + 1e-9] = 0.0
        return np.nan_to_num(out, nan=0.0)

    @property
    def rms_m_s2(self) -> np.ndarray | None:
        """(3,) RMS of the force disturbance per axis, m/s^2, W (None when not estimated)."""
        if self.accel_m_s2_W is None:
            return None
        return np.sqrt(np.mean(self.accel_m_s2_W ** 2, axis=0))

    @property
    def rms_rad_s2(self) -> np.ndarray:
        """(3,) RMS of each axis, rad/s^2."""
        return np.sqrt(np.mean(self.accel_rad_s2_B ** 2, axis=0))


def equivalent_disturbance(recorded: Trajectory, t_control_s: np.ndarray,
                           thrust_cmd_n: np.ndarray, armed: np.ndarray,
                           model: IdentifiedModel, *, control_rate_hz: float = 100.0,
                           smooth_s: float = 0.09, airborne_margin_m: float = 0.05
                           ) -> Disturbance:
    """The recorded equivalent disturbance of a flight under an identified model.

    Parameters
    ----------
    recorded : Trajectory
        The recorded trajectory (the smoothed EKF estimate).
    t_control_s : ndarray, shape (k,)
        ``/control`` stamps, s.
    thrust_cmd_n : ndarray, shape (k, 4)
        Recorded commanded rotor thrusts, N.
    armed : ndarray of bool, shape (k,)
    model : IdentifiedModel
    smooth_s : float
        Width of the Savitzky-Golay differentiator, s (at least 5 samples).

    Returns
    -------
    Disturbance
    """
    from scipy.signal import savgol_filter   # here: scipy.signal costs 0.5 s to 0.9 s to load
    from taqs.rotation import quaternion_from_euler_zyx
    from taqs.sim import compiled_derivative as derivative

    if np.size(t_control_s) < 2:
        raise MissingTopicError("equivalent_disturbance: /control is missing or empty",
                                topic="/control")
    if not (math.isfinite(smooth_s) and smooth_s > 0):
        raise ConfigError(f"equivalent_disturbance: smooth_s must be positive, not {smooth_s!r}")
    dt = 1.0 / control_rate_hz
    t0 = max(float(recorded.t_s[0]), float(t_control_s[0]))
    t1 = min(float(recorded.t_s[-1]), float(t_control_s[-1]))
    n = max(math.floor((t1 - t0) / dt) + 1, 0)
    t = t0 + dt * np.arange(n)
    tc = np.asarray(t_control_s, float)
    cmd = np.nan_to_num(zoh(t, tc, np.asarray(thrust_cmd_n, float)), nan=0.0)
    arm = np.nan_to_num(zoh(t, tc, np.asarray(armed, float)), nan=0.0) > 0.5
    cmd[~arm] = 0.0
    motors, _ = motor_history(recorded, t, cmd, model)
    # the motor state acts after the delay: the plant sees the delayed command's lagged value
    st = np.column_stack([np.interp(t, recorded.t_s, recorded.states[:, j]) for j in range(12)])
    psi = np.unwrap(recorded.euler_rad[:, 2])
    st[:, 8] = np.interp(t, recorded.t_s, psi)
    window = max(5, 2 * round(smooth_s / dt / 2) + 1)
    if n < window:
        return Disturbance(t, np.zeros((n, 3)), smooth_s)
    rates = st[:, 9:12]
    acc_rec = savgol_filter(rates, window, 2, deriv=1, delta=dt, axis=0)
    acc_model = np.empty((n, 3))
    lin_model = np.empty((n, 3))
    # the plant states of every sample at once (the quaternions in one call: the same
    # elementwise cos/sin as one sample at a time), then the compiled derivative per sample
    xs = np.empty((n, 17))
    xs[:, S_POS] = st[:, 0:3]
    xs[:, S_VEL] = st[:, 3:6]
    xs[:, S_QUAT] = quaternion_from_euler_zyx(st[:, 6:9])
    xs[:, S_RATE] = st[:, 9:12]
    xs[:, S_THRUST] = motors
    wind = np.zeros(3)
    p = model.packed
    for k in range(n):
        xd = derivative(xs[k], p, cmd[k], wind)
        acc_model[k] = xd[S_RATE]
        lin_model[k] = xd[S_VEL]
    d = acc_rec - acc_model
    lin_rec = savgol_filter(st[:, 3:6], window, 2, deriv=1, delta=dt, axis=0)
    f = lin_rec - lin_model
    air = arm & (st[:, 2] > model.vehicle.sonar_height_m + airborne_margin_m)
    d[~air] = 0.0
    f[~air] = 0.0
    return Disturbance(t, d, float(window * dt), f, air)


_TORQUE_AXES = ("x", "y", "z")


@dataclass(frozen=True)
class DisturbanceProcess:
    """The equivalent disturbance as a stochastic process: one first-order Gauss-Markov process
    per axis of the residual angular acceleration (B) and of the residual specific force (W),
    fitted on the recording's airborne samples (:func:`fit_disturbance_process`).

    A replay driven by :meth:`realise` meets air with the recorded statistics, not the recorded
    curve: the recorded curve is one realisation, smoothed by the differentiating filter, and a
    compensator fed it exactly rejects it far better than it could the real air.
    """

    torque: tuple[GaussMarkov, GaussMarkov, GaussMarkov]
    force: tuple[GaussMarkov, GaussMarkov, GaussMarkov] | None
    dt_s: float
    smooth_s: float

    def realise(self, like: Disturbance, rng: np.random.Generator) -> Disturbance:
        """A realisation on ``like``'s time base, zero where ``like`` is on the ground.

        Each axis's mean is drawn first from its standard error
        (:meth:`GaussMarkov.with_mean_drawn`): the fitted mean -- the trim torque, and the
        thrust-to-weight offset of the force -- is one flight's estimate; holding it fixed
        made the take-off and landing's height intervals a few tenths of a per cent wide."""
        n = like.t_s.size
        air = like.airborne if like.airborne is not None else np.ones(n, dtype=bool)
        d = realise_gauss_markov([m.with_mean_drawn(rng) for m in self.torque], n, self.dt_s,
                                 rng)
        d[~air] = 0.0
        f = None
        if self.force is not None:
            f = realise_gauss_markov([m.with_mean_drawn(rng) for m in self.force], n,
                                     self.dt_s, rng)
            f[~air] = 0.0
        return Disturbance(like.t_s, d, self.smooth_s, f, air, kind="realisation")

    def to_dict(self) -> dict[str, object]:
        """JSON-ready parameters with their standard errors (summary and PARAMS-like output)."""
        out: dict[str, object] = {
            "model": "first-order Gauss-Markov (AR(1)) per axis, fitted on the airborne "
                     "residual (what the identified model does not explain)",
            "torque_rad_s2_B": {a: m.to_dict() for a, m in zip(_TORQUE_AXES, self.torque)},
            "smooth_s": self.smooth_s}
        if self.force is not None:
            out["force_m_s2_W"] = {a: m.to_dict() for a, m in zip(_TORQUE_AXES, self.force)}
        return out


def _less_noise(m: GaussMarkov, noise_sigma: float) -> GaussMarkov:
    """``m`` with the differentiated measurement noise's variance taken out of ``sigma``."""
    if not (math.isfinite(noise_sigma) and noise_sigma > 0) or m.sigma <= 0:
        return m
    sigma = math.sqrt(max(m.sigma ** 2 - noise_sigma ** 2, 0.0))
    return dataclasses.replace(m, sigma=sigma,
                               sigma_std=m.sigma_std * m.sigma / max(sigma, 1e-12)
                               if math.isfinite(m.sigma_std) else m.sigma_std)


def fit_disturbance_process(d: Disturbance, recorded: Trajectory | None = None
                            ) -> DisturbanceProcess:
    """Fit :class:`DisturbanceProcess` to a recorded :class:`Disturbance` (airborne samples).

    With ``recorded`` (the trajectory ``d`` was computed from), the white noise of its body
    rates and velocities (second differences, :func:`replay._feedback.white_sigma`) carried
    through the differentiating filter is taken out of each axis's variance: that part of
    ``d`` is the estimate's noise differentiated, not air (for a gyro of 0.004 rad/s at 100 Hz
    and a 9-sample filter, 0.05 rad/s^2 -- most of what a calm hover's residual shows).
    """
    from scipy.signal import savgol_coeffs

    from taqs.replay._feedback import white_sigma

    n = d.t_s.size
    dt = float(np.median(np.diff(d.t_s))) if n > 1 else 0.01
    air = d.airborne if d.airborne is not None else np.any(d.accel_rad_s2_B != 0, axis=1)
    noise_w = np.zeros(3)
    noise_v = np.zeros(3)
    if recorded is not None and n > 8:
        window = max(5, 2 * round(d.smooth_s / dt / 2) + 1)
        if window % 2 == 0:
            window += 1
        gain = float(np.linalg.norm(savgol_coeffs(window, 2, deriv=1, delta=dt)))
        st = np.column_stack([np.interp(d.t_s, recorded.t_s, recorded.states[:, j])
                              for j in range(3, 6)] +
                             [np.interp(d.t_s, recorded.t_s, recorded.states[:, j])
                              for j in range(9, 12)])
        noise_v = np.array([white_sigma(st[:, j], air) for j in range(3)]) * gain
        noise_w = np.array([white_sigma(st[:, 3 + j], air) for j in range(3)]) * gain
    tq = tuple(_less_noise(fit_gauss_markov(d.accel_rad_s2_B[:, j], dt, air), noise_w[j])
               for j in range(3))
    fc = None
    if d.accel_m_s2_W is not None:
        fc = tuple(_less_noise(fit_gauss_markov(d.accel_m_s2_W[:, j], dt, air), noise_v[j])
                   for j in range(3))
    return DisturbanceProcess(tq, fc, dt, d.smooth_s)  # type: ignore[arg-type]
