"""sim: the TAQS simulator -- truth for tests, the sample flights in ``data/samples``.

Flights (``sim.flights``)
    simulate(case, seed, controller="robust"|"pd", gains=None, ...) -> SimResult
    CASES                      ("hover", "square", "takeoff_landing", "excitation")
    SimResult                  .flight (flightlog.Flight), .truth (VehicleParams), .truth_dict()
    SAMPLE_GAINS               the gains of the sample flights (the paper's but the height loop)
    flight_spec(case)          what a case flies (FlightSpec: reference, duration, arming)

Truth (``sim.params``)
    VehicleParams, WindParams, SensorParams      frozen dataclasses, X650-class values
    WorldParams                kind (default of simulate) or hard (WorldParams.hard(seed)):
                               gyro in the rate loop, turbulence, prop-wash, rotor scatter

Plant
    sim.dynamics               numpy reference: plant_derivative, rk4_step, rest_state, ...
    sim.plant                  the same model compiled (numba): derivative, rk4, advance
    S_POS S_VEL S_QUAT S_RATE S_THRUST   the plant state's layout (slices of the 17-vector)
    pack_params(vehicle), PARAM_INDEX    the flat parameter vector the compiled plant takes
    compiled_advance, compiled_derivative   sim.plant's advance (steps a batch of members in
                               one call: a Monte Carlo, or one flight), derivative (for replay)
    plant_kernels()            those two with the signatures the replay calls (jit.compile_ahead)
    plant_batch_of_one(x, p, n_ring)   one flight as compiled_advance's batch (states, ...)
    nominal_vehicle()          the controller's nominal vehicle of the sample flights

Files
    write_simulation(result, path), truth_path(log_path)   a flight and its truth JSON

Sensors, estimator, references, excitation
    sim.sensors                imu/mag/sonar/flow formulas, draw_noise (all randomness)
    sim.estimator              OnboardEstimator (complementary filter the controller flies on)
    sim.references             the paper's trajectories (Table 2, Case 3) with derivatives
    sim.excitation             ExcitationPlan: doublets and multisines on u1..u3;
                               TableExcitation.from_csv(plan): a designed plan file played
                               (simulate(..., plan=table), planned_spec(table))
    sim.closed_loop            run_closed_loop: the 100 Hz loop around the 1 kHz plant

Regenerate the sample flights: ``python -m taqs.sim.make_samples``; the paper's figures:
``python -m taqs.replay.reproduce`` (writes docs/reproduce-paper.md).
"""

from taqs.sim._dynamics import S_POS, S_QUAT, S_RATE, S_THRUST, S_VEL
from taqs.sim._files import truth_path, write_simulation
from taqs.sim._flights import (
    CASES, SAMPLE_GAINS, FlightSpec, SimResult, flight_spec, nominal_vehicle, planned_spec,
    simulate,
)
from taqs.sim._excitation import TableExcitation
from taqs.sim._params import (
    GRAVITY_M_S2, WORLDS, SensorParams, VehicleParams, WindParams, WorldParams, pack_params,
)
from taqs.sim._params import P as PARAM_INDEX
from taqs.sim._plant import advance as compiled_advance, derivative as compiled_derivative
from taqs.sim._plant import batch_of_one as plant_batch_of_one
from taqs.sim._plant import kernels as plant_kernels

__all__ = [
    "CASES",
    "GRAVITY_M_S2",
    "SAMPLE_GAINS",
    "WORLDS",
    "FlightSpec",
    "SensorParams",
    "SimResult",
    "TableExcitation",
    "VehicleParams",
    "WindParams",
    "WorldParams",
    "flight_spec",
    "simulate",
    "PARAM_INDEX",
    "S_POS",
    "S_QUAT",
    "S_RATE",
    "S_THRUST",
    "S_VEL",
    "compiled_advance",
    "compiled_derivative",
    "nominal_vehicle",
    "pack_params",
    "planned_spec",
    "plant_batch_of_one",
    "plant_kernels",
    "truth_path",
    "write_simulation",
]
