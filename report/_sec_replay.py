"""Report sections: replay against the recording, and the paper's claims table."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from taqs.pipeline import judge_claims
from taqs.replay import ClaimResult
from taqs.replay import param_value
from taqs.report._html import Raw, Section, badge, cards, esc, figure, fmt, table
from taqs.report._inputs import ReportInputs
from taqs.report._plots import Series, time_plot
from taqs.report._sec_ekf import COMPARISON_HEADERS, comparison_rows, display_dict, display_name
from taqs.report._sec_flight import best_trajectory

__all__ = ["claims_section", "replay_section"]


#: what-if table columns: claim id (or "roll_pitch": the one of the case's controller), header
_WHAT_IF_COLUMNS = (
    ("roll_pitch", "roll/pitch (deg)"),
    ("hover_attitude_tracking", "attitude \u00b11 deg"),
    ("hover_position", "hover \u00b10.2 m"),
    ("square_position", "square \u00b10.2 m"),
    ("takeoff_landing_height", "take-off/landing \u00b10.04 m"),
)


def _small(x: float) -> str:
    """A claim figure: '< 0.001' below a thousandth of its unit (a replay without noise)."""
    return "< 0.001" if math.isfinite(x) and abs(x) < 1e-3 else fmt(x)


def _verdict_badge(verdict: str | None) -> Raw:
    """The interval's verdict against the band: pass / fail / straddles / n/a."""
    if verdict == "pass":
        return badge(True)
    if verdict == "fail":
        return badge(False)
    if verdict == "straddles":
        return Raw('<span class="badge na">straddles</span>')
    return badge(None)


def _interval_text(iv: Any) -> str:
    """'median [lo, hi]' of a :class:`replay.ClaimInterval`."""
    return f"{_small(iv.median)} [{_small(iv.lo)}, {_small(iv.hi)}]"


#: a recording within this fraction of a band edge is too close to call (agreement statistic)
EDGE_FRACTION = 0.10


def _mc_note(suite: Any) -> str:
    cfg = getattr(suite, "mc_config", None)
    cases = getattr(suite, "monte_carlo", ())
    if cfg is None or not cases:
        return ""
    n = cases[0].n
    mf = [iv.model_form_log_sd for c in cases for iv in c.intervals.values()
          if getattr(iv, "model_form_log_sd", 0.0) > 0]
    widened = (f", widened by the model-form error the as-flown replay shows against the "
               f"recording on {cfg.model_form_segments} held-out segments (up to "
               f"{100 * max(mf):.0f} % in log)" if mf else "")
    return (f"{n} realisations per case (of the air as a Gauss-Markov process, of the flight "
            "computer's estimate error where the replay goes beyond the recording, its size per "
            "flight phase, and of each b_i from its identified std); median and "
            f"{round(cfg.interval * 100)} % prediction interval (log-normal) of the p95 figure"
            + widened + _window_note(cases[0]))


def _window_note(case: Any) -> str:
    """Where the realisations flew: the armed span (+/- 3 s), and on a long flight only its
    first ``MonteCarloConfig.max_replay_s`` seconds (the case's own note says so)."""
    w = getattr(case, "window_s", None)
    if not w or not all(np.isfinite(w)):
        return ""
    note = getattr(case, "window_note", "")
    return (f"; replayed over t = {w[0]:.1f} to {w[1]:.1f} s (the armed flight)"
            + (f": {note}" if note else ""))


def _claims_dict(claims: list[ClaimResult]) -> dict[str, dict[str, Any]]:
    return {c.claim.id: {"measured": c.measured, "max_abs": c.max_abs, "passed": c.passed,
                         "applicable": c.applicable} for c in claims}


