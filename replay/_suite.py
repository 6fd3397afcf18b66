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

from taqs.flightlog import Flight
from taqs.flightlog._records import flight_record
from taqs.flightlog._records import vehicle_record as vehicle_record_of
from taqs.replay._closed_loop import ClosedLoopResult, ReplayConfig, replay_closed_loop
from taqs.replay._disturbance import Disturbance, equivalent_disturbance
from taqs.replay._model import IdentifiedModel, ParamsLike, identified_model, vehicle_record
from taqs.replay._normalised import (
    NormalisedUnits, control_units, normalised_control, normalised_replay_inputs, rescaled_gains,
)
from taqs.replay._open_loop import OpenLoopResult, replay_open_loop
from taqs.replay._trajectory import References, Trajectory
from taqs.replay._whatif import WhatIfCase, run_what_if, what_if_cases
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
    flight_rec = flight_record(metadata).raw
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
    return flight_record(metadata).flown_controller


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
    progress : callable, optional
        ``progress(done, total)`` over the replays run.
    """
    config = config or ReplayConfig()
    setup = _setup(flight, params, recorded, gains, config)
    config, recorded, params = setup.config, setup.recorded, setup.params
    errors = setup.errors
    model = identified_model(params, setup.metadata, geometry=setup.geometry)
    flown = flown_controller(setup.metadata)
    make = _controller_factory(setup)
    # progress counts replays: the closed loop, the open loop, each what-if case
    total = 2 + len(what_if_cases(what_if))

    def tick(done: int) -> None:
        if progress is not None:
            progress(min(done, total), total)

    ctl = _recorded_control(flight, setup.norm)
    dist = _disturbance(recorded, ctl, model, config, errors) if disturbance else None
    closed = None
    try:
        label = f"replay ({'PD + compensator' if flown == 'robust' else 'PD'})"
        closed = replay_closed_loop(recorded, setup.refs, model,
                                    make(setup.gains, flown == "robust"), config=config,
                                    controller_name=flown, label=label, disturbance=dist)
    except TaqsError as exc:
        errors["closed_loop"] = str(exc)
    tick(1)
    opened = _open_loop(recorded, ctl, model, config, horizon_s, errors)
    tick(2)
    sweep: list[WhatIfCase] = []
    if what_if != "none":
        try:
            sweep = run_what_if(recorded, setup.refs, params, setup.metadata, make, setup.gains,
                                kind=what_if, rho=rho, config=config,
                                reuse={flown: closed} if closed else None, disturbance=dist,
                                progress=lambda k, n: tick(2 + k))
        except TaqsError as exc:
            errors["what_if"] = str(exc)
        tick(total)
    return ReplaySuite(model=model, gains=setup.gains, gains_source=setup.gains_source,
                       controller=flown, recorded=recorded, closed_loop=closed,
                       open_loop=opened, what_if=tuple(sweep), errors=errors, rho=rho,
                       disturbance=dist, normalised=setup.norm)


@dataclass
class _Setup:
    """What every replay of a flight shares: the inputs in the replay's units."""

    metadata: dict[str, Any]
    params: ParamsLike
    recorded: Trajectory
    refs: References
    gains: Any
    gains_source: str
    geometry: Any
    norm: NormalisedUnits | None
    config: ReplayConfig
    errors: dict[str, str]


def _setup(flight: Flight, params: ParamsLike, recorded: Trajectory | None, gains: Any,
           config: ReplayConfig) -> _Setup:
    """Units, recording, references, gains and rotor geometry of the replay; a flight in
    normalised units carried into rotor-command units (:mod:`replay.normalised`)."""
    from taqs.controller import RotorGeometry

    md = dict(flight.metadata or {})
    units = control_units(md)
    if units not in ("newton", "normalised"):
        raise ProfileError(f"commands in {units} units (taqs.vehicle control_units): the replay "
                           "knows newton and normalised", topic="/control")
    if recorded is None:
        recorded = Trajectory.from_flight(flight, "/state_estimate")
    if int(np.isfinite(np.asarray(recorded.states, float)).any(axis=1).sum()) < 2:
        raise ProfileError("fewer than 2 finite recorded states (NaN, or non-physical values "
                           "the reader set to NaN): nothing to replay", topic="/state_estimate")
    refs = References.from_flight(flight)
    g, g_src = resolve_gains(md, gains)
    try:
        geometry = RotorGeometry.from_metadata(md) if vehicle_record_of(md) else None
    except TaqsError:
        geometry = None
    setup = _Setup(md, params, recorded, refs, g, g_src, geometry, None, config, {})
    if units == "normalised":
        _to_rotor_units(setup)
    return setup


