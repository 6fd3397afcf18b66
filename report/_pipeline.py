"""Run what the report needs and is missing: EKF, identification, replay.

Each stage that fails with a :class:`taqs.errors.TaqsError` (a missing topic, data that cannot
be identified) is recorded in ``ReportInputs.stage_errors`` and the report goes on without it;
anything else is a bug and propagates. Progress: ``progress(stage)`` returns a context manager
yielding a ``(done, total)`` callback for that stage (``taqs.progress.terminal_progress`` has
that shape).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager
from typing import Any

import numpy as np
import pandas as pd

from taqs.replay import Trajectory
from taqs.report._inputs import EkfView, LogInfo, ReportInputs, SensorConsistency
from taqs.errors import NotIdentifiableError, TaqsError
from taqs.progress import ProgressCallback, null_progress

__all__ = ["StageProgress", "ekf_view", "prepare_inputs"]

StageProgress = Callable[[str], AbstractContextManager[ProgressCallback]]


@contextlib.contextmanager
def _quiet(stage: str) -> Iterator[ProgressCallback]:
    yield null_progress


def ekf_view(result: Any) -> EkfView:
    """An :class:`estimation.EstimationResult` as the report's :class:`EkfView`.

    NIS statistics use the updates the filter used (status 0 and forced accepts); the gate's
    rejections are counted.
    """
    st = result.states
    est = Trajectory(np.asarray(st.t_s, float), np.asarray(st.position_m_W, float),
                     np.asarray(st.velocity_m_s_W, float), np.asarray(st.euler_rad, float),
                     np.asarray(st.body_rates_rad_s, float),
                     label="EKF (smoothed)" if st.smoothed else "EKF (filtered)")
    fl = result.filtered
    filt = Trajectory(np.asarray(fl.t_s, float), np.asarray(fl.position_m_W, float),
                      np.asarray(fl.velocity_m_s_W, float), np.asarray(fl.euler_rad, float),
                      np.asarray(fl.body_rates_rad_s, float), label="EKF (filtered)")
    units = {"sonar": ("m",), "flow": ("rad/s", "rad/s"), "mag": ("T", "T", "T"),
             "position": ("m", "m"), "zupt": ("m/s", "m/s", "m/s"), "baro": ("m",),
             "gnss": ("m", "m"), "gnss_z": ("m",), "fake_position": ("m", "m")}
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
            units=units.get(name, ("",) * inn.shape[1])[: inn.shape[1]]))
    return EkfView(estimate=est, sensors=tuple(sensors), smoothed=bool(st.smoothed),
                   filtered=filt, raw=result)


def _run(stage: str, inp: ReportInputs, fn: Callable[[], Any]) -> Any:
    t0 = time.perf_counter()
    try:
        return fn()
    except TaqsError as exc:
        inp.stage_errors[stage] = str(exc)
        return None
    finally:
        inp.timings_s[stage] = time.perf_counter() - t0


def _identify(flight: Any, ekf: EkfView | None, log: LogInfo,
              progress: ProgressCallback) -> tuple[dict, Any]:
    """PARAMS.json content for one flight (``sysid.identify`` on the smoothed EKF states)."""
    from taqs import sysid

    estimate = None
    if ekf is not None and ekf.raw is not None:
        fr = ekf.raw.states.to_frame()
        # one array per column (copy=False keeps them apart): sysid writes into the arrays
        # it selects, which pandas' copy-on-write hands out read-only from a single block
        estimate = pd.DataFrame({c: fr[c].to_numpy(float, copy=True) for c in fr.columns},
                                index=fr.index.copy(), copy=False)
    data = sysid.channel_data_from_flight(flight, estimate=estimate,
                                          name=log.path or getattr(flight, "source", None))
    vehicle = sysid.VehicleConstants.from_metadata(getattr(flight, "metadata", {}) or {})
    result = sysid.identify([data], vehicle, progress=progress)
    if not result.success:
        raise NotIdentifiableError(f"identification: {result.message}")
    logs = [{"path": log.path or "", "sha256": log.sha256 or ""}]
    return sysid.params_to_dict(result, logs), result


def prepare_inputs(flight: Any, *, log: LogInfo | None = None,
                   params: dict[str, Any] | None = None, params_source: str = "file",
                   run_ekf: bool = True, identify: bool = True, replay: bool = True,
                   what_if: str = "basic", rho: float = 0.3, gains: Any = None,
                   disturbance: bool = True,
                   ekf_config: Any = None, progress: StageProgress | None = None
                   ) -> ReportInputs:
    """Everything a report shows, computing what is not given.

    Parameters
    ----------
    flight : flightlog.Flight
    log : LogInfo, optional
        Path, hash and size of the log file (gathered by the caller).
    params : dict, optional
        PARAMS.json content; when None and ``identify``, identification runs on this flight.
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
    ekf_config : estimation.EkfConfig, optional
    progress : callable, optional
        ``progress(stage)`` -> context manager yielding a ``(done, total)`` callback.
    """
    prog = progress or _quiet
    inp = ReportInputs(flight=flight, log=log or LogInfo(path=getattr(flight, "source", None)))
    if run_ekf:
        def ekf() -> EkfView:
            from taqs.estimation import run_ekf as _run_ekf

            with prog("EKF") as cb:
                t0 = time.perf_counter()
                res = _run_ekf(flight, ekf_config, smooth=True, progress=cb)
                view = ekf_view(res)
            if not res.success:
                inp.stage_errors["ekf"] = f"the EKF diverged: {res.message}"
                return None  # type: ignore[return-value]
            return EkfView(view.estimate, view.sensors, view.smoothed, view.filtered,
                           time.perf_counter() - t0, raw=res)

        inp.ekf = _run("ekf", inp, ekf)
    else:
        inp.stage_errors["ekf"] = "not run (--no-ekf)"
    from taqs.report._sec_flight import best_trajectory

    recorded = best_trajectory(inp)
    if params is not None:
        inp.params, inp.params_source = params, params_source
    elif identify:
        def ident() -> tuple[dict, Any]:
            with prog("identification") as cb:
                return _identify(flight, inp.ekf, inp.log, cb)

        got = _run("identification", inp, ident)
        if got is not None:
            inp.params, inp.sysid_result = got
            inp.params_source = "identified"
    else:
        inp.stage_errors["identification"] = "no PARAMS.json given and identification not run"
    if replay:
        def rep() -> Any:
            from taqs.replay import replay_flight

            with prog("replay") as cb:
                return replay_flight(flight, inp.params, recorded=recorded, gains=gains,
                                     what_if=what_if, rho=rho, disturbance=disturbance,
                                     progress=cb)

        inp.replay = _run("replay", inp, rep)
    else:
        inp.stage_errors["replay"] = "not run (--no-replay)"
    return inp