def replay_section(inp: ReportInputs, summary: dict[str, Any]) -> Section:
    """The identified model flown by the paper's controller, against the recording."""
    sec = Section("replay", "Replay on the identified model")
    out: dict[str, Any] = {"status": "ok"}
    summary["replay"] = out
    suite = inp.replay
    if suite is None:
        reason = inp.stage_errors.get("replay", "replay did not run")
        sec.status, sec.message = "missing", reason
        out.update({"status": "missing", "reason": reason})
        return sec
    trims = _model_summary(suite, inp, out)
    if inp.replay_params_from is not None:  # never silently (fleet: a borrowed model)
        out["params_from"] = inp.replay_params_from
        sec.add(Raw(f'<p class="msg">The replay flies the parameters identified on '
                    f'{esc(inp.replay_params_from)}, this vehicle\'s identification flight: this '
                    "flight identifies no complete model of its own (its own identification is "
                    "in the Identification section).</p>"))
    _inputs_part(sec, suite, out)
    _model_part(sec, suite, out, trims)
    _closed_loop_part(sec, suite, out)
    _open_loop_part(sec, suite, out)
    _what_if_part(sec, suite, out)
    for part, msg in suite.errors.items():
        if part != "open_loop":
            sec.add(Raw(f'<p class="msg">{esc(part)}: {esc(msg)}</p>'))
    return sec




def _model_summary(suite: Any, inp: ReportInputs, out: dict[str, Any]) -> str:
    """The replayed model into ``out``; the trims as text."""
    m = suite.model
    v = m.vehicle
    out["controller"] = suite.controller
    out["gains_source"] = suite.gains_source
    out["gains"] = suite.gains.to_dict() if hasattr(suite.gains, "to_dict") else None
    out["model"] = {"b": {"b_phi": float(m.b[0]), "b_theta": float(m.b[1]),
                          "b_psi": float(m.b[2])},
                    "mass_kg": v.mass_kg, "ixx_kg_m2": v.ixx_kg_m2, "iyy_kg_m2": v.iyy_kg_m2,
                    "izz_kg_m2": v.izz_kg_m2, "motor_tau_s": v.motor_tau_s,
                    "motor_delay_s": m.delay_s, "sources": dict(m.sources)}
    out["errors"] = dict(suite.errors)
    d_vals = [param_value(inp.params, k) for k in ("d_phi", "d_theta", "d_psi")]
    trims = " / ".join(fmt(x) for x in d_vals) if any(x is not None for x in d_vals) else "0"
    out["model"]["trim_rad_s2"] = {"d_phi": d_vals[0], "d_theta": d_vals[1], "d_psi": d_vals[2]}
    out["model"]["rotor_radius_m"] = v.rotor_radius_m
    return trims


def _inputs_part(sec: Section, suite: Any, out: dict[str, Any]) -> None:
    """What the replay flew in: the air, the estimate error, the Monte Carlo."""
    dist = getattr(suite, "disturbance", None)
    out["disturbance"] = None if dist is None else {
        "injected": True, "smooth_s": dist.smooth_s,
        "rms_rad_s2": {"x": float(dist.rms_rad_s2[0]), "y": float(dist.rms_rad_s2[1]),
                       "z": float(dist.rms_rad_s2[2])}}
    proc = getattr(suite, "process", None)
    if proc is not None and out["disturbance"] is not None:
        out["disturbance"]["process"] = proc.to_dict()
        if dist is not None and dist.rms_m_s2 is not None:
            out["disturbance"]["force_rms_m_s2"] = {a: float(x) for a, x in
                                                    zip("xyz", dist.rms_m_s2)}
    fbk = getattr(suite, "feedback", None)
    out["feedback"] = None if fbk is None else fbk.summary()
    air = ("the recorded equivalent disturbance injected (what the identified model does not "
           "explain of the recorded angular accelerations and specific forces: RMS "
           + " / ".join(fmt(float(v)) for v in dist.rms_rad_s2) + " rad/s\u00b2 about x, y, z)"
           if dist is not None else "in still air (no disturbance injected)")
    if fbk is not None:
        ch = fbk.summary()["channels"]
        feed = ("the flight computer's recorded estimate error added to the state the "
                f"controller sees ({fbk.source} minus our smoothed EKF: roll/pitch "
                f"{fmt(ch['phi_deg']['mean'])}\u00b1{fmt(ch['phi_deg']['std'])} / "
                f"{fmt(ch['theta_deg']['mean'])}\u00b1{fmt(ch['theta_deg']['std'])} deg, "
                "plus the gyro's white noise "
                + " / ".join(fmt(float(np.degrees(v))) for v in fbk.rate_white_rad_s)
                + " deg/s)")
    else:
        feed = "perfect state feedback (" + suite.errors.get(
            "feedback", "no onboard estimate error in the loop") + ")"
    sec.add(Raw(f"<p>The paper's controller (<b>{esc('PD + compensator' if suite.controller == 'robust' else 'PD')}"
                f"</b>, as flown; gains from {esc(suite.gains_source)}) flies the simulator's "
                "6-DOF plant configured from the identified parameters, from the recorded "
                f"initial state, on the recorded /setpoint, with {esc(air)}; {esc(feed)}.</p>"))
    mcs = getattr(suite, "monte_carlo", ())
    out["monte_carlo"] = [c.as_dict() for c in mcs]
    if mcs:
        sec.add(Raw(f"<p><b>Monte Carlo.</b> {esc(_mc_note(suite))}; the air's process per "
                    "axis (torque: sigma / correlation time) "
                    + esc(", ".join(f"{a} {fmt(m.sigma)} rad/s\u00b2 / {fmt(m.tau_s)} s"
                                    for a, m in zip("xyz", proc.torque)) if proc else "")
                    + ".</p>"))


