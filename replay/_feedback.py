"""The flight computer's errors, fed to the replayed controller.

On the vehicle the controller does not see the state: it sees the onboard estimate
(``/state_estimate``; for a PX4 log the importer's ``vehicle_attitude`` +
``vehicle_local_position``), whose body rates are the gyro's less its bias. What limits a
well-compensated hover is mostly that error, not the air. A replay fed the true state predicts
the compensated flight far too good (issue 13: 0.02 against 0.57 deg).

The error the recorded controller saw is estimated as the onboard estimate minus our smoothed
EKF (the best state the log gives), per channel, on the control grid:

    e(t) = x_onboard(t) - x_smoothed(t)        (12 channels: position W, velocity W, ZYX Euler,
                                                 body rates B; angles wrapped)

and the gyro's noise as the ``/imu`` gyro minus the smoothed body rate (reported). A smoother
that passes the gyro through (ours does: the body rates are the gyro less its bias) leaves the
gyro's white noise out of ``e``; it is measured on the gyro itself from second differences
(:func:`white_sigma`) and what ``e``'s rate channels lack of it is added as white noise
(``rate_white_rad_s``). The replay adds ``e`` to the plant's state before the controller sees
it:

* where the replay follows the recording (the flight as flown), the **recorded series**;
* where it must go beyond it (what-if cases fly another trajectory, longer runs, another
  flight's prediction), a **realisation** of the per-channel spectrum fitted on the airborne
  samples (:class:`replay.SpectralNoise`), with a bias drawn per realisation from
  ``N(0, recorded mean^2)``: the recorded bias is one flight's draw of the sensors' biases.

The smoother's own error is part of ``e``; it is small against the onboard estimate's (the
smoother uses every sensor both ways), and is the price of not having the truth.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from taqs.replay._metrics import wrap_angle
from taqs.replay._noise import SpectralNoise, fit_spectral_noise
from taqs.replay._trajectory import References, Trajectory

__all__ = ["FEEDBACK_CHANNELS", "FeedbackError", "feedback_error", "white_sigma"]

#: flight phases of the references in which the estimate error has its own size: low (on or
#: near the ground: not armed or z_d < 0.3 m), still at height, moving (setpoint speed or
#: acceleration above 0.02 m/s, m/s^2). A hover's take-off is "moving": the onboard
#: velocity and position errors there are several times the hover's.
PHASES = ("low", "still", "moving")

#: channel pairs (x and y of one sensor triad and one estimator) whose bias and spectrum are
#: pooled in realisations: position, velocity, roll/pitch, p/q
POOLED_PAIRS = ((0, 1), (3, 4), (6, 7), (9, 10))

#: the channels of the controller's input, in :data:`replay.STATE_COLUMNS` order
FEEDBACK_CHANNELS = ("x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s", "phi_rad", "theta_rad",
                     "psi_rad", "p_rad_s", "q_rad_s", "r_rad_s")


@dataclass(frozen=True)
class FeedbackError:
    """What the recorded controller saw beyond the state.

    Attributes
    ----------
    t_s : ndarray, shape (n,)
        Uniform control grid, s.
    error : ndarray, shape (n, 12)
        Onboard estimate minus smoothed state, per :data:`FEEDBACK_CHANNELS` (SI, rad).
    model : SpectralNoise
        The per-channel spectrum of ``error`` fitted on the airborne samples.
    gyro_error : ndarray or None, shape (n, 3)
        ``/imu`` gyro minus the smoothed body rate, rad/s, B.
    gyro_model : SpectralNoise or None
    source : str
        What the onboard estimate was (``"/state_estimate"``).
    phase_rms : ndarray or None, shape (3, 12)
        The error's RMS (mean removed) in each flight phase of :data:`PHASES`, pooled over
        :data:`POOLED_PAIRS`; None: a stationary process.
    unit_model : SpectralNoise or None
        The spectrum of the error divided by its phase's RMS (unit variance).
    phase_t_s, phase : ndarray or None
        The phase (index into :data:`PHASES`) on a time grid: the recording's, or another
        flight's references (:meth:`for_references`).
    """

    t_s: np.ndarray = field(repr=False)
    error: np.ndarray = field(repr=False)
    model: SpectralNoise
    gyro_error: np.ndarray | None = field(default=None, repr=False)
    gyro_model: SpectralNoise | None = None
    source: str = "/state_estimate"
    rate_white_rad_s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    phase_rms: np.ndarray | None = field(default=None, repr=False)
    unit_model: SpectralNoise | None = field(default=None, repr=False)
    phase_t_s: np.ndarray | None = field(default=None, repr=False)
    phase: np.ndarray | None = field(default=None, repr=False)

    def for_references(self, refs: References) -> FeedbackError:
        """The same process on another flight's phases (its references and arming)."""
        if self.phase_rms is None or refs.t_s.size < 2:
            return self
        t = np.arange(float(refs.t_s[0]), float(refs.t_s[-1]) + 1.0, 0.01)
        return dataclasses.replace(self, phase_t_s=t, phase=reference_phase(refs, t))

    def _scale_on(self, t_s: np.ndarray) -> np.ndarray | None:
        """(n, 12) the RMS of the error at each time from its phase, or None (stationary)."""
        if self.phase_rms is None or self.phase is None or self.phase_t_s is None:
            return None
        from taqs.replay._trajectory import zoh

        ph = zoh(t_s, self.phase_t_s, self.phase.astype(float)[:, None])[:, 0]
        ph = np.where(np.isfinite(ph), ph, 1.0).astype(int)
        return self.phase_rms[np.clip(ph, 0, len(PHASES) - 1)]

    def _white(self, n: int, rng: np.random.Generator | None) -> np.ndarray:
        out = np.zeros((n, 12))
        if rng is not None and np.any(self.rate_white_rad_s > 0):
            out[:, 9:12] = rng.standard_normal((n, 3)) * self.rate_white_rad_s
        return out

    def recorded_on(self, t_s: np.ndarray, rng: np.random.Generator | None = None
                    ) -> np.ndarray:
        """(n, 12) the recorded error held onto ``t_s``; zero outside the recording. With
        ``rng``, plus a realisation of the gyro's white noise the recorded error misses
        (``rate_white_rad_s``)."""
        from taqs.replay._trajectory import zoh

        out = zoh(np.asarray(t_s, float), self.t_s, self.error)
        out[np.asarray(t_s) > self.t_s[-1] + 1e-9] = 0.0
        return np.nan_to_num(out, nan=0.0) + self._white(np.size(t_s), rng)

    def realise(self, t_s: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """(n, 12) a realisation of the fitted error process on the uniform grid ``t_s``
        (the gyro's missing white noise included).

        The recorded mean (the estimate's bias: sensor turn-on biases, misalignment) is one
        flight's draw: each realisation draws its own from ``N(0, mean^2)`` per channel.
        """
        t_s = np.asarray(t_s, float)
        dt = float(t_s[1] - t_s[0]) if t_s.size > 1 else self.model.dt_s
        bias = rng.standard_normal(12) * self.bias_scale
        scale = self._scale_on(t_s)
        if scale is None or self.unit_model is None:
            y = pooled_pairs(self.model).realise(t_s.size, dt, rng, include_mean=False)
        else:
            y = self.unit_model.realise(t_s.size, dt, rng, include_mean=False) * scale
        return y + bias + self._white(t_s.size, rng)

    @property
    def bias_scale(self) -> np.ndarray:
        """(12,) standard deviation of the bias drawn per realisation: the recorded mean,
        pooled over x and y of each pair in :data:`POOLED_PAIRS` (one triad of sensors, one
        specification: two draws of its bias distribution, not one)."""
        m = np.abs(np.asarray(self.model.mean, float)).copy()
        for i, j in POOLED_PAIRS:
            m[i] = m[j] = math.sqrt(0.5 * (m[i] ** 2 + m[j] ** 2))
        return m

    @property
    def rms(self) -> np.ndarray:
        """(12,) RMS of the recorded error per channel (over the fitted samples' spread)."""
        return np.sqrt(self.model.std ** 2 + self.model.mean ** 2)

    def summary(self) -> dict[str, Any]:
        """JSON-ready: per channel RMS, mean, std of the recorded error; the gyro's too."""
        deg = {6, 7, 8, 9, 10, 11}
        ch = {}
        for j, nm in enumerate(FEEDBACK_CHANNELS):
            f = math.degrees(1.0) if j in deg else 1.0
            name = nm.replace("_rad_s", "_deg_s").replace("_rad", "_deg")
            ch[name] = {"mean": float(self.model.mean[j] * f), "std": float(self.model.std[j] * f)}
        out: dict[str, Any] = {"source": self.source, "statistic": "onboard minus smoothed",
                               "gyro_white_added_deg_s": [float(math.degrees(v)) for v in
                                                          self.rate_white_rad_s],
                               "model": "per-channel Welch spectrum (random-phase realisations)",
                               "channels": ch}
        if self.gyro_model is not None:
            out["gyro_noise_deg_s"] = {a: {"mean": float(math.degrees(self.gyro_model.mean[i])),
                                           "std": float(math.degrees(self.gyro_model.std[i]))}
                                       for i, a in enumerate("pqr")}
        return out


def reference_phase(refs: References, t_s: np.ndarray) -> np.ndarray:
    """(n,) the phase (index into :data:`PHASES`) of the references at ``t_s``."""
    sp = refs.setpoint_on(t_s)
    z = np.nan_to_num(sp["position"][:, 2], nan=0.0)
    v = np.nan_to_num(np.linalg.norm(sp["velocity"], axis=1), nan=0.0)
    a = np.nan_to_num(np.linalg.norm(sp["acceleration"], axis=1), nan=0.0)
    ph = np.where((v > 0.02) | (a > 0.02), 2, 1)
    ph[~refs.armed_on(t_s) | (z < 0.3)] = 0
    return ph.astype(np.int8)


def phase_rms(e: np.ndarray, mean: np.ndarray, phase: np.ndarray, mask: np.ndarray | None,
              min_samples: int = 200) -> np.ndarray:
    """(3, 12) RMS of ``e - mean`` per phase over ``mask``, x/y pairs pooled; a phase with
    fewer than ``min_samples`` samples takes the RMS over all of them."""
    ok = np.ones(e.shape[0], bool) if mask is None else np.asarray(mask, bool)
    d = e - mean
    overall = np.sqrt(np.mean(d[ok] ** 2, axis=0)) if ok.any() else np.zeros(e.shape[1])
    out = np.tile(overall, (len(PHASES), 1))
    for k in range(len(PHASES)):
        m = ok & (phase == k)
        if m.sum() >= min_samples:
            out[k] = np.sqrt(np.mean(d[m] ** 2, axis=0))
    for i, j in POOLED_PAIRS:
        out[:, i] = out[:, j] = np.sqrt(0.5 * (out[:, i] ** 2 + out[:, j] ** 2))
    return out


def pooled_pairs(model: SpectralNoise) -> SpectralNoise:
    """``model`` with the spectrum and standard deviation of each pair of
    :data:`POOLED_PAIRS` replaced by the pair's average (the power averaged)."""
    import dataclasses

    psd = np.array(model.psd, float, copy=True)
    std = np.array(model.std, float, copy=True)
    if psd.shape[1] < 12:
        return model
    for i, j in POOLED_PAIRS:
        psd[:, i] = psd[:, j] = 0.5 * (psd[:, i] + psd[:, j])
        std[i] = std[j] = math.sqrt(0.5 * (std[i] ** 2 + std[j] ** 2))
    return dataclasses.replace(model, psd=psd, std=std)


def _on_grid(traj: Trajectory, t: np.ndarray) -> np.ndarray:
    st = traj.states
    out = np.empty((t.size, 12))
    for j in range(12):
        y = st[:, j]
        if j in (6, 7, 8):
            y = np.unwrap(np.nan_to_num(y, nan=0.0))
        ok = np.isfinite(st[:, j])
        out[:, j] = np.interp(t, traj.t_s[ok], y[ok]) if ok.sum() >= 2 else np.nan
    return out


def feedback_error(flight: Any, smoothed: Trajectory, *, control_rate_hz: float = 100.0,
                   airborne: tuple[np.ndarray, np.ndarray] | None = None,
                   topic: str = "/state_estimate") -> FeedbackError | None:
    """The recorded controller's input error of ``flight`` against ``smoothed``.

    Parameters
    ----------
    flight : flightlog.Flight
    smoothed : Trajectory
        Our best state (the smoothed EKF). When it *is* the onboard estimate (no EKF) there is
        nothing to compare and None is returned.
    control_rate_hz : float
        Grid rate, Hz.
    airborne : (t_s, mask), optional
        Where to fit the spectrum (default: every sample).
    topic : str
        The onboard estimate's topic.

    Returns
    -------
    FeedbackError or None
        None when the log has no onboard estimate, or ``smoothed`` is that estimate.
    """
    if smoothed.label == topic:
        return None
    df = flight.topics.get(topic) if hasattr(flight, "topics") else None
    if df is None or len(df) < 2:
        return None
    try:
        onboard = Trajectory.from_frame(df[~df.index.duplicated(keep="last")].sort_index(),
                                        topic=topic, label=topic)
    except (KeyError, ValueError):
        return None
    dt = 1.0 / control_rate_hz
    t0 = max(float(onboard.t_s[0]), float(smoothed.t_s[0]))
    t1 = min(float(onboard.t_s[-1]), float(smoothed.t_s[-1]))
    if t1 <= t0 + 10 * dt:
        return None
    t = t0 + dt * np.arange(math.floor((t1 - t0) / dt) + 1)
    a, b = _on_grid(onboard, t), _on_grid(smoothed, t)
    e = a - b
    e[:, 6:9] = wrap_angle(e[:, 6:9])
    # a channel the onboard estimate does not carry (NaN) is fed the state itself
    e = np.where(np.isfinite(e), e, 0.0)
    if not np.any(e):
        return None          # the same trajectory: nothing to feed
    mask = None
    if airborne is not None:
        ta, ma = airborne
        mask = np.interp(t, np.asarray(ta, float), np.asarray(ma, float)) > 0.5
    model = fit_spectral_noise(e, dt, mask, names=FEEDBACK_CHANNELS)
    phases = _phases_of(flight, t)
    rms_ph = unit = None
    if phases is not None:
        rms_ph = phase_rms(e, model.mean, phases, mask)
        scale = np.where(rms_ph[phases] > 0, rms_ph[phases], 1.0)
        unit = pooled_pairs(fit_spectral_noise((e - model.mean) / scale, dt, mask,
                                               names=FEEDBACK_CHANNELS))
    gyro_err, gyro_model = None, None
    imu = flight.topics.get("/imu")
    cols = ["gyro_x_rad_s", "gyro_y_rad_s", "gyro_z_rad_s"]
    if imu is not None and len(imu) > 2 and all(c in imu.columns for c in cols):
        imu = imu[~imu.index.duplicated(keep="last")].sort_index()
        ti = imu.index.to_numpy(float)
        g = np.column_stack([np.interp(t, ti, imu[c].to_numpy(float)) for c in cols])
        gyro_err = g - b[:, 9:12]
        gyro_model = fit_spectral_noise(gyro_err, dt, mask, names=("p", "q", "r"))
        # the gyro's white noise at its own rate (second differences cancel the smooth rate)
        mi: np.ndarray | None = None
        if airborne is not None:
            mi = np.interp(ti, np.asarray(airborne[0], float),
                           np.asarray(airborne[1], float)) > 0.5
        sg = np.array([white_sigma(imu[c].to_numpy(float), mi) for c in cols])
        se = np.array([white_sigma(e[:, 9 + i], mask) for i in range(3)])
        white = np.sqrt(np.maximum(sg ** 2 - se ** 2, 0.0))
    else:
        white = np.zeros(3)
    return FeedbackError(t, e, model, gyro_err, gyro_model, topic, white, rms_ph, unit,
                         t if phases is not None else None, phases)


def _phases_of(flight: Any, t: np.ndarray) -> np.ndarray | None:
    """The recording's phases on ``t`` (None without usable references)."""
    from taqs.errors import TaqsError

    try:
        refs = References.from_flight(flight)
    except (TaqsError, KeyError, ValueError):
        return None
    return reference_phase(refs, t) if refs.t_s.size >= 2 else None


def white_sigma(x: np.ndarray, mask: np.ndarray | None = None) -> float:
    """The white-noise standard deviation of a sampled series from its second differences:
    ``var(x[k+1] - 2 x[k] + x[k-1]) = 6 sigma^2`` for white noise, while a signal smooth at
    the sample rate contributes little (robust: the median absolute deviation)."""
    x = np.asarray(x, float)
    if x.size < 5:
        return 0.0
    d2 = x[2:] - 2.0 * x[1:-1] + x[:-2]
    ok = np.isfinite(d2)
    if mask is not None:
        m = np.asarray(mask, bool)
        ok &= m[2:] & m[1:-1] & m[:-2]
    if ok.sum() < 16:
        return 0.0
    mad = float(np.median(np.abs(d2[ok] - np.median(d2[ok]))))
    return 1.4826 * mad / math.sqrt(6.0)
