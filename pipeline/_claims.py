"""The claims stage: the paper's figures judged once, on the state source's trajectory.

``claims.json``, the fleet table, ``summary.json`` and the report's table all show this one
:class:`Claims`: the 95th percentile of the absolute error over each claim's window against
``/setpoint`` (attitude against the ``/control`` attitude setpoint), measured on the trajectory
of :mod:`pipeline.state`'s rule, with the closed-loop replay's prediction beside it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from taqs.flightlog import Flight
from taqs.errors import TaqsError

if TYPE_CHECKING:  # taqs.replay loads when a claim is judged, not with the pipeline
    from taqs.replay import ClaimResult, ReplaySuite, Trajectory

__all__ = ["Claims", "judge_claims"]

DEFINITION = ("95th percentile of |error| over the claim's window; pass when inside the "
              "paper's band")


@dataclass(frozen=True)
class Claims:
    """The paper's claims on one flight.

    ``recorded`` are measured on ``trajectory_source``; ``predicted`` (by claim id) on the
    closed-loop replay when it ran. ``status`` is ``"missing"`` (with ``reason``) when there is
    nothing to measure against (no ``/setpoint``) or no trajectory.
    """

    status: str
    recorded: tuple[ClaimResult, ...] = ()
    predicted: Mapping[str, ClaimResult] = field(default_factory=dict)
    trajectory_source: str | None = None
    reason: str | None = None
    #: who flew the recorded trajectory: "px4" for a PX4 import (its own controller, not the
    #: paper's), else the ``taqs.flight`` controller ("pd", "robust") or None
    flown_by: str | None = None
    #: the replay's verdict: "replayed" (with ``replay_model``) or "not run: <why>" -- e.g.
    #: "not run: model not identified" (docs/deviations.md, "Replay on real flights")
    replay_verdict: str | None = None
    replay_model: str | None = None

    @property
    def judged(self) -> list[ClaimResult]:
        return [c for c in self.recorded if c.passed is not None]

    @property
    def passed(self) -> int:
        return sum(1 for c in self.judged if c.passed)

    def items(self) -> list[dict[str, Any]]:
        """One dict per claim: ``ClaimResult.as_dict()`` plus the replay's figure."""
        out = []
        for c in self.recorded:
            d = c.as_dict()
            p = self.predicted.get(c.claim.id)
            d["replay_measured"] = p.measured if p is not None else None
            d["replay_passed"] = p.passed if p is not None else None
            out.append(d)
        return out

    def as_dict(self) -> dict[str, Any]:
        """``claims.json`` / summary.json ``claims`` (numbers not yet JSON-cleaned)."""
        rep = {"flown_by": self.flown_by, "replay_verdict": self.replay_verdict,
               "replay_model": self.replay_model}
        if self.status != "ok":
            return {"status": self.status, "statistic": "p95_abs", "definition": DEFINITION,
                    "reason": self.reason, "items": [], **rep}
        pj = [p for p in self.predicted.values() if p.passed is not None]
        return {"status": "ok", "statistic": "p95_abs", "definition": DEFINITION,
                "trajectory_source": self.trajectory_source, "items": self.items(),
                "passed": self.passed, "judged": len(self.judged),
                "replay_passed": sum(1 for p in pj if p.passed) if self.predicted else None,
                "replay_judged": len(pj) if self.predicted else None, **rep}


#: PX4's own controller flew a PX4 import: the paper's controller-specific figures are
#: measured on the recording, judged only on the replay (the paper's controller)
PX4_NOTE = ("flown by PX4's controller, not the paper's: measured, not judged (the paper's "
            "controller is judged on the replay)")
#: attitude claims need the attitude loop closed (vehicle_attitude_setpoint published)
ATTITUDE_CLAIMS = ("hover_roll_pitch_robust", "hover_roll_pitch_pd", "hover_attitude_tracking")


