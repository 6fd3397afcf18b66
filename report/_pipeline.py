"""The report's inputs from the single-flight pipeline (:func:`pipeline.run_flight`).

The report never runs the numerics itself: :func:`prepare_inputs` runs the pipeline on the
flight and hands its typed results to the renderer as a :class:`ReportInputs`. Each stage that
fails with a :class:`taqs.errors.TaqsError` is recorded in ``ReportInputs.stage_errors`` and
the report goes on without it. Progress: ``progress(stage)`` returns a context manager
yielding a ``(done, total)`` callback for that stage (``taqs.progress.terminal_progress`` has
that shape).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from taqs.estimation import EkfConfig
from taqs.estimation import EstimationResult
from taqs.flightlog import Flight
from taqs.pipeline import LogRef
from taqs.pipeline import FlightRun, StageProgress, run_flight
from taqs.pipeline import ekf_trajectory
from taqs.replay import Trajectory
from taqs.report._inputs import EkfView, LogInfo, ReportInputs, SensorConsistency
from taqs.sysid import IdentifiedParams

__all__ = ["StageProgress", "ekf_view", "inputs_from_run", "prepare_inputs"]

#: innovation units by sensor (the report's axis labels)
_UNITS = {"sonar": ("m",), "flow": ("rad/s", "rad/s"), "mag": ("T", "T", "T"),
          "position": ("m", "m"), "zupt": ("m/s", "m/s", "m/s"), "baro": ("m",),
          "gnss": ("m", "m"), "gnss_z": ("m",), "fake_position": ("m", "m")}


def ekf_view(result: EstimationResult, elapsed_s: float | None = None, *,
             estimate: Trajectory | None = None) -> EkfView:
    """An :class:`estimation.EstimationResult` as the report's :class:`EkfView`.

    NIS statistics use the updates the filter used (status 0 and forced accepts); the gate's
    rejections are counted. ``estimate``: ``pipeline.ekf_trajectory(result)`` when the caller
    already has it (the state source's trajectory): not made a second time (an hour at 1 kHz
    is 0.37 GB per copy).
    """
    sensors = []
    for name, tr in result.innovations.items():
        status = np.asarray(tr.status)
        used = (status == 0) | (status == 3)
        cons = result.consistency.get(name)
        rejected = int(cons.n_rejected) if cons is not None else int(np.sum(status == 1))
        # (n_events, dof), also for a sensor with no events (reshape(0, -1) is ambiguous)
        inn = np.asarray(tr.innovation, float).reshape(np.size(tr.t_s), max(int(tr.dof), 1))
        sensors.append(SensorConsistency(
            name=name, t_s=np.asarray(tr.t_s, float)[used], innovation=inn[used],
            nis=np.asarray(tr.nis, float)[used], dof=int(tr.dof), rejected=rejected,
            units=_UNITS.get(name, ("",) * inn.shape[1])[: inn.shape[1]]))
    return EkfView(estimate=estimate if estimate is not None else ekf_trajectory(result),
                   sensors=tuple(sensors),
                   smoothed=bool(result.states.smoothed),
                   filtered=(ekf_trajectory(result, filtered=True)
                             if np.size(result.filtered.t_s) else None), elapsed_s=elapsed_s,
                   raw=result)


def inputs_from_run(run: FlightRun, log: LogInfo | None = None) -> ReportInputs:
    """A :class:`ReportInputs` of a pipeline run (nothing recomputed)."""
    ekf = None
    est = run.estimation
    if est is not None and est.success:
        src = run.state_source
        same = src is not None and src.kind == "ekf" and run.trajectory is not None
        ekf = ekf_view(est, run.timings_s.get("ekf"), estimate=run.trajectory if same else None)
    ident = run.identification
    return ReportInputs(
        flight=run.flight, log=log or LogInfo(path=run.flight.source), ekf=ekf,
        params=dict(run.params.document) if run.params is not None else None,
        params_source=run.params_source,
        sysid_result=ident.result if ident is not None else None, replay=run.replay,
        stage_errors=dict(run.errors), timings_s=dict(run.timings_s),
        state_source=run.state_source, trajectory=run.trajectory, claims=run.claims,
        ekf_verdict=run.verdict if est is not None else None)


def prepare_inputs(flight: Flight, *, log: LogInfo | None = None,
                   params: IdentifiedParams | Mapping[str, Any] | None = None,
                   params_source: str = "file",
                   run_ekf: bool = True, identify: bool = True, replay: bool = True,
                   what_if: str = "basic", rho: float = 0.3, gains: Any = None,
                   disturbance: bool = True, state_source: str = "auto",
                   ekf_config: EkfConfig | None = None, progress: StageProgress | None = None
                   ) -> ReportInputs:
    """Everything a report shows: :func:`pipeline.run_flight` on ``flight``.

    Parameters
    ----------
    flight : flightlog.Flight
    log : LogInfo, optional
        Path, hash and size of the log file (gathered by the caller).
    params : sysid.IdentifiedParams or PARAMS.json document, optional
        Given parameters; when None and ``identify``, identification runs on this flight.
    params_source : str
        What ``params`` is, for the report (default ``"file"``).
    run_ekf, identify, replay : bool
        Stages to run.
    what_if : {"none", "basic", "full"}
        The replay's what-if sweep.
    rho : float
        Relative move of each b_i in the full sweep.
    gains : controller.ControllerGains, optional
        Overrides the log's controller gains.
    disturbance : bool
        Inject the recorded equivalent disturbance into the replays.
    state_source : {"auto", "ekf", "onboard"}
        :func:`pipeline.choose_state_source`.
    ekf_config : estimation.EkfConfig, optional
    progress : callable, optional
        ``progress(stage)`` -> context manager yielding a ``(done, total)`` callback.

    Example
    -------
    >>> from taqs.flightlog import read_flight
    >>> inp = prepare_inputs(read_flight("data/samples/hover_robust.mcap"), what_if="none")
    >>> # a hover of the hard world identifies no b_i: pass params= from its identification flight
    >>> inp.params_source, inp.state_source.kind, inp.claims.status
    (None, 'ekf', 'ok')
    """
    info = log or LogInfo(path=flight.source)
    run = run_flight(flight, log=LogRef(info.path or "", info.sha256 or ""), params=params,
                     run_ekf=run_ekf, identify=identify, replay=replay,
                     state_source=state_source, ekf_config=ekf_config, what_if=what_if,
                     rho=rho, gains=gains, disturbance=disturbance, progress=progress,
                     keep_filtered=False)  # the report draws the smoothed states alone
    inp = inputs_from_run(run, info)
    if params is not None:
        inp.params_source = params_source
    return inp