def _model_part(sec: Section, suite: Any, out: dict[str, Any], trims: str) -> None:
    """The normalised-units note (PX4) and the model table."""
    m = suite.model
    v = m.vehicle
    norm = getattr(suite, "normalised", None)
    out["normalised"] = None if norm is None else norm.to_dict()
    per, mass_label = "N", "mass (kg)"
    if norm is not None:
        per, mass_label = "unit", "virtual mass (units per m/s\u00b2)"
        bn = norm.b_normalised
        sec.add(Raw(
            "<p><b>Normalised units (PX4 log).</b> This flight's /control holds PX4's normalised "
            "torque and thrust setpoints, so the replay runs in rotor-command units: one unit is "
            "one full motor command (each rotor 0..1, the mixer's limits), with the log's rotor "
            "geometry and PX4's own allocation carrying the identified model over (b per "
            "normalised unit " + " / ".join(fmt(float(x), 4) for x in bn) + " rad/s\u00b2 "
            "become " + " / ".join(fmt(float(x), 4) for x in norm.b_replay) + " per unit of "
            "the geometry's u; u scale " + " / ".join(fmt(float(x), 3) for x in norm.u_scale)
            + "). The paper's PD gains are rescaled by b<sup>N</sup> (paper) / b (identified) "
            "= " + " / ".join(fmt(float(x), 3) for x in norm.gain_scale) + ", which keeps the "
            "paper's attitude poles on this vehicle. PX4, not the paper's controller, flew "
            "this flight: the closed loop <i>predicts</i> how the paper's controller would fly "
            "this vehicle on the recorded references (PX4's velocity-only stretches integrated "
            "into position references), and its difference from the recording is PX4's "
            "flying against the paper's, not a model error. The <b>open loop</b> (the recorded "
            "torque setpoints through the model) is the model check of identification and the "
            "meaningful comparison with the recording.</p>"))
    sec.add(table(["model quantity", "value", "from"],
                  [(f"b_phi (rad/s\u00b2/{per})", fmt(float(m.b[0]), 4), m.sources.get("ixx_kg_m2")),
                   (f"b_theta (rad/s\u00b2/{per})", fmt(float(m.b[1]), 4), m.sources.get("iyy_kg_m2")),
                   (f"b_psi (rad/s\u00b2/{per})", fmt(float(m.b[2]), 4), m.sources.get("izz_kg_m2")),
                   (mass_label, fmt(v.mass_kg, 4), m.sources.get("mass_kg")),
                   ("motor time constant (s)", fmt(v.motor_tau_s), m.sources.get("motor_tau_s")),
                   ("motor delay (s)", fmt(m.delay_s), m.sources.get("motor_delay_s")),
                   ("trim d_phi / d_theta / d_psi (rad/s\u00b2)", trims, m.sources.get("trim")),
                   ("ground effect: rotor radius R = 4 sqrt(kappa) (m)", fmt(v.rotor_radius_m),
                    m.sources.get("ground_effect")),
                   (f"drag xy / z ({per} s/m)", f"{fmt(v.drag_xy_n_s_m)} / {fmt(v.drag_z_n_s_m)}",
                    m.sources.get("drag_xy_n_s_m"))], numeric=(1,)))


