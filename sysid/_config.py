"""Parameters of an identification run: vehicle constants and method settings (frozen)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from taqs.flightlog import vehicle_record
from taqs.errors import ConfigError

__all__ = ["IdentificationConfig", "VehicleConstants"]


def _positive_or_none(name: str, value: float | None) -> None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise ConfigError(f"{name} must be a positive finite number or None, not {value!r}")


@dataclass(frozen=True)
class VehicleConstants:
    """Known geometry that turns the identified ``b_i`` into ``a_i1`` (and thrust into mass).

    Attributes
    ----------
    arm_length_m : float or None
        Rotor arm length l (m), source ``taqs.vehicle/arm_length_m`` or an argument.
        ``a_phi1 = b_phi / l``, ``a_theta1 = b_theta / l``.
    k_f_m : float or None
        Yaw torque per newton of thrust (m), source ``taqs.vehicle/k_f_m``.
        ``a_psi1 = b_psi / k_f``.
    mass_kg : float or None
        Nominal mass (kg), ``taqs.vehicle/mass_kg``; only used to express drag in N s/m.
    control_units : {"newton", "normalised"}
        Units of ``/control`` u1..u4 (``taqs.vehicle/control_units``); with ``normalised``
        (imported PX4 logs) the ``b_i`` are per normalised unit and no ``a_i1`` is derived.
    """

    arm_length_m: float | None = None
    k_f_m: float | None = None
    mass_kg: float | None = None
    control_units: str = "newton"

    def __post_init__(self) -> None:
        _positive_or_none("arm_length_m", self.arm_length_m)
        _positive_or_none("k_f_m", self.k_f_m)
        _positive_or_none("mass_kg", self.mass_kg)
        if self.control_units not in ("newton", "normalised"):
            raise ConfigError(f"control_units must be 'newton' or 'normalised', "
                              f"not {self.control_units!r}")

    @classmethod
    def from_metadata(cls, metadata: Mapping[str, Mapping[str, str]], *,
                      arm_length_m: float | None = None, k_f_m: float | None = None,
                      mass_kg: float | None = None) -> VehicleConstants:
        """Constants from a flight's ``taqs.vehicle`` record; explicit arguments win."""
        record = vehicle_record(metadata or {})
        md = record.raw

        def num(key: str, given: float | None) -> float | None:
            if given is not None:
                return float(given)
            raw = md.get(key)
            if raw in (None, ""):
                return None
            try:
                value = float(raw)
            except ValueError as exc:
                raise ConfigError(f"taqs.vehicle/{key}: not a number: {raw!r}") from exc
            return value if math.isfinite(value) and value > 0 else None

        return cls(arm_length_m=num("arm_length_m", arm_length_m),
                   k_f_m=num("k_f_m", k_f_m), mass_kg=num("mass_kg", mass_kg),
                   control_units="normalised" if record.normalised else "newton")


