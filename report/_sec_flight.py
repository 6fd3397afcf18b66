"""Report sections: the log, the flight (path, height, attitude against setpoints), data quality."""

from __future__ import annotations

import datetime as _dt
from typing import Any

import numpy as np

from taqs.flightlog import Flight
from taqs.flightlog import flight_record
from taqs.pipeline import choose_state_source, ekf_observes_position, state_trajectory
from taqs.replay import References, Trajectory
from taqs.report._html import Raw, Section, badge, cards, esc, figure, fmt, kv_table, table
from taqs.report._inputs import ReportInputs
from taqs.report._plots import Series, time_plot, xy_plot
from taqs.errors import TaqsError

__all__ = [
    "AIRBORNE_MARGIN_M",
    "best_trajectory",
    "ekf_health",
    "ekf_observes_position",
    "flight_figures",
    "flight_section",
    "health_banner",
    "log_summary",
    "quality_section",
]

#: height above the resting sonar height (0.11 m) taken as airborne
AIRBORNE_MARGIN_M = 0.05
REST_HEIGHT_M = 0.11


def _topics(flight: Flight) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for name, df in sorted(getattr(flight, "topics", {}).items()):
        t = df.index.to_numpy(float) if len(df) else np.empty(0)
        span = float(t[-1] - t[0]) if t.size > 1 else 0.0
        out[name] = {"type": getattr(flight, "types", {}).get(name), "count": len(df),
                     "t_start_s": float(t[0]) if t.size else None,
                     "t_end_s": float(t[-1]) if t.size else None,
                     "rate_hz": (t.size - 1) / span if span > 0 else None}
    return out


def _time_base(flight: Any) -> str:
    """``utc`` or ``boot``: what ``t0_ns`` counts from (``taqs.flight`` ``time_base``, as the
    ULog importer writes it; a log without it is taken as UTC, as the profile's are)."""
    tb = str((getattr(flight, "metadata", None) or {}).get("taqs.flight", {})
             .get("time_base", "utc"))
    return "boot" if tb.startswith("boot") else "utc"


def log_summary(inp: ReportInputs) -> dict[str, Any]:
    """The ``log`` object of the summary (``t0_utc`` only when the log is timed in UTC; a log
    timed from the flight computer's boot gets ``t0_since_boot_s`` instead)."""
    f = inp.flight
    t0 = getattr(f, "t0_ns", None)
    boot = _time_base(f) == "boot"
    utc = (_dt.datetime.fromtimestamp(t0 / 1e9, tz=_dt.UTC).isoformat()
           if t0 and not boot else None)
    return {"path": inp.log.path or getattr(f, "source", None), "sha256": inp.log.sha256,
            "size_bytes": inp.log.size_bytes, "encoding": getattr(f, "encoding", None),
            "t0_ns": t0, "t0_utc": utc,
            "t0_since_boot_s": (t0 / 1e9 if t0 is not None else None) if boot else None,
            "metadata": {k: dict(v) for k, v in getattr(f, "metadata", {}).items()},
            "topics": _topics(f)}


def best_trajectory(inp: ReportInputs) -> Trajectory | None:
    """The flight's states by the pipeline's one rule (:func:`pipeline.choose_state_source`):
    ``inp.trajectory`` when the pipeline gave it, else the same rule on what ``inp`` holds."""
    if inp.trajectory is not None:
        return inp.trajectory
    est = inp.ekf.raw if inp.ekf is not None else None
    try:
        src = choose_state_source(inp.flight, estimation=est, ekf_ran=est is not None)
        if src.kind == "ekf" and est is None and inp.ekf is not None:
            return inp.ekf.estimate
        return state_trajectory(inp.flight, src, est)
    except (TaqsError, KeyError, ValueError):  # malformed: the quality section reports it
        return inp.ekf.estimate if inp.ekf is not None else None


def _traj(flight: Flight, topic: str) -> Trajectory | None:
    df = flight.topics.get(topic)
    if df is None or not len(df):
        return None
    try:
        return Trajectory.from_frame(df, topic=topic, label=topic)
    except (TaqsError, KeyError, ValueError):
        return None


