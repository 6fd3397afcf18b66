"""The claims stage: the paper's figures judged once, on the state source's trajectory.

``claims.json``, the fleet table, ``summary.json`` and the report's table all show this one
:class:`Claims`: the 95th percentile of the absolute error over each claim's window against
``/setpoint`` (attitude against the ``/control`` attitude setpoint), measured on the trajectory
of :mod:`pipeline.state`'s rule, with the closed-loop replay's prediction beside it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from taqs.flightlog import Flight
from taqs.replay import ClaimResult
from taqs.replay import ReplaySuite
from taqs.replay import Trajectory
from taqs.errors import TaqsError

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
        if self.status != "ok":
            return {"status": self.status, "statistic": "p95_abs", "definition": DEFINITION,
                    "reason": self.reason, "items": []}
        pj = [p for p in self.predicted.values() if p.passed is not None]
        return {"status": "ok", "statistic": "p95_abs", "definition": DEFINITION,
                "trajectory_source": self.trajectory_source, "items": self.items(),
                "passed": self.passed, "judged": len(self.judged),
                "replay_passed": sum(1 for p in pj if p.passed) if self.predicted else None,
                "replay_judged": len(pj) if self.predicted else None}


def judge_claims(flight: Flight, trajectory: Trajectory | None,
                 replay: ReplaySuite | None = None) -> Claims:
    """Judge the paper's claims on ``trajectory`` (the state source's) of ``flight``.

    The controller and case come from the ``taqs.flight`` record; a claim for the other
    controller is measured but not judged.
    """
    from taqs.flightlog import flight_record
    from taqs.replay import evaluate_claims
    from taqs.replay import References

    try:
        refs = References.from_flight(flight)
    except TaqsError as exc:  # no /setpoint: nothing to measure against
        return Claims("missing", reason=str(exc))
    if trajectory is None:
        return Claims("missing", reason="no trajectory to measure")
    rec = flight_record(flight.metadata)
    controller = rec.controller if rec.controller in ("pd", "robust") else None
    results = evaluate_claims(trajectory, refs, controller=controller, case=rec.case)
    cl = replay.closed_loop if replay is not None else None
    pred = {c.claim.id: c for c in cl.claims} if cl is not None else {}
    return Claims("ok", tuple(results), pred, trajectory_source=trajectory.label)
