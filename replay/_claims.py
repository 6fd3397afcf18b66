"""The paper's figures (its claims), measured on a trajectory against its references.

Each claim of *Robust Tracking Control of a Quadrotor Helicopter* is a band ("within +/-0.2 m").
A band read as a maximum is decided by one outlier sample, so each figure here is measured as
the **95th percentile of the absolute error** over the claim's window, with the maximum reported
beside it; a claim passes when that percentile is inside the band. The windows:

``hover``
    armed, position setpoint stationary (speed and acceleration below 1e-3) at a height of at
    least 0.3 m, after ``settle_s`` (5 s) of settling at the start of each such stretch.
``square``
    a flight whose horizontal setpoint spans more than 0.5 m: every armed sample with the height
    setpoint at least 0.3 m, after ``settle_s`` from the first such sample.
``takeoff_landing``
    a flight whose height setpoint crosses 0.2 m: every armed sample with ``z_d > 0.2 m`` (the
    landing cut-off), take-off and landing transients included (the ground effect is the point).

A claim whose window is empty (a hover flight has no square) is reported as not applicable.
Errors: attitude ``phi - phi_d`` (and theta, psi) against the attitude setpoint of ``/control``
when it exists, else against zero; position against the ``/setpoint`` position. The paper's
hover roll/pitch figure was flown with attitude references zero, where ``phi - phi_d`` is the
roll itself; with the position loop closed the attitude reference moves, and the figure is the
roll and pitch *tracking* error (the larger of the two at each sample): a PD loop holding a
constant disturbance torque shows it as a steady tracking error ``d / (b k_p)`` while the
vehicle itself stays level.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from taqs.replay._metrics import wrap_angle
from taqs.replay._trajectory import References, Trajectory

__all__ = ["PAPER_CLAIMS", "Claim", "ClaimResult", "claim_windows", "evaluate_claims"]


@dataclass(frozen=True)
class Claim:
    """One figure the paper reports: a band on an error, in a flight of a given kind."""

    id: str
    text: str
    case: str
    band: float
    unit: str
    controller: str | None = None  # the claim holds for this controller ("pd" | "robust")


#: the paper's figures (paper-notes "Flights and the results they report")
PAPER_CLAIMS: tuple[Claim, ...] = (
    Claim("hover_roll_pitch_robust", "hover roll/pitch steady-state error (PD + compensator)",
          "hover", 0.6, "deg", "robust"),
    Claim("hover_roll_pitch_pd", "hover roll/pitch steady-state error (PD alone)",
          "hover", 2.0, "deg", "pd"),
    Claim("hover_attitude_tracking", "hover attitude tracking error (roll, pitch, yaw)",
          "hover", 1.0, "deg"),
    Claim("hover_position", "hover horizontal position error", "hover", 0.2, "m"),
    Claim("square_position", "square trajectory horizontal error", "square", 0.2, "m"),
    Claim("takeoff_landing_height", "take-off and landing height error",
          "takeoff_landing", 0.04, "m"),
)


@dataclass(frozen=True)
class ClaimResult:
    """A claim measured on one trajectory.

    ``measured`` is the 95th percentile of the absolute error over the window (the claim's
    unit), ``max_abs`` the maximum; ``passed`` is None when the claim is not applicable (empty
    window) or is for another controller than the one flown.
    """

    claim: Claim
    measured: float
    max_abs: float
    window_s: float
    t_start_s: float
    t_end_s: float
    applicable: bool
    passed: bool | None
    note: str = ""

    def as_dict(self) -> dict[str, object]:
        c = self.claim
        return {"id": c.id, "claim": c.text, "case": c.case, "band": c.band, "unit": c.unit,
                "controller": c.controller, "statistic": "p95_abs",
                "measured": self.measured, "max_abs": self.max_abs,
                "window_duration_s": self.window_s, "t_start_s": self.t_start_s,
                "t_end_s": self.t_end_s, "applicable": self.applicable, "passed": self.passed,
                "note": self.note}


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Start and end (exclusive) indices of the True runs of ``mask``."""
    m = np.concatenate([[False], mask.astype(bool), [False]])
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def _settled(t: np.ndarray, mask: np.ndarray, settle_s: float) -> np.ndarray:
    out = np.zeros_like(mask, dtype=bool)
    for a, b in _runs(mask):
        out[a:b] = t[a:b] >= t[a] + settle_s
    return out


def claim_windows(traj: Trajectory, refs: References, settle_s: float = 5.0
                  ) -> dict[str, np.ndarray]:
    """Boolean masks over ``traj.t_s`` of the three windows (see the module docstring)."""
    t = traj.t_s
    sp = refs.setpoint_on(t)
    armed = refs.armed_on(t)
    z_d = sp["position"][:, 2]
    vel = sp["velocity"]
    acc = sp["acceleration"]
    still = (np.nan_to_num(np.linalg.norm(vel, axis=1), nan=0.0) < 1e-3) \
        & (np.nan_to_num(np.linalg.norm(acc, axis=1), nan=0.0) < 1e-3)
    finite = np.all(np.isfinite(sp["position"]), axis=1)
    high = finite & (z_d >= 0.3) & armed
    hover = _settled(t, high & still, settle_s)
    xy = refs.position_m_W[:, :2]
    xy = xy[np.all(np.isfinite(xy), axis=1)]
    span = float(np.max(np.ptp(xy, axis=0))) if xy.shape[0] else 0.0
    square = np.zeros_like(high)
    if span > 0.5 and high.any():
        first = t[np.argmax(high)]
        square = high & (t >= first + settle_s)
    zall = refs.position_m_W[:, 2]
    zall = zall[np.isfinite(zall)]
    crosses = zall.size > 0 and zall.min() < 0.2 < zall.max()
    tol = finite & (z_d > 0.2) & armed if crosses else np.zeros_like(high)
    return {"hover": hover, "square": square, "takeoff_landing": tol}


