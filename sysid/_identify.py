"""The identification pipeline: segments, equation error, output error, validation.

:func:`identify` takes channel data of one or more flights of one vehicle (see
:func:`sysid.channel_data_from_flight`) and returns an :class:`IdentificationResult`.
The parameters are fitted on all selected samples; the held-out metrics come from a second
fit on the first ``1 - validation_fraction`` of each flight's selected samples, predicting
the rest (so the validation numbers are honest out-of-sample figures).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, replace

import numpy as np
from threadpoolctl import threadpool_limits

from taqs.progress import ProgressCallback, null_progress

from ._attitude import (
    CHANNELS, N_FIXED, AttitudeDesign, AttitudeFit, build_design, coloured_rms, excitation_rms,
    fit_at, fit_output_error, param_names, predict,
)
from ._config import IdentificationConfig, VehicleConstants
from ._data import ChannelData
from ._iv import fit_at_channels, fit_equation_error
from ._result import ChannelFit, IdentificationResult, IdentificationWarning, ParameterEstimate
from ._segments import Segment, airborne_mask, applied_mask, saturation_mask, select_segments
from ._translational import LinearChannelFit, fit_drag, fit_height
from ._uncertainty import correlation_from_cov
from ._validation import fit_metrics

__all__ = ["identify", "split_train_validation"]

_WEAK_REL = 0.05
_NOT_ID_REL = 0.25


def split_train_validation(mask: np.ndarray, fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """Train = the first ``1 - fraction`` of the True samples in time, validation = the rest."""
    idx = np.nonzero(mask)[0]
    train, val = np.zeros_like(mask), np.zeros_like(mask)
    if idx.size == 0:
        return train, val
    cut = int(round(idx.size * (1.0 - fraction)))
    train[idx[:cut]] = True
    val[idx[cut:]] = True
    return train, val


def _status(value: float, std: float) -> str:
    if not (np.isfinite(value) and np.isfinite(std)):
        return "not_identified"
    rel = std / abs(value) if value != 0 else np.inf
    if rel > _NOT_ID_REL or value <= 0:
        return "not_identified"
    return "weak" if rel > _WEAK_REL else "identified"


def _units(vehicle: VehicleConstants) -> dict[str, str]:
    per_u = "rad/s^2/N" if vehicle.control_units == "newton" else "rad/s^2/unit"
    return {"b": per_u, "e": per_u, "a": "rad/s^2/(N m)", "c": "1", "d": "rad/s^2",
            "s": "s"}


def _select_estimate(ee: AttitudeFit, oe: AttitudeFit | None, k: int, config: IdentificationConfig
                     ) -> tuple[AttitudeFit, str | None]:
    """The fit reported for channel k and, if the two methods disagree, what to say."""
    if oe is None:
        return ee, None
    if config.estimator == "output_error":
        return oe, None
    if not oe.success:
        return ee, f"output error did not converge ({oe.message}): equation error reported"
    s_ee = float(np.sqrt(ee.cov[k][0, 0]))
    diff = abs(oe.theta[k][0] - ee.theta[k][0])
    if s_ee > 0 and diff > config.oe_disagree_sigma * s_ee:
        return ee, (f"output error b_{CHANNELS[k]} = {oe.theta[k][0]:.5g} differs from "
                    f"equation error {ee.theta[k][0]:.5g} by {diff / s_ee:.1f} standard errors "
                    "(closed-loop noise and disturbances bias output error): equation error "
                    "reported")
    return (ee if config.estimator == "equation_error" else oe), None


def _fit_attitude(flights: list[tuple[ChannelData, np.ndarray]], config: IdentificationConfig
                  ) -> tuple[AttitudeDesign, AttitudeFit, AttitudeFit | None]:
    design = build_design(flights, config)
    n_s = sum(int(m.sum()) * d.dt_s for d, m in flights)
    if design.mode == "setpoint" and config.instruments == "auto" and n_s < 5.0:
        # too short to tell a white disturbance from a coloured one (the 3 Hz test needs
        # a few seconds) and far too short for setpoint instruments: lagged commands,
        # untested, so at best weak
        design = build_design(flights, replace(config, instruments="lagged"))
        ee = fit_equation_error(design)
    elif design.mode == "setpoint" and config.instruments == "auto":
        # no excitation: the setpoint instruments are consistent but weak; lagged commands
        # are sharp and valid if the disturbance is white -- which their residual shows
        lag = build_design(flights, replace(config, instruments="lagged"))
        lfit = fit_equation_error(lag)
        col = coloured_rms(lag, lfit)
        if max(col.get(0, np.inf), col.get(1, np.inf)) < config.white_disturbance_rad_s2:
            lag.white_tested = True
            design, ee = lag, lfit
        else:
            ee = fit_equation_error(design)
        design.coloured = col
    else:
        ee = fit_equation_error(design)
        if design.mode == "lagged" and design.Q is not None:
            # neither excitation nor setpoints: lagged commands are all there is; whether
            # the disturbance is white enough for them decides what their numbers are worth
            design.coloured = coloured_rms(design, ee)
            design.white_tested = max(design.coloured.get(0, np.inf),
                                      design.coloured.get(1, np.inf)) \
                < config.white_disturbance_rad_s2
    oe = None
    if config.output_error and ee.channel_actuator:
        # the check at each channel's own (tau_m, delay)
        oe = fit_at_channels(design, ee.channel_actuator, "output_error")
    elif config.output_error:
        if config.estimator == "equation_error":
            # a check of theta only: at equation error's (tau_m, delay), no outer search
            oe = fit_at(design, ee.tau_m_s, ee.delay_s, "output_error")
        else:
            oe = fit_output_error(design, ee)
    return design, ee, oe


def identify(flights: Sequence[ChannelData], vehicle: VehicleConstants | None = None,
             config: IdentificationConfig | None = None, *,
             progress: ProgressCallback | None = None) -> IdentificationResult:
    """Identify the attitude, actuator, height and drag parameters of one vehicle.

    Parameters
    ----------
    flights : sequence of ChannelData
        One or more flights of the same vehicle (time on axis 0, uniform grid each).
    vehicle : VehicleConstants, optional
        Arm length and k_f for a_i1 (None: only b_i), control units.
    config : IdentificationConfig, optional
    progress : callable(done, total), optional
        Called after each of the pipeline's stages.

    Returns
    -------
    IdentificationResult
        ``success`` False (and no numbers) when no flight has a usable segment.
    """
    # the matrices here are tall and narrow: BLAS threads only add synchronisation, and on
    # a loaded machine their spin-waiting made a run 5 times slower (benchmarks/bench_sysid)
    with threadpool_limits(limits=1, user_api="blas"):
        return _identify(flights, vehicle, config, progress)


def _identify(flights: Sequence[ChannelData], vehicle: VehicleConstants | None,
              config: IdentificationConfig | None, progress: ProgressCallback | None
              ) -> IdentificationResult:
    vehicle = vehicle or VehicleConstants()
    config = config or IdentificationConfig()
    report = progress or null_progress
    if not flights:
        raise ValueError("flights must hold at least one ChannelData")
    total = 7
    warnings: list[IdentificationWarning] = []
    used, segments = _usable_flights(flights, config, warnings)
    report(1, total)
    if not used:
        return IdentificationResult(parameters={}, fits={}, segments=[], warnings=warnings,
                                    success=False, message="no flight has a usable segment "
                                    "(airborne, armed, not saturated): nothing identified",
                                    method_settings=_settings(config))
    n_total = sum(int(m.sum()) for _, m in used)
    if n_total * used[0][0].dt_s < 10.0:
        warnings.append(IdentificationWarning(
            "short_data", f"only {n_total * used[0][0].dt_s:.1f} s of usable data: "
            "standard errors are rough"))

    design, ee, oe = _fit_attitude(used, config)
    report(3, total)
    params: dict[str, ParameterEstimate] = {}
    trims: dict[str, list[float]] = {}
    chosen: dict[int, AttitudeFit] = {}
    for k in design.channels:
        fit, disagree = _select_estimate(ee, oe, k, config)
        chosen[k] = fit
        if disagree:
            warnings.append(IdentificationWarning("oe_ee_disagree", disagree,
                                                  channel=CHANNELS[k]))
    # actuator: from output error when every channel took it, else equation error
    act = oe if oe is not None and all(chosen[k] is oe for k in design.channels) else ee
    _actuator_params(params, act, used[0][0].dt_s)
    _instrument_warnings(design, config, warnings)
    units = _units(vehicle)
    for k in design.channels:
        _channel_params(params, trims, warnings, k, chosen[k], design, config, vehicle,
                        units, used)
    report(4, total)

    tr_va = [split_train_validation(m, config.validation_fraction) for _, m in used]
    fits = _validation_fits(used, tr_va, design, act, oe, chosen, config)
    report(5, total)
    correlation = {"attitude": (act.full_names, correlation_from_cov(act.full_cov))}
    _vaf_check(params, fits, warnings)
    report(6, total)
    _translational_params(params, fits, warnings, correlation, used, tr_va, design, act,
                          config, vehicle)
    report(7, total)
    settings = _settings(config) | {"instruments_used": design.mode}
    if not any(params[f"b_{ch}"].value is not None for ch in CHANNELS):
        # the same answer (exit 6) as a log with no usable segment: no b, nothing to fly on
        return IdentificationResult(
            parameters=params, fits=fits, segments=segments, warnings=warnings,
            correlation=correlation, trims=trims, success=False,
            message="no b_i identified (" + "; ".join(
                w.message for w in warnings
                if w.code in ("not_identified", "weak_instruments", "no_excitation")) + ")",
            method_settings=settings)
    return IdentificationResult(parameters=params, fits=fits, segments=segments,
                                warnings=warnings, correlation=correlation, trims=trims,
                                success=True, message="", method_settings=settings)


def _usable_flights(flights: Sequence[ChannelData], config: IdentificationConfig,
                    warnings: list[IdentificationWarning]
                    ) -> tuple[list[tuple[ChannelData, np.ndarray]], list[Segment]]:
    """Each flight with its mask of usable samples (flights with none left out), the
    segments, and a warning for heavy saturation or no segment."""
    segments: list[Segment] = []
    used: list[tuple[ChannelData, np.ndarray]] = []
    for data in flights:
        mask, segs = select_segments(data, config)
        air = airborne_mask(data, config)
        sat = saturation_mask(data, config.saturation_margin)
        if air.any() and sat[air].mean() > 0.02:
            kept = (config.saturated_samples == "applied"
                    and bool(applied_mask(data, sat)[sat & air].all()))
            warnings.append(IdentificationWarning(
                "saturation", f"{100 * sat[air].mean():.1f} % of the airborne samples have a "
                "rotor command at its limit; " + (
                    "the log's u1..u4 are the mixer's output there (what the rotors were "
                    "sent), so they stay in the equations, but the excitation is not known "
                    "there and is no instrument" if kept else
                    "those samples (and 0.2 s after) are not used"), flight=data.name))
        if not segs:
            why = ("it never leaves the ground (no airborne, armed stretch of "
                   f"{config.min_segment_s} s)" if not air.any() else
                   "no airborne stretch long enough without saturation")
            warnings.append(IdentificationWarning("no_segments", f"{data.name}: nothing usable: "
                                                  f"{why}", flight=data.name))
            continue
        segments.extend(segs)
        used.append((data, mask))
    return used, segments


def _actuator_params(params: dict[str, ParameterEstimate], act: AttitudeFit, dt: float
                     ) -> None:
    """tau_m, delay (roll's and pitch's mean) and each channel's own, into ``params``."""
    act_std = np.sqrt(np.clip(np.diag(act.full_cov[:2, :2]), 0, None))
    for name, val, sd in (("tau_m", act.tau_m_s, act_std[0]), ("delay", act.delay_s, act_std[1])):
        params[name] = _actuator_estimate(name, float(val), float(sd), dt, act.method,
                                          "the mean of the roll and pitch channels' (all four "
                                          "rotors)" if act.channel_actuator else "")
    for k, (tk, dk) in act.channel_actuator.items():
        sd2 = np.sqrt(np.clip(np.diag(act.channel_actuator_cov[k]), 0, None))
        ch = CHANNELS[k]
        params[f"tau_m_{ch}"] = _actuator_estimate(
            f"tau_m_{ch}", tk, float(sd2[0]), dt, act.method,
            f"channel {ch}'s own motor lag (its rotor pair; yaw: all four)")
        params[f"delay_{ch}"] = _actuator_estimate(f"delay_{ch}", dk, float(sd2[1]), dt,
                                                   act.method, f"channel {ch}'s own delay")


