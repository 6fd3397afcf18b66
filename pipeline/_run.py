"""``run_flight``: the single-flight pipeline, Flight -> EstimationResult -> Identification ->
ReplaySuite -> Claims, with the one rule of each stage (:mod:`pipeline.ekf`,
:mod:`pipeline.state`, :mod:`pipeline.identification`, :mod:`pipeline.claims`).

A stage that fails with a :class:`taqs.errors.TaqsError` (a missing topic, data that cannot be
identified) is recorded in ``FlightRun.errors`` and the run goes on without it; anything else
is a bug and propagates. Progress: ``progress(stage)`` returns a context manager yielding a
``(done, total)`` callback for that stage (``taqs.progress.terminal_progress`` has that shape).
"""

from __future__ import annotations

import contextlib
import re
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import AbstractContextManager
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, TypeVar

from taqs.estimation import EkfConfig
from taqs.estimation import EstimationResult
from taqs.flightlog import Flight
from taqs.pipeline._claims import Claims, judge_claims
from taqs.pipeline._ekf import EkfVerdict, ekf_verdict, run_estimation
from taqs.pipeline._identification import (
    Identification, LogRef, as_params, channel_data, identify_flights,
)
from taqs.pipeline._state import StateSource, choose_state_source, state_trajectory
from taqs.sysid import IdentificationConfig, VehicleConstants
from taqs.sysid import IdentifiedParams
from taqs.errors import NotIdentifiableError, TaqsError
from taqs.progress import ProgressCallback, null_progress

if TYPE_CHECKING:  # taqs.replay loads when a replay runs (identify-params never does)
    from taqs.replay import ReplaySuite, Trajectory

__all__ = ["FlightRun", "StageProgress", "identify_flight", "replay_on", "run_flight"]

StageProgress = Callable[[str], AbstractContextManager[ProgressCallback]]
T = TypeVar("T")


@contextlib.contextmanager
def _quiet(stage: str) -> Iterator[ProgressCallback]:
    yield null_progress


@dataclass
class FlightRun:
    """Every stage's typed output for one flight (None where a stage did not run or failed;
    ``errors`` says why, by stage: ``"ekf"``, ``"identification"``, ``"replay"``, ``"claims"``).

    ``params_source`` is ``"file"`` (given) or ``"identified"`` (by this run).
    """

    flight: Flight
    log: LogRef
    estimation: EstimationResult | None = None
    verdict: EkfVerdict | None = None
    state_source: StateSource | None = None
    trajectory: Trajectory | None = None
    identification: Identification | None = None
    params: IdentifiedParams | None = None
    params_source: str | None = None
    replay: ReplaySuite | None = None
    claims: Claims | None = None
    errors: dict[str, str] = field(default_factory=dict)
    timings_s: dict[str, float] = field(default_factory=dict)


def _stage(run: FlightRun, name: str, fn: Callable[[], T]) -> T | None:
    t0 = time.perf_counter()
    try:
        return fn()
    except TaqsError as exc:
        run.errors[name] = str(exc)
        return None
    finally:
        run.timings_s[name] = time.perf_counter() - t0


def identify_flight(flight: Flight, source: StateSource,
                    estimation: EstimationResult | None = None, *, log: LogRef | None = None,
                    vehicle: VehicleConstants | None = None,
                    config: IdentificationConfig | None = None, rate_source: str = "gyro",
                    progress: ProgressCallback | None = None) -> Identification:
    """Identify the vehicle from one flight on the states of ``source`` (any outcome:
    ``.success`` says whether anything was identified)."""
    log = log or LogRef(flight.source or "", "", source)
    if log.state_source is None:
        log = LogRef(log.path, log.sha256, source)
    data = channel_data(flight, source, estimation, rate_source=rate_source,
                        name=log.path or flight.source)
    vehicle = vehicle or VehicleConstants.from_metadata(flight.metadata)
    return identify_flights([data], [log], vehicle, config, progress=progress)