#: flight cases (``taqs.flight`` ``case``) on which the paper's figures are measured but not
#: judged: an identification flight perturbs the attitude on purpose
UNJUDGED_CASES = {"excitation": "an identification flight: the attitude is excited on purpose, "
                                "so the paper's figures are measured, not judged"}


def _result(claim: Claim, t: np.ndarray, err: np.ndarray, mask: np.ndarray,
            controller: str | None, case: str | None = None) -> ClaimResult:
    e = np.abs(err[mask])
    e = e[np.isfinite(e)]
    nan = float("nan")
    if e.size == 0:
        return ClaimResult(claim, nan, nan, 0.0, nan, nan, False, None,
                           f"no {claim.case} window in this flight")
    tm = t[mask]
    dt = np.median(np.diff(t)) if t.size > 1 else 0.0
    p95 = float(np.percentile(e, 95.0))
    passed: bool | None = bool(p95 <= claim.band)
    note = ""
    if claim.controller is not None and controller is not None and claim.controller != controller:
        passed, note = None, f"claim is for controller {claim.controller!r}, flight flew {controller!r}"
    elif case in UNJUDGED_CASES:
        passed, note = None, UNJUDGED_CASES[case]
    return ClaimResult(claim, p95, float(e.max()), float(mask.sum() * dt), float(tm[0]),
                       float(tm[-1]), True, passed, note)


def evaluate_claims(traj: Trajectory, refs: References, *, controller: str | None = None,
                    settle_s: float = 5.0, case: str | None = None,
                    within: tuple[float, float] | None = None) -> list[ClaimResult]:
    """Measure every claim of :data:`PAPER_CLAIMS` on ``traj`` against ``refs``.

    Parameters
    ----------
    traj : Trajectory
        The flown (or replayed) trajectory.
    refs : References
        The flight's references (``/setpoint`` and the attitude setpoint of ``/control``).
    controller : {"pd", "robust"}, optional
        The controller flown (the log's ``taqs.flight`` metadata); claims for the other one are
        measured but not judged.
    settle_s : float
        Settling time (s) skipped at the start of each hover or square window.
    case : str, optional
        The flight's case (``taqs.flight`` metadata). On an identification flight
        (``"excitation"``) every claim is measured but not judged (:data:`UNJUDGED_CASES`).
    within : (t0_s, t1_s), optional
        Measure only the part of each window inside ``[t0_s, t1_s)`` (the windows themselves
        are found on the whole trajectory: a segment of a flight, as the model-form check of
        :mod:`replay.montecarlo` uses).
    """
    t = traj.t_s
    win = claim_windows(traj, refs, settle_s)
    if within is not None:
        seg = (t >= within[0]) & (t < within[1])
        win = {k: m & seg for k, m in win.items()}
    errs = _claim_errors(traj, refs)
    return [_result(c, t, errs[c.id], win[c.case], controller, case) for c in PAPER_CLAIMS]


def _claim_errors(traj: Trajectory, refs: References) -> dict[str, np.ndarray]:
    """Each claim's error series on ``traj.t_s`` (deg or m; see the module docstring)."""
    t = traj.t_s
    sp = refs.setpoint_on(t)
    att_d = refs.attitude_setpoint_on(t)
    e_trk = np.rad2deg(np.abs(wrap_angle(traj.euler_rad - att_d)))
    e_att_abs = np.max(e_trk[:, :2], axis=1)
    e_trk_all = np.max(e_trk, axis=1)
    e_xy = np.linalg.norm(traj.position_m_W[:, :2] - sp["position"][:, :2], axis=1)
    e_z = traj.position_m_W[:, 2] - sp["position"][:, 2]
    out = {}
    for c in PAPER_CLAIMS:
        if c.id.startswith("hover_roll_pitch"):
            out[c.id] = e_att_abs
        elif c.id == "hover_attitude_tracking":
            out[c.id] = e_trk_all
        elif c.id in ("hover_position", "square_position"):
            out[c.id] = e_xy
        else:
            out[c.id] = e_z
    return out


def segment_figures(traj: Trajectory, refs: References,
                    segments: Sequence[tuple[float, float]], settle_s: float = 5.0
                    ) -> dict[str, list[float]]:
    """Each claim's figure (p95 of |error|) on each segment ``[t0_s, t1_s)`` of its window,
    NaN where the segment holds none of it; the windows and errors computed once (the same
    figures as :func:`evaluate_claims` with ``within``)."""
    t = traj.t_s
    win = claim_windows(traj, refs, settle_s)
    errs = _claim_errors(traj, refs)
    segs = [(t >= a) & (t < b) for a, b in segments]
    out: dict[str, list[float]] = {}
    for c in PAPER_CLAIMS:
        e_all = np.abs(errs[c.id])
        vals = []
        for m in segs:
            e = e_all[win[c.case] & m]
            e = e[np.isfinite(e)]
            vals.append(float(np.percentile(e, 95.0)) if e.size else float("nan"))
        out[c.id] = vals
    return out
