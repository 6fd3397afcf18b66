"""The health verdict of an EKF run: ``ok``, ``degraded`` (which states, from when) or ``diverged``.

A filter that is not told its position (no GNSS, camera or flow) still prints one: dead
reckoning that runs away, or (with EKF2's fake position) a held value. Neither is a
measurement. The verdict says which states the run observed:

- ``diverged``: a non-finite state or covariance; a speed above ``health_max_speed_m_s``; a
  position sigma above ``health_max_position_sigma_m`` where the position is aided; or an
  absolute sensor (baro, GNSS, sonar, camera) whose events were refused more often than
  ``health_max_rejected_fraction`` (the filter and the sensor disagree for most of the run).
- ``degraded``: some states are not observed for part of the run -- horizontal position and
  velocity without horizontal aiding (the fake-position spans), height without a height sensor
  (sonar, baro, a GNSS or camera height). Each entry names the states, the span and why.
- ``ok``: every state observed for the whole run and nothing above.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from taqs.estimation import _kernels as kn

__all__ = ["HEALTH_VERDICTS", "DegradedStates", "EkfHealth", "assess_health"]

HEALTH_VERDICTS = ("ok", "degraded", "diverged")


@dataclass(frozen=True)
class DegradedStates:
    """States not observed from ``t_start_s`` to ``t_end_s`` (s), and why."""

    states: tuple[str, ...]
    t_start_s: float
    t_end_s: float
    reason: str

    def to_dict(self) -> dict[str, Any]:
        return {"states": list(self.states), "t_start_s": self.t_start_s,
                "t_end_s": self.t_end_s, "reason": self.reason}


@dataclass(frozen=True)
class EkfHealth:
    """The verdict (``HEALTH_VERDICTS``), the degraded states and the reasons for it."""

    verdict: str = "ok"
    degraded: tuple[DegradedStates, ...] = ()
    reasons: tuple[str, ...] = field(default_factory=tuple)

    @property
    def unobservable(self) -> set[str]:
        """The states declared unobservable for some span of the run."""
        return {s for d in self.degraded for s in d.states}

    def summary(self) -> str:
        """One line: the verdict and its reasons."""
        parts = list(self.reasons) + [
            f"{', '.join(d.states)} unobservable {d.t_start_s:.1f}-{d.t_end_s:.1f} s "
            f"({d.reason})" for d in self.degraded]
        return self.verdict + (": " + "; ".join(parts) if parts else "")

    def to_dict(self) -> dict[str, Any]:
        return {"verdict": self.verdict, "reasons": list(self.reasons),
                "degraded": [d.to_dict() for d in self.degraded]}


def _spans(t: np.ndarray, gap_s: float) -> list[tuple[float, float]]:
    """Runs of sorted times ``t`` no farther apart than ``gap_s``."""
    if t.size == 0:
        return []
    cut = np.flatnonzero(np.diff(t) > gap_s)
    starts = np.concatenate([[0], cut + 1])
    ends = np.concatenate([cut, [t.size - 1]])
    return [(float(t[a]), float(t[b])) for a, b in zip(starts, ends)]


def assess_health(finite: bool, t_s: np.ndarray, velocity_m_s_W: np.ndarray,
                  position_sigma_m: np.ndarray, ev_kind: np.ndarray, ev_t: np.ndarray,
                  status: np.ndarray, cfg: Any) -> EkfHealth:
    """The verdict of a forward pass: its velocity (N, 3, W) and one-sigma position error
    (N, 3, m) on ``t_s`` (the filtered trajectory, which the bounded-memory smoother keeps),
    the events' kinds, stamps and outcomes; ``cfg`` the :class:`EkfConfig`."""
    if not finite:
        return EkfHealth("diverged", (), ("non-finite state or covariance",))
    reasons: list[str] = []
    degraded: list[DegradedStates] = []
    t0, t1 = float(t_s[0]), float(t_s[-1])
    fake = ev_kind == kn.FAKE_POSITION
    horiz = np.isin(ev_kind, (kn.POSITION, kn.GNSS, kn.FLOW)) & (status != kn.OUT_OF_RANGE)
    if fake.any() or not horiz.any():
        spans = _spans(np.sort(ev_t[fake]), 2.0 * cfg.fake_position_period_s + 1e-9) \
            if fake.any() else [(t0, t1)]
        for a, b in spans:
            degraded.append(DegradedStates(("horizontal position", "horizontal velocity"), a, b,
                                           "no horizontal aiding (no GNSS, camera or flow)"
                                           + ("; fake position held as EKF2 does"
                                              if fake.any() else "; dead reckoning")))
    height = np.isin(ev_kind, (kn.SONAR, kn.BARO, kn.POSITION_Z, kn.GNSS_Z)) & \
        (status != kn.OUT_OF_RANGE)
    if not height.any():
        degraded.append(DegradedStates(("height", "vertical velocity"), t0, t1,
                                       "no height sensor (sonar, baro, GNSS height)"))
    speed = np.linalg.norm(velocity_m_s_W, axis=1)
    if float(np.max(speed)) > cfg.health_max_speed_m_s:
        k = int(np.argmax(speed > cfg.health_max_speed_m_s))
        reasons.append(f"speed {float(np.max(speed)):.1f} m/s above "
                       f"{cfg.health_max_speed_m_s:g} m/s from t = {float(t_s[k]):.1f} s")
    unobs = {s for d in degraded for s in d.states}
    axes = ([] if "horizontal position" in unobs else [0, 1]) + \
        ([] if "height" in unobs else [2])
    if axes:  # column by column: no float64 copy of the (N, 3) sigmas
        worst = max(float(np.max(position_sigma_m[:, a])) for a in axes)
        if worst > cfg.health_max_position_sigma_m:
            reasons.append(f"position sigma {worst:.1f} m above "
                           f"{cfg.health_max_position_sigma_m:g} m although aided")
    for code in kn.ABSOLUTE:
        sel = ev_kind == code
        if sel.sum() < 10:
            continue
        refused = float(np.mean(status[sel] != kn.USED))
        if refused > cfg.health_max_rejected_fraction:
            reasons.append(f"{kn.SENSOR_NAMES[code]}: {refused:.0%} of its events rejected or "
                           "forced (the filter and the sensor disagree)")
    if reasons:
        return EkfHealth("diverged", tuple(degraded), tuple(reasons))
    return EkfHealth("degraded" if degraded else "ok", tuple(degraded), ())