def _instrument_warnings(design: AttitudeDesign, config: IdentificationConfig,
                         warnings: list[IdentificationWarning]) -> None:
    """What the instruments were and why: the white test, no excitation, advice."""
    exc_rms = excitation_rms(design.pieces)
    col = design.coloured
    if col:
        warnings.append(IdentificationWarning(
            "coloured_disturbance" if not design.white_tested else "white_disturbance",
            "unexplained angular acceleration below 3 Hz (lagged-command fit): "
            + ", ".join(f"{CHANNELS[k]} {v:.3g}" for k, v in col.items()) + " rad/s^2; "
            + ("white enough for lagged commands as instruments" if design.white_tested else
               f"above {config.white_disturbance_rad_s2:g}: lagged commands would be biased, "
               "the setpoints are the instruments")))
    if design.mode != "excitation":
        what = ("the position references (/setpoint)" if design.mode == "setpoint" else
                "commands a few samples old (the residual is white enough)"
                if design.white_tested else
                "commands a few samples old, which are valid only for white disturbances")
        warnings.append(IdentificationWarning(
            "no_excitation", "no external excitation in the log (u - u_pd - u_sc RMS "
            + ", ".join(f"{v:.3g}" for v in exc_rms) + " N on u1..u3): the commands are "
            f"feedback only; instruments: {what}"))
        warnings.append(IdentificationWarning("excitation_advice", excitation_advice()))


