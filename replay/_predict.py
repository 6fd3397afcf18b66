"""Cross-flight validation: from flight A of a vehicle, predict flight B's figures.

What is taken from A: the identified model (and its b_i std), the flight computer's estimate
error (its per-channel spectrum, :mod:`replay.feedback`) and the air (the disturbance process,
:mod:`replay.disturbance`). What is taken from B: its controller (``taqs.flight`` controller,
``taqs.controller`` gains, ``taqs.vehicle`` nominal values), its references (``/setpoint``),
its arming and its initial state. The Monte Carlo replays (:mod:`replay.montecarlo`) give each
of the paper's figures as a median and a 90 % interval; B's recording is measured the same way
(:func:`replay.evaluate_claims`) and each figure is judged inside or outside.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from taqs.replay._claims import evaluate_claims
from taqs.replay._closed_loop import ReplayConfig
from taqs.replay._disturbance import Disturbance, DisturbanceProcess, fit_disturbance_process
from taqs.replay._feedback import FeedbackError
from taqs.replay._model import identified_model
from taqs.replay._montecarlo import (
    ClaimInterval, ControllerSpec, McCaseSpec, MonteCarloCase, MonteCarloConfig, run_monte_carlo,
)
from taqs.replay._normalised import control_units
from taqs.replay._trajectory import References, Trajectory
from taqs.errors import ConfigError, ProfileError

__all__ = ["ClaimPrediction", "FlightSource", "Prediction", "predict_flight", "prediction_source"]


#: why a ``figures_only`` prediction flew nothing
NO_FIGURE = ("flight B has no figure of the paper to compare (no claim's window applies): "
             "no realisation flown")


@dataclass(frozen=True)
class ClaimPrediction:
    """One figure of flight B: recorded, predicted from A, and whether it fell inside."""

    claim_id: str
    text: str
    band: float
    unit: str
    recorded: float
    recorded_passed: bool | None
    interval: ClaimInterval
    inside: bool

    def as_dict(self) -> dict[str, Any]:
        return {"id": self.claim_id, "claim": self.text, "band": self.band, "unit": self.unit,
                "recorded": self.recorded, "recorded_passed": self.recorded_passed,
                "predicted": self.interval.as_dict(), "inside": self.inside}


@dataclass(frozen=True)
class Prediction:
    """Flight B predicted from flight A."""

    controller: str
    case: MonteCarloCase
    claims: tuple[ClaimPrediction, ...]
    source: dict[str, str]

    @property
    def n_inside(self) -> int:
        return sum(1 for c in self.claims if c.inside)

    def as_dict(self) -> dict[str, Any]:
        return {"format": "taqs.prediction", "controller": self.controller,
                "source": dict(self.source), "monte_carlo": self.case.as_dict(),
                "claims": [c.as_dict() for c in self.claims],
                "inside": self.n_inside, "compared": len(self.claims)}


def _template(recorded: Trajectory, refs: References, sonar_height_m: float,
              control_rate_hz: float) -> Disturbance:
    """B's time base and airborne mask (armed and off the ground), for the air's realisations."""
    dt = 1.0 / control_rate_hz
    t0, t1 = float(recorded.t_s[0]), float(recorded.t_s[-1])
    t = t0 + dt * np.arange(max(math.floor((t1 - t0) / dt) + 1, 1))
    z = np.interp(t, recorded.t_s, np.nan_to_num(recorded.position_m_W[:, 2], nan=0.0))
    air = refs.armed_on(t) & (z > sonar_height_m + 0.05)
    return Disturbance(t, np.zeros((t.size, 3)), 0.0, np.zeros((t.size, 3)), air)


@dataclass(frozen=True)
class FlightSource:
    """What flight B's prediction takes from flight A: its replay model, the flight
    computer's estimate error (None: perfect state feedback) and the air (None: still air)."""

    model: Any
    feedback: FeedbackError | None
    process: DisturbanceProcess | None


def prediction_source(flight_a: Any, params_a: dict[str, Any] | None,
                      recorded_a: Trajectory) -> FlightSource:
    """A's model, estimate error and air, as :func:`replay.replay_flight` derives them
    (default :class:`ReplayConfig`) before it replays anything: the replays themselves (closed
    and open loop) are not needed for a prediction and are not flown."""
    from taqs.replay._suite import _control, _feedback, _inputs, _recorded_disturbance
    from taqs.sysid import IdentifiedParams

    if isinstance(params_a, IdentifiedParams):
        params_a = dict(params_a.document)  # as replay_flight reads it
    errors: dict[str, str] = {}
    inp = _inputs(flight_a, params_a, recorded_a, None, ReplayConfig(), errors)
    model = identified_model(inp.params, inp.md, geometry=inp.geometry)
    dist = _recorded_disturbance(inp.recorded, _control(flight_a, inp.norm), model, inp.config,
                                 errors)
    fb = _feedback(flight_a, inp.recorded, dist, inp.config, errors)
    process = fit_disturbance_process(dist, inp.recorded) if dist is not None else None
    return FlightSource(model, fb, process)


