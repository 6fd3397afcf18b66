"""Height channel on the simulator's sample flights: thrust_to_mass with an honest interval.

The sample flights' accelerometers carry a turn-on z bias (0.04 m/s^2 std, +-0.06 on these
logs), collinear with thrust at hover; uncalibrated it put thrust_to_mass 0.5-0.8 % off with
standard errors 30-50 times too small. It is now calibrated on the landed samples and what is
left is an explicit model-error term (docs/identification.md, "Height").
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from taqs.flightlog import read_flight
from taqs.sysid import IdentificationConfig, VehicleConstants, channel_data_from_flight, identify
from taqs.sysid._translational import landed_accel_z_bias

SAMPLES = Path(__file__).resolve().parent.parent / "data" / "samples"
VEH = VehicleConstants(arm_length_m=0.325, k_f_m=0.0165, mass_kg=1.5)


def _load(name: str):  # type: ignore[no-untyped-def]
    data = channel_data_from_flight(read_flight(SAMPLES / f"{name}.mcap"))
    truth = json.loads((SAMPLES / f"{name}.truth.json").read_text())["parameters"]
    return data, truth


@pytest.fixture(scope="module")
def flights():  # type: ignore[no-untyped-def]
    return {n: _load(n) for n in ("excitation", "hover_pd")}


@pytest.mark.parametrize("name", ["excitation", "hover_pd"])
def test_thrust_to_mass_two_sigma_interval_covers_truth(flights, name: str) -> None:
    data, truth = flights[name]
    p = identify([data], VEH).parameters["thrust_to_mass"]
    t = truth["thrust_to_mass"]["value"]
    # 2 sigma (95 %): before the calibration these were 22 and 43 sigma off
    assert abs(p.value - t) < 2.0 * p.std
    # honest, not vacuous: the interval stays under 0.3 % of the value (a 10 g mass
    # resolution at 1.5 kg), and the estimate within 0.3 % of the truth
    assert p.std < 0.003 * t
    assert abs(p.value - t) < 0.003 * t


def test_landed_bias_is_calibrated_and_b_is_unaffected(flights) -> None:
    data, _ = flights["excitation"]
    bias = landed_accel_z_bias(data)
    assert bias is not None
    b, sd, n = bias
    # the simulated turn-on bias is 0.04 m/s^2 std; this log's is about -0.06, and its mean
    # over >= 300 landed samples of 0.06 m/s^2 noise is known to a few mm/s^2
    assert -0.1 < b < -0.02 and sd < 0.01 and n >= 300
    base = identify([data], VEH)
    # another gravity moves the calibration (and thrust_to_mass by the same fraction) ...
    g2 = identify([data], VEH, replace(IdentificationConfig(), gravity_m_s2=9.78))
    r = g2.value("thrust_to_mass") / base.value("thrust_to_mass")
    assert r == pytest.approx(9.78 / 9.80665, rel=5e-4)   # tol: drag and ground-effect terms
    # ... but the attitude gains only through the free-air referral (kappa), < 1e-4 relative
    for k in ("b_phi", "b_theta", "b_psi"):
        assert g2.value(k) == pytest.approx(base.value(k), rel=1e-4)
    # without the model-error term the interval is the (too narrow) sandwich alone
    no_me = identify([data], VEH, replace(IdentificationConfig(),
                                          accel_bias_model_error_m_s2=0.0))
    assert no_me.parameters["thrust_to_mass"].std < 0.5 * base.parameters["thrust_to_mass"].std
    assert np.isfinite(no_me.value("thrust_to_mass"))