@dataclass(frozen=True)
class IdentificationConfig:
    """Method settings. Defaults suit a 100 Hz TAQS log; every field has a unit.

    Attributes
    ----------
    cutoff_hz : float or None
        Corner of the zero-phase Butterworth low-pass applied alike to outputs and regressors
        before differentiation (Hz). None (the default) uses no filter and a forward
        difference ``(omega[i+1] - omega[i]) / dt`` against the inputs at i: in closed loop
        this keeps the equation error white and uncorrelated with the inputs (the feedback
        acts only after at least one sample), so least squares is unbiased; any non-causal
        filter mixes future feedback into the residual and biases b low (docs/identification.md).
    filter_order : int
        Order of that low-pass (the zero-phase filter has twice the order).
    tau_m_grid_s : tuple of float
        Motor time constants tried by the equation-error grid (s).
    delay_grid_s : tuple of float
        Transport delays tried by the equation-error grid (s).
    output_error : bool
        Refine the equation-error fit by output error (windowed simulation of the rates).
    oe_window_s : float
        Length of the output-error simulation windows (s); each starts from the measured rate.
    loss : str
        Robust loss of ``scipy.optimize.least_squares`` in the output-error step.
    selection_cutoff_hz : float
        Corner (Hz) of the zero-phase low-pass applied alike to both sides of the equation
        error when *choosing* (tau_m, delay). The forward difference of a gyro is blue noise
        that, unfiltered, makes the (tau_m, delay) cost prefer a longer lag with no delay on
        weakly excited flights (b then 15 % high on a simulated hover); the parameters
        themselves are estimated unfiltered, by two-stage least squares, at that choice.
    instrument_lags : tuple of int
        Lags (samples) of the commands that serve as instruments of the equation error
        (two-stage least squares). In closed loop the command at sample i already contains
        the gyro noise of sample i, which is also in the forward difference; ordinary least
        squares then overestimates b (by 12 % on the simulator's identification flight) and
        drives the delay to zero. Commands two or more samples old are uncorrelated with that
        noise. Empty: ordinary least squares.
    validation_window_s : float
        Length of the simulation windows of the held-out rate prediction (s): a
        half-second horizon, longer than the OE windows (a wrong gain shows) and short
        enough that unmodelled slow disturbances (wind outdoors) do not swamp the metric.
    estimator : {"equation_error", "auto", "output_error"}
        Which estimate is reported. ``equation_error`` (default): two-stage least squares,
        unbiased in closed loop; output error still runs, as a check (a warning when it
        disagrees by more than ``oe_disagree_sigma`` standard errors). ``auto``: output error
        unless it failed or disagrees so. ``output_error``: always output error. On the
        simulator's hover and square flights output error is 2-4 % off in b_phi, b_theta and
        25-40 % in b_psi with intervals 3-8 times too narrow; equation error is within 2 %
        (docs/identification.md).
    oe_disagree_sigma : float
        Threshold of that check (standard errors).
    validation_fraction : float
        Share of the selected samples (the last part in time) held out for validation.
    min_airborne_height_m : float
        Height above the landed height (0.11 m) that counts as airborne (m).
    min_segment_s : float
        Shortest segment kept (s).
    saturation_margin : float
        Commands within this fraction of the observed (or declared) thrust range count as
        saturated (1).
    saturated_samples : {"applied", "exclude"}
        What becomes of samples with a rotor command at its limit. ``applied`` (default): a
        saturated sample stays in the equations when its logged u1..u4 are what its logged
        rotor commands apply (the linear map u = M f, learned on the unsaturated samples,
        holds there too: the log records the mixer's output, and the plant is linear in it);
        samples where it does not hold (a log of the controller's demand) are dropped with
        0.2 s after them. ``exclude``: every saturated sample and the 0.2 s after it are
        dropped (the rule before issue 12's saturation follow-up). Either way the logged
        excitation ``u - u_pd - u_sc`` is not used as an instrument on saturated samples
        (docs/deviations.md).
    hac_bandwidth : int or None
        Newey-West lag window (samples); None chooses it from the residual autocorrelation.
    ground_effect_height_m : float
        Heights below this (m) are used for the ground-effect coefficient.
    gravity_m_s2 : float
        Local gravity (m/s^2) the landed accelerometer is compared with to calibrate its z
        bias; standard gravity by default (local gravity differs by up to 0.3 %, which then
        shows one for one in ``thrust_to_mass``: give it when known).
    accel_bias_model_error_m_s2 : float
        Standard deviation (m/s^2) of the z-accelerometer bias left after the landed
        calibration (drift over the flight, gravity error), propagated into the height
        channel's covariance; without landed samples 5 times this (an uncalibrated MEMS bias).
    instruments : {"auto", "excitation", "setpoint", "lagged"}
        Instruments of the attitude equation error (docs/identification.md). ``excitation``:
        the logged external input ``u - u_pd - u_sc`` at ``excitation_lags``; ``setpoint``:
        the ``/setpoint`` position references at ``reference_lags``; both are external
        signals the disturbance cannot reach, so the fit is consistent in closed loop with
        coloured disturbances, and ``(tau_m, delay)`` are chosen by the same instrumented
        criterion. ``lagged``: the commands ``instrument_lags`` old (valid only for white
        disturbances; chosen by ``auto`` only when the log has neither; statuses are then
        at best ``weak``). ``auto``: excitation when its airborne RMS exceeds
        ``min_excitation_n`` on some channel, else the setpoints, else lagged commands.
    excitation_lags, reference_lags : tuple of int
        Lags (samples) of the instrument signals.
    min_excitation_n : float
        Airborne RMS (N) of ``u - u_pd - u_sc`` above which a flight counts as excited.
    white_disturbance_rad_s2 : float
        Without excitation, the lagged-command fit is used (it is far sharper than the
        setpoint instruments) only when its residual leaves less than this RMS (rad/s^2) of
        coloured angular acceleration below 3 Hz on roll and pitch: then the disturbance is
        white enough for commands two samples old to be valid instruments. The simulator's
        kind world leaves 0.02-0.03, its hard world (0.1-0.5 rad/s^2 turbulence) 0.17-0.28.
    setpoint_max_rel_std : float
        With setpoint instruments (no excitation, coloured disturbance) a b gets a number
        only when its relative standard error is below this (weak instruments bias IV by
        about its own standard error: a 2-sigma interval of 15 %).
    b_model_error_rel : float
        Relative model error of the b_i (1), added in quadrature to their standard error
        with external instruments. The attitude model is not exact (the actuator's
        discretisation, the attitude-dependent ground effect, the thrust-dependent torque
        of an offset centre of mass): on the simulator's kind world with the *true* rates
        b comes out 0.5-0.7 % high at 8 standard errors, and 1-2 % on short flights.
    weak_instrument_f : float
        First-stage F (effective samples) below which a b is at best ``weak``; below a
        tenth of it, no number (weak instruments: 2SLS is biased towards OLS and its
        interval is too narrow).
    whiten_order : int
        Order (samples) of the autoregressive noise model of the refined IV with external
        instruments: each channel's residual is whitened by it and the equation, regressors
        and instruments are prefiltered alike before the final fit (0: the basic IV).
    """

    cutoff_hz: float | None = None
    filter_order: int = 4
    tau_m_grid_s: tuple[float, ...] = (0.01, 0.025, 0.04, 0.06, 0.09)
    delay_grid_s: tuple[float, ...] = (0.0, 0.01, 0.02, 0.035)
    output_error: bool = True
    oe_window_s: float = 0.25
    loss: str = "soft_l1"
    selection_cutoff_hz: float = 8.0
    instrument_lags: tuple[int, ...] = (2, 3, 4, 6, 9, 14)
    validation_window_s: float = 0.5
    estimator: str = "equation_error"
    oe_disagree_sigma: float = 3.0
    validation_fraction: float = 0.25
    min_airborne_height_m: float = 0.05
    min_segment_s: float = 1.0
    saturation_margin: float = 0.02
    saturated_samples: str = "applied"
    hac_bandwidth: int | None = None
    ground_effect_height_m: float = 0.6
    gravity_m_s2: float = 9.80665
    accel_bias_model_error_m_s2: float = 0.01
    instruments: str = "auto"
    excitation_lags: tuple[int, ...] = (0, 1, 2, 3, 5, 8, 12, 18, 27, 40, 60)
    reference_lags: tuple[int, ...] = (0, 10, 25, 50, 80, 120)
    min_excitation_n: float = 0.03
    weak_instrument_f: float = 10.0
    white_disturbance_rad_s2: float = 0.06
    b_model_error_rel: float = 0.01
    setpoint_max_rel_std: float = 0.075
    whiten_order: int = 20

    def __post_init__(self) -> None:
        if self.cutoff_hz is not None and not (self.cutoff_hz > 0):
            raise ConfigError(f"cutoff_hz must be > 0, not {self.cutoff_hz!r}")
        if self.filter_order < 1:
            raise ConfigError(f"filter_order must be >= 1, not {self.filter_order!r}")
        if not self.tau_m_grid_s or min(self.tau_m_grid_s) < 0:
            raise ConfigError("tau_m_grid_s must be a non-empty tuple of times >= 0 s")
        if not self.delay_grid_s or min(self.delay_grid_s) < 0:
            raise ConfigError("delay_grid_s must be a non-empty tuple of times >= 0 s")
        if not (self.oe_window_s > 0):
            raise ConfigError(f"oe_window_s must be > 0, not {self.oe_window_s!r}")
        if self.loss not in ("linear", "soft_l1", "huber", "cauchy", "arctan"):
            raise ConfigError(f"loss must be a least_squares loss name, not {self.loss!r}")
        if any(int(l) < 1 for l in self.instrument_lags):
            raise ConfigError("instrument_lags must be >= 1 sample")
        if self.estimator not in ("auto", "equation_error", "output_error"):
            raise ConfigError("estimator must be 'auto', 'equation_error' or 'output_error', "
                              f"not {self.estimator!r}")
        if not (self.validation_window_s > 0 and self.oe_disagree_sigma > 0):
            raise ConfigError("validation_window_s and oe_disagree_sigma must be > 0")
        if not (0.0 <= self.validation_fraction < 0.9):
            raise ConfigError("validation_fraction must be in [0, 0.9)")
        if self.min_segment_s <= 0:
            raise ConfigError("min_segment_s must be > 0 s")
        if not (0 <= self.saturation_margin < 0.5):
            raise ConfigError("saturation_margin must be in [0, 0.5)")
        if self.hac_bandwidth is not None and self.hac_bandwidth < 0:
            raise ConfigError("hac_bandwidth must be >= 0 samples or None")
        if self.saturated_samples not in ("applied", "exclude"):
            raise ConfigError("saturated_samples must be 'applied' or 'exclude', not "
                              f"{self.saturated_samples!r}")
        if self.instruments not in ("auto", "excitation", "setpoint", "lagged"):
            raise ConfigError("instruments must be 'auto', 'excitation', 'setpoint' or "
                              f"'lagged', not {self.instruments!r}")
        if any(int(l) < 0 for l in (*self.excitation_lags, *self.reference_lags)):
            raise ConfigError("excitation_lags and reference_lags must be >= 0 samples")
        if not 0 <= self.whiten_order <= 200:
            raise ConfigError(f"whiten_order must be 0 to 200 samples, not {self.whiten_order!r}")
        if not (self.min_excitation_n >= 0 and self.weak_instrument_f > 0):
            raise ConfigError("min_excitation_n must be >= 0 N and weak_instrument_f > 0")
        if not (math.isfinite(self.gravity_m_s2) and 9.7 < self.gravity_m_s2 < 9.9):
            raise ConfigError("gravity_m_s2 must be in (9.7, 9.9) m/s^2, not "
                              f"{self.gravity_m_s2!r}")
        if not (math.isfinite(self.accel_bias_model_error_m_s2)
                and self.accel_bias_model_error_m_s2 >= 0):
            raise ConfigError("accel_bias_model_error_m_s2 must be >= 0 m/s^2, not "
                              f"{self.accel_bias_model_error_m_s2!r}")
