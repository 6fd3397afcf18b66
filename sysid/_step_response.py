"""Closed-loop step responses from flight data (Wiener deconvolution over windows) and models.

What a person tuning a multicopter looks at first (Flight Review, PID-Analyzer): the response of
the loop to a unit step of its setpoint, estimated from ordinary flight without a step ever
being flown. As PID-Analyzer does it: the flight is cut into overlapping windows; in each, the
loop's impulse response from setpoint to measurement is the Wiener deconvolution

    h = IFFT( Y conj(X) / (|X|^2 + lambda(f)) )

of the Hann-windowed, mean-removed setpoint ``x`` and measurement ``y`` (``lambda`` is the
noise-to-signal term: the window's mean input power divided by ``snr`` below ``cutoff_hz``,
rising smoothly to suppress everything above); its running sum is the step response. The
windows where the setpoint moves (and the vehicle is airborne) are averaged; the band is the
95 % confidence interval of that mean (``1.96 std / sqrt(n_windows)``).

Numbers (:class:`StepMetrics`): rise time 10 % to 90 % of the final value, overshoot above the
final value (% of it), settling time into a +-5 % band of it for good; the final value is the
mean of the last fifth of the response.

No file is opened here; :func:`flight_step_responses` takes a ``Flight``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from taqs.errors import ConfigError

__all__ = ["AXES", "StepMetrics", "StepResponse", "deconvolve_step", "flight_step_responses",
           "model_step_responses", "params_plant", "step_metrics"]

#: the three attitude axes: name, /control setpoint column, /state_estimate column
AXES = (("roll", "phi_d_rad", "phi_rad"), ("pitch", "theta_d_rad", "theta_rad"),
        ("yaw", "psi_d_rad", "psi_rad"))

Z95 = 1.959963984540054


@dataclass(frozen=True)
class StepMetrics:
    """Numbers of one step response (None where the response does not reach the level).

    Attributes
    ----------
    rise_time_s : float or None
        From 10 % to 90 % of the final value, s.
    overshoot_pct : float or None
        ``100 (max - final) / final`` (0 when it never exceeds the final value), %.
    settling_time_s : float or None
        Last time outside ``final +- settle_band * final``, s.
    final_value : float
        Mean of the last fifth of the response (1 for a loop without steady error).
    """

    rise_time_s: float | None
    overshoot_pct: float | None
    settling_time_s: float | None
    final_value: float

    def to_dict(self) -> dict[str, float | None]:
        return {"rise_time_s": self.rise_time_s, "overshoot_pct": self.overshoot_pct,
                "settling_time_s": self.settling_time_s, "final_value": self.final_value}


@dataclass(frozen=True)
class StepResponse:
    """A step response with its confidence band (time on axis 0).

    Attributes
    ----------
    t_s : ndarray, shape (M,)
        Time since the step, s.
    step : ndarray, shape (M,)
        Response to a unit step of the setpoint (output unit per input unit).
    band_lo, band_hi : ndarray, shape (M,)
        95 % confidence band of the mean over windows (equal to ``step`` for a model).
    n_windows : int
        Windows averaged (0 for a model).
    metrics : StepMetrics
    success : bool
    message : str
    validated : bool
        False where the setpoint is not independent of what disturbs the loop (a position
        loop closes it): the response is then biased by the feedback (closed-loop
        identification) and ``band_lo``/``band_hi`` are NaN, since no interval of the mean
        over windows covers that bias.
    reason : str
        Why it is not validated (empty when it is).
    """

    t_s: np.ndarray
    step: np.ndarray
    band_lo: np.ndarray
    band_hi: np.ndarray
    n_windows: int
    metrics: StepMetrics
    success: bool = True
    message: str = ""
    validated: bool = True
    reason: str = ""


def step_metrics(t_s: np.ndarray, y: np.ndarray, settle_band: float = 0.05) -> StepMetrics:
    """Rise time, overshoot and settling time of a step response.

    Parameters
    ----------
    t_s : ndarray, shape (M,)
        Time since the step, s, increasing.
    y : ndarray, shape (M,)
        The response.
    settle_band : float
        Half-width of the settling band as a fraction of the final value.
    """
    t = np.asarray(t_s, float)
    y = np.asarray(y, float)
    m = y.size
    final = float(np.mean(y[-max(1, m // 5):]))
    if not np.isfinite(final) or abs(final) < 1e-9:
        return StepMetrics(None, None, None, final)
    z = y / final

    def crossing(level: float) -> float | None:
        idx = np.flatnonzero(z >= level)
        if idx.size == 0:
            return None
        i = int(idx[0])
        if i == 0:
            return float(t[0])
        a, b = z[i - 1], z[i]    # linear interpolation between the samples around it
        return float(t[i - 1] + (level - a) / (b - a) * (t[i] - t[i - 1]))

    t10, t90 = crossing(0.1), crossing(0.9)
    rise = t90 - t10 if t10 is not None and t90 is not None else None
    over = max(0.0, 100.0 * (float(np.max(z)) - 1.0))
    outside = np.flatnonzero(np.abs(z - 1.0) > settle_band)
    if outside.size == 0:
        settle: float | None = float(t[0])
    elif outside[-1] >= m - 1:
        settle = None
    else:
        settle = float(t[outside[-1] + 1])
    return StepMetrics(rise, over, settle, final)


def _noise_term(freq_hz: np.ndarray, cutoff_hz: float, power: float, snr: float) -> np.ndarray:
    """``lambda(f)``: ``power / snr`` below the cutoff, rising as a raised cosine over one
    octave to ``power * 1e6`` (the band above is suppressed)."""
    f = np.abs(freq_hz)
    x = np.clip((f - cutoff_hz) / cutoff_hz, 0.0, 1.0)
    w = 0.5 - 0.5 * np.cos(np.pi * x)          # 0 below the cutoff, 1 an octave above
    return power / snr * np.exp(w * np.log(1e6 * snr))


def deconvolve_step(t_s: np.ndarray, setpoint: np.ndarray, measured: np.ndarray, *,
                    response_s: float = 1.0, window_s: float | None = None,
                    overlap: float = 0.5, cutoff_hz: float | None = None, snr: float = 100.0,
                    valid: np.ndarray | None = None, min_input_std: float = 0.0,
                    ) -> StepResponse:
    """The loop's step response from setpoint to measurement, averaged over windows.

    Parameters
    ----------
    t_s : ndarray, shape (N,)
        Uniform sample times, s.
    setpoint, measured : ndarray, shape (N,)
        The loop's reference and its measured output, same unit (rad or rad/s).
    response_s : float
        Length of the step response, s.
    window_s : float, optional
        Window length, s (default ``8 * response_s``, at least 1 s): long windows keep the
        slow part of the response (a compensator's creep to the final value).
    overlap : float
        Fraction of a window shared with the next (0 to 0.9).
    cutoff_hz : float, optional
        Above it the deconvolution is suppressed (default: a fifth of the sample rate).
    snr : float
        Signal-to-noise ratio assumed below the cutoff (PID-Analyzer: 10).
    valid : ndarray of bool, shape (N,), optional
        Samples that may be used (airborne, armed); a window needs all of its samples valid.
    min_input_std : float
        Windows whose setpoint varies less (std, input unit) carry no information: skipped.

    Returns
    -------
    StepResponse
        ``success`` False (NaN response) when no window qualifies.
    """
    t = np.asarray(t_s, float)
    x_all = np.asarray(setpoint, float)
    y_all = np.asarray(measured, float)
    n = t.size
    if x_all.shape != (n,) or y_all.shape != (n,):
        raise ValueError("setpoint and measured must have the shape of t_s")
    if not (response_s > 0 and 0 <= overlap <= 0.9 and snr > 0):
        raise ConfigError("deconvolve_step: response_s > 0, 0 <= overlap <= 0.9, snr > 0")
    if n < 4:
        raise ConfigError("deconvolve_step: fewer than 4 samples")
    dt = float((t[-1] - t[0]) / (n - 1))
    window = max(1.0, 8.0 * response_s) if window_s is None else float(window_s)
    nw = round(window / dt)
    m = round(response_s / dt) + 1
    if nw < m:
        raise ConfigError(f"deconvolve_step: window_s ({window:g} s) shorter than "
                          f"response_s ({response_s:g} s)")
    cut = 0.2 / dt if cutoff_hz is None else float(cutoff_hz)
    ok = np.isfinite(x_all) & np.isfinite(y_all)
    if valid is not None:
        ok &= np.asarray(valid, bool)
    hop = max(1, round(nw * (1.0 - overlap)))
    nfft = 1 << int(np.ceil(np.log2(2 * nw)))
    freq = np.fft.rfftfreq(nfft, dt)
    hann = np.hanning(nw)
    steps = []
    for a in range(0, n - nw + 1, hop):
        if not ok[a:a + nw].all():
            continue
        x = x_all[a:a + nw]
        if not np.std(x) > min_input_std:
            continue
        x = (x - x.mean()) * hann
        y = (y_all[a:a + nw] - y_all[a:a + nw].mean()) * hann
        X = np.fft.rfft(x, nfft)
        Y = np.fft.rfft(y, nfft)
        power = float(np.mean(np.abs(X[freq <= cut]) ** 2))
        if not power > 0:
            continue
        h = np.fft.irfft(Y * np.conj(X) / (np.abs(X) ** 2 + _noise_term(freq, cut, power, snr)),
                         nfft)
        steps.append(np.cumsum(h[:m]))
    tt = dt * np.arange(m)
    if not steps:
        nan = np.full(m, np.nan)
        return StepResponse(tt, nan, nan, nan, 0, StepMetrics(None, None, None, float("nan")),
                            False, "no window with a moving setpoint (and valid samples)")
    s = np.array(steps)
    mean = s.mean(axis=0)
    half = Z95 * s.std(axis=0, ddof=1) / np.sqrt(len(s)) if len(s) > 1 else np.zeros(m)
    return StepResponse(tt, mean, mean - half, mean + half, len(s), step_metrics(tt, mean),
                        True, f"{len(s)} windows of {window:g} s")


def _uniform(flight: Any) -> tuple[np.ndarray, Any, Any] | None:
    ctl = flight.topics.get("/control")
    est = flight.topics.get("/state_estimate")
    if ctl is None or est is None or len(ctl) < 10 or len(est) < 10:
        return None
    ctl = ctl[~ctl.index.duplicated(keep="last")].sort_index()
    est = est[~est.index.duplicated(keep="last")].sort_index()
    tc = ctl.index.to_numpy(float)
    dt = float(np.median(np.diff(tc)))
    t0, t1 = max(tc[0], est.index[0]), min(tc[-1], est.index[-1])
    if not (dt > 0 and t1 > t0 + 20 * dt):
        return None
    t = t0 + dt * np.arange(int(np.floor((t1 - t0) / dt)) + 1)
    return t, ctl, est


def flight_step_responses(flight: Any, *, response_s: float = 1.0,
                          window_s: float | None = None, min_height_m: float = 0.15,
                          assume_open_loop: bool = False) -> dict[str, StepResponse]:
    """The attitude loop's measured step response per axis (roll, pitch, yaw).

    Setpoint: ``/control`` ``phi_d_rad``, ``theta_d_rad``, ``psi_d_rad`` (held, as the
    controller applied it); measurement: ``/state_estimate`` ``phi_rad``, ``theta_rad``,
    ``psi_rad`` (what the controller flew on), interpolated onto the /control grid. PX4 logs
    imported by ``flightlog.import_ulog`` carry ``vehicle_attitude_setpoint`` there, so this is
    PX4's attitude loop too (the importer has no ``vehicle_rates_setpoint``). Samples are valid
    where armed and more than ``min_height_m`` above the start height (airborne), and outside
    an injected excitation (``taqs.flight`` ``excitation_start_s`` to ``excitation_end_s``
    plus ``response_s``): added to the applied input, it moves the angle without the setpoint
    and the position loop feeds it back into the setpoint, which biases the deconvolution (on
    ``excitation.mcap`` the rise time came out 35 % long with it).

    Verdict: roll and pitch, whose setpoints a position loop computes, are ``validated``
    False with their reason and no band (:func:`_feedback_reason`); ``assume_open_loop``
    (for a flight known to be nearly undisturbed, the method's own tests) skips that.

    Returns
    -------
    dict of str to StepResponse
        Per axis; absent axes (no columns) are left out; an empty dict without /control or
        /state_estimate.
    """
    got = _uniform(flight)
    if got is None:
        return {}
    t, ctl, est = got
    idx = np.clip(np.searchsorted(ctl.index.to_numpy(float), t + 1e-9, side="right") - 1, 0,
                  len(ctl) - 1)
    te = est.index.to_numpy(float)
    valid = np.ones(t.size, bool)
    if "armed" in ctl.columns:
        valid &= ctl["armed"].to_numpy(bool)[idx]
    if "z_m" in est.columns:
        z = est["z_m"].to_numpy(float)
        z0 = float(np.nanmedian(z[: max(1, min(len(z), 20))]))
        valid &= np.interp(t, te, z) > z0 + min_height_m
    fl = (getattr(flight, "metadata", None) or {}).get("taqs.flight", {})
    try:   # injected excitation: the setpoint is not the loop's only input there
        a, b = float(fl["excitation_start_s"]), float(fl["excitation_end_s"])
        valid &= ~((t >= a) & (t <= b + response_s))
    except (KeyError, TypeError, ValueError):
        pass
    out: dict[str, StepResponse] = {}
    for axis, sp_col, meas_col in AXES:
        if sp_col not in ctl.columns or meas_col not in est.columns:
            continue
        sp = ctl[sp_col].to_numpy(float)[idx]
        meas = est[meas_col].to_numpy(float)
        if axis == "yaw":
            finite = np.isfinite(meas)
            meas = meas.copy()
            meas[finite] = np.unwrap(meas[finite])
            y = np.interp(t, te, meas)
            sp = y + (np.angle(np.exp(1j * (sp - y))))   # the setpoint's nearest turn
        else:
            y = np.interp(t, te, meas)
        r = deconvolve_step(t, sp, y, response_s=response_s, window_s=window_s, valid=valid,
                            min_input_std=1e-4)
        why = None if assume_open_loop else _feedback_reason(flight, axis, t, valid)
        if why is not None and r.success:
            nan = np.full(r.t_s.size, np.nan)
            r = replace(r, band_lo=nan, band_hi=nan, validated=False, reason=why)
        out[axis] = r
    return out


def _feedback_reason(flight: Any, axis: str, t: np.ndarray, valid: np.ndarray) -> str | None:
    """Why ``axis``'s measured response is not the loop's own (None: its setpoint is
    independent of the disturbance).

    The heading setpoint is the reference's (``/setpoint`` ``yaw_rad``), from outside the
    loop. Roll and pitch setpoints are the position loop's output: its answer to the
    reference and to the disturbance the attitude loop is fighting, so the setpoint is
    correlated with the disturbance and the deconvolution is biased (docs/deviations.md,
    "Step response"), whether or not the reference also moves. Without ``/setpoint`` the log
    does not say where the setpoint comes from: not validated either.
    """
    if axis == "yaw":
        return None
    sp = flight.topics.get("/setpoint")
    col = "y_m" if axis == "roll" else "x_m"
    if sp is None or col not in sp.columns or len(sp) < 2:
        return ("not validated: the log has no /setpoint, so nothing says the attitude "
                "setpoint is independent of the disturbance (a position loop would make it "
                "its answer to it, which biases the deconvolution)")
    sp = sp[~sp.index.duplicated(keep="last")].sort_index()
    ref = np.interp(t, sp.index.to_numpy(float), sp[col].to_numpy(float))
    moving = float(np.ptp(ref[valid])) if valid.any() else 0.0
    source = (f"the reference {col} never moves while airborne, so the setpoint is the "
              f"position loop's answer to the disturbance alone" if moving < 1e-3 else
              f"the reference {col} moves ({moving:.2g} m), but the setpoint is still the "
              f"position loop's output, fed back from the disturbance")
    return ("not validated (closed loop): " + source + "; the deconvolution assumes a "
            "setpoint independent of the disturbance and is biased here (measured rise time "
            "0.69 to 1.39 times the true loop's in turbulence); no band is given")



def model_step_responses(gains: Any, vehicle: Any, b: tuple[float, float, float],
                         tau_m_s: float, delay_s: float, *, use_compensator: bool = True,
                         response_s: float = 1.0, rate_hz: float = 100.0,
                         ) -> dict[str, StepResponse]:
    """The step response a plant model and the paper's controller predict, per axis.

    The sampled attitude loop of ``controller._loops.attitude_step`` on the plant
    ``b`` (rad/s^2/N), motor lag ``tau_m_s`` and delay ``delay_s``, closed by the PD (and
    compensator) with ``gains`` (``controller.ControllerGains``) and ``vehicle``
    (``controller.NominalVehicle``, the controller's nominal ``b^N``).
    """
    from taqs.controller import PlantModel, attitude_step

    plant = PlantModel(b=b, motor_time_constant_s=max(0.0, float(tau_m_s)),
                       delay_s=max(0.0, float(delay_s)))
    out = {}
    for ch, (axis, _, _) in enumerate(AXES):
        t, y = attitude_step(gains, vehicle, plant, channel=ch, rate_hz=rate_hz,
                             use_compensator=use_compensator, duration_s=response_s)
        out[axis] = StepResponse(t, y, y, y, 0, step_metrics(t, y), True, "model")
    return out


def params_plant(params: Mapping[str, Any]) -> tuple[tuple[float, float, float], float, float]:
    """(b, tau_m_s, delay_s) from a PARAMS.json document or a truth file's ``parameters``."""
    table = params.get("parameters", params)

    def val(name: str) -> float:
        e = table.get(name) if isinstance(table, Mapping) else None
        v = e.get("value") if isinstance(e, Mapping) else e
        if v is None:
            raise ConfigError(f"parameters.{name}: not identified")
        return float(v)
    return (val("b_phi"), val("b_theta"), val("b_psi")), val("tau_m"), val("delay")