def _b_status(k: int, value: float, sd: float, fit: AttitudeFit, design: AttitudeDesign,
              config: IdentificationConfig, warnings: list[IdentificationWarning]) -> str:
    """The status of b_k: its relative error, the strength of its instruments, whether
    lagged commands were tested white (each downgrade says why in ``warnings``)."""
    ch = CHANNELS[k]
    st = _status(value, sd)
    r2, f_stat = fit.strength.get(k, (float("nan"), float("nan")))
    if st != "not_identified" and design.consistent and np.isfinite(f_stat):
        if f_stat < config.weak_instrument_f / 10.0:
            st = "not_identified"
            warnings.append(IdentificationWarning(
                "weak_instruments", f"b_{ch}: its input u{k + 1} is hardly driven by the "
                f"external signals (first-stage F {f_stat:.2g}, partial R^2 {r2:.2g}): "
                "no number", channel=ch))
        elif f_stat < config.weak_instrument_f and design.mode == "setpoint":
            # weak setpoint instruments: IV is pulled towards least squares and its
            # interval is too narrow (a hard-world hover: 20 % off at 4 sigma) -- no number
            st = "not_identified"
            warnings.append(IdentificationWarning(
                "weak_instruments", f"b_{ch}: the setpoints hardly drive u{k + 1} "
                f"(first-stage F {f_stat:.2g} < {config.weak_instrument_f:g}): no number",
                channel=ch))
        elif f_stat < config.weak_instrument_f:
            st = "weak"
            warnings.append(IdentificationWarning(
                "weak_instruments", f"b_{ch}: weak instruments (first-stage F "
                f"{f_stat:.2g} < {config.weak_instrument_f:g}): at best weak", channel=ch))
    rel = sd / abs(value) if value != 0 else np.inf
    if st != "not_identified" and design.mode == "setpoint" \
            and rel > config.setpoint_max_rel_std:
        st = "not_identified"
    if st == "identified" and not design.consistent and not design.white_tested:
        st = "weak"
        warnings.append(IdentificationWarning(
            "endogenous_instruments", f"b_{ch}: lagged commands as instruments (the log "
            "has neither an excitation nor setpoints): biased under coloured "
            "disturbances, so at best weak", channel=ch))
    return st


