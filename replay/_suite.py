"""Everything replay does for one flight: closed loop as flown, open loop, the what-if sweep.

Gains, in order of precedence: the ``gains`` argument (the CLI reads a config file into it),
the log's ``taqs.controller`` metadata record, the paper's Section 5 values. The controller
replayed as "flown" is the one the log's ``taqs.flight`` record names (``pd`` or ``robust``;
``robust`` when it says nothing). The nominal vehicle the controller is given is the log's
``taqs.vehicle`` record, as on the vehicle. A flight in normalised units (PX4) is replayed in
rotor-command units with the paper's PD gains rescaled to the identified b
(:mod:`replay.normalised`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from taqs.replay._closed_loop import ClosedLoopResult, ReplayConfig, replay_closed_loop
from taqs.replay._disturbance import (
    Disturbance, DisturbanceProcess, equivalent_disturbance, fit_disturbance_process,
)
from taqs.replay._feedback import FeedbackError, feedback_error
from taqs.replay._model import IdentifiedModel, ParamsLike, identified_model, vehicle_record
from taqs.replay._montecarlo import (
    ControllerSpec, McCaseSpec, MonteCarloCase, MonteCarloConfig, run_monte_carlo,
)
from taqs.replay._normalised import (
    NormalisedUnits, control_units, normalised_control, normalised_replay_inputs, rescaled_gains,
)
from taqs.replay._open_loop import OpenLoopResult, replay_open_loop
from taqs.replay._trajectory import References, Trajectory
from taqs.replay._whatif import WhatIfCase, run_what_if, what_if_cases
from taqs.flightlog import Flight
from taqs.sysid import IdentifiedParams
from taqs.errors import ProfileError, TaqsError
from taqs.progress import ProgressCallback

__all__ = [
    "ReplaySuite",
    "flown_controller",
    "nominal_vehicle",
    "replay_flight",
    "resolve_gains",
]


@dataclass(frozen=True)
class ReplaySuite:
    """The replays of one flight.

    ``errors`` maps a part (``"closed_loop"``, ``"open_loop"``, ``"what_if"``) that could not
    run to the one-line reason. ``normalised`` is set for a flight in normalised units
    (:mod:`replay.normalised`): then the model, gains, thrusts and ``u`` of every replay are in
    rotor-command units (one "newton" is one full motor command).
    """

    model: IdentifiedModel
    gains: Any
    gains_source: str
    controller: str
    recorded: Trajectory
    closed_loop: ClosedLoopResult | None
    open_loop: OpenLoopResult | None
    what_if: tuple[WhatIfCase, ...] = ()
    errors: dict[str, str] = field(default_factory=dict)
    rho: float = 0.3
    disturbance: Disturbance | None = None
    normalised: NormalisedUnits | None = None
    feedback: FeedbackError | None = None
    process: DisturbanceProcess | None = None
    monte_carlo: tuple[MonteCarloCase, ...] = ()
    mc_config: MonteCarloConfig | None = None

    def mc_case(self, name: str) -> MonteCarloCase | None:
        """The Monte Carlo case ``name`` (``"as_flown"``, ``"pd"``, ``"robust"``), or None."""
        for c in self.monte_carlo:
            if c.name == name:
                return c
        return None


def resolve_gains(metadata: dict[str, Any], gains: Any = None) -> tuple[Any, str]:
    """The controller gains and where they came from ("argument", "log metadata", "paper")."""
    from taqs.controller import ControllerGains
    from taqs.controller import GAINS_RECORD

    if gains is not None:
        return gains, "argument"
    rec = metadata.get(GAINS_RECORD)
    if rec:
        return ControllerGains.from_metadata(metadata), f"log metadata ({GAINS_RECORD})"
    # some recorders put them in the flight record as "gain.<name>"
    flight_rec = metadata.get("taqs.flight", {}) or {}
    alt = {k[len("gain."):]: v for k, v in flight_rec.items() if k.startswith("gain.")}
    if alt:
        return ControllerGains.from_metadata(alt, source="taqs.flight gain.*"), \
            "log metadata (taqs.flight gain.*)"
    return ControllerGains(), "paper (Section 5)"


def nominal_vehicle(metadata: dict[str, Any]) -> Any:
    """The controller's nominal vehicle from ``taqs.vehicle`` (with other recorders' spellings)."""
    from taqs.controller import NominalVehicle
    from taqs.controller import VEHICLE_RECORD

    if not metadata.get(VEHICLE_RECORD):
        return NominalVehicle()
    return NominalVehicle.from_metadata({VEHICLE_RECORD: vehicle_record(metadata)})


def flown_controller(metadata: dict[str, Any]) -> str:
    """``"pd"`` or ``"robust"``: what the log says was flown (default robust)."""
    c = str(metadata.get("taqs.flight", {}).get("controller", "robust")).strip().lower()
    return "pd" if c == "pd" else "robust"


#: a recorded position moving faster than this (m/s) is an invalid estimate, not a flight
_MAX_SPEED_M_S = 100.0


def implausible_from(recorded: Trajectory) -> float | None:
    """The first time (s) where the recorded position jumps faster than
    :data:`_MAX_SPEED_M_S` (PX4's estimate after a failsafe), or None."""
    dt = np.diff(recorded.t_s)
    step = np.linalg.norm(np.diff(recorded.position_m_W, axis=0), axis=1)
    bad = np.nonzero((dt > 0) & (step > _MAX_SPEED_M_S * np.maximum(dt, 1e-6)))[0]
    return float(recorded.t_s[bad[0]]) if bad.size else None


def replay_flight(flight: Flight, params: ParamsLike, *,
                  recorded: Trajectory | None = None, gains: Any = None,
                  what_if: str = "basic", rho: float = 0.3, horizon_s: float = 1.0,
                  disturbance: bool = True,
                  config: ReplayConfig | None = None,
                  feedback: bool = True,
                  monte_carlo: MonteCarloConfig | None | bool = True,
                  progress: ProgressCallback | None = None) -> ReplaySuite:
    """Replay a flight on its identified model.

    Parameters
    ----------
    flight : flightlog.Flight
        Needs ``/setpoint`` (closed loop) and ``/control`` (open loop, arming).
    params : sysid.IdentifiedParams, PARAMS.json mapping, or None
        The identified parameters; None replays on the nominal vehicle of the metadata.
    recorded : Trajectory, optional
        The recorded trajectory to start from and compare with (the EKF estimate); default
        the log's ``/state_estimate``.
    gains : controller.ControllerGains, optional
        Overrides the log's gains.
    what_if : {"none", "basic", "full"}
        The sweep (:func:`replay.what_if_cases`).
    rho : float
        Relative move of each b_i in the full sweep.
    horizon_s : float
        Open-loop window, s.
    disturbance : bool
        Inject the recorded equivalent disturbance (:mod:`replay.disturbance`) into the
        closed-loop replays (needs ``/control``); False replays in still air.
    feedback : bool
        Feed the replayed controller the flight computer's estimate error
        (:mod:`replay.feedback`: ``/state_estimate`` minus ``recorded``): recorded where the
        replay follows the recording (as flown), realised from its spectrum in the what-if
        cases. Needs ``recorded`` to be another estimate than ``/state_estimate``.
    monte_carlo : MonteCarloConfig or bool
        Run the Monte Carlo replays (:mod:`replay.montecarlo`): the flight as flown and the
        basic what-if pair, each over realisations of the air, the estimate error and b_i;
        True uses the defaults, False or None skips them.
    progress : callable, optional
        ``progress(done, total)`` over the replays run.
    """
    from taqs.controller import RobustController

    if isinstance(params, IdentifiedParams):
        params = dict(params.document)  # the stages below read the PARAMS.json document
    config = config or ReplayConfig()
    errors: dict[str, str] = {}
    inp = _inputs(flight, params, recorded, gains, config, errors)
    params, md, recorded, refs, g, config = inp.params, inp.md, inp.recorded, inp.refs, \
        inp.gains, inp.config
    norm, geometry = inp.norm, inp.geometry
    vehicle = nominal_vehicle(md)

    def make(gains_: Any, use_sc: bool) -> RobustController:
        # a PX4 mission turns its heading: the paper's simplified law assumes psi near 0, so
        # a normalised (PX4) flight is flown with it in the heading frame (controller docs)
        return RobustController(gains_, vehicle, geometry, use_compensator=use_sc,
                                position_law="heading" if norm is not None else "simplified",
                                attitude_rate_hz=config.control_rate_hz)

    model = identified_model(params, md, geometry=geometry)
    flown = flown_controller(md)
    # progress counts replays: the closed loop, the open loop, each what-if case
    total = 2 + len(what_if_cases(what_if))

    def tick(done: int) -> None:
        if progress is not None:
            progress(min(done, total), total)

    ctl = _control(flight, norm)
    dist = _recorded_disturbance(recorded, ctl, model, config, errors) if disturbance \
        else None
    fb = _feedback(flight, recorded, dist, config, errors) if feedback else None
    process = fit_disturbance_process(dist, recorded) if dist is not None else None
    mc_cfg = _mc_config(monte_carlo)
    rng = np.random.default_rng(mc_cfg.seed if mc_cfg is not None else 0)

    def fb_realised(t_s: np.ndarray) -> np.ndarray:
        assert fb is not None
        return fb.realise(t_s, rng)

    def fb_recorded(t_s: np.ndarray) -> np.ndarray:
        assert fb is not None
        return fb.recorded_on(t_s, rng)

    closed = None
    try:
        closed = replay_closed_loop(recorded, refs, model, make(g, flown == "robust"),
                                    config=config, controller_name=flown,
                                    label=f"replay ({'PD + compensator' if flown == 'robust' else 'PD'})",
                                    disturbance=dist,
                                    feedback_error=fb_recorded if fb is not None else None)
    except TaqsError as exc:
        errors["closed_loop"] = str(exc)
    tick(1)
    opened = _open_loop(recorded, ctl, model, horizon_s, config, errors)
    tick(2)
    sweep: list[WhatIfCase] = []
    if what_if != "none":
        try:
            sweep = run_what_if(recorded, refs, params, md, make, g, kind=what_if, rho=rho,
                                config=config, reuse={flown: closed} if closed else None,
                                disturbance=dist,
                                progress=lambda k, n: tick(2 + k),
                                feedback_error=fb_realised if fb is not None else None)
        except TaqsError as exc:
            errors["what_if"] = str(exc)
        tick(total)
    mc_out: tuple[MonteCarloCase, ...] = ()
    if mc_cfg is not None and closed is not None:
        cases = _mc_cases(g, vehicle, geometry, norm, config, flown, what_if, fb is not None)
        try:
            mc_out = tuple(run_monte_carlo(cases, recorded, refs, inp.params, md,
                                           geometry=geometry, config=config, feedback=fb,
                                           process=process, like=dist, mc=mc_cfg))
        except TaqsError as exc:
            errors["monte_carlo"] = str(exc)
    return ReplaySuite(model=model, gains=g, gains_source=inp.gains_source, controller=flown,
                       recorded=recorded, closed_loop=closed, open_loop=opened,
                       what_if=tuple(sweep), errors=errors, rho=rho, disturbance=dist,
                       normalised=norm, feedback=fb, process=process, monte_carlo=mc_out,
                       mc_config=mc_cfg)


@dataclass(frozen=True)
class _Inputs:
    """What the replays of one flight start from (in rotor-command units for PX4)."""

    params: Any
    md: dict[str, Any]
    recorded: Trajectory
    refs: References
    gains: Any
    gains_source: str
    geometry: Any
    norm: NormalisedUnits | None
    config: ReplayConfig


def _inputs(flight: Flight, params: Any, recorded: Trajectory | None, gains: Any,
            config: ReplayConfig, errors: dict[str, str]) -> _Inputs:
    """The metadata, trajectory, references, gains and geometry a replay flies on."""
    from taqs.controller import RotorGeometry

    md = dict(getattr(flight, "metadata", {}) or {})
    units = control_units(md)
    if units not in ("newton", "normalised"):
        raise ProfileError(f"commands in {units} units (taqs.vehicle control_units): the replay "
                           "knows newton and normalised", topic="/control")
    if recorded is None:
        recorded = Trajectory.from_flight(flight, "/state_estimate")
    refs = References.from_flight(flight)
    g, g_src = resolve_gains(md, gains)
    try:
        geometry = RotorGeometry.from_metadata(md) if md.get("taqs.vehicle") else None
    except TaqsError:
        geometry = None
    norm: NormalisedUnits | None = None
    if units == "normalised":
        if geometry is None:
            raise ProfileError("commands in normalised units need the rotor geometry "
                               "(taqs.vehicle rotor{i}_x_m/_y_m/_spin) to be replayed",
                               topic="/control")
        params, md, norm = normalised_replay_inputs(params, md, geometry)
        recorded = recorded.finite_filled()    # PX4's estimate has invalid stretches (NaN)
        t_bad = implausible_from(recorded)
        if t_bad is not None and (config.t_end_s is None or t_bad < config.t_end_s):
            config = dataclasses.replace(config, t_end_s=t_bad)
            errors["recording"] = (f"the recorded position jumps faster than "
                                   f"{_MAX_SPEED_M_S:g} m/s at t = {t_bad:.2f} s (an invalid "
                                   "estimate): the replay stops there")
        refs = refs.velocity_only_filled(recorded)
        if g_src.startswith("paper"):
            g = rescaled_gains(g, norm)
            g_src = ("paper (Section 5), PD gains rescaled by b^N (paper) / b (identified) "
                     "to keep the paper's attitude poles")
    return _Inputs(params, md, recorded, refs, g, g_src, geometry, norm, config)


_THRUSTS = [f"thrust{i}_n" for i in range(1, 5)]


def _control(flight: Flight, norm: NormalisedUnits | None) -> Any:
    """The recorded /control (rotor units for a normalised flight), or None."""
    ctl = flight.topics.get("/control") if hasattr(flight, "topics") else None
    if ctl is None or not len(ctl):
        return None
    ctl = ctl[~ctl.index.duplicated(keep="last")].sort_index()
    if norm is not None:     # the torque setpoints through PX4's allocation (rotor units)
        ctl = normalised_control(ctl, norm)
    return ctl


def _armed(ctl: Any) -> np.ndarray:
    return ctl["armed"].to_numpy(bool) if "armed" in ctl.columns else \
        np.ones(len(ctl), dtype=bool)


def _recorded_disturbance(recorded: Trajectory, ctl: Any, model: IdentifiedModel,
                          config: ReplayConfig, errors: dict[str, str]) -> Disturbance | None:
    """The recorded equivalent disturbance, or None (the reason in ``errors``)."""
    if ctl is None or not all(c in ctl.columns for c in _THRUSTS):
        errors["disturbance"] = "no /control thrusts: replayed in still air"
        return None
    try:
        return equivalent_disturbance(recorded, ctl.index.to_numpy(float),
                                      ctl[_THRUSTS].to_numpy(float), _armed(ctl), model,
                                      control_rate_hz=config.control_rate_hz)
    except TaqsError as exc:
        errors["disturbance"] = str(exc)
        return None


def _feedback(flight: Flight, recorded: Trajectory, dist: Disturbance | None,
              config: ReplayConfig, errors: dict[str, str]) -> FeedbackError | None:
    """The flight computer's estimate error, or None (the reason in ``errors``)."""
    air = (dist.t_s, dist.airborne) if dist is not None and dist.airborne is not None \
        else None
    fb = None
    try:
        fb = feedback_error(flight, recorded, control_rate_hz=config.control_rate_hz,
                            airborne=air)
    except (TaqsError, KeyError, ValueError) as exc:
        errors["feedback"] = f"the estimate error could not be measured: {exc}"
    if fb is None and "feedback" not in errors:
        errors["feedback"] = ("no onboard estimate to compare with our smoothed state: "
                              "perfect state feedback")
    return fb


def _open_loop(recorded: Trajectory, ctl: Any, model: IdentifiedModel, horizon_s: float,
               config: ReplayConfig, errors: dict[str, str]) -> OpenLoopResult | None:
    if ctl is None:
        errors["open_loop"] = "no /control topic: the recorded inputs are needed"
        return None
    try:
        return replay_open_loop(recorded, ctl.index.to_numpy(float),
                                ctl[_THRUSTS].to_numpy(float), _armed(ctl), model,
                                horizon_s=horizon_s, control_rate_hz=config.control_rate_hz,
                                plant_rate_hz=config.plant_rate_hz)
    except (TaqsError, KeyError) as exc:
        errors["open_loop"] = str(exc)
        return None


def _mc_config(monte_carlo: MonteCarloConfig | None | bool) -> MonteCarloConfig | None:
    if monte_carlo is True:
        return MonteCarloConfig()
    if monte_carlo is False or monte_carlo is None:
        return None
    return monte_carlo


def _mc_cases(g: Any, vehicle: Any, geometry: Any, norm: NormalisedUnits | None,
              config: ReplayConfig, flown: str, what_if: str, has_feedback: bool
              ) -> list[McCaseSpec]:
    """The Monte Carlo cases: the flight as flown and, with a what-if, the other controller."""
    law = "heading" if norm is not None else "simplified"

    def spec(name: str, desc: str, use_sc: bool, fb_mode: str) -> McCaseSpec:
        return McCaseSpec(name, desc, ControllerSpec(g, vehicle, geometry, use_sc, law,
                                                     config.control_rate_hz),
                          "robust" if use_sc else "pd", fb_mode if has_feedback else "none")

    label = "PD + compensator" if flown == "robust" else "PD"
    cases = [spec("as_flown", f"{label} as flown: the recorded estimate error, realisations "
                  "of the air and of b_i", flown == "robust", "recorded")]
    if what_if != "none":
        other = "pd" if flown == "robust" else "robust"
        cases.append(spec(other, ("PD alone" if other == "pd" else "PD + compensator")
                          + ": realisations of the estimate error, the air and b_i",
                          other == "robust", "realised"))
    return cases
