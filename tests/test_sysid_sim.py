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
from taqs.sysid import IdentificationConfig, VehicleConstants, channel_data_from_flight, identify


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


HARD_SEEDS = (0, 1, 2)


def _hard_vehicle(seed: int) -> VehicleParams:
    """The draw of benchmarks/bench_sysid_accuracy.py since issue 12 (lag 20-60 ms, delay
    0-20 ms)."""
    rng = np.random.default_rng(10_000 + seed)
    v = VehicleParams()
    s = rng.uniform(0.85, 1.15, 3)
    return replace(v, ixx_kg_m2=v.ixx_kg_m2 * s[0], iyy_kg_m2=v.iyy_kg_m2 * s[1],
                   izz_kg_m2=v.izz_kg_m2 * s[2], motor_tau_s=float(rng.uniform(0.02, 0.06)),
                   motor_delay_s=float(rng.uniform(0.0, 0.02)))


@pytest.fixture(scope="module")
def hard_runs() -> dict[int, tuple[object, object]]:
    """Three 55 s hard-world identification flights (gyro in the loop, coloured turbulence,
    rotor scatter), identified from the log alone: {seed: (result, truth vehicle)}."""
    out = {}
    for seed in HARD_SEEDS:
        sim = simulate("excitation", seed, vehicle=_hard_vehicle(seed), duration_s=55.0,
                       world="hard")
        out[seed] = (identify([channel_data_from_flight(sim.flight)],
                              VehicleConstants.from_metadata(sim.flight.metadata)), sim.truth)
    return out


@pytest.mark.parametrize("seed", HARD_SEEDS)
def test_hard_world_short_identification_flight_is_unbiased_and_covered(hard_runs, seed: int
                                                                        ) -> None:
    """Before issue 12 every b came out 10-20 % low here with intervals excluding the truth.

    Tolerances (55 s, a 20 s multisine): relative std of b_phi, b_theta 1.2-1.7 %, b_psi
    2.5-3 % (the 1 % model-error floor included), so b_phi, b_theta within 4 % and b_psi
    within 7 % (about 2.5 sigma; measured over seeds 0-7: at most 2.8 % and 3.2 %) and each
    inside its 3-sigma interval; the rotors' mean lag within 10 % and the delay within 5 ms
    (the issue's bar for full identification flights; measured on seeds 0-7: 5 % and 0.5 ms).
    """
    res, truth = hard_runs[seed]
    b = truth.b_coefficients()
    for name, bar in (("b_phi", 0.04), ("b_theta", 0.04), ("b_psi", 0.07)):
        p = res.parameters[name]
        assert p.value is not None and p.std is not None, name
        assert abs(p.value / b[name] - 1) < bar, (name, p.value, b[name])
        assert abs(p.value - b[name]) < 3 * p.std, (name, p.value, p.std, b[name])
    assert abs(res.value("tau_m") / truth.motor_tau_mean_s - 1) < 0.10
    assert abs(res.value("delay") - truth.motor_delay_s) < 0.005


def test_hard_world_two_sigma_intervals_cover_the_truth(hard_runs) -> None:
    """Coverage over the nine b's of the three flights: at least 8 inside 2 sigma (at the
    nominal 95 % the chance of 7 or fewer is 7 %; the benchmark's 50 full flights: 97-100 %)."""
    inside = 0
    for res, truth in hard_runs.values():
        b = truth.b_coefficients()
        for name in ("b_phi", "b_theta", "b_psi"):
            p = res.parameters[name]
            inside += abs(p.value - b[name]) < 2 * p.std
    assert inside >= 8, inside


def test_hard_world_saturating_vehicle_keeps_its_applied_samples_and_honest_intervals() -> None:
    """The benchmark's hard seed-10 vehicle (60 ms lag, 19 ms delay) limit-cycles in pitch
    and saturates its rotors (16 % of the airborne samples on this 55 s flight). The log's
    u1..u4 are the mixer's output, so the saturated samples stay in the equations (the
    plant is linear in what the rotors were sent) while the excitation, not known there,
    is zeroed as an instrument. Before, the saturated samples and the 0.2 s after them were
    dropped: about half the flight, and with it most of the excitation.

    Tolerances: every b given a number is inside its 3-sigma interval and within 5 %
    (b_psi 7 %): relative stds here 1.5-2.5 %; measured -1.1 % (phi, 0.6 sigma) and -2.3 %
    (psi, 1.0 sigma). b_theta's input is 99 % limit cycle, which the excitation does not
    drive (first-stage F below 1): no number is the honest answer, so it is not required.
    """
    vehicle = _hard_vehicle(10)
    sim = simulate("excitation", 10, vehicle=vehicle, duration_s=55.0, world="hard")
    data = channel_data_from_flight(sim.flight)
    veh = VehicleConstants.from_metadata(sim.flight.metadata)
    res = identify([data], veh)
    warn = [w for w in res.warnings if w.code == "saturation"]
    assert warn and "stay in the equations" in warn[0].message
    share = float(warn[0].message.split(" %")[0])
    assert share > 5.0, share                  # the case is exercised
    b = sim.truth.b_coefficients()
    named = 0
    for name, bar in (("b_phi", 0.05), ("b_theta", 0.05), ("b_psi", 0.07)):
        p = res.parameters[name]
        if p.value is None:
            continue
        named += 1
        assert abs(p.value / b[name] - 1) < bar, (name, p.value, b[name])
        assert abs(p.value - b[name]) < 3 * p.std, (name, p.value, p.std, b[name])
    assert named >= 2
    old = identify([data], veh, IdentificationConfig(saturated_samples="exclude"))
    assert sum(s.n_samples for s in res.segments) > 1.5 * sum(s.n_samples for s in old.segments)