def predict_flight(flight_a: Any, params_a: dict[str, Any] | None, recorded_a: Trajectory,
                   flight_b: Any, recorded_b: Trajectory, *, gains_b: Any = None,
                   mc: MonteCarloConfig | None = None,
                   source_a: FlightSource | None = None,
                   figures_only: bool = False) -> Prediction:
    """Predict flight B's figures from flight A (see the module docstring).

    Parameters
    ----------
    flight_a, flight_b : flightlog.Flight
    params_a : dict or None
        PARAMS.json content identified on A (None: A's nominal vehicle).
    recorded_a, recorded_b : Trajectory
        Our smoothed state of each flight (the estimate error is A's onboard estimate minus
        ``recorded_a``; B's figures are measured on ``recorded_b``).
    gains_b : controller.ControllerGains, optional
        Overrides B's logged gains.
    mc : MonteCarloConfig
    source_a : FlightSource, optional
        A's model, estimate error and air when the caller has them already
        (:func:`prediction_source` of these ``flight_a``, ``params_a``, ``recorded_a``, or the
        same fields of A's own :func:`replay.replay_flight` suite); then ``flight_a`` is only
        read for its metadata.
    figures_only : bool
        Fly no realisation when flight B has no figure of the paper to compare (no claim's
        window applies to it): the prediction then has no figure and an empty case (``n``
        0, the reason in its ``messages``).
    """
    from taqs.controller import RotorGeometry
    from taqs.replay._suite import flown_controller, nominal_vehicle, resolve_gains

    for name, fl in (("A", flight_a), ("B", flight_b)):
        units = control_units(dict(getattr(fl, "metadata", {}) or {}))
        if units != "newton":
            raise ProfileError(f"predict: flight {name} has commands in {units} units; "
                               "cross-flight prediction knows newton units",
                               topic="/control")
    suite_a = source_a if source_a is not None else prediction_source(flight_a, params_a,
                                                                      recorded_a)
    md_b = dict(getattr(flight_b, "metadata", {}) or {})
    refs_b = References.from_flight(flight_b)
    g, g_src = resolve_gains(md_b, gains_b)
    geometry = RotorGeometry.from_metadata(md_b) if md_b.get("taqs.vehicle") else None
    ctrl = flown_controller(md_b)
    spec = McCaseSpec("predicted", f"flight B's {ctrl} controller and references, flight A's "
                      "model, estimate error and air", ControllerSpec(
                          g, nominal_vehicle(md_b), geometry, ctrl == "robust"), ctrl,
                      "realised" if suite_a.feedback is not None else "none")
    like = _template(recorded_b, refs_b, suite_a.model.vehicle.sonar_height_m, 100.0)
    # A's estimate error, its size per flight phase taken on B's references
    fb_b = suite_a.feedback.for_references(refs_b) if suite_a.feedback is not None else None
    rec = evaluate_claims(recorded_b, refs_b, controller=ctrl,
                          case=md_b.get("taqs.flight", {}).get("case"))
    if figures_only and not any(c.applicable and c.passed is not None for c in rec):
        case = MonteCarloCase(spec.name, spec.description, 0, 0, {}, 0.0, spec.feedback, False,
                              (NO_FIGURE,))
    else:
        case = run_monte_carlo([spec], recorded_b, refs_b, params_a, dict(flight_a.metadata),
                               geometry=geometry, feedback=fb_b,
                               process=suite_a.process, like=like if suite_a.process else None,
                               mc=mc)[0]
        if case.n_ok == 0:
            raise ConfigError("predict: no realisation of flight B could be replayed: "
                              + "; ".join(case.messages))
    out = []
    for c in rec:
        iv = case.intervals.get(c.claim.id)
        if iv is None or not c.applicable or c.passed is None or not iv.n:
            continue
        out.append(ClaimPrediction(c.claim.id, c.claim.text, c.claim.band, c.claim.unit,
                                   c.measured, c.passed, iv, iv.contains(c.measured)))
    src = {"model": "flight A (identified)" if params_a else "flight A (nominal vehicle)",
           "estimate_error": "flight A" if suite_a.feedback is not None else "none",
           "air": "flight A" if suite_a.process is not None else "still",
           "controller": f"flight B ({ctrl}, gains from {g_src})",
           "references": "flight B /setpoint"}
    return Prediction(ctrl, case, tuple(out), src)
