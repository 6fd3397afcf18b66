"""Report section: the attitude loop's step response, measured from the flight and predicted.

Measured: ``sysid._step_response.flight_step_responses`` (Wiener deconvolution of setpoint to
estimated attitude over windows, PID-Analyzer's method) with its 95 % band and window count.
Predicted: the sampled attitude loop of the identified plant (``b_i``, ``tau_m``, ``delay`` of
PARAMS.json) closed by the controller the log flew (gains of ``taqs.controller``, the paper's
when absent), ``controller._loops.attitude_step``. Rise time, overshoot and settling time of
both, as numbers. A PX4 log has no prediction: the paper's controller does not fly it.

The deconvolution runs here (it is cheap: a few FFTs); it belongs in the single-flight pipeline
once that exists (``report.pipeline``, iss11), which would pass its result in.
"""

from __future__ import annotations

import math
from typing import Any

from taqs.report._html import Raw, Section, esc, figure, fmt, table
from taqs.report._inputs import ReportInputs
from taqs.report._plots import Series, time_plot

__all__ = ["step_section", "step_summary"]

DASH = "\u2013"


def _response_s(flight: Any) -> float:
    fl = (getattr(flight, "metadata", None) or {}).get("taqs.flight", {})
    return 1.0 if fl.get("source") == "px4_ulog" else 2.0


def _predicted(inp: ReportInputs, response_s: float) -> tuple[dict[str, Any], str]:
    from taqs.controller import ControllerGains, NominalVehicle
    from taqs.sysid import model_step_responses, params_plant
    from taqs.errors import ConfigError

    md = getattr(inp.flight, "metadata", None) or {}
    if md.get("taqs.vehicle", {}).get("control_units") == "normalised":
        return {}, ("no prediction: the log is in normalised control units (PX4); the paper's "
                    "controller does not fly this vehicle")
    if inp.params is None:
        return {}, "no prediction: no identified parameters"
    try:
        b, tau, delay = params_plant(inp.params)
        gains = ControllerGains.from_metadata(md)
        vehicle = NominalVehicle.from_metadata(md)
        pd_only = md.get("taqs.flight", {}).get("controller") == "pd"
        pred = model_step_responses(gains, vehicle, b, tau, delay, use_compensator=not pd_only,
                                    response_s=response_s)
    except (ConfigError, ValueError) as exc:
        return {}, f"no prediction: {exc}"
    return pred, ("identified b_i, tau_m and delay with the flown gains"
                  + (" (PD alone)" if pd_only else " (PD and compensator)"))


def _num(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def step_summary(inp: ReportInputs) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """(summary block, measured responses, predicted responses) for ``inp``."""
    from taqs.sysid import flight_step_responses

    response_s = _response_s(inp.flight)
    measured = flight_step_responses(inp.flight, response_s=response_s)
    predicted, how = _predicted(inp, response_s)
    out: dict[str, Any] = {"status": "ok", "response_s": response_s,
                           "method": "Wiener deconvolution over windows (PID-Analyzer), "
                                     "setpoint /control *_d_rad to /state_estimate angle",
                           "prediction": how, "axes": {}}
    if not measured:
        out.update({"status": "missing", "reason": "needs /control (attitude setpoints) and "
                    "/state_estimate (attitude)"})
        return out, measured, predicted
    any_ok = False
    for axis, r in measured.items():
        row: dict[str, Any] = {"n_windows": r.n_windows, "message": r.message,
                               "validated": bool(r.validated) if r.success else None,
                               "reason": r.reason,
                               "measured": {k: _num(v) for k, v in r.metrics.to_dict().items()}
                               if r.success else None}
        any_ok |= r.success
        p = predicted.get(axis)
        row["predicted"] = ({k: _num(v) for k, v in p.metrics.to_dict().items()}
                            if p is not None else None)
        out["axes"][axis] = row
    if not any_ok:   # an axis whose setpoint never moves is data (said per axis), not a gap
        out["status"] = "partial"
        out["reason"] = "no window where the setpoint moves while airborne"
    elif not any(r.success and r.validated for r in measured.values()):
        out["reason"] = ("measured responses not validated: the attitude setpoint is closed "
                         "by the position loop (closed-loop bias), see the verdict per axis")
    return out, measured, predicted


def _verdict(row: dict[str, Any]) -> str:
    if row.get("validated") is None:
        return DASH
    return "validated" if row["validated"] else "not validated (closed loop)"


def step_section(inp: ReportInputs, summary: dict[str, Any]) -> Section:
    """The step response per axis: figure, numbers, and how they were made."""
    sec = Section("step_response", "Step response")
    out, measured, predicted = step_summary(inp)
    summary["step_response"] = out
    sec.status = out["status"]
    if out["status"] == "missing":
        sec.message = out["reason"]
        sec.add(Raw(f"<p>{esc(out['reason'])}.</p>"))
        return sec
    sec.message = out.get("reason", "")
    panels = []
    for axis, r in measured.items():
        series = []
        if r.success and r.validated:
            series += [Series(r.t_s, r.step, f"measured ({r.n_windows} windows)", "-",
                              "tab:blue"),
                       Series(r.t_s, r.band_lo, "95 % band", ":", "tab:blue"),
                       Series(r.t_s, r.band_hi, "", ":", "tab:blue")]
        elif r.success:   # no band: none covers the closed-loop bias
            series.append(Series(r.t_s, r.step, f"measured, NOT VALIDATED ({r.n_windows} "
                                 "windows, closed loop)", "-", "tab:gray"))
        p = predicted.get(axis)
        if p is not None:
            series.append(Series(p.t_s, p.step, "predicted", "--", "tab:orange"))
        if series:
            panels.append((f"{axis} (rad/rad)", series))
    if panels:
        sec.add(figure(time_plot(panels, xlabel="time since the step (s)", height_in=1.8),
                       "Response to a unit step of the attitude setpoint: measured (the mean "
                       "over windows, dotted its 95 % band; grey and without a band where not "
                       "validated: the setpoint is closed by the position loop) and predicted "
                       "by the identified model with the controller flown."))
    rows = []
    for axis, row in out["axes"].items():
        m, p = row["measured"] or {}, row["predicted"] or {}
        rows.append((axis, row["n_windows"], fmt(m.get("rise_time_s"), 3),
                     fmt(p.get("rise_time_s"), 3), fmt(m.get("overshoot_pct"), 1),
                     fmt(p.get("overshoot_pct"), 1), fmt(m.get("settling_time_s"), 3),
                     fmt(p.get("settling_time_s"), 3), fmt(m.get("final_value"), 3),
                     _verdict(row)))
    sec.add(table(["axis", "windows", "rise (s)", "rise pred. (s)", "overshoot (%)",
                   "overshoot pred. (%)", "settling (s)", "settling pred. (s)", "final",
                   "measured verdict"], rows, numeric=(1, 2, 3, 4, 5, 6, 7, 8)))
    reasons = sorted({row["reason"] for row in out["axes"].values() if row.get("reason")})
    for why in reasons:
        sec.add(Raw(f"<p><strong>Measured response {esc(why)}.</strong></p>"))
    sec.add(Raw(f"<p>Over the plotted {fmt(out['response_s'], 2)} s: rise time 10 % to 90 % "
                f"of the final value (the mean of the last fifth, column final); overshoot "
                f"above it; settling into +-5 % of it. {esc(out['method'])}; {esc(out['prediction'])}. An axis "
                f"whose setpoint never moves while airborne has no windows ({DASH}).</p>"))
    return sec
