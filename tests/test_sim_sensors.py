"""Sensor models against their formulas (docs/log-profile.md), and the logged sensors of a flight."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from taqs.sim import SensorParams, VehicleParams, WindParams, simulate
from taqs.sim._closed_loop import truth_quantities
from taqs.sim._dynamics import rest_state
from taqs.sim._params import GRAVITY_M_S2, pack_params
from taqs.sim._plant import specific_force
from taqs.rotation import quaternion_from_euler_zyx, rotation_from_quaternion as R_from_quat
from taqs.sim._sensors import (
    flow_ideal, flow_quality_ideal, flow_quality_scalar, mag_ideal, sonar_ideal,
)

S = SensorParams()


def _R(phi: float, theta: float, psi: float) -> np.ndarray:
    return R_from_quat(quaternion_from_euler_zyx([phi, theta, psi]))


def test_flow_sign_conventions_of_the_profile() -> None:
    level = _R(0.0, 0.0, 0.0)
    # flying forward (+x_B) at 1 m/s, 2 m up: the floor streams backwards, flow_x = -v/d
    f = flow_ideal(np.array([1.0, 0.0, 0.0]), level, np.zeros(3), 2.0)
    np.testing.assert_allclose(f, [-0.5, 0.0], atol=1e-15)
    # flying left (+y_B): flow_y = -v_y/d
    f = flow_ideal(np.array([0.0, 1.0, 0.0]), level, np.zeros(3), 2.0)
    np.testing.assert_allclose(f, [0.0, -0.5], atol=1e-15)
    # pitching nose down (omega_y > 0) in place: flow_x = +omega_y
    f = flow_ideal(np.zeros(3), level, np.array([0.0, 0.3, 0.0]), 2.0)
    np.testing.assert_allclose(f, [0.3, 0.0], atol=1e-15)
    # rolling right wing down (omega_x > 0): flow_y = -omega_x
    f = flow_ideal(np.zeros(3), level, np.array([0.3, 0.0, 0.0]), 2.0)
    np.testing.assert_allclose(f, [0.0, -0.3], atol=1e-15)
    # yawed 90 deg: a velocity along +x_W is along -y_B
    f = flow_ideal(np.array([1.0, 0.0, 0.0]), _R(0, 0, math.pi / 2), np.zeros(3), 1.0)
    np.testing.assert_allclose(f, [0.0, 1.0], atol=1e-12)


def test_sonar_reads_along_body_minus_z() -> None:
    R = _R(0.2, -0.1, 0.7)
    assert sonar_ideal(0.5, R) == pytest.approx(0.5 / (math.cos(0.2) * math.cos(-0.1)), rel=1e-12)
    assert sonar_ideal(0.5, _R(math.pi, 0, 0)) == math.inf     # facing the ceiling


def test_site_field_has_the_declination_and_inclination() -> None:
    B = S.mag_field_T_W()
    assert np.linalg.norm(B) == pytest.approx(S.mag_field_t, rel=1e-12)
    assert math.atan2(-B[2], math.hypot(B[0], B[1])) == pytest.approx(S.mag_inclination_rad)
    # magnetic north in W (CCW from x): heading of x_W minus declination
    assert math.atan2(B[1], B[0]) == pytest.approx(S.w_heading_rad - S.mag_declination_rad)
    # yawing the vehicle by +psi turns the field in B by -psi
    m = mag_ideal(_R(0, 0, 0.4), B)
    assert math.atan2(m[1], m[0]) == pytest.approx(math.atan2(B[1], B[0]) - 0.4)


def test_flow_quality_drops_over_poor_texture_and_low_height() -> None:
    cx, cy = S.poor_texture_center_m
    good = flow_quality_ideal(0.0, 0.0, 0.5, S)
    assert good == pytest.approx(255.0)
    assert flow_quality_ideal(cx, cy, 0.5, S) < 0.15 * 255       # glossy patch
    assert flow_quality_ideal(0.0, 0.0, 0.11, S) == 0.0           # on the floor: out of focus
    mid = 0.5 * (S.flow_min_height_m + S.flow_full_height_m)
    assert flow_quality_ideal(0.0, 0.0, mid, S) == pytest.approx(127.5)
    # the compiled scalar version the closed loop uses is the same function
    rng = np.random.default_rng(4)
    for x, y, d in zip(rng.uniform(-3, 1, 40), rng.uniform(-3, 1, 40), rng.uniform(0, 1, 40)):
        assert flow_quality_scalar(x, y, d, cx, cy, S.poor_texture_radius_m,
                                   S.flow_min_height_m, S.flow_full_height_m) == \
            pytest.approx(float(flow_quality_ideal(x, y, d, S)), rel=1e-12, abs=1e-12)


def test_compiled_truth_quantities_equal_the_formulas() -> None:
    v = VehicleParams()
    p = pack_params(v)
    rng = np.random.default_rng(3)
    B = S.mag_field_T_W()
    for _ in range(30):
        x = rest_state(v)
        x[2] = 0.3 + rng.random()
        x[3:6] = rng.normal(size=3)
        x[6:10] = quaternion_from_euler_zyx((rng.normal(size=3) * 0.3))
        x[10:13] = rng.normal(size=3)
        x[13:17] = 3 + rng.random(4)
        wind = rng.normal(size=3)
        tq = truth_quantities(x, p, wind, B)
        R = R_from_quat(x[6:10])
        # same formulas, different code: rounding only
        np.testing.assert_allclose(tq[14:16], flow_ideal(x[3:6], R, x[10:13], x[2]), rtol=1e-12,
                                   atol=1e-12)
        np.testing.assert_allclose(tq[10:13], mag_ideal(R, B), rtol=1e-12, atol=1e-18)
        assert tq[13] == pytest.approx(float(sonar_ideal(x[2], R)), rel=1e-12)
        np.testing.assert_allclose(tq[3:6], specific_force(x, p, wind), rtol=1e-12)


_QUIET = dataclasses.replace(
    S, gyro_noise_rad_s=0.0, gyro_bias_init_rad_s=0.0, gyro_bias_rw_rad_s_sqrt_s=0.0,
    accel_noise_m_s2=0.0, accel_bias_init_m_s2=0.0, accel_bias_rw_m_s2_sqrt_s=0.0,
    mag_noise_t=0.0, mag_hard_iron_t=(0.0, 0.0, 0.0), sonar_noise_m=0.0,
    sonar_dropout_prob=0.0, sonar_spike_prob=0.0, flow_noise_rad_s=0.0, flow_dropout_prob=0.0,
    camera_noise_m=0.0, camera_dropout_prob=0.0)


@pytest.fixture(scope="module")
def quiet_flight():
    # noiseless sensors: every logged reading must equal its formula on the ground truth
    return simulate("hover", 5, sensors=_QUIET, wind=WindParams(gust_std_m_s=0.0),
                    duration_s=12.0).flight


def test_logged_imu_and_sonar_equal_their_formulas(quiet_flight) -> None:
    imu, gt = quiet_flight.topics["/imu"], quiet_flight.topics["/ground_truth"]
    np.testing.assert_array_equal(imu.index.values, gt.index.values)
    np.testing.assert_allclose(imu[["gyro_x_rad_s", "gyro_y_rad_s", "gyro_z_rad_s"]].values,
                               gt[["p_rad_s", "q_rad_s", "r_rad_s"]].values, atol=1e-15)
    rest = imu.loc[:4.0]                                  # on the floor before arming
    np.testing.assert_allclose(rest[["accel_x_m_s2", "accel_y_m_s2", "accel_z_m_s2"]].values,
                               np.tile([0, 0, GRAVITY_M_S2], (len(rest), 1)), atol=1e-6)
    son = quiet_flight.topics["/sonar"]
    g = gt.loc[son.index]
    expect = g["z_m"] / (np.cos(g["phi_rad"]) * np.cos(g["theta_rad"]))
    np.testing.assert_allclose(son["range_m"].values, expect.values, rtol=1e-12)
    assert son["range_m"].loc[:4.0].between(0.11 - 1e-6, 0.11 + 1e-6).all()   # at rest: 0.11 m


def test_logged_flow_is_the_window_mean_stamped_at_its_centre(quiet_flight) -> None:
    flow, gt = quiet_flight.topics["/flow"], quiet_flight.topics["/ground_truth"]
    assert np.allclose(flow["integration_time_s"], 0.04)
    R = np.array([_R(*e) for e in gt[["phi_rad", "theta_rad", "psi_rad"]].values])
    inst = flow_ideal(gt[["vx_m_s", "vy_m_s", "vz_m_s"]].values, R,
                      gt[["p_rad_s", "q_rad_s", "r_rad_s"]].values, gt["z_m"].values)
    t = gt.index.values
    good = flow[flow["quality"] >= S.flow_quality_threshold]
    assert len(good) > 50
    for ts, row in good.iterrows():
        k = round((ts + 0.02) / 0.01)                # window end = stamp + T/2
        w = np.array([0.5, 1, 1, 1, 0.5]) / 4            # trapezoid over the 40 ms window
        assert t[k] == pytest.approx(ts + 0.02)
        np.testing.assert_allclose([row["flow_x_rad_s"], row["flow_y_rad_s"]],
                                   w @ inst[k - 4:k + 1], atol=1e-12)
    assert (flow["quality"].loc[:5.0] == 0).all()         # on the floor the lens is out of focus


def test_noise_has_the_configured_size_and_failures_happen() -> None:
    f = simulate("hover", 9, duration_s=30.0).flight
    imu, gt = f.topics["/imu"], f.topics["/ground_truth"]
    err = imu["gyro_x_rad_s"].values - gt["p_rad_s"].values
    white = np.diff(err) / math.sqrt(2)                   # differencing removes the slow bias
    # 3000 samples: the sample std is within ~3 % of the truth; bias drift adds < 1 %
    assert np.std(white) == pytest.approx(S.gyro_noise_rad_s, rel=0.1)
    son = f.topics["/sonar"]["range_m"]
    frac_nan = son.isna().mean()
    assert 0.003 < frac_nan < 0.06                         # configured 2 % no-echo
    spikes = (son - gt["z_m"].reindex(son.index, method="nearest")).abs() > 0.1
    assert spikes.sum() >= 1                               # multipath spikes are there
