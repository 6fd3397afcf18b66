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
        assert abs(p.value / truth[name] - 1) < 0.03, (name, p.value, truth[name])
        assert abs(p.value - truth[name]) < 3 * p.std, (name, p.value, p.std, truth[name])
    # motor lag within 3 ms (a third of a sample) of the truth
    assert abs(res.value("tau_m") - vehicle.motor_tau_s) < 0.003