def _closed_loop_part(sec: Section, suite: Any, out: dict[str, Any]) -> None:
    cl = suite.closed_loop
    if cl is None:
        sec.status = "partial"
        sec.message = f"closed loop: {suite.errors.get('closed_loop', 'did not run')}"
        out["closed_loop"] = None
    else:
        d = display_dict(cl.comparison)
        out["closed_loop"] = {"success": cl.success, "message": cl.message,
                              "elapsed_s": cl.elapsed_s, "realtime_factor": cl.realtime_factor,
                              "comparison": d, "claims": _claims_dict(cl.claims)}
        sec.add(Raw(f"<h3>Closed loop</h3><p>{badge(cl.success, 'complete' if cl.success else 'diverged')} "
                    f"{esc(cl.message)}; {fmt(cl.realtime_factor)}x real time.</p>"),
                table(COMPARISON_HEADERS, comparison_rows(d), numeric=(2, 3, 4, 5, 6)))
        rec, tr = suite.recorded, cl.trajectory
        refs = cl.references
        panels = []
        for j, c in enumerate("xyz"):
            panels.append((f"{c} (m)", [Series(rec.t_s, rec.position_m_W[:, j], "recorded"),
                                        Series(tr.t_s, tr.position_m_W[:, j], "replay", "-"),
                                        Series(refs.t_s, refs.position_m_W[:, j], "setpoint",
                                               "k--", alpha=0.6)]))
        for j, c in enumerate(("phi", "theta", "psi")):
            panels.append((f"{c} (deg)", [Series(rec.t_s, np.rad2deg(rec.euler_rad[:, j]),
                                                 "recorded"),
                                          Series(tr.t_s, np.rad2deg(tr.euler_rad[:, j]),
                                                 "replay")]))
        sec.add(figure(time_plot(panels, height_in=1.5),
                       f"Replayed against recorded trajectory (recorded = {rec.label or 'EKF estimate'}); "
                       "setpoint = the references the replay flew."))


def _open_loop_part(sec: Section, suite: Any, out: dict[str, Any]) -> None:
    norm = getattr(suite, "normalised", None)
    ol = suite.open_loop
    out["open_loop"] = None if ol is None else {
        "success": ol.success, "message": ol.message, "horizon_s": ol.horizon_s,
        "windows": ol.n_windows, "elapsed_s": ol.elapsed_s,
        "comparison": display_dict(ol.comparison) if ol.success else None,
        "vaf_percent": {display_name(k): v for k, v in ol.vaf_percent.items()}}
    if ol is not None:
        what = ("torque and thrust setpoints through PX4's allocation and the model"
                if norm is not None else "thrusts through the model")
        sec.add(Raw(f"<h3>Open loop</h3><p>{esc(ol.message)}: the recorded /control {what}, "
                    "body rates against the recording (plots in "
                    "<a href=\"#identification\">Identification</a>).</p>"))
        if ol.success:
            dd = display_dict(ol.comparison)
            sec.add(table(COMPARISON_HEADERS + ["VAF (%)"],
                          [(*r, fmt(v)) for r, v in
                           zip(comparison_rows(dd), ol.vaf_percent.values())],
                          numeric=(2, 3, 4, 5, 6, 7)))
    elif "open_loop" in suite.errors:
        sec.add(Raw(f'<h3>Open loop</h3><p class="msg">{esc(suite.errors["open_loop"])}</p>'))