def _refs(flight: Flight) -> References | None:
    try:
        return References.from_flight(flight)
    except (TaqsError, KeyError, ValueError):
        return None


def flight_section(inp: ReportInputs, summary: dict[str, Any]) -> Section:
    """Path, height and attitude against the setpoints; headline figures."""
    sec = Section("flight", "The flight")
    f = inp.flight
    rec = flight_record(f)
    case, ctrl = rec.case, rec.controller
    traj = best_trajectory(inp)
    refs = _refs(f)
    out: dict[str, Any] = {"status": "ok", "case": case, "controller": ctrl,
                           "state_source": traj.label if traj is not None else None}
    summary["flight"] = out
    log = summary["log"]
    sec.add(kv_table([("log", log["path"] or "\u2013"), ("sha256", log["sha256"] or "\u2013"),
                      ("encoding", log["encoding"] or "\u2013"),
                      (("start (time since boot)", f"{fmt(log['t0_since_boot_s'])} s")
                       if log.get("t0_since_boot_s") is not None
                       else ("start (UTC)", log["t0_utc"] or "\u2013")),
                      ("case / controller", f"{case or 'unknown'} / {ctrl or 'unknown'}")]))
    if traj is None or traj.t_s.size < 2:
        sec.status = "missing"
        sec.message = ("no state in the log (/state_estimate, /ground_truth) and no EKF "
                       "estimate: nothing to plot")
        out["status"] = "missing"
        out["reason"] = sec.message
        _topics_table(sec, log)
        return sec
    health = ekf_health(inp)
    if health is not None:
        sec.add(health_banner(health))
        out["ekf_health"] = health.verdict
    fig = flight_figures(inp, traj, health)
    out.update(fig)
    sec.add(cards([("duration", f"{fmt(out['duration_s'])} s"),
                   ("airborne", f"{fmt(out['airborne_s'])} s"),
                   ("max height", f"{fmt(out['max_height_m'])} m"),
                   ("path length", "unobservable" if out["horizontal_unobservable"]
                    else f"{fmt(out['path_length_m'])} m"),
                   ("max horizontal speed", "unobservable" if out["horizontal_unobservable"]
                    else f"{fmt(out['max_horizontal_speed_m_s'])} m/s"),
                   ("max tilt", f"{fmt(out['max_tilt_deg'])} deg")]))
    sec.add(Raw(f'<p class="msg">Height from {esc(out["height_source"])}; airborne from '
                f'{esc(out["airborne_rule"])}.</p>'))
    _position_plots(sec, inp, traj, refs, out["height_source"])
    _attitude_plot(sec, traj, refs)
    _commands_plot(sec, f)
    _topics_table(sec, log)
    return sec


def _position_plots(sec: Section, inp: ReportInputs, traj: Trajectory, refs: Any,
                    height_source: str) -> None:
    """The path from above and the height and position against the setpoint."""
    f = inp.flight
    t = traj.t_s
    z = traj.position_m_W[:, 2]
    onboard = _traj(f, "/state_estimate") if traj.label != "/state_estimate" else None
    truth = _traj(f, "/ground_truth") if traj.label != "/ground_truth" else None
    others = [(o, st) for o, st in ((onboard, ":"), (truth, "--")) if o is not None]
    xy = [Series(traj.position_m_W[:, 0], traj.position_m_W[:, 1], traj.label or "estimate")]
    xy += [Series(o.position_m_W[:, 0], o.position_m_W[:, 1], o.label, st) for o, st in others]
    if refs is not None:
        xy.append(Series(refs.position_m_W[:, 0], refs.position_m_W[:, 1], "setpoint", "k--",
                         alpha=0.7))
    sec.add(Raw("<h3>Path</h3>"), figure(xy_plot(xy, xlabel="x (m, W)", ylabel="y (m, W)"),
                                         "Path seen from above (W frame, x = initial heading)."))
    hz = [Series(t, z, traj.label or "estimate")]
    if inp.ekf is not None and height_source.startswith("the EKF") and \
            traj is not inp.ekf.estimate:
        e = inp.ekf.estimate
        hz.append(Series(e.t_s, e.position_m_W[:, 2], "EKF fused height", "-."))
    hz += [Series(o.t_s, o.position_m_W[:, 2], o.label, st) for o, st in others]
    if refs is not None:
        hz.append(Series(refs.t_s, refs.position_m_W[:, 2], "z_d", "k--", alpha=0.8))
    son = f.topics.get("/sonar")
    if son is not None and len(son) and "range_m" in son.columns:
        hz.append(Series(son.index.to_numpy(float), son["range_m"].to_numpy(float), "sonar range",
                         ".", color="tab:gray", alpha=0.35, autoscale=False))
    panels = [("height z (m)", hz)]
    if refs is not None:
        for j, c in enumerate("xy"):
            panels.append((f"{c} (m)", [Series(t, traj.position_m_W[:, j], traj.label),
                                       Series(refs.t_s, refs.position_m_W[:, j], f"{c}_d", "k--")]))
    sec.add(Raw("<h3>Height and position against the setpoint</h3>"),
            figure(time_plot(panels), "Position in W against /setpoint; sonar raw range "
                   "(along body -z) in grey."))


