"""Report section: the EKF against the onboard estimate (and the truth), innovations, NIS bands."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from taqs.flightlog import Flight
from taqs.pipeline import ekf_verdict
from taqs.estimation import chi2_ppf
from taqs.replay import Comparison, compare_trajectories
from taqs.replay import STATE_COLUMNS, Trajectory
from taqs.report._html import Raw, Section, badge, figure, fmt, table
from taqs.report._inputs import ReportInputs, SensorConsistency
from taqs.report._plots import Series, band_plot, time_plot
from taqs.errors import TaqsError

__all__ = ["ANGLE_NAMES", "comparison_rows", "ekf_section", "nis_summary", "rate_loop_signal",
           "state_comparison"]

ANGLE_NAMES = ("phi_rad", "theta_rad", "psi_rad")
_UNITS = ("m", "m", "m", "m/s", "m/s", "m/s", "rad", "rad", "rad", "rad/s", "rad/s", "rad/s")
_DEG = 180.0 / np.pi


def state_comparison(test: Trajectory, ref: Trajectory,
                     window_s: tuple[float, float] | None = None) -> Comparison:
    """Per state channel errors of ``test`` against ``ref`` (test on ref's time base)."""
    return compare_trajectories(ref.t_s, ref.states, test.t_s, test.states, STATE_COLUMNS,
                                _UNITS, angle_channels=ANGLE_NAMES, window_s=window_s)


def display_name(name: str) -> str:
    """A channel's name in display units: ``phi_rad`` -> ``phi_deg``, ``p_rad_s`` -> ``p_deg_s``."""
    if name.endswith("_rad_s"):
        return name[: -len("_rad_s")] + "_deg_s"
    if name.endswith("_rad"):
        return name[: -len("_rad")] + "_deg"
    return name


def display_dict(comp: Comparison) -> dict[str, Any]:
    """``comp.as_dict()`` with angles and rates in degrees (the report's display unit), the
    channel names renamed to say so (``phi_deg``, ``p_deg_s``)."""
    d = comp.as_dict()
    out: dict[str, Any] = {}
    channels: dict[str, dict[str, Any]] = d["channels"]  # type: ignore[assignment]
    for name, ch in channels.items():
        if ch["unit"] in ("rad", "rad/s"):
            for k in ("rms", "max_abs", "p95_abs", "bias"):
                ch[k] = ch[k] * _DEG
            ch["unit"] = "deg" if ch["unit"] == "rad" else "deg/s"
        out[display_name(name)] = ch
    d["channels"] = out
    return d


def comparison_rows(d: dict[str, Any]) -> list[tuple[object, ...]]:
    """Table rows (channel, unit, RMS, p95, max, bias) of a :func:`display_dict`."""
    return [(name, ch["unit"], fmt(ch["rms"]), fmt(ch["p95_abs"]), fmt(ch["max_abs"]),
             fmt(ch["bias"]), ch["n"]) for name, ch in d["channels"].items()]


COMPARISON_HEADERS = ["channel", "unit", "RMS", "95th pct |e|", "max |e|", "bias", "samples"]


def nis_summary(s: SensorConsistency) -> dict[str, Any]:
    """NIS statistics of one sensor with its chi-square 95 % bounds."""
    nis = np.asarray(s.nis, dtype=float)
    nis = nis[np.isfinite(nis)]
    lo, hi = chi2_ppf(np.array([0.025, 0.975]), s.dof)
    n = nis.size
    out: dict[str, Any] = {"dof": s.dof, "updates": int(n), "rejected": int(s.rejected),
                           "bound95_low": float(lo), "bound95_high": float(hi)}
    if n:
        m_lo, m_hi = chi2_ppf(np.array([0.025, 0.975]), n * s.dof) / n
        out.update({"mean": float(nis.mean()), "fraction_inside_95": float(
            np.mean((nis >= lo) & (nis <= hi))), "mean_bound95_low": float(m_lo),
            "mean_bound95_high": float(m_hi), "fraction_above_95": float(np.mean(nis > hi))})
    else:
        out.update({"mean": None, "fraction_inside_95": None, "mean_bound95_low": None,
                    "mean_bound95_high": None, "fraction_above_95": None})
    return out


def _traj(flight: Flight, topic: str) -> Trajectory | None:
    df = flight.topics.get(topic)
    if df is None or not len(df):
        return None
    try:
        return Trajectory.from_frame(df, topic=topic)
    except (TaqsError, KeyError, ValueError):
        return None


def rate_loop_signal(est: Trajectory, flight: Any) -> tuple[Trajectory, str]:
    """``est`` with its body rates as PX4's rate loop saw them, for the comparison with an
    imported flight's ``/state_estimate`` rates from ``vehicle_angular_velocity``: the EKF's rates
    are the raw gyro less its bias, PX4's are low-passed at ``IMU_GYRO_CUTOFF`` (the
    ``taqs.flight`` ``px4_gyro_cutoff_hz``), so the EKF's go through the same causal
    second-order Butterworth at the IMU rate. Unchanged (with an empty note) for other logs,
    or when the cutoff is at or above 0.45 of the IMU rate."""
    md = (getattr(flight, "metadata", None) or {}).get("taqs.flight", {})
    if not str(md.get("px4_source_state_estimate", "")).endswith("vehicle_angular_velocity"):
        return est, ""  # before v1.10 the rates are the (driver-filtered) gyro's, as ours
    try:
        fc = float(md.get("px4_gyro_cutoff_hz", "nan"))
    except ValueError:
        fc = float("nan")
    t = np.asarray(est.t_s, float)
    if not np.isfinite(fc) or fc <= 0 or t.size < 10:
        return est, ""
    fs = 1.0 / float(np.median(np.diff(t)))
    if fc >= 0.45 * fs:
        return est, ""
    from scipy.signal import butter, lfilter

    b, a = butter(2, fc / (0.5 * fs))
    rates = np.asarray(est.body_rates_rad_s, float)
    x = np.where(np.isfinite(rates), rates, 0.0)
    filt = lfilter(b, a, x - x[0], axis=0) + x[0]
    out = dataclasses.replace(est, body_rates_rad_s=filt)
    return out, (f"the EKF's rates low-passed at {fc:g} Hz (IMU_GYRO_CUTOFF, 2nd-order "
                 "Butterworth) as PX4's rate loop input vehicle_angular_velocity is")


def ekf_section(inp: ReportInputs, summary: dict[str, Any]) -> Section:
    """The EKF estimate against the onboard one and the truth, innovations and NIS."""
    sec = Section("ekf", "Navigation (EKF)")
    out: dict[str, Any] = {"status": "ok"}
    summary["ekf"] = out
    if inp.ekf is None:
        reason = inp.stage_errors.get("ekf", "the EKF did not run")
        sec.status, sec.message = "missing", reason
        out.update({"status": "missing", "reason": reason})
        return sec
    est = inp.ekf.estimate
    health = getattr(inp.ekf.raw, "health", None)
    if health is not None:
        from taqs.report._sec_flight import health_banner

        out["health"] = health.to_dict()
        sec.add(health_banner(health))
        if health.verdict != "ok":
            sec.status = "partial"
            sec.message = f"EKF {health.summary()}"
            out["status"] = "partial"
    out["smoothed"] = inp.ekf.smoothed
    verdict = inp.ekf_verdict
    if verdict is None and inp.ekf.raw is not None:
        verdict = ekf_verdict(inp.ekf.raw)
    if verdict is not None:  # the pipeline's one verdict (the fleet table's ekf_consistent)
        out["verdict"] = verdict.as_dict()
    out["elapsed_s"] = inp.ekf.elapsed_s
    sec.add(Raw(f"<p>Estimate: <b>{'RTS-smoothed' if inp.ekf.smoothed else 'filtered'}</b>, "
                f"{est.t_s.size} samples over {fmt(est.duration_s)} s.</p>"))
    onboard = _traj(inp.flight, "/state_estimate")
    truth = _traj(inp.flight, "/ground_truth")
    _comparisons(sec, inp, est, onboard, truth, out)
    _estimate_plot(sec, est, onboard, truth)
    _consistency(sec, inp, out)
    return sec


def _comparisons(sec: Section, inp: ReportInputs, est: Trajectory, onboard: Trajectory | None,
                 truth: Trajectory | None, out: dict[str, Any]) -> None:
    """The estimate against the onboard estimate (rates through PX4's rate-loop filter) and
    the truth: tables and ``out["vs_onboard"]``, ``out["vs_ground_truth"]``."""
    for key, ref, title in (("vs_onboard", onboard, "Against the onboard estimate"),
                            ("vs_ground_truth", truth, "Against the ground truth")):
        if ref is None:
            out[key] = None
            continue
        test, note = (rate_loop_signal(est, inp.flight) if key == "vs_onboard"
                      else (est, ""))
        d = display_dict(state_comparison(test, ref))
        if note:
            d["rates_note"] = note
        out[key] = d
        sec.add(Raw(f"<h3>{title} ({'/state_estimate' if key == 'vs_onboard' else '/ground_truth'}"
                    ")</h3>"), table(COMPARISON_HEADERS, comparison_rows(d),
                                     numeric=(2, 3, 4, 5, 6)))
        if note:
            sec.add(Raw(f'<p class="msg">Body rates: {note}.</p>'))


def _estimate_plot(sec: Section, est: Trajectory, onboard: Trajectory | None,
                   truth: Trajectory | None) -> None:
    """Attitude, horizontal velocity and height of the estimate against the references."""
    panels = []
    for j, lab in enumerate(("phi (deg)", "theta (deg)", "psi (deg)")):
        ser = [Series(est.t_s, np.rad2deg(est.euler_rad[:, j]), "EKF")]
        if onboard is not None:
            ser.append(Series(onboard.t_s, np.rad2deg(onboard.euler_rad[:, j]), "onboard", ":"))
        if truth is not None:
            ser.append(Series(truth.t_s, np.rad2deg(truth.euler_rad[:, j]), "truth", "--",
                              alpha=0.8))
        panels.append((lab, ser))
    def column(tr: Trajectory, j: int) -> np.ndarray:
        return tr.velocity_m_s_W[:, j] if j < 2 else tr.position_m_W[:, 2]

    for j, lab in enumerate(("vx (m/s)", "vy (m/s)", "z (m)")):
        def col(tr: Trajectory, j: int = j) -> np.ndarray:
            return column(tr, j)

        ser = [Series(est.t_s, col(est), "EKF")]
        if onboard is not None:
            ser.append(Series(onboard.t_s, col(onboard), "onboard", ":"))
        if truth is not None:
            ser.append(Series(truth.t_s, col(truth), "truth", "--", alpha=0.8))
        panels.append((lab, ser))
    sec.add(Raw("<h3>Estimate</h3>"), figure(time_plot(panels, height_in=1.6),
                                             "EKF estimate against the onboard estimate and, "
                                             "where the log has it, the ground truth."))


def _consistency(sec: Section, inp: ReportInputs, out: dict[str, Any]) -> None:
    """The NIS table and plots and the innovations of each sensor (``out["sensors"]``)."""
    assert inp.ekf is not None
    sensors: dict[str, Any] = {}
    out["sensors"] = sensors
    rows, nis_panels, innov_panels = [], [], []
    for s in inp.ekf.sensors:
        ns = nis_summary(s)
        sensors[s.name] = ns
        inside = ns["fraction_inside_95"]
        rows.append((s.name, s.dof, ns["updates"], ns["rejected"], fmt(ns["mean"]),
                     f"[{fmt(ns['mean_bound95_low'])}, {fmt(ns['mean_bound95_high'])}]",
                     fmt(None if inside is None else 100 * inside),
                     badge(None if inside is None else inside >= 0.9)))
        if np.size(s.t_s):
            nis_panels.append((f"NIS {s.name}", np.asarray(s.t_s), np.asarray(s.nis),
                               ns["bound95_low"], ns["bound95_high"]))
            inn = np.asarray(s.innovation).reshape(np.size(s.t_s), -1)
            labels = s.labels or tuple(f"{s.name}[{k}]" for k in range(inn.shape[1]))
            unit = s.units[0] if s.units else ""
            innov_panels.append((f"{s.name} ({unit})", [Series(s.t_s, inn[:, k], labels[k], ".")
                                                        for k in range(inn.shape[1])]))
    if rows:
        sec.add(Raw("<h3>Consistency (NIS)</h3>"),
                table(["sensor", "dof", "updates", "rejected", "mean NIS", "95 % band of the mean",
                       "% inside 95 % band", "\u2265 90 % inside"], rows,
                      numeric=(1, 2, 3, 4, 6)))
        sec.add(figure(band_plot(nis_panels), "NIS of each update with its chi-square 95 % "
                       "bounds (dashed)."))
        sec.add(Raw("<h3>Innovations</h3>"),
                figure(time_plot(innov_panels, height_in=1.5),
                       "Innovation (measurement minus prediction) of each sensor update."))
    else:
        sec.status = "partial"
        sec.message = "the EKF reported no innovations"
        out["status"] = "partial"