def _what_if_part(sec: Section, suite: Any, out: dict[str, Any]) -> None:
    if suite.what_if:
        results = [w.result for w in suite.what_if if w.result is not None]
        applicable = {c.claim.id for r in results for c in r.claims if c.applicable}
        cols = [(key, label) for key, label in _WHAT_IF_COLUMNS
                if (key == "roll_pitch" and applicable & {"hover_roll_pitch_robust",
                                                          "hover_roll_pitch_pd"})
                or key in applicable]
        rows, wi = [], []
        for w in suite.what_if:
            r = w.result
            entry: dict[str, Any] = {"name": w.name, "description": w.description,
                                     "success": None if r is None else r.success,
                                     "message": w.message}
            name_cell = Raw(f"<b>{esc(w.name)}</b><br><small>{esc(w.description)}</small>")
            if r is not None:
                entry["claims"] = _claims_dict(r.claims)
                dd = display_dict(r.comparison)["channels"]
                entry["rms_vs_recording"] = {k: dd[k]["rms"] for k in
                                             ("x_m", "y_m", "z_m", "phi_deg", "theta_deg")}
                by_id = {c.claim.id: c for c in r.claims}
                mcase = suite.mc_case("as_flown" if w.name == suite.controller else w.name) \
                    if hasattr(suite, "mc_case") else None
                if mcase is not None:
                    entry["monte_carlo"] = {k: v.as_dict() for k, v in mcase.intervals.items()}
                cells = []
                for key, _ in cols:
                    if key == "roll_pitch":  # judged against the band of this case's controller
                        key = "hover_roll_pitch_pd" if w.name == "pd" else \
                            "hover_roll_pitch_robust"
                    c = by_id[key]
                    iv = mcase.intervals.get(key) if mcase is not None else None
                    if not c.applicable:
                        cells.append("\u2013")
                    elif iv is not None and iv.n:
                        cells.append(Raw(f"{esc(_interval_text(iv))} "
                                         f"{_verdict_badge(iv.verdict if c.passed is not None else None)}"))
                    else:
                        cells.append(Raw(f"{esc(_small(c.measured))} {badge(c.passed)}"))
                rows.append((name_cell, badge(r.success, "ok" if r.success else "diverged"),
                             *cells))
            else:
                rows.append((name_cell, badge(False, "not run"), *["\u2013"] * len(cols)))
            wi.append(entry)
        out["what_if"] = wi
        out["rho"] = suite.rho
        mc_txt = (" Cases with Monte Carlo replays show the median and the interval "
                  f"[lo, hi] ({esc(_mc_note(suite))}); the badge judges the whole interval "
                  "against the band (straddles: the band edge is inside it)."
                  if getattr(suite, "monte_carlo", ()) else "")
        sec.add(Raw("<h3>What if</h3><p>The paper's figures predicted for each case: 95th "
                    "percentile of the error over the claim's window, against the paper's "
                    "band (roll/pitch: \u00b10.6 deg with the compensator, \u00b12 deg for PD "
                    f"alone).{mc_txt}</p>"),
                table(["case", "replay", *[label for _, label in cols]], rows,
                      numeric=tuple(range(2, 2 + len(cols)))))
    else:
        out["what_if"] = []


def _headline(summary: dict[str, Any], claims: dict[str, Any]) -> list[tuple[str, str]]:
    """The report's answer in a few figures, read from the other sections' summaries."""
    items = [("claims pass on the recording", f"{claims['passed']} / {claims['judged']}")]
    if claims.get("replay_judged") is not None:
        items.append(("claims pass in the replay",
                      f"{claims['replay_passed']} / {claims['replay_judged']}"))
    cl = (summary.get("replay") or {}).get("closed_loop") or {}
    ch = (cl.get("comparison") or {}).get("channels") or {}
    if ch:
        xy = float(np.hypot(ch["x_m"]["rms"], ch["y_m"]["rms"]))
        items.append(("replay vs recording, horizontal RMS", f"{fmt(xy)} m"))
        items.append(("replay vs recording, height RMS", f"{fmt(ch['z_m']['rms'])} m"))
        items.append(("replay vs recording, roll/pitch RMS",
                      f"{fmt(ch['phi_deg']['rms'])} / {fmt(ch['theta_deg']['rms'])} deg"))
    mc = (summary.get("identification") or {}).get("model_check") or {}
    if mc.get("vaf_percent"):
        v = mc["vaf_percent"]
        items.append(("model check VAF p / q / r",
                      " / ".join(fmt(v[k], 2) for k in ("p_deg_s", "q_deg_s", "r_deg_s")) + " %"))
    verdict = (summary.get("ekf") or {}).get("verdict") or {}
    sensors = verdict.get("sensors") or {}
    if sensors:  # the pipeline's verdict: the real sensors the EKF fused (pipeline.ekf)
        need = verdict.get("fraction_required", 0.9)
        ok = sum(1 for s in sensors.values() if (s.get("inside_95") or 0) >= need)
        items.append((f"EKF sensors with NIS {100 * need:.0f} % inside", f"{ok} / {len(sensors)}"))
    return items