def _channel_params(params: dict[str, ParameterEstimate], trims: dict[str, list[float]],
                    warnings: list[IdentificationWarning], k: int, fit: AttitudeFit,
                    design: AttitudeDesign, config: IdentificationConfig,
                    vehicle: VehicleConstants, units: dict[str, str],
                    used: list[tuple[ChannelData, np.ndarray]]) -> None:
    """b_k, a_k1, the coupling and cross-input gains and the trims of channel k."""
    names = param_names(k, design.n_flights)
    th, cov, covn = fit.theta[k], fit.cov[k], fit.cov_naive[k]
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    sdn = np.sqrt(np.clip(np.diag(covn), 0, None))
    if design.consistent:
        # the model's own error (actuator discretisation, attitude-dependent ground
        # effect, thrust-dependent centre-of-mass torque): an explicit relative floor
        sd[0] = float(np.hypot(sd[0], config.b_model_error_rel * abs(th[0])))
    ch = CHANNELS[k]
    st = _b_status(k, float(th[0]), float(sd[0]), fit, design, config, warnings)
    exc = float(np.std(np.concatenate([d.u_cmd[m, k] for d, m in used])))
    if st == "not_identified":
        warnings.append(IdentificationWarning(
            "not_identified", f"b_{ch}: relative standard error "
            f"{sd[0] / max(abs(th[0]), 1e-30):.0%} (input u{k + 1} RMS {exc:.3g}): too "
            "little excitation for a number", channel=ch))
    elif st == "weak":
        warnings.append(IdentificationWarning(
            "low_excitation", f"b_{ch}: relative standard error "
            f"{sd[0] / abs(th[0]):.1%}: excite u{k + 1} more for a sharper estimate",
            channel=ch))
    corr = correlation_from_cov(cov)
    for i in range(1, N_FIXED):
        if abs(corr[0, i]) > 0.95:
            warnings.append(IdentificationWarning(
                "collinear", f"b_{ch} and {names[i]} are correlated "
                f"({corr[0, i]:+.2f}): their inputs move together", channel=ch))
    ok = st != "not_identified"
    params[f"b_{ch}"] = ParameterEstimate(f"b_{ch}", float(th[0]) if ok else None,
                                          float(sd[0]) if ok else None, units["b"],
                                          fit.method, st, float(sdn[0]) if ok else None)
    lk = vehicle.arm_length_m if k < 2 else vehicle.k_f_m
    a_name = f"a_{ch}1"
    lname = "l" if k < 2 else "k_f"
    if ok and lk and vehicle.control_units == "newton":
        params[a_name] = ParameterEstimate(a_name, float(th[0] / lk), float(sd[0] / lk),
                                           units["a"], fit.method, st,
                                           note=f"b_{ch} / {lname} with {lname} = {lk:g} m")
    else:
        params[a_name] = ParameterEstimate(
            a_name, None, None, units["a"], fit.method, "not_identified",
            note="needs b_i and the arm length / k_f in newton units" if ok or not lk
            else "b not identified")
    for i, nm in enumerate(names[1:N_FIXED], start=1):
        unit = units["c"] if nm.startswith("c_") else units["e"]
        params[nm] = ParameterEstimate(nm, float(th[i]), float(sd[i]), unit, fit.method,
                                       "identified", float(sdn[i]))
    dvals, dsd = th[N_FIXED:], sd[N_FIXED:]
    w = 1.0 / np.maximum(dsd, 1e-30) ** 2
    params[f"d_{ch}"] = ParameterEstimate(
        f"d_{ch}", float(np.sum(w * dvals) / np.sum(w)), float(np.sqrt(1.0 / np.sum(w))),
        units["d"], fit.method, "identified",
        note="trim (constant disturbance torque / inertia); per flight in 'trims'")
    trims[f"d_{ch}"] = [float(v) for v in dvals]