def _to_rotor_units(setup: _Setup) -> None:
    """A PX4 flight (normalised commands): parameters, metadata and gains in rotor-command
    units, the invalid stretches of PX4's estimate filled, the replay stopped where it jumps."""
    if setup.geometry is None:
        raise ProfileError("commands in normalised units need the rotor geometry "
                           "(taqs.vehicle rotor{i}_x_m/_y_m/_spin) to be replayed",
                           topic="/control")
    setup.params, setup.metadata, setup.norm = normalised_replay_inputs(
        setup.params, setup.metadata, setup.geometry)
    setup.recorded = setup.recorded.finite_filled()  # PX4's estimate has invalid stretches
    t_bad = implausible_from(setup.recorded)
    config = setup.config
    if t_bad is not None and (config.t_end_s is None or t_bad < config.t_end_s):
        setup.config = dataclasses.replace(config, t_end_s=t_bad)
        setup.errors["recording"] = (f"the recorded position jumps faster than "
                                     f"{_MAX_SPEED_M_S:g} m/s at t = {t_bad:.2f} s (an invalid "
                                     "estimate): the replay stops there")
    setup.refs = setup.refs.velocity_only_filled(setup.recorded)
    if setup.gains_source.startswith("paper"):
        setup.gains = rescaled_gains(setup.gains, setup.norm)
        setup.gains_source = ("paper (Section 5), PD gains rescaled by b^N (paper) / b "
                              "(identified) to keep the paper's attitude poles")


def _controller_factory(setup: _Setup) -> Any:
    """``make(gains, use_compensator) -> RobustController`` on the nominal vehicle."""
    from taqs.controller import RobustController

    vehicle = nominal_vehicle(setup.metadata)
    norm, geometry, rate = setup.norm, setup.geometry, setup.config.control_rate_hz

    def make(gains_: Any, use_sc: bool) -> RobustController:
        # a PX4 mission turns its heading: the paper's simplified law assumes psi near 0, so
        # a normalised (PX4) flight is flown with it in the heading frame (controller docs)
        return RobustController(gains_, vehicle, geometry, use_compensator=use_sc,
                                position_law="heading" if norm is not None else "simplified",
                                attitude_rate_hz=rate)

    return make


_THRUST_COLUMNS = [f"thrust{i}_n" for i in range(1, 5)]


def _recorded_control(flight: Flight, norm: NormalisedUnits | None) -> Any:
    """``/control`` without repeated stamps, sorted (rotor units for a PX4 flight); None if
    the log has none."""
    ctl = flight.topics.get("/control")
    if ctl is not None and len(ctl):
        ctl = ctl[~ctl.index.duplicated(keep="last")].sort_index()
        if norm is not None:     # the torque setpoints through PX4's allocation (rotor units)
            ctl = normalised_control(ctl, norm)
    return ctl


def _armed(ctl: Any) -> np.ndarray:
    return ctl["armed"].to_numpy(bool) if "armed" in ctl.columns else \
        np.ones(len(ctl), dtype=bool)


def _disturbance(recorded: Trajectory, ctl: Any, model: IdentifiedModel, config: ReplayConfig,
                 errors: dict[str, str]) -> Disturbance | None:
    """The recorded equivalent disturbance (None, with the reason in ``errors``, without
    /control thrusts)."""
    if ctl is None or not len(ctl) or not all(c in ctl.columns for c in _THRUST_COLUMNS):
        errors["disturbance"] = "no /control thrusts: replayed in still air"
        return None
    try:
        return equivalent_disturbance(recorded, ctl.index.to_numpy(float),
                                      ctl[_THRUST_COLUMNS].to_numpy(float), _armed(ctl), model,
                                      control_rate_hz=config.control_rate_hz)
    except TaqsError as exc:
        errors["disturbance"] = str(exc)
        return None


def _open_loop(recorded: Trajectory, ctl: Any, model: IdentifiedModel, config: ReplayConfig,
               horizon_s: float, errors: dict[str, str]) -> OpenLoopResult | None:
    """The open-loop replay of the recorded commands (None, with the reason in ``errors``)."""
    if ctl is None or not len(ctl):
        errors["open_loop"] = "no /control topic: the recorded inputs are needed"
        return None
    try:
        return replay_open_loop(recorded, ctl.index.to_numpy(float),
                                ctl[_THRUST_COLUMNS].to_numpy(float), _armed(ctl), model,
                                horizon_s=horizon_s, control_rate_hz=config.control_rate_hz,
                                plant_rate_hz=config.plant_rate_hz)
    except (TaqsError, KeyError) as exc:
        errors["open_loop"] = str(exc)
        return None