def judge_claims(flight: Flight, trajectory: Trajectory | None,
                 replay: ReplaySuite | None = None, *,
                 replay_verdict: str | None = None,
                 replay_model: str | None = None) -> Claims:
    """Judge the paper's claims on ``trajectory`` (the state source's) of ``flight``.

    The controller and case come from the ``taqs.flight`` record; a claim for the other
    controller is measured but not judged. A PX4 import (``source = px4_ulog``) was flown by
    PX4's controller: every controller-specific claim is measured, not judged, on the
    recording (the replay judges the paper's controller), and an attitude claim is not judged
    where PX4 flew on rate setpoints alone (``/rates_setpoint`` without an attitude setpoint:
    the attitude loop was open). ``replay_verdict`` / ``replay_model`` say what the replay ran
    on, or why it did not run (default: from ``replay`` and the flight's units).
    """
    from taqs.flightlog import flight_record, vehicle_record
    from taqs.replay import evaluate_claims
    from taqs.replay import References

    rec = flight_record(flight.metadata)
    px4 = rec.source == "px4_ulog"
    flown_by = "px4" if px4 else rec.controller
    if replay_verdict is None:
        if replay is not None:
            replay_verdict = "replayed"
        elif vehicle_record(flight.metadata).control_units == "normalised":
            replay_verdict = ("not run: model not identified (no b_i: the commands are in "
                              "normalised units, no nominal vehicle can stand in)")
        else:
            replay_verdict = "not run"
    info: dict[str, Any] = {"flown_by": flown_by, "replay_verdict": replay_verdict,
                            "replay_model": replay_model}
    try:
        refs = References.from_flight(flight)
    except TaqsError as exc:  # no /setpoint: nothing to measure against
        return Claims("missing", reason=str(exc), **info)
    if trajectory is None:
        return Claims("missing", reason="no trajectory to measure", **info)
    controller = "px4" if px4 else rec.controller if rec.controller in ("pd", "robust") \
        else None
    results = evaluate_claims(trajectory, refs, controller=controller, case=rec.case)
    if px4:
        held = _px4_setpoint_cover(refs, trajectory)
        results = [_px4_judgement(flight, r, held) for r in results]
    cl = replay.closed_loop if replay is not None else None
    pred = {c.claim.id: c for c in cl.claims} if cl is not None else {}
    return Claims("ok", tuple(results), pred, trajectory_source=trajectory.label, **info)


def _px4_setpoint_cover(refs: Any, trajectory: Trajectory) -> str:
    """How much of the armed time PX4 held a height and a horizontal position setpoint."""
    import numpy as np

    t = trajectory.t_s
    armed = refs.armed_on(t)
    sp = refs.setpoint_on(t)["position"][armed]
    if not sp.size:
        return "PX4 held no position setpoint while armed"
    z = 100.0 * float(np.mean(np.isfinite(sp[:, 2])))
    xy = 100.0 * float(np.mean(np.isfinite(sp[:, :2]).all(axis=1)))
    return (f"PX4 held a height setpoint over {z:.0f} % and a horizontal position setpoint "
            f"over {xy:.0f} % of the armed time")


def _px4_judgement(flight: Flight, r: ClaimResult, held: str) -> ClaimResult:
    """A claim measured on a PX4 recording, re-judged by what PX4 flew (see judge_claims)."""
    import dataclasses

    import numpy as np

    if not r.applicable:
        return dataclasses.replace(r, note=f"{r.note} ({held}; the window needs the position "
                                             "setpoint held, see replay.claim_windows)")
    if r.claim.controller is not None and r.applicable:
        return dataclasses.replace(r, passed=None, note=PX4_NOTE)
    if r.claim.id not in ATTITUDE_CLAIMS or not r.applicable or r.passed is None:
        return r
    rs, ctl = flight.topics.get("/rates_setpoint"), flight.topics.get("/control")
    if rs is None or not len(rs) or ctl is None or "phi_d_rad" not in ctl.columns:
        return r
    t = ctl.index.to_numpy(float)
    w = (t >= r.t_start_s) & (t <= r.t_end_s)
    att = ctl[["phi_d_rad", "theta_d_rad"]].to_numpy(float)[w]
    tr = rs.index.to_numpy(float)
    rates = bool(np.any((tr >= r.t_start_s) & (tr <= r.t_end_s)))
    open_frac = float(np.mean(~np.isfinite(att).all(axis=1))) if att.size else 1.0
    if rates and open_frac > 0.5:
        return dataclasses.replace(
            r, passed=None, note=(f"PX4 flew on rate setpoints alone over {100 * open_frac:.0f} "
                                  "% of the window (no vehicle_attitude_setpoint: the attitude "
                                  "loop was open): measured against zero, not judged"))
    return r