def _attitude_plot(sec: Section, traj: Trajectory, refs: Any) -> None:
    """The attitude against the attitude setpoint of ``/control``."""
    t = traj.t_s
    att = []
    names = [("roll phi", 0), ("pitch theta", 1), ("yaw psi", 2)]
    for lab, j in names:
        ser = [Series(t, np.rad2deg(traj.euler_rad[:, j]), traj.label or "estimate")]
        if refs is not None and refs.t_control_s.size:
            ser.append(Series(refs.t_control_s, np.rad2deg(refs.attitude_setpoint_rad[:, j]),
                              "setpoint (/control)", "k--", alpha=0.8))
        att.append((f"{lab} (deg)", ser))
    sec.add(Raw("<h3>Attitude against the attitude setpoint</h3>"),
            figure(time_plot(att), "ZYX Euler angles against the setpoint the position loop "
                   "commanded (/control attitude_setpoint)."))


def _commands_plot(sec: Section, f: Any) -> None:
    """The commanded rotor thrusts and u1..u3 (``/control``)."""
    ctl = f.topics.get("/control")
    if ctl is not None and len(ctl) and "thrust1_n" in ctl.columns:
        tc = ctl.index.to_numpy(float)
        thr = [Series(tc, ctl[f"thrust{i}_n"].to_numpy(float), f"f{i}") for i in range(1, 5)]
        us = [Series(tc, ctl[f"u{i}_n"].to_numpy(float), f"u{i}") for i in range(1, 4)
              if f"u{i}_n" in ctl.columns]
        sec.add(Raw("<h3>Commands</h3>"),
                figure(time_plot([("rotor thrust (N)", thr), ("u1..u3 (N)", us)]),
                       "Commanded rotor thrusts and the roll, pitch and yaw inputs (/control)."))


def ekf_health(inp: ReportInputs) -> Any:
    """The EKF run's :class:`estimation._health.EkfHealth`, or None when the EKF did not run
    (or its result does not carry one)."""
    if inp.ekf is None:
        return None
    return getattr(inp.ekf.raw, "health", None)


def health_banner(health: Any) -> Raw:
    """The EKF health as a banner: ``ok`` / ``degraded`` (the unobservable states and their
    spans) / ``diverged`` (why)."""
    verdict = str(health.verdict)
    cls = {"ok": "pass", "degraded": "na", "diverged": "fail"}.get(verdict, "na")
    detail = health.summary().partition(": ")[2]
    text = {"ok": "every state observed", "degraded": "some states are not observed: their "
            "numbers are not measurements", "diverged": "the estimate is not usable"}.get(
        verdict, "")
    return Raw(f'<p class="banner"><span class="badge {cls}">EKF {esc(verdict)}</span> '
               f'{esc(text)}{(": " + esc(detail)) if detail else ""}</p>')


def _px4_import(flight: Any) -> bool:
    md = getattr(flight, "metadata", None) or {}
    return md.get("taqs.flight", {}).get("source") == "px4_ulog"


