"""Excitation design: an orthogonal multisine a flight computer can play (issue 12).

Morelli's orthogonal phase-optimised multisines (Morelli, "Multiple input design for real-time
parameter estimation in the frequency domain", 2003): the three inputs u1..u3 take
interleaved harmonics of ``1 / period_s`` (channel k the harmonics ``3 j + k``), so they are
orthogonal over each period and one flight excites all three axes at once; Schroeder phases
keep the peak factor low. The amplitude and duration per axis come from
:func:`sysid.identify.excitation_advice`'s scaling (relative std ~ 1 / (amplitude
sqrt(duration))), bounded so that no rotor leaves ``[0, thrust_max]`` around hover.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from taqs.errors import ConfigError

if TYPE_CHECKING:  # loaded by design_plan: identification itself never needs the controller
    from taqs.controller import ControllerGains, NominalVehicle

__all__ = ["PlanDesign", "design_multisine", "design_plan", "plan_csv", "plan_noise", "plan_table",
           "write_plan"]


def design_multisine(duration_s: float, amplitudes_n: tuple[float, float, float], *,
                     rate_hz: float = 100.0, period_s: float = 10.0,
                     harmonics: tuple[int, int] = (2, 60)) -> tuple[np.ndarray, np.ndarray]:
    """Times (n,) s and inputs (n, 3) N of orthogonal Schroeder-phased multisines.

    Channel k (0, 1, 2 = u1, u2, u3) uses harmonics ``h`` of ``1 / period_s`` in
    ``harmonics`` with ``h % 3 == k``; each is scaled to its peak ``amplitudes_n[k]``; a
    0.5 s raised-cosine fade at each end (no step at the start or the end).
    """
    if not (duration_s > 0 and period_s > 0 and rate_hz > 0):
        raise ValueError("duration_s, period_s and rate_hz must be > 0")
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    out = np.zeros((t.size, 3))
    lo, hi = harmonics
    tt = np.linspace(0.0, period_s, 4001)
    for k in range(3):
        h = np.arange(lo, hi + 1)
        h = h[h % 3 == k].astype(float)
        n = h.size
        ph = -np.pi * np.arange(1, n + 1) * np.arange(n) / n
        w = 2 * np.pi * h / period_s
        peak = np.abs(np.cos(np.multiply.outer(tt, w) + ph).sum(axis=-1)).max()
        out[:, k] = amplitudes_n[k] * np.cos(np.multiply.outer(t, w) + ph).sum(axis=-1) / peak
    fade = np.minimum(1.0, np.minimum(t, duration_s - t) / 0.5)
    out *= (0.5 - 0.5 * np.cos(np.pi * np.clip(fade, 0.0, 1.0)))[:, None]
    return t, out


def plan_table(target_rel: float = 0.02, thrust_max_n: float = 7.0, hover_n: float = 15.0,
               rate_hz: float = 100.0) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
    """The designed input for b within ``target_rel`` (one std): times, u1..u3, and a summary.

    The duration is the longest axis's need (yaw, usually), rounded up to whole periods; the
    amplitudes are the reference ones (0.3, 0.3, 0.6 N), reduced if a rotor could leave
    ``[0, thrust_max_n]`` about ``hover_n / 4`` (rotor i sees u1/2, u2/2, u3/4 on a '+').
    """
    from taqs.sysid._identify import _ADVICE_REF
    chans = ("phi", "theta", "psi")
    need = {c: _ADVICE_REF[c][2] * (_ADVICE_REF[c][0] / target_rel) ** 2 for c in chans}
    # one flight for all three axes: at least a minute, as long as roll and pitch need; an
    # axis needing longer gets a larger amplitude instead (std ~ 1 / (A sqrt(T)))
    dur = 10.0 * np.ceil(max(60.0, need["phi"], need["theta"]) / 10.0)
    amps = [_ADVICE_REF[c][1] * max(1.0, float(np.sqrt(need[c] / dur))) for c in chans]
    head = min(hover_n / 4.0, thrust_max_n - hover_n / 4.0)
    worst = amps[0] / 2 + amps[1] / 2 + amps[2] / 4
    scale = min(1.0, 0.8 * head / worst)
    if scale < 1.0:          # the rotors cannot take it: fly longer instead
        dur = 10.0 * np.ceil(dur / scale ** 2 / 10.0)
    a = (amps[0] * scale, amps[1] * scale, amps[2] * scale)
    t, u = design_multisine(float(dur), a, rate_hz=rate_hz)
    return t, u, {"duration_s": float(dur), "u1_peak_n": a[0], "u2_peak_n": a[1],
                  "u3_peak_n": a[2]}


# ---- a plan designed from the identified model (issue 12: the follow-up flight) --------------

_AXES = ("phi", "theta", "psi")
#: the loop is retuned for the plan when the identified model leaves it less gain margin
_MIN_GAIN_MARGIN = 2.0
#: the smallest peak per axis (N): the standard identification flight's multisine
_ADVICE_AMP = {"phi": 0.3, "theta": 0.3, "psi": 0.6}
_RETUNE_SCALES = (0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3, 0.2)


@dataclass(frozen=True)
class PlanDesign:
    """An excitation designed for one vehicle from its identified model.

    ``t_s`` (n,) s from the plan's start and ``u_n`` (n, 3) N on u1..u3 (added to the
    commands, at ``rate_hz``); ``predicted_rel_std`` per axis the relative standard error of
    b the plan should reach (model floor included); ``gains`` the controller gains to fly it
    with -- the logged ones, or retuned where the identified model predicts a gain margin
    below :data:`_MIN_GAIN_MARGIN` (``retune_scale`` per axis, 1.0 = unchanged, ``None``: no
    scale down to 0.2 reaches it); ``model`` the b, tau_m and delay it was designed on.
    """

    t_s: np.ndarray
    u_n: np.ndarray
    duration_s: float
    peaks_n: tuple[float, float, float]
    predicted_rel_std: dict[str, float]
    target_rel: float
    gains: ControllerGains
    retune_scale: dict[str, float | None]
    gain_margin_ok: dict[str, bool]
    model: dict[str, float]
    notes: list[str] = field(default_factory=list)
    calibration: dict[str, float] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """JSON-ready description (the plan file's sidecar)."""
        return {"format": "taqs.plan", "version": 1, "duration_s": self.duration_s,
                "rate_hz": float(round(1.0 / (self.t_s[1] - self.t_s[0]))),
                "peaks_n": {f"u{k + 1}": self.peaks_n[k] for k in range(3)},
                "target_rel_std": self.target_rel,
                "predicted_rel_std": {f"b_{a}": v for a, v in self.predicted_rel_std.items()},
                "retune_scale": {a: v for a, v in self.retune_scale.items()},
                "gain_margin_ok_as_flown": dict(self.gain_margin_ok),
                "model": dict(self.model), "calibration": dict(self.calibration),
                "controller_gains": self.gains.to_metadata(),
                "notes": list(self.notes)}


def _plan_model(params: Mapping[str, Any], nominal: NominalVehicle) -> dict[str, float]:
    """b, tau_m and delay to design on: the identified values, else conservative ones (an
    unidentified roll or pitch b is the larger of the nominal and the other axis's: a larger
    b leaves the loop less margin)."""
    def val(name: str) -> float | None:
        p = params.get(name)
        v = getattr(p, "value", None) if p is not None else None
        return float(v) if v is not None and np.isfinite(v) and v > 0 else None

    b = {a: val(f"b_{a}") for a in _AXES}
    bn = [float(x) for x in nominal.b_n]
    for k, a in enumerate(_AXES[:2]):
        if b[a] is None:
            other = b[_AXES[1 - k]]
            b[a] = max(bn[k], other or 0.0)
    if b["psi"] is None:
        b["psi"] = bn[2]
    tau, dl = val("tau_m"), val("delay")
    return {"b_phi": float(b["phi"]), "b_theta": float(b["theta"]),  # type: ignore[arg-type]
            "b_psi": float(b["psi"]),  # type: ignore[arg-type]
            "tau_m_s": tau if tau is not None else float(nominal.motor_time_constant_s),
            "delay_s": dl if dl is not None else float(nominal.motor_delay_s)}


def _scaled_gains(gains: ControllerGains, k: int, s: float) -> ControllerGains:
    """Axis k's PD gains times ``s`` and its compensator corners times ``sqrt(s)`` (the
    compensator's loop gain ``g1 g2 / b^N`` times ``s``): the loop slowed, its shape kept."""
    from dataclasses import replace
    ag, cg = gains.attitude, gains.compensator
    i = k + 1
    a = replace(ag, **{f"k{i}p": getattr(ag, f"k{i}p") * s, f"k{i}d": getattr(ag, f"k{i}d") * s})
    r = float(np.sqrt(s))
    c = replace(cg, **{f"g{i}1": getattr(cg, f"g{i}1") * r, f"g{i}2": getattr(cg, f"g{i}2") * r})
    return replace(gains, attitude=a, compensator=c)


def _margin_ok(gains: ControllerGains, nominal: NominalVehicle, plant: Any, k: int) -> bool:
    """Stable with every b times :data:`_MIN_GAIN_MARGIN` (a gain margin of at least that)."""
    from taqs.controller import PlantModel, attitude_loop
    p2 = PlantModel(b=tuple(x * _MIN_GAIN_MARGIN for x in plant.b),
                    motor_time_constant_s=plant.motor_time_constant_s, delay_s=plant.delay_s)
    return attitude_loop(gains, nominal, plant, channel=k).stable and \
        attitude_loop(gains, nominal, p2, channel=k).stable


def _retune(gains: ControllerGains, nominal: NominalVehicle, plant: Any
            ) -> tuple[ControllerGains, dict[str, float | None], dict[str, bool], list[str]]:
    """The flown gains, each axis scaled down (if needed) to a gain margin of 2."""
    scales: dict[str, float | None] = {}
    ok: dict[str, bool] = {}
    notes: list[str] = []
    out = gains
    for k, a in enumerate(_AXES):
        ok[a] = _margin_ok(gains, nominal, plant, k)
        scales[a] = 1.0
        if ok[a]:
            continue
        scales[a] = None
        for s in _RETUNE_SCALES:
            g = _scaled_gains(out, k, s)
            if _margin_ok(g, nominal, plant, k):
                out, scales[a] = g, s
                break
        sc = scales[a]
        notes.append(
            f"{a}: with the logged gains the identified model (b {plant.b[k]:.4g}, tau_m "
            f"{plant.motor_time_constant_s * 1e3:.3g} ms, delay {plant.delay_s * 1e3:.3g} ms) "
            f"leaves a gain margin below {_MIN_GAIN_MARGIN:g} (or is unstable: a limit cycle "
            "no excitation within the rotor limits can identify through); "
            + (f"fly the plan with the axis's PD gains times {sc:g} and its "
               f"compensator corners times {np.sqrt(sc):.3g}" if sc is not None
               else "no scale down to 0.2 reaches it: retune this axis by hand"))
    return out, scales, ok, notes


def _axis_power(gains: ControllerGains, nominal: NominalVehicle, plant: Any, k: int,
                period_s: float, harmonics: tuple[int, int], rate_hz: float
                ) -> tuple[float, float]:
    """Per unit peak of axis k's multisine: the mean square of the actuated input it drives
    through the closed loop (N^2) and the peak of the command it causes (N per N)."""
    from taqs.controller import excitation_response
    lo, hi = harmonics
    h = np.arange(lo, hi + 1)
    h = h[h % 3 == k].astype(float)
    n = h.size
    ph = -np.pi * np.arange(1, n + 1) * np.arange(n) / n
    w = 2 * np.pi * h / period_s
    tt = np.linspace(0.0, period_s, 4001)
    a0 = 1.0 / np.abs(np.cos(np.multiply.outer(tt, w) + ph).sum(axis=-1)).max()
    h_u, h_a, radius = excitation_response(gains, nominal, plant, h / period_s, channel=k,
                                           rate_hz=rate_hz)
    if radius >= 1.0:
        return float("nan"), float("nan")
    ms = float(np.sum(0.5 * (a0 * np.abs(h_a)) ** 2))
    u = (a0 * np.abs(h_u) * np.cos(np.multiply.outer(tt, w) + ph + np.angle(h_u))).sum(axis=-1)
    return ms, float(np.abs(u).max())


def plan_noise(result: Any, floor_rel: float = 0.01) -> dict[str, tuple[float, float, float]]:
    """Per axis, from an identification: the equation-error residual RMS (rad/s^2), the
    factor its colour puts on a standard error (Newey-West over naive; the largest of the
    axes' where the axis's own b has none; 1.5 when nothing says) and the relative standard
    error of b the flight reached without the model floor (NaN when b has no number)."""
    fac: dict[str, float] = {}
    rel: dict[str, float] = {}
    for a in _AXES:
        p = result.parameters.get(f"b_{a}")
        if p is None or p.value is None or not p.std:
            continue
        rel[a] = float(np.sqrt(max((p.std / abs(p.value)) ** 2 - floor_rel ** 2, 0.0)))
        if p.std_naive:
            fac[a] = max(1.0, float(p.std / p.std_naive))
    default = max(fac.values(), default=1.5)
    out = {}
    for a in _AXES:
        f = result.fits.get(a)
        rms = f.residual_rms if f is not None and f.residual_rms else float("nan")
        out[a] = (float(rms), fac.get(a, default), rel.get(a, float("nan")))
    return out


def _logged_power(gains: ControllerGains, nominal: NominalVehicle, plant: Any, k: int,
                  flights: Sequence[Any], segments: Sequence[Any], rate_hz: float) -> float:
    """Sum of squares (N^2 samples) of the actuated input the flights' own logged excitation
    (``u - u_pd - u_sc`` on the used segments) drove through the closed loop; NaN when the
    loop has no steady state or the flights no excitation."""
    from taqs.controller import excitation_response
    tot = 0.0
    for d in flights:
        if d.excitation_n is None:
            continue
        for seg in segments:
            if seg.flight != d.name:
                continue
            m = (d.t_s >= seg.t_start_s) & (d.t_s <= seg.t_end_s)
            e = d.excitation_n[m, k] - d.excitation_n[m, k].mean()
            if e.size < 64:
                continue
            f = np.fft.rfftfreq(e.size, d.dt_s)
            _, h_a, radius = excitation_response(gains, nominal, plant, f, channel=k,
                                                 rate_hz=rate_hz)
            if radius >= 1.0:
                return float("nan")
            y = np.fft.irfft(np.fft.rfft(e) * h_a, n=e.size)
            tot += float(np.sum(y * y))
    return tot if tot > 0 else float("nan")


def _calibration(gains0: ControllerGains, nominal: NominalVehicle, plant: Any,
                 noise: Mapping[str, tuple[float, ...]], flights: Sequence[Any],
                 segments: Sequence[Any], rate_hz: float) -> dict[str, float]:
    """Per axis: the first flight's achieved standard error over what the formula predicts
    for its own logged excitation in its own (logged-gain) loop -- how far the residual's
    colour at the excitation's frequencies is from the white-noise assumption. An axis
    without one borrows the median of the others (roll and pitch share); clipped to
    [0.25, 4]; 1 when no flight says."""
    kap: dict[str, float] = {}
    for k, a in enumerate(_AXES):
        sig, fac, rel = (tuple(noise.get(a, ())) + (float("nan"),) * 3)[:3]
        if not np.isfinite(rel) or not flights:
            continue
        ss = _logged_power(gains0, nominal, plant, k, flights, segments, rate_hz)
        pred = sig * fac / (plant.b[k] * np.sqrt(ss)) if np.isfinite(ss) else float("nan")
        if np.isfinite(pred) and pred > 0:
            kap[a] = float(np.clip(rel / pred, 0.25, 4.0))
    rp = [kap[a] for a in ("phi", "theta") if a in kap]
    for a in ("phi", "theta"):
        kap.setdefault(a, float(np.median(rp)) if rp else 1.0)
    kap.setdefault("psi", 1.0)
    return kap


def design_plan(params: Mapping[str, Any], noise: Mapping[str, tuple[float, float]],
                metadata: Mapping[str, Any], target_rel: float = 0.015, *,
                target_rel_psi: float | None = None, floor_rel: float = 0.01, rate_hz: float = 100.0, period_s: float = 10.0,
                harmonics: tuple[int, int] = (2, 60), min_duration_s: float = 60.0,
                max_duration_s: float = 600.0, flights: Sequence[Any] = (),
                segments: Sequence[Any] = ()) -> PlanDesign:
    """An orthogonal multisine sized, per axis, for b within ``target_rel`` (one std).

    From the identified ``params`` (``ParameterEstimate`` or anything with ``.value``), the
    residual ``noise`` (:func:`plan_noise`) and the log's ``taqs.vehicle`` and
    ``taqs.controller`` records: the closed loop's response to the excitation
    (``controller.excitation_response`` on the identified b, tau_m and delay) gives the
    actuated input per newton of excitation; the instrumental-variable standard error is then
    ``sigma c / (b sqrt(n mean(u_act^2)))`` (``sigma`` the residual RMS, ``c`` its colour
    factor, ``n`` the samples), the model floor ``floor_rel`` added in quadrature. Where the
    model leaves the logged gains less than a gain margin of 2 the plan flies retuned gains
    (:class:`PlanDesign`). Amplitudes are bounded so that no rotor leaves 80 % of its
    headroom about hover (the duration grows instead, up to ``max_duration_s``). Yaw's
    target is ``target_rel_psi`` (default ``target_rel`` times 5/3: issue 12's 5 % bar for
    b_psi against 3 % for roll and pitch). With the first ``flights`` (``ChannelData``) and
    the ``segments`` their identification used, the formula is first calibrated per axis on
    the flights' own logged excitation and achieved standard error (:func:`_calibration`).
    """
    from taqs.controller import ControllerGains, NominalVehicle, PlantModel
    if not (target_rel > floor_rel * 1.05):
        raise ConfigError(f"target_rel {target_rel!r} must exceed the model floor {floor_rel:g}")
    nominal = NominalVehicle.from_metadata(metadata)
    model = _plan_model(params, nominal)
    plant = PlantModel(b=(model["b_phi"], model["b_theta"], model["b_psi"]),
                       motor_time_constant_s=model["tau_m_s"], delay_s=model["delay_s"])
    gains0 = ControllerGains.from_metadata(metadata)
    kap = _calibration(gains0, nominal, plant, noise, flights, segments, rate_hz)
    gains, scales, ok, notes = _retune(gains0, nominal, plant)
    t_psi = target_rel * 5.0 / 3.0 if target_rel_psi is None else target_rel_psi
    tgt = (target_rel, target_rel, max(t_psi, floor_rel * 1.05))
    need, peak = [], []
    for k, a in enumerate(_AXES):
        sd_t = float(np.sqrt(tgt[k] ** 2 - floor_rel ** 2))
        ms, upk = _axis_power(gains, nominal, plant, k, period_s, harmonics, rate_hz)
        sig, fac = tuple(noise.get(a, (float("nan"), 1.5)))[:2]
        fac *= kap[a]
        # amplitude * sqrt(duration) that reaches the target on this axis
        need.append(sig * fac / (sd_t * plant.b[k] * np.sqrt(rate_hz * ms)))
        peak.append(upk)
    if not all(np.isfinite(need)) or not all(np.isfinite(peak)):
        notes.append("the loop (or the residual) of an axis gives no prediction: the "
                     "reference amplitudes are used")
        need = [np.nan_to_num(x, nan=0.3 * np.sqrt(60.0)) for x in need]
        peak = [np.nan_to_num(x, nan=3.0) for x in peak]
    dur = 10.0 * np.ceil(min_duration_s / 10.0)
    # never below the reference amplitudes (what the standard identification flight flies)
    # and never above twice them: a large yaw input through rotors of scattered lag leaks
    # into roll and pitch torques the one-lag-per-channel model does not have (hard seed 10:
    # 2.2 N on u3 biased b_phi and b_theta by -3 %); an axis capped flies longer instead
    ref = np.array([_ADVICE_AMP[a] for a in _AXES])
    amps = np.clip(np.asarray(need) / np.sqrt(dur), ref, 2.0 * ref)
    dur = min(10.0 * np.ceil(max(dur, float(np.max(np.square(np.asarray(need) / amps))))
                             / 10.0), max_duration_s)
    head = min(nominal.hover_thrust_n / 4.0, nominal.thrust_max_n - nominal.hover_thrust_n / 4.0)
    load = amps[0] * peak[0] / 2 + amps[1] * peak[1] / 2 + amps[2] * peak[2] / 4
    if load > 0.8 * head:           # the rotors cannot take it: fly longer instead
        amps *= 0.8 * head / load
        dur = min(10.0 * np.ceil(max(dur, float(np.max(np.square(need / amps)))) / 10.0),
                  max_duration_s)
    pred = {a: float(np.hypot(need[k] / (amps[k] * np.sqrt(dur))
                              * np.sqrt(tgt[k] ** 2 - floor_rel ** 2), floor_rel))
            for k, a in enumerate(_AXES)}
    t, u = design_multisine(float(dur), (float(amps[0]), float(amps[1]), float(amps[2])),
                            rate_hz=rate_hz, period_s=period_s, harmonics=harmonics)
    return PlanDesign(t, u, float(dur), (float(amps[0]), float(amps[1]), float(amps[2])), pred,
                      float(target_rel), gains, scales, ok, model, notes, kap)


def plan_csv(t_s: np.ndarray, u_n: np.ndarray) -> str:
    """The plan file's text: ``t_s,u1_n,u2_n,u3_n``, one row per loop period."""
    lines = ["t_s,u1_n,u2_n,u3_n"] + [f"{a:.2f},{b:.5f},{c:.5f},{d:.5f}"
                                      for a, (b, c, d) in zip(t_s, u_n)]
    return "\n".join(lines) + "\n"


def write_plan(path: Any, design: PlanDesign) -> Any:
    """Write ``design`` as the plan file ``path`` (CSV, what a flight computer plays) and its
    description beside it (``path`` + ``.json``: gains to fly it with, predicted precision),
    both atomically. Returns the description's path."""
    import json
    from pathlib import Path

    from taqs.flightlog import write_text_atomic
    p = Path(path)
    side = p.with_name(p.name + ".json")
    write_text_atomic(p, plan_csv(design.t_s, design.u_n))
    write_text_atomic(side, json.dumps(design.summary(), indent=2, allow_nan=False) + "\n")
    return side