def _validation_fits(used: list[tuple[ChannelData, np.ndarray]],
                     tr_va: list[tuple[np.ndarray, np.ndarray]], design: AttitudeDesign,
                     act: AttitudeFit, oe: AttitudeFit | None, chosen: dict[int, AttitudeFit],
                     config: IdentificationConfig) -> dict[str, ChannelFit]:
    """Held-out validation: theta refitted on the first part, predicting the rest."""
    vfit: AttitudeFit | None = None
    if config.validation_fraction > 0 and all(t.sum() > 0 for t, _ in tr_va):
        # theta refitted on the training part only; tau_m and the delay are kept from the
        # full fit (re-choosing them would double the run time for a small gain in rigour)
        # with the instruments the full fit used (not chosen again on the training part)
        dtr = build_design([(d, t) for (d, _), (t, _) in zip(used, tr_va)],
                           replace(config, instruments=design.mode))
        if act.channel_actuator:
            vfit = fit_at_channels(dtr, act.channel_actuator,
                                   "output_error" if act is oe else "instrumental_variable")
        else:
            vfit = fit_at(dtr, act.tau_m_s, act.delay_s,
                          "output_error" if act is oe else "equation_error")
    cfg_pred = replace(config, oe_window_s=config.validation_window_s)
    pred_train = build_design([(d, t) for (d, _), (t, _) in zip(used, tr_va)], cfg_pred,
                              instruments=False)
    pred_val = build_design([(d, v) for (d, _), (_, v) in zip(used, tr_va)], cfg_pred,
                            instruments=False)
    fits: dict[str, ChannelFit] = {}
    for k in design.channels:
        f = vfit or chosen[k]
        tr_m = fit_metrics(*predict(pred_train, f, k, "oe"))
        tr_a = fit_metrics(*predict(pred_train, f, k, "sel"))
        va_m = va_a = None
        if vfit is not None and pred_val.n_rows > 0:
            va_m = fit_metrics(*predict(pred_val, f, k, "oe"))
            va_a = fit_metrics(*predict(pred_val, f, k, "sel"))
        fits[CHANNELS[k]] = ChannelFit(
            CHANNELS[k], chosen[k].method, tr_m, va_m, tr_a, va_a,
            residual_rms=chosen[k].residual_rms[k], hac_bandwidth=chosen[k].hac_bandwidth,
            n_train=pred_train.n_rows, n_validation=pred_val.n_rows)
    return fits