#: an imported flight's airborne height margin above its resting height (m): the barometer's
#: noise and ground effect (a few decimetres)
PX4_AIRBORNE_MARGIN_M = 0.5
#: an imported flight is airborne where armed with at least this fraction of the collective
#: thrust it flies on (the median normalised thrust above 0.15 while armed)
THRUST_AIRBORNE_FRACTION = 0.7


def _thrust_airborne(flight: Any, t: np.ndarray) -> np.ndarray | None:
    """Where an imported (normalised-thrust) flight holds its weight on the rotors: armed, with
    the collective thrust ``u4`` at least ``THRUST_AIRBORNE_FRACTION`` of its in-flight level.
    None without ``/control``."""
    ctl = flight.topics.get("/control")
    if ctl is None or not len(ctl) or "u4_n" not in ctl.columns or "armed" not in ctl.columns:
        return None
    tc = ctl.index.to_numpy(float)
    u4 = ctl["u4_n"].to_numpy(float)
    armed = ctl["armed"].to_numpy(bool)
    spun = armed & np.isfinite(u4) & (u4 > 0.15)
    if not spun.any():
        return np.zeros(t.size, bool)
    level = float(np.median(u4[spun]))
    holds = armed & np.isfinite(u4) & (u4 >= THRUST_AIRBORNE_FRACTION * level)
    j = np.clip(np.searchsorted(tc, t, side="right") - 1, 0, tc.size - 1)
    return holds[j] & (t >= tc[0]) & (t <= tc[-1] + 0.5)


def flight_figures(inp: ReportInputs, traj: Trajectory, health: Any) -> dict[str, Any]:
    """The flight's headline figures.

    Height from the EKF's fused height when it ran and observed the height (its health), else
    from ``traj``. Airborne: above the resting height (the profile's 0.11 m sonar height plus
    ``AIRBORNE_MARGIN_M``; an imported flight's first-second height plus
    ``PX4_AIRBORNE_MARGIN_M``), or, for an imported flight, holding its weight on the rotors
    (``_thrust_airborne``: a hop close to the ground moves a barometer by less than its noise).
    Path length and horizontal speed are None-flagged as unobservable when neither source
    observes the horizontal states.
    """
    f = inp.flight
    t = traj.t_s
    unobs = set(getattr(health, "unobservable", set()) or set()) if health is not None else set()
    fused = inp.ekf.estimate if inp.ekf is not None and health is not None and \
        health.verdict != "diverged" else None
    h_src, h_traj = traj.label or "estimate", traj
    if fused is not None and "height" not in unobs:
        h_src, h_traj = f"the EKF's fused height ({fused.label})", fused
    th = h_traj.t_s
    z = h_traj.position_m_W[:, 2]
    px4 = _px4_import(f)
    if px4:
        rest = th <= th[0] + 1.0
        z_rest = float(np.nanmedian(z[rest])) if np.isfinite(z[rest]).any() else 0.0
        air_h = z > z_rest + PX4_AIRBORNE_MARGIN_M
        rule = (f"the height above the first second's by {PX4_AIRBORNE_MARGIN_M} m, or armed "
                f"with >= {THRUST_AIRBORNE_FRACTION:.0%} of the in-flight collective thrust")
    else:
        air_h = z > REST_HEIGHT_M + AIRBORNE_MARGIN_M
        rule = f"the height above {REST_HEIGHT_M + AIRBORNE_MARGIN_M:.2f} m"
    air = air_h
    dth = np.diff(th, prepend=th[0])
    if px4:
        thrust = _thrust_airborne(f, th)
        if thrust is not None:
            air = air_h | thrust
    horiz_src = traj
    if fused is not None and "horizontal position" not in unobs:
        horiz_src = fused
    steps = np.linalg.norm(np.diff(horiz_src.position_m_W[:, :2], axis=0), axis=1)
    speed_h = np.linalg.norm(horiz_src.velocity_m_s_W[:, :2], axis=1)
    h_unobs = not np.isfinite(speed_h).any() or (horiz_src is fused and
                                                 "horizontal position" in unobs)
    if horiz_src is traj and fused is not None and "horizontal position" in unobs and \
            traj.label and traj.label.startswith("EKF"):
        h_unobs = True
    tilt = np.rad2deg(np.arccos(np.clip(np.cos(traj.euler_rad[:, 0])
                                        * np.cos(traj.euler_rad[:, 1]), -1, 1)))
    return {
        # an imported log's t = 0 is the log's start: its duration is the time to the end
        "t_start_s": float(t[0]), "t_end_s": float(t[-1]),
        "duration_s": float(t[-1]) if px4 else traj.duration_s,
        "airborne_s": float(dth[air].sum()),
        "takeoff_t_s": float(th[np.argmax(air)]) if air.any() else None,
        "landing_t_s": float(th[len(air) - 1 - np.argmax(air[::-1])]) if air.any() else None,
        "max_height_m": float(np.nanmax(z)) if np.isfinite(z).any() else None,
        "height_source": h_src, "airborne_rule": rule,
        "horizontal_unobservable": bool(h_unobs),
        "path_length_m": None if h_unobs else float(np.nansum(steps)),
        "max_horizontal_speed_m_s": None if h_unobs else float(np.nanmax(speed_h)),
        "max_tilt_deg": float(np.nanmax(tilt)),
    }