def claims_section(inp: ReportInputs, summary: dict[str, Any]) -> Section:
    """The paper's figures on this flight: measured on the recording, predicted by replay."""
    sec = Section("claims", "The paper's claims")
    out: dict[str, Any] = {"status": "ok", "statistic": "p95_abs",
                           "definition": "95th percentile of |error| over the claim's window; "
                                         "pass when inside the paper's band"}
    summary["claims"] = out
    claims = inp.claims if inp.claims is not None else \
        judge_claims(inp.flight, best_trajectory(inp), inp.replay)
    if claims.status != "ok":
        reason = claims.reason or "nothing to measure"
        out.update({"status": "missing", "reason": reason, "items": []})
        sec.status, sec.message = "missing", reason
        return sec
    rec = list(claims.recorded)
    out["trajectory_source"] = claims.trajectory_source
    pred = dict(claims.predicted)
    mcase = inp.replay.mc_case("as_flown") if inp.replay is not None and \
        hasattr(inp.replay, "mc_case") else None
    ivs = mcase.intervals if mcase is not None else {}
    items, rows = [], []
    rpass: list[bool] = []
    agree = {"compared": 0, "agree": 0, "near_edge": 0}
    for c in rec:
        d = c.as_dict()
        p = pred.get(c.claim.id)
        iv = ivs.get(c.claim.id)
        d["replay_point_measured"] = p.measured if p is not None else None
        d["replay_point_passed"] = p.passed if p is not None else None
        if iv is not None and iv.n and p is not None and p.passed is not None:
            # the prediction is the Monte Carlo's: its median, and the interval's verdict
            d["replay_measured"] = iv.median
            d["replay_interval"] = [iv.lo, iv.hi]
            d["replay_verdict"] = iv.verdict
            d["replay_passed"] = iv.passed
            d["recording_inside_interval"] = iv.contains(c.measured)
            cell = _interval_text(iv)
            vb = _verdict_badge(iv.verdict)
        else:
            d["replay_measured"] = p.measured if p is not None else None
            d["replay_passed"] = p.passed if p is not None else None
            cell = _small(p.measured) if p is not None and p.applicable else "\u2013"
            vb = badge(p.passed) if p is not None else badge(None)
        if d["replay_passed"] is not None:
            rpass.append(bool(d["replay_passed"]))
        if c.passed is not None and d["replay_passed"] is not None:
            near = abs(c.measured - c.claim.band) <= EDGE_FRACTION * c.claim.band
            d["recording_near_band_edge"] = bool(near)
            if near:
                agree["near_edge"] += 1
            else:
                agree["compared"] += 1
                agree["agree"] += int(bool(d["replay_passed"]) == bool(c.passed))
        items.append(d)
        rows.append((c.claim.text, f"\u00b1{fmt(c.claim.band)}\u00a0{c.claim.unit}",
                     fmt(c.measured) if c.applicable else "\u2013",
                     fmt(c.max_abs) if c.applicable else "\u2013",
                     f"{fmt(c.t_start_s)}\u2013{fmt(c.t_end_s)}\u00a0s" if c.applicable else "\u2013",
                     badge(c.passed), cell, vb, c.note))
    doc = claims.as_dict()
    out["items"] = items
    for key in ("passed", "judged"):  # the pipeline's judgement of the recording
        out[key] = doc[key]
    # the replay's: the Monte Carlo median where it ran (the report), else the single replay
    # (the pipeline's Claims, as claims.json and the fleet table have it)
    out["replay_passed"] = sum(rpass) if pred else None
    out["replay_judged"] = len(rpass) if pred else None
    out["replay_statistic"] = ("Monte Carlo median" if ivs else "single replay")
    out["agreement"] = dict(agree, edge_fraction=EDGE_FRACTION)
    sec.add(cards(_headline(summary, out)))
    sec.add(Raw(f"<p>Measured on <b>{esc(claims.trajectory_source or '')}</b> against "
                "/setpoint (attitude against the /control attitude setpoint). Figure: the 95th percentile of the absolute "
                f"error over the claim's window. {out['passed']} of {out['judged']} judged "
                "claims pass.</p>"))
    if ivs:
        sec.add(Raw(f"<p>Replay: {esc(_mc_note(inp.replay))}; the badge judges the whole "
                    "interval against the band. Claims pass in the replay when the median "
                    "does.</p>"))
    sec.add(table(["claim", "paper", "measured (p95)", "max", "window", "recording",
                   "replay (p95, median [90 %])" if ivs else "replay (p95)", "replay",
                   "note"], rows, numeric=(2, 3, 6)))
    return sec