def _translational_params(params: dict[str, ParameterEstimate], fits: dict[str, ChannelFit],
                          warnings: list[IdentificationWarning],
                          correlation: dict[str, tuple[list[str], np.ndarray]],
                          used: list[tuple[ChannelData, np.ndarray]],
                          tr_va: list[tuple[np.ndarray, np.ndarray]], design: AttitudeDesign,
                          act: AttitudeFit, config: IdentificationConfig,
                          vehicle: VehicleConstants) -> None:
    """Height, ground effect and drag; b_i referred to free air."""
    three = [(d, t, v) for (d, _), (t, v) in zip(used, tr_va)]
    three_all = [(d, m, v) for (d, m), (_, v) in zip(used, tr_va)]
    dt = used[0][0].dt_s
    # the height channel keeps the end-of-step convention: half a step less delay than the
    # IV's interval-mean one
    dl_h = max(act.delay_s - 0.5 * dt, 0.0) if design.consistent else act.delay_s
    hfit = fit_height(three, act.tau_m_s, dl_h, config)
    hall = fit_height(three_all, act.tau_m_s, dl_h, config)
    _height_params(params, fits, warnings, hfit, hall, vehicle)
    _ground_effect_correction(params, used, design, hall, vehicle)
    if hall is not None:
        correlation["height"] = (hall.names, correlation_from_cov(np.nan_to_num(hall.cov)))
    mass = (params["mass_eff"].value if "mass_eff" in params else None) or vehicle.mass_kg
    for axis in (0, 1):
        dv = fit_drag(three, axis, config)
        da = fit_drag(three_all, axis, config)
        _drag_params(params, fits, dv, da, mass)


#: what the simulator's hard-world identification flights reach (benchmarks sysid_accuracy):
#: relative std of b with an orthogonal multisine of this peak amplitude (N) over this time (s)
_ADVICE_REF = {"phi": (0.012, 0.3, 50.0), "theta": (0.012, 0.3, 50.0), "psi": (0.05, 0.6, 50.0)}


def excitation_advice(target_rel: float = 0.02) -> str:
    """What to fly for b_i within ``target_rel`` (one standard error): per axis, the amplitude
    and duration of an orthogonal multisine on u_k, scaled from the hard-world identification
    flights (relative std ~ 1 / (amplitude sqrt(duration)))."""
    parts = []
    for ch, (sd, amp, dur) in _ADVICE_REF.items():
        t = dur * (sd / target_rel) ** 2
        k = "u1" if ch == "phi" else "u2" if ch == "theta" else "u3"
        parts.append(f"{ch}: {amp:g} N peak on {k} for {max(t, 10.0):.0f} s")
    return (f"for b within about {target_rel:.0%} (1 sigma) fly orthogonal multisines "
            "(0.2-6 Hz, interleaved harmonics, Schroeder phases: identify-params --plan writes "
            "one) added to the commands, logged in /control u beside u_pd and u_sc: "
            + "; ".join(parts) + " (hovering, within the rotor limits; yaw needs the most)")