def _topics_table(sec: Section, log: dict[str, Any]) -> None:
    rows = [(name, v["type"] or "\u2013", v["count"], fmt(v["rate_hz"]),
             fmt(v["t_start_s"]), fmt(v["t_end_s"])) for name, v in log["topics"].items()]
    sec.add(Raw("<h3>Topics</h3>"),
            table(["topic", "type", "messages", "rate (Hz)", "first (s)", "last (s)"], rows,
                  numeric=(2, 3, 4, 5)))
    md = log["metadata"]
    if md:
        rows2 = [(rec, k, v) for rec, kv in md.items() for k, v in kv.items()]
        sec.add(Raw("<details><summary>Metadata records</summary>"),
                table(["record", "key", "value"], rows2), Raw("</details>"))


#: findings shown in the page (all are in summary.json)
MAX_FINDING_ROWS = 200


def quality_section(inp: ReportInputs, summary: dict[str, Any]) -> Section:
    """The reader's data-quality findings, most severe first."""
    sec = Section("quality", "Data quality")
    findings = list(getattr(inp.flight, "findings", []) or [])
    rows = []
    for fd in findings:
        rows.append({k: getattr(fd, k, None) for k in
                     ("severity", "code", "topic", "message", "t_start_s", "t_end_s")})
    order = {"error": 0, "warning": 1, "info": 2}
    rows.sort(key=lambda r: (order.get(str(r["severity"]), 3), r["t_start_s"] or 0.0))
    counts = {s: sum(1 for r in rows if r["severity"] == s) for s in ("error", "warning", "info")}
    summary["data_quality"] = {"status": "ok", "counts": counts, "findings": rows}
    if inp.stage_errors:
        summary["data_quality"]["stage_errors"] = dict(inp.stage_errors)
    verdict = badge(counts["error"] == 0, "no errors" if counts["error"] == 0
                    else f"{counts['error']} error(s)")
    sec.add(Raw(f"<p>{verdict} {counts['warning']} warning(s), {counts['info']} note(s).</p>"))
    if rows:
        shown = rows[:MAX_FINDING_ROWS]
        sec.add(table(["severity", "code", "topic", "from (s)", "to (s)", "message"],
                      [(Raw(f'<span class="sev-{esc(r["severity"])}">{esc(r["severity"])}</span>'),
                        r["code"], r["topic"] or "\u2013", fmt(r["t_start_s"]),
                        fmt(r["t_end_s"]), r["message"]) for r in shown], numeric=(3, 4)))
        if len(rows) > len(shown):
            sec.add(Raw(f'<p class="msg">{len(rows) - len(shown)} more in summary.json.</p>'))
    else:
        sec.add(Raw('<p class="msg">The reader found nothing to report.</p>'))
    if inp.stage_errors:
        sec.add(Raw("<h3>Steps that could not run</h3>"),
                table(["step", "reason"], sorted(inp.stage_errors.items())))
    return sec