def replay_on(flight: Flight, params: IdentifiedParams | None, trajectory: Trajectory, *,
              what_if: str = "basic", rho: float = 0.3, gains: Any = None,
              disturbance: bool = True, monte_carlo: bool = True,
              progress: ProgressCallback | None = None) -> ReplaySuite:
    """``replay.replay_flight`` from the state source's trajectory (``monte_carlo``: the
    replays as intervals over realisations of the noise, the air and b_i)."""
    from taqs.replay import replay_flight

    return replay_flight(flight, params, recorded=trajectory, gains=gains,
                         what_if=what_if, rho=rho, disturbance=disturbance,
                         monte_carlo=monte_carlo, progress=progress)


def run_flight(flight: Flight, *, log: LogRef | None = None,
               params: IdentifiedParams | Mapping[str, Any] | None = None,
               run_ekf: bool = True, identify: bool = True, replay: bool = True,
               state_source: str = "auto", ekf_config: EkfConfig | None = None,
               smooth: bool = True, what_if: str = "basic", rho: float = 0.3,
               gains: Any = None, disturbance: bool = True,
               progress: StageProgress | None = None, keep_filtered: bool = True) -> FlightRun:
    """Run the toolkit on one flight.

    Parameters
    ----------
    flight : flightlog.Flight
    log : LogRef, optional
        Path and sha256 of the log file (recorded in PARAMS.json).
    params : IdentifiedParams or PARAMS.json document, optional
        Given parameters (``params_source = "file"``); else identified when ``identify``.
    run_ekf, identify, replay : bool
        Stages to run.
    state_source : {"auto", "ekf", "onboard"}
        :func:`pipeline.choose_state_source`.
    ekf_config : estimation.EkfConfig, optional
        Default :func:`pipeline.ekf_config_for` (by metadata).
    what_if, rho, gains, disturbance
        The replay's settings (:func:`replay.replay_flight`).
    progress : callable, optional
        ``progress(stage)`` -> context manager yielding a ``(done, total)`` callback.
    keep_filtered : bool
        Keep the EKF's filtered trajectory beside the smoothed one (``run.estimation.filtered``;
        False: its verdicts, NEES and accuracy are kept, its rows released: one trajectory in
        memory, what the report and the batch use).

    Example
    -------
    >>> from taqs.flightlog import read_flight
    >>> run = run_flight(read_flight("data/samples/hover_robust.mcap"), what_if="none")
    >>> # a hover of the hard world: feedback-only commands, so no b_i (errors say why)
    >>> run.state_source.kind, run.verdict.consistent, sorted(run.errors)
    ('ekf', True, ['identification'])
    >>> run.params is None, run.claims.status, run.claims.passed
    (True, 'ok', 2)
    """
    prog = progress or _quiet
    run = FlightRun(flight=flight, log=log or LogRef(flight.source or "", ""))
    if run_ekf:
        run.estimation = _stage(run, "ekf", lambda: _ekf(flight, ekf_config, smooth, prog,
                                                         keep_filtered))
        if run.estimation is not None:
            run.verdict = ekf_verdict(run.estimation)
            if not run.estimation.success:
                run.errors["ekf"] = f"the EKF diverged: {run.estimation.message}"
    else:
        run.errors["ekf"] = "not run (--no-ekf)"
    ok_est = run.estimation if run.estimation is not None and run.estimation.success else None
    run.state_source = _stage(run, "state", lambda: choose_state_source(
        flight, state_source, estimation=ok_est, ekf_ran=ok_est is not None))
    if run.state_source is not None:
        src = run.state_source
        run.trajectory = _stage(run, "state", lambda: state_trajectory(flight, src, ok_est))
        run.log = LogRef(run.log.path, run.log.sha256, src)
    if params is not None:
        run.params, run.params_source = as_params(params), "file"
    elif identify and run.state_source is not None:
        run.identification = _stage(run, "identification",
                                    lambda: _identify(run, ok_est, prog))
        if run.identification is not None:
            run.params, run.params_source = run.identification.params, "identified"
    elif identify:
        run.errors["identification"] = "no state to identify from"
    else:
        run.errors["identification"] = "no PARAMS.json given and identification not run"
    missing_b = _unidentified_b(flight, run)
    verdict: str | None = None
    if replay and run.trajectory is not None and missing_b is not None:
        # normalised units (PX4): no nominal vehicle can stand in for an unidentified b
        verdict = f"not run: model not identified ({missing_b})"
        run.errors["replay"] = verdict
    elif replay and run.trajectory is not None:
        traj = run.trajectory

        def rep() -> ReplaySuite:
            with prog("replay") as cb:
                return replay_on(flight, run.params, traj, what_if=what_if, rho=rho,
                                 gains=gains, disturbance=disturbance, progress=cb)

        run.replay = _stage(run, "replay", rep)
    elif replay:
        run.errors["replay"] = "no recorded trajectory to replay from"
    else:
        run.errors["replay"] = "not run (--no-replay)"
    if run.replay is not None:
        verdict = "replayed"
    elif verdict is None:
        verdict = f"not run: {run.errors.get('replay', 'replay not requested')}"
    run.claims = judge_claims(flight, run.trajectory, run.replay, replay_verdict=verdict,
                              replay_model=_replay_model(run) if run.replay is not None
                              else None)
    return run


