"""Fast version of benchmarks/bench_sysid_accuracy.py: a few seeds of short simulated flights.

The simulator (``sim.simulate``) flies the identification flight with a vehicle drawn around
the X650 truth; identification sees only the log's gyro, commands and onboard state.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from taqs.sim import simulate
from taqs.sim import VehicleParams
from taqs.sysid import VehicleConstants, channel_data_from_flight, identify


def _vehicle(seed: int) -> VehicleParams:
    """The draw of benchmarks/bench_sysid_accuracy.py (same seeds, same vehicles)."""
    rng = np.random.default_rng(10_000 + seed)
    v = VehicleParams()
    s = rng.uniform(0.85, 1.15, 3)
    return replace(v, ixx_kg_m2=v.ixx_kg_m2 * s[0], iyy_kg_m2=v.iyy_kg_m2 * s[1],
                   izz_kg_m2=v.izz_kg_m2 * s[2], motor_tau_s=float(rng.uniform(0.025, 0.045)),
                   motor_delay_s=float(rng.uniform(0.006, 0.018)))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_short_identification_flight_recovers_b(seed: int) -> None:
    vehicle = _vehicle(seed)
    sim = simulate("excitation", seed, vehicle=vehicle, duration_s=35.0)
    res = identify([channel_data_from_flight(sim.flight)],
                   VehicleConstants.from_metadata(sim.flight.metadata))
    truth = vehicle.b_coefficients()
    for name in ("b_phi", "b_theta", "b_psi"):
        p = res.parameters[name]
        assert p.value is not None, name
        # the 3 % bar for identification flights, and the reported interval must
        # hold the truth at 3 sigma (over 20 full-length seeds the 2-sigma coverage is
        # 100 %: benchmarks/bench_sysid_accuracy.py)
        # (b_psi 5 %: issue 12's bar; on 35 s its relative std is about 5 %)
        bar = 0.05 if name == "b_psi" else 0.03
        assert abs(p.value / truth[name] - 1) < bar, (name, p.value, truth[name])
        assert abs(p.value - truth[name]) < 3 * p.std, (name, p.value, p.std, truth[name])
    # motor lag within 3 ms (a third of a sample) of the truth
    assert abs(res.value("tau_m") - vehicle.motor_tau_s) < 0.003


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_hard_world_short_identification_flight_is_unbiased_and_covered(seed: int) -> None:
    """The hard world (gyro in the loop, coloured turbulence, rotor scatter), 55 s flights.

    Before issue 12 every b came out 10-20 % low here with intervals excluding the truth.
    Tolerances: b_phi and b_theta within 6 % (their relative std on 55 s is 1-2 %, so this
    is about 3 sigma) and inside the reported 3-sigma interval; b_psi (yaw: a third of the
    excitation time, weak) either no number or inside its 3-sigma interval; the mean motor
    lag within 15 % (the benchmark's full flights: 10 %).
    """
    # the draw of benchmarks/bench_sysid_accuracy.py since issue 12 (lag 20-60 ms, delay
    # 0-20 ms)
    rng = np.random.default_rng(10_000 + seed)
    v = VehicleParams()
    s = rng.uniform(0.85, 1.15, 3)
    vehicle = replace(v, ixx_kg_m2=v.ixx_kg_m2 * s[0], iyy_kg_m2=v.iyy_kg_m2 * s[1],
                      izz_kg_m2=v.izz_kg_m2 * s[2], motor_tau_s=float(rng.uniform(0.02, 0.06)),
                      motor_delay_s=float(rng.uniform(0.0, 0.02)))
    sim = simulate("excitation", seed, vehicle=vehicle, duration_s=55.0, world="hard")
    res = identify([channel_data_from_flight(sim.flight)],
                   VehicleConstants.from_metadata(sim.flight.metadata))
    truth = sim.truth.b_coefficients()
    for name in ("b_phi", "b_theta", "b_psi"):
        p = res.parameters[name]
        if name == "b_psi" and p.value is None:
            continue
        assert p.value is not None and p.std is not None, name
        if name != "b_psi":
            assert abs(p.value / truth[name] - 1) < 0.06, (name, p.value, truth[name])
        assert abs(p.value - truth[name]) < 3 * p.std, (name, p.value, p.std, truth[name])
    assert abs(res.value("tau_m") / sim.truth.motor_tau_mean_s - 1) < 0.15