def _actuator_estimate(name: str, val: float, sd: float, dt_s: float, method: str,
                       note: str) -> ParameterEstimate:
    """tau_m or a delay: ``at_bound`` with a one-sided limit when its interval reaches 0.

    At (or within two standard errors of) the lower bound 0 the Gaussian interval means
    nothing (the projected Jacobian column vanishes there: stds of 0 or 1e-300); the value
    is kept for the models that need one, ``std`` is None and ``upper_limit`` is the larger
    of value + 2 std and one sample step (the resolution of the log).
    """
    if not np.isfinite(sd):
        sd = float("inf")
    if val <= 1e-3 or val < 2.0 * sd or sd <= 1e-9:
        lim = max(val + 2.0 * sd if np.isfinite(sd) else val, dt_s)
        return ParameterEstimate(
            name, max(float(val), 0.0), None, "s", method, "at_bound",
            note=(note + "; " if note else "") + f"at (or within 2 std of) its lower bound "
            f"0: a one-sided limit, below {lim * 1e3:.3g} ms", upper_limit=float(lim))
    st = "identified" if sd < 0.25 * val else "weak"
    return ParameterEstimate(name, float(val), float(sd), "s", method, st, note=note)


def _vaf_check(params: dict[str, ParameterEstimate], fits: dict[str, ChannelFit],
               warnings: list[IdentificationWarning]) -> None:
    """A b whose own channel's held-out rate prediction is worse than none (VAF < 0) is at
    best ``weak``, and says so (the model explains less than the mean does)."""
    for ch in CHANNELS:
        p, f = params.get(f"b_{ch}"), fits.get(ch)
        if p is None or p.value is None or f is None or f.validation is None:
            continue
        vaf = f.validation.vaf_pct
        if vaf is None or not np.isfinite(vaf) or vaf >= 0:
            continue
        params[f"b_{ch}"] = replace(p, status="weak", note=(p.note + "; " if p.note else "")
                                    + f"held-out VAF {vaf:.0f} %: the model predicts the "
                                    "held-out rates worse than their mean")
        warnings.append(IdentificationWarning(
            "negative_vaf", f"b_{ch}: held-out rate prediction VAF {vaf:.0f} % (< 0): the "
            "torque model explains less than nothing of the held-out motion; b is at best "
            "weak", channel=ch))


def _ground_effect_correction(params: dict[str, ParameterEstimate],
                              used: list[tuple[ChannelData, np.ndarray]],
                              design: AttitudeDesign, hall: LinearChannelFit | None,
                              vehicle: VehicleConstants) -> None:
    """Refer b_i (and a_i1) to free air: divide by the mean ground-effect thrust factor.

    Every rotor's thrust, and so every torque, is ``GE(h) = 1 / (1 - kappa / h^2)`` times
    its free-air value; the fit sees ``b GE``. With kappa identified on the height channel,
    the mean factor over the attitude samples is divided out (0.5 % at 0.5 m on an X650).
    """
    kp = params.get("ground_effect_kappa")
    if hall is None or kp is None or kp.value is None or kp.value <= 0:
        return
    kappa = float(kp.value)
    hs = np.concatenate([p.data.z_m[p.rows] for p in design.pieces])
    hs = hs[np.isfinite(hs)]
    if hs.size == 0:
        return
    ge = float(np.mean(1.0 / (1.0 - np.minimum(kappa / np.maximum(hs, 1e-3) ** 2, 0.5))))
    for ch in CHANNELS:
        for name in (f"b_{ch}", f"a_{ch}1"):
            p = params.get(name)
            if p is None or p.value is None:
                continue
            note = (p.note + "; " if p.note else "") + (
                f"referred to free air: divided by the mean ground-effect factor {ge:.5f}")
            params[name] = replace(p, value=p.value / ge, std=(p.std or 0.0) / ge,
                                   std_naive=None if p.std_naive is None
                                   else p.std_naive / ge, note=note)


def _settings(config: IdentificationConfig) -> dict[str, object]:
    d = asdict(config)
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}


