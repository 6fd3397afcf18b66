"""The engineer's follow-up flight (issue 12): a plan designed from a first flight, written
as the file a flight computer plays, read back and flown; it identifies the axis the first
flight could not.

The vehicle is hard seed 10 of ``benchmarks sysid_accuracy`` (inertias and the 60 ms / 19 ms
motor lag and delay drawn there): with the logged gains its pitch loop is unstable on the
identified model and limit-cycles between the rotor limits, so a short first flight gives
b_theta no number. The plan retunes the loop (gain margin 2) and sizes the multisine.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from taqs.controller import ControllerGains
from taqs.sim import TableExcitation, VehicleParams, WorldParams, simulate
from taqs.sysid import (
    IdentificationConfig, VehicleConstants, channel_data_from_flight, design_plan, identify,
    plan_noise, write_plan,
)

SEED = 10


def _vehicle() -> VehicleParams:
    v = VehicleParams()
    return replace(v, ixx_kg_m2=0.02769812403548527, iyy_kg_m2=0.028805134901553668,
                   izz_kg_m2=0.061933522803679336, motor_tau_s=0.05979020239913592,
                   motor_delay_s=0.019051954780009216)


@pytest.fixture(scope="module")
def first():  # type: ignore[no-untyped-def]
    """A 45 s identification flight (doublets and 7 s of multisine) of the seed-10 vehicle."""
    sim = simulate("excitation", SEED, vehicle=_vehicle(), world="hard", duration_s=45.0)
    data = channel_data_from_flight(sim.flight)
    veh = VehicleConstants.from_metadata(sim.flight.metadata)
    res = identify([data], veh, IdentificationConfig(output_error=False,
                                                     validation_fraction=0.0))
    return sim, veh, res, data


def test_plan_file_round_trips_and_is_playable(first, tmp_path) -> None:  # type: ignore[no-untyped-def]
    sim, _, res, data = first
    d = design_plan(res.parameters, plan_noise(res), sim.flight.metadata, 0.015,
                    max_duration_s=60.0, flights=[data], segments=res.segments)
    side = write_plan(tmp_path / "plan.csv", d)
    tab = TableExcitation.from_csv(str(tmp_path / "plan.csv"), t_start_s=14.0)
    # the CSV holds 5 decimals of a newton: the played table is the design to 5e-6 N
    np.testing.assert_allclose(tab.u_n, d.u_n, atol=5.1e-6, rtol=0)
    assert tab.rate_hz == 100.0 and tab.t_end_s == pytest.approx(14.0 + d.duration_s - 0.01)
    f = tab.as_function()
    assert f(13.99) is None and f(tab.t_end_s + 0.01) is None
    np.testing.assert_allclose(f(14.0 + 1.0), tab.u_n[100])   # zero-order hold at 100 Hz
    doc = json.loads(side.read_text())
    assert ControllerGains.from_metadata(doc["controller_gains"]) == d.gains
    # the model predicts the logged pitch loop short of a gain margin of 2: retuned
    assert doc["gain_margin_ok_as_flown"]["theta"] is False and 0.2 <= d.retune_scale["theta"] < 1
    # rotors: 80 % of the headroom about hover (3.25 N) at most, with the loop's own response
    assert max(d.peaks_n) <= 1.2 + 1e-12 and min(d.peaks_n) >= 0.3 - 1e-12


def test_planned_flight_identifies_the_axis_the_first_could_not(first, tmp_path) -> None:  # type: ignore[no-untyped-def]
    sim, veh, res, data = first
    assert res.parameters["b_theta"].value is None        # the limit cycle: no number
    d = design_plan(res.parameters, plan_noise(res), sim.flight.metadata, 0.015,
                    max_duration_s=60.0, flights=[data], segments=res.segments)
    side = write_plan(tmp_path / "plan.csv", d)
    tab = TableExcitation.from_csv(str(tmp_path / "plan.csv"))
    gains = ControllerGains.from_metadata(json.loads(side.read_text())["controller_gains"])
    sim2 = simulate("excitation", 100_000 + SEED, vehicle=sim.truth, world=WorldParams.hard(SEED),
                    gains=gains, plan=tab)
    res2 = identify([channel_data_from_flight(sim2.flight)], veh,
                    IdentificationConfig(output_error=False, validation_fraction=0.0))
    truth = sim2.truth.b_coefficients()["b_theta"]
    p = res2.parameters["b_theta"]
    assert p.value is not None and p.std is not None
    # issue 12's bar is 3 %; 4 % here is 3 sigma of a 60 s plan's ~1.3 % standard error
    assert abs(p.value / truth - 1) < 0.04, (p.value, truth)
    assert abs(p.value - truth) < 3 * p.std
    # the plan's predicted precision is the achieved one within a factor 2 either way
    ratio = p.std / truth / d.predicted_rel_std["theta"]
    assert 0.5 < ratio < 2.0, ratio
