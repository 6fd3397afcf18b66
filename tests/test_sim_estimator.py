"""The simulated flight computer's onboard estimator (sim.estimator): what it is documented to do."""

from __future__ import annotations

import math

import numpy as np
import pytest

from taqs.sim._estimator import EstimatorGains, OnboardEstimator
from taqs.sim import GRAVITY_M_S2, SensorParams
from taqs.errors import ConfigError

S = SensorParams()
G = np.array([0.0, 0.0, GRAVITY_M_S2])


def _landed(est: OnboardEstimator, n: int, gyro_bias: np.ndarray, rng) -> None:
    field = S.mag_field_T_W()
    for k in range(n):
        est.imu(gyro_bias + rng.normal(0, 0.004, 3), G + rng.normal(0, 0.06, 3))
        if k % 2 == 0:
            est.mag(field)
        if k % 5 == 0:
            est.sonar(0.11 + rng.normal(0, 0.004), S.sonar_min_m, S.sonar_max_m, 0.05)


def test_landed_it_learns_the_gyro_bias_and_holds_level_and_yaw() -> None:
    rng = np.random.default_rng(0)
    est = OnboardEstimator(EstimatorGains(), 0.01, 0.11)
    bias = np.array([0.012, -0.009, 0.015])
    _landed(est, 500, bias, rng)                       # 5 s on the floor
    assert est.landed
    v = est.vector
    # low-pass of tau 0.7 s over 5 s: the bias to within the noise it averages
    # (0.004 rad/s white, ~70 samples in the time constant: ~5e-4 std)
    np.testing.assert_allclose(est.gyro_bias_rad_s, bias, atol=2e-3)
    assert np.degrees(np.abs(v[6:9])).max() < 0.3     # level, yaw held at 0 (the profile's W)
    # the height observer takes 60 % of each 4 mm-noise sonar innovation: a few mm of noise
    assert v[2] == pytest.approx(0.11, abs=0.012)
    np.testing.assert_allclose(v[3:6], 0.0, atol=0.01)  # zero-velocity while landed


def test_sonar_spikes_are_rejected_and_a_persistent_jump_is_accepted() -> None:
    rng = np.random.default_rng(1)
    g = EstimatorGains()
    est = OnboardEstimator(g, 0.01, 0.11)
    _landed(est, 200, np.zeros(3), rng)
    assert not est.sonar(2.5, S.sonar_min_m, S.sonar_max_m, 0.05)       # a spike
    assert est.vector[2] == pytest.approx(0.11, abs=0.01)
    assert not est.sonar(math.nan, S.sonar_min_m, S.sonar_max_m, 0.05)  # no echo
    for _ in range(g.reject_persist - 1):
        assert not est.sonar(0.5, S.sonar_min_m, S.sonar_max_m, 0.05)
    assert est.sonar(0.5, S.sonar_min_m, S.sonar_max_m, 0.05)           # it persists: reset
    # tilt-corrected by cos of the (tiny) estimated tilt: 1 - O(1e-6)
    assert est.vector[2] == pytest.approx(0.5, abs=1e-5)


def test_flow_becomes_velocity_with_the_rotation_removed() -> None:
    est = OnboardEstimator(EstimatorGains(flow_gain=1.0), 0.01, 0.11)
    est._e[9] = 1.0                                   # airborne at 1 m, level
    est._e[19] = 0.0
    # forward 0.3 m/s at 1 m while pitching at 0.2 rad/s: flow_x = -0.3 + 0.2
    assert est.flow(-0.3 + 0.2, 0.0, 200, np.array([0.0, 0.2, 0.0]))
    np.testing.assert_allclose(est.vector[3:5], [0.3, 0.0], atol=1e-12)
    assert not est.flow(1.0, 1.0, 10, np.zeros(3))    # below the quality threshold: ignored


def test_gains_are_checked() -> None:
    with pytest.raises(ConfigError, match="kp_att_air"):
        EstimatorGains(kp_att_air=-1.0)
    with pytest.raises(ConfigError, match="reject_persist"):
        EstimatorGains(reject_persist=0)
