"""The paper's flights (Section 5) and an identification flight, simulated end to end.

=================  ==========  =======================================================
case               length      what is flown
=================  ==========  =======================================================
``hover``          65 s        take-off at 6 s (Case 3's profile) to 0.5 m, fixed-point
                               hover at (0, 0, 0.5), landing from 56 s
``square``         90 s        Case 2: climb to 0.5 m at 8 s, the 2 m square of Table 2
                               (``z_d2 = -0.39``), landing from 80 s
``takeoff_landing`` 92 s       Case 3: take-off at 10 s, hover, landing from 80 s
``excitation``     88 s        take-off at 5 s, hover at 0.5 m with doublets then
                               multisines on u1..u3 from 14 s to 62 s, landing from 78 s
=================  ==========  =======================================================

In every flight the vehicle rests on the floor at the start (sonar 0.11 m) and the controller is
armed one second before the take-off reference starts; the landing cut-off (z_d below 0.2 m while
descending) stops the rotors and the vehicle drops onto its gear.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from taqs.controller import ControllerGains, PositionGains
from taqs.flightlog import vehicle_record
from taqs.sim._closed_loop import LoopConfig, LoopLog, run_closed_loop
from taqs.sim._estimator import EstimatorGains
from taqs.sim._excitation import ExcitationPlan, TableExcitation
from taqs.sim._params import WORLDS, SensorParams, VehicleParams, WindParams, WorldParams
from taqs.sim._record import flight_from_log
from taqs.sim._references import SQUARE_X, SQUARE_Y, SQUARE_Z, TAKEOFF_LANDING_Z, Reference, hover_z
from taqs.errors import ConfigError
from taqs.progress import ProgressCallback

if TYPE_CHECKING:
    from taqs.flightlog import Flight

__all__ = [
    "CASES",
    "SAMPLE_GAINS",
    "SIM_VERSION",
    "FlightSpec",
    "SimResult",
    "flight_spec",
    "nominal_vehicle",
    "planned_spec",
    "simulate",
]

SIM_VERSION = "1"


#: The gains the sample flights fly: the paper's attitude and compensator gains, and the
#: nearest position gains that meet the paper's figures on this plant (docs/reproduce-paper.md).
#: Height: the paper's ``kzd = 45`` (1/s) is unstable at 25 Hz with the motor lag (the thrust
#: limit-cycles) and ``kzp = 2.5`` (1/s^2) leaves about 0.05 m of steady error for a 2 % mass
#: error: ``kzp = 6``, ``kzd = 5`` (poles -2, -3 rad/s, as controller.paper_check suggests).
#: Horizontal: ``kxp = kyp = 1.5`` (paper 0.49) for the +-0.2 m figures; ``kxd`` kept.
SAMPLE_GAINS = ControllerGains(position=PositionGains(kxp=1.5, kyp=1.5, kzp=6.0, kzd=5.0))

CASES = ("hover", "square", "takeoff_landing", "excitation")


@dataclass(frozen=True)
class FlightSpec:
    """What one simulated flight flies."""

    case: str
    reference: Reference
    duration_s: float
    arm_time_s: float
    excitation: ExcitationPlan | TableExcitation | None = None

    def __post_init__(self) -> None:
        if self.case not in CASES:
            raise ConfigError(f"FlightSpec.case: expected one of {', '.join(CASES)}, "
                              f"not {self.case!r}")
        if not (self.arm_time_s >= 0 and self.duration_s > 0):
            raise ConfigError("FlightSpec: arm_time_s must be >= 0 and duration_s > 0")


def flight_spec(case: str, duration_s: float | None = None) -> FlightSpec:
    """The spec of one of :data:`CASES`; ``duration_s`` shortens (or lengthens) it.

    A flight shorter than its arming time never leaves the floor (a log without excitation).
    """
    if case == "hover":
        spec = FlightSpec("hover", Reference(z=hover_z(6.0, 56.0)), 65.0, 5.0)
    elif case == "square":
        spec = FlightSpec("square", Reference(SQUARE_X, SQUARE_Y, SQUARE_Z), 90.0, 7.0)
    elif case == "takeoff_landing":
        spec = FlightSpec("takeoff_landing", Reference(z=TAKEOFF_LANDING_Z), 92.0, 9.0)
    elif case == "excitation":
        spec = FlightSpec("excitation", Reference(z=hover_z(5.0, 78.0)), 88.0, 4.0,
                          ExcitationPlan(t_start_s=14.0))
    else:
        raise ConfigError(f"unknown case {case!r}; expected one of {', '.join(CASES)}")
    if duration_s is not None:
        if not duration_s > 0:
            raise ConfigError(f"duration_s must be positive, not {duration_s!r}")
        spec = dataclasses.replace(spec, duration_s=float(duration_s))
    return spec


def planned_spec(table: TableExcitation) -> FlightSpec:
    """An identification flight that plays ``table`` (a designed plan): take-off at 5 s to
    0.5 m, the table from its ``t_start_s``, landing 4 s after its end, 10 s more logged."""
    land = table.t_end_s + 4.0
    return FlightSpec("excitation", Reference(z=hover_z(5.0, land)), land + 10.0, 4.0, table)


def nominal_vehicle():
    """The nominal vehicle the simulated flight computer is given (``controller.NominalVehicle``).

    The controller's X650-class defaults, with the thrust limit of the flight computer's mixer
    set just below the true motors' (7.0 N against 7.2 N).
    """
    from taqs.controller import NominalVehicle

    return NominalVehicle(thrust_max_n=7.0)


@dataclass(frozen=True)
class SimResult:
    """A simulated flight and its truth.

    Attributes
    ----------
    flight : flightlog.Flight
        Every profile topic, ``/ground_truth`` included; metadata ``taqs.vehicle`` (nominal
        values), ``taqs.flight`` (case, controller, seed) and ``taqs.controller`` (gains).
    truth : VehicleParams
        The true vehicle flown.
    sensors, wind : SensorParams, WindParams
        The true sensor and air models.
    spec : FlightSpec
    seed : int
    controller : str
        ``"pd"`` or ``"robust"``.
    estimator_counts : dict
        Sonar readings rejected, flow messages used and ignored by the onboard estimator.
    wall_time_s : float
        Time the closed loop took.
    """

    flight: Flight
    truth: VehicleParams
    sensors: SensorParams
    wind: WindParams
    spec: FlightSpec
    seed: int
    controller: str
    estimator_counts: dict[str, int] = field(default_factory=dict)
    wall_time_s: float = 0.0
    log: LoopLog | None = None
    world: WorldParams = field(default_factory=WorldParams)

    def truth_dict(self) -> dict[str, object]:
        """The true parameters as JSON-ready data (what ``taqs simulate`` writes beside a log)."""
        return {
            "format": "taqs.sim.truth",
            "version": SIM_VERSION,
            "case": self.spec.case,
            "controller": self.controller,
            "seed": self.seed,
            "vehicle": self.truth.to_dict(),
            "parameters": self.truth.identifiable(),
            "sensors": _jsonable(dataclasses.asdict(self.sensors)),
            "mag_field_t_W": self.sensors.mag_field_T_W().tolist(),
            "wind": dataclasses.asdict(self.wind),
            "nominal": dict(vehicle_record(self.flight).raw),
        } | ({"world": _jsonable(dataclasses.asdict(self.world))}
             if self.world.name != "kind" else {})


def _jsonable(d: dict) -> dict:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}


def _vehicle_metadata(nominal, geometry) -> dict[str, str]:
    md = {
        "mass_kg": repr(float(nominal.mass_kg)),
        "arm_length_m": repr(float(nominal.arm_length_m)),
        "frame": "plus",
        "k_f_m": repr(float(nominal.k_f_m)),
        "ixx_kg_m2": repr(float(nominal.ixx_kg_m2)),
        "iyy_kg_m2": repr(float(nominal.iyy_kg_m2)),
        "izz_kg_m2": repr(float(nominal.izz_kg_m2)),
        "thrust_min_n": repr(float(nominal.thrust_min_n)),
        "thrust_max_n": repr(float(nominal.thrust_max_n)),
        "motor_time_constant_s": repr(float(nominal.motor_time_constant_s)),
        "control_units": "newton",
        "rotor_count": str(int(geometry.n_rotors)),
    }
    pos = np.asarray(geometry.positions_m_B, float)
    for i in range(int(geometry.n_rotors)):
        md[f"rotor{i + 1}_x_m"] = repr(float(pos[i, 0]))
        md[f"rotor{i + 1}_y_m"] = repr(float(pos[i, 1]))
        md[f"rotor{i + 1}_spin"] = str(int(np.asarray(geometry.spin)[i]))
    return md


def simulate(case: str, seed: int, *, controller: str = "robust", gains=None,
             vehicle: VehicleParams | None = None, sensors: SensorParams | None = None,
             wind: WindParams | None = None, estimator_gains: EstimatorGains | None = None,
             duration_s: float | None = None, keep_log: bool = False,
             progress: ProgressCallback | None = None,
             world: str | WorldParams = "kind",
             plan: TableExcitation | None = None) -> SimResult:
    """Fly one case in simulation.

    Parameters
    ----------
    case : {"hover", "square", "takeoff_landing", "excitation"}
    seed : int
        Seeds the flight's one ``np.random.Generator``: same seed, same flight.
    controller : {"robust", "pd"}
        PD plus robust compensator, or PD alone.
    gains : controller.ControllerGains, optional
        Default: :data:`SAMPLE_GAINS` (the paper's but for the height loop); pass
        ``controller.ControllerGains()`` for the paper's own.
    vehicle, sensors, wind : optional
        The truth (defaults: :class:`VehicleParams`, :class:`SensorParams`,
        :class:`WindParams`).
    duration_s : float, optional
        Shorter flights for tests.
    keep_log : bool
        Keep the raw arrays (``SimResult.log``).
    progress : callable, optional
        ``progress(done, total)`` in 10 ms loop periods.
    world : {"kind", "hard"} or WorldParams
        ``"kind"`` (the default for the library call): no rotational process noise, the
        controller on bias-corrected rates, identical rotors. ``"hard"``: drawn per seed by
        :meth:`WorldParams.hard` -- the gyro in the rate loop, coloured turbulence torques,
        prop-wash near the floor, rotor thrust and lag scatter (drawn into the vehicle unless
        ``vehicle`` already sets them). The sample flights and the accuracy benchmark fly
        the hard world (docs/deviations.md).
    plan : TableExcitation, optional
        Fly this designed input instead (``case`` must be ``"excitation"``): the flight of
        :func:`planned_spec`; ``duration_s`` is then ignored.

    Returns
    -------
    SimResult
    """
    from taqs.controller import RobustController, RotorGeometry, Setpoint, StateEstimate

    if controller not in ("robust", "pd"):
        raise ConfigError(f"controller must be 'robust' or 'pd', not {controller!r}")
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"seed must be a non-negative integer, not {seed!r}")
    spec = flight_spec(case, duration_s)
    if plan is not None:
        if case != "excitation":
            raise ConfigError(f"a plan is flown in the 'excitation' case, not {case!r}")
        spec = planned_spec(plan)
    vehicle = vehicle or VehicleParams()
    if isinstance(world, str):
        if world not in WORLDS:
            raise ConfigError(f"world must be one of {', '.join(WORLDS)}, not {world!r}")
        world = WorldParams.hard(int(seed)) if world == "hard" else WorldParams()
    vehicle = world.scatter_rotors(vehicle, int(seed))
    sensors = sensors or SensorParams()
    wind = wind or WindParams()
    gains = gains or SAMPLE_GAINS
    nominal = nominal_vehicle()
    geometry = RotorGeometry.plus(nominal.arm_length_m, nominal.k_f_m)
    ctrl = RobustController(gains, nominal, geometry, use_compensator=(controller == "robust"))
    rng = np.random.default_rng(int(seed))
    exc = spec.excitation.as_function() if spec.excitation is not None else None
    t0 = time.perf_counter()
    log = run_closed_loop(ctrl, StateEstimate, Setpoint, spec.reference, spec.duration_s,
                          spec.arm_time_s, vehicle, sensors, wind, rng,
                          estimator_gains=estimator_gains, excitation=exc,
                          config=LoopConfig(), progress=progress, world=world)
    wall = time.perf_counter() - t0
    flight_md = {"case": spec.case, "controller": controller, "seed": str(int(seed)),
                 "simulator": f"taqs sim {SIM_VERSION}", "duration_s": repr(spec.duration_s),
                 "arm_time_s": repr(spec.arm_time_s)}
    if world.name != "kind":
        flight_md["world"] = world.name
    if spec.excitation is not None:
        e = spec.excitation
        flight_md["excitation"] = (
            f"u1..u3 planned table {e.t_start_s:g} s to {e.t_end_s:g} s"
            if isinstance(e, TableExcitation) else
            f"u1..u3 doublets from {e.t_start_s:g} s, multisines "
            f"{e.doublet_end_s:g} s to {e.t_end_s:g} s")
        flight_md["excitation_start_s"] = repr(e.t_start_s)
        flight_md["excitation_end_s"] = repr(e.t_end_s)
    metadata = {"taqs.vehicle": _vehicle_metadata(nominal, geometry),
                "taqs.flight": flight_md,
                "taqs.controller": gains.to_metadata()}
    flight = flight_from_log(log, metadata)
    return SimResult(flight, vehicle, sensors, wind, spec, int(seed), controller,
                     log.estimator_counts, wall, log if keep_log else None, world)