#: the input gains the replay needs identified (or given) in normalised units
REPLAY_GAINS = ("b_phi", "b_theta", "b_psi")


def _unidentified_b(flight: Flight, run: FlightRun) -> str | None:
    """Why the replay of a flight in normalised units cannot run (a b_i neither identified
    nor given), or None: such a flight has no nominal vehicle to fall back on."""
    from taqs.flightlog import vehicle_record

    if vehicle_record(flight.metadata).control_units != "normalised":
        return None
    if run.params is None:
        why = run.errors.get("identification", "no PARAMS.json")
        rse = re.findall(r"(b_phi|b_theta|b_psi): relative standard error (\d+%)", why)
        if rse:  # the identification's own reasons, one per b
            why = ", ".join(f"{b} {e}" for b, e in rse) + " relative standard error"
        elif len(why) > 200:
            why = why[:200] + "..."
        return f"no b_i identified or given: {why}"
    doc = run.params.document.get("parameters", {})
    bad = [b for b in REPLAY_GAINS
           if (doc.get(b) or {}).get("status") not in ("identified", "weak")
           or (doc.get(b) or {}).get("value") is None]
    if bad:
        return ", ".join(bad) + " not identified (status not identified/weak)"
    return None


def _replay_model(run: FlightRun) -> str:
    """What the replay ran on: the source of its parameters and their b_i."""
    if run.params is None:
        return "the nominal vehicle of the log's taqs.vehicle record (nothing identified)"
    doc = run.params.document.get("parameters", {})
    bs = ", ".join(f"{b} = {doc[b]['value']:.3g} ({doc[b].get('status')})" for b in REPLAY_GAINS
                   if (doc.get(b) or {}).get("value") is not None)
    src = "PARAMS.json given" if run.params_source == "file" else "identified on this flight"
    return f"{src}: {bs}" if bs else src


def _ekf(flight: Flight, config: EkfConfig | None, smooth: bool,
         prog: StageProgress, keep_filtered: bool = True) -> EstimationResult:
    with prog("EKF") as cb:
        return run_estimation(flight, config, smooth=smooth, progress=cb,
                              keep_filtered=keep_filtered)


def _identify(run: FlightRun, estimation: EstimationResult | None,
              prog: StageProgress) -> Identification:
    assert run.state_source is not None
    with prog("identification") as cb:
        ident = identify_flight(run.flight, run.state_source, estimation, log=run.log,
                                progress=cb)
    if not ident.success:
        raise NotIdentifiableError(f"identification: {ident.result.message}")
    return ident