def _height_params(params: dict[str, ParameterEstimate], fits: dict[str, ChannelFit],
                   warnings: list[IdentificationWarning], hval: LinearChannelFit | None,
                   hall: LinearChannelFit | None, vehicle: VehicleConstants) -> None:
    if hall is None:
        warnings.append(IdentificationWarning(
            "height_not_identified", "no accelerometer, height and attitude on the used "
            "samples: thrust-to-mass ratio, ground effect and z drag not identified",
            channel="z"))
        return
    sd = np.sqrt(np.clip(np.diag(hall.cov), 0, None))
    unit_t = "1/kg" if vehicle.control_units == "newton" else "m/s^2/unit"
    t, st = float(hall.theta[0]), float(sd[0])
    stt = _status(t, st)
    params["thrust_to_mass"] = ParameterEstimate("thrust_to_mass", t, st, unit_t,
                                                 "equation_error", stt,
                                                 note="specific force per newton of thrust")
    if vehicle.control_units == "newton" and t > 0:
        params["mass_eff"] = ParameterEstimate("mass_eff", 1.0 / t, st / t ** 2, "kg",
                                               "equation_error", stt,
                                               note="1 / thrust_to_mass")
    kst = (_status(float(hall.theta[1]), float(sd[1])) if np.isfinite(hall.cov[1, 1])
           else "not_identified")
    if kst != "not_identified":
        params["ground_effect_kappa"] = ParameterEstimate(
            "ground_effect_kappa", float(hall.theta[1]), float(sd[1]), "m^2", "equation_error",
            kst, note="thrust factor 1 / (1 - kappa / h^2), kappa = (R/4)^2")
    elif np.isfinite(hall.cov[1, 1]):
        params["ground_effect_kappa"] = ParameterEstimate(
            "ground_effect_kappa", None, None, "m^2", "equation_error", "not_identified",
            note=f"{hall.theta[1]:.3g} +/- {sd[1]:.2g} m^2: not distinguishable from none")
    else:
        params["ground_effect_kappa"] = ParameterEstimate(
            "ground_effect_kappa", None, None, "m^2", "equation_error", "not_identified",
            note=hall.message)
        warnings.append(IdentificationWarning("ground_effect_not_identified", hall.message,
                                              channel="z"))
    kz, sz = float(hall.theta[2]), float(sd[2])
    stz = _status(kz, sz)
    okz = stz != "not_identified"
    params["drag_z"] = ParameterEstimate(
        "drag_z", kz if okz else None, sz if okz else None, "1/s", "equation_error", stz,
        note="specific force per m/s of body z velocity" + (
            "" if okz else f"; not identified: {kz:.3g} +/- {sz:.2g} 1/s"))
    fits["z"] = ChannelFit("z", "equation_error", (hval or hall).train,
                           None if hval is None else hval.validation,
                           n_train=(hval or hall).n_rows, hac_bandwidth=hall.hac_bandwidth)


def _drag_params(params: dict[str, ParameterEstimate], fits: dict[str, ChannelFit],
                 dval: LinearChannelFit | None, dall: LinearChannelFit | None,
                 mass: float | None) -> None:
    if dall is None:
        return
    name = dall.names[0]
    sd = float(np.sqrt(max(dall.cov[0, 0], 0.0)))
    k = float(dall.theta[0])
    st = _status(k, sd)
    ok = st != "not_identified"
    why = "" if ok else (f"; not identified: {k:.3g} +/- {sd:.2g} 1/s (too little horizontal "
                         "velocity, or a non-positive drag)")
    params[name] = ParameterEstimate(name, k if ok else None, sd if ok else None, "1/s",
                                     "equation_error", st,
                                     note="linear drag over mass, on body velocity" + why)
    if mass:
        params[f"{name}_n_s_m"] = ParameterEstimate(
            f"{name}_n_s_m", k * mass if ok else None, sd * mass if ok else None, "N s/m",
            "equation_error", st, note=f"{name} times mass {mass:.4g} kg")
    axis = name[-1]
    fits[axis] = ChannelFit(axis, "equation_error", (dval or dall).train,
                            None if dval is None else dval.validation,
                            n_train=(dval or dall).n_rows, hac_bandwidth=dall.hac_bandwidth)
