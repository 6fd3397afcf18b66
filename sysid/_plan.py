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

import numpy as np

__all__ = ["design_multisine", "plan_table"]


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
