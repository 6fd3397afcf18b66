"""The plant: rigid-body invariants, ground contact, motors, and numba == numpy."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from taqs.sim import _dynamics as D
from taqs.sim import _plant as P
from taqs.sim._params import GRAVITY_M_S2, VehicleParams, pack_params
from taqs.errors import ConfigError
from taqs.rotation import (
    euler_zyx_from_quaternion, quaternion_from_euler_zyx, rotation_from_quaternion,
    rotation_scalars,
)

V = VehicleParams()
PV = pack_params(V)


def _random_state(rng: np.random.Generator, near_ground: bool) -> np.ndarray:
    x = D.rest_state(V)
    x[0:2] = rng.normal(size=2)
    x[2] = 0.09 + 0.05 * rng.random() if near_ground else 0.2 + 2 * rng.random()
    x[3:6] = rng.normal(size=3)
    x[6:10] = quaternion_from_euler_zyx((rng.normal(size=3) * 0.3))
    x[10:13] = rng.normal(size=3)
    x[13:17] = rng.random(4) * 6
    return x


@pytest.mark.parametrize("near_ground", [False, True])
def test_numba_derivative_equals_numpy_reference(near_ground: bool) -> None:
    rng = np.random.default_rng(1)
    for _ in range(50):
        x = _random_state(rng, near_ground)
        cmd = rng.random(4) * 9 - 0.5          # beyond both thrust limits, to test saturation
        wind = rng.normal(size=3)
        ref, sf_ref = D.plant_derivative(0.0, x, cmd, wind, V)
        got = P.derivative(x, PV, cmd, wind)
        # two implementations of the same floating-point formulas: rounding only
        np.testing.assert_allclose(got, ref, rtol=1e-11, atol=1e-9)
        np.testing.assert_allclose(P.specific_force(x, PV, wind), sf_ref, rtol=1e-11,
                                   atol=1e-9)


def test_numba_trajectory_equals_numpy_reference() -> None:
    np.random.default_rng(2)
    x_ref = D.rest_state(V)
    x_nb = x_ref.copy()
    dt = 1e-3
    for k in range(300):                                 # 0.3 s: take-off from the floor
        cmd = np.full(4, 4.6) + 0.8 * np.sin(0.05 * k + np.arange(4))
        wind = np.array([0.3, -0.2, 0.05]) * np.cos(0.01 * k)
        x_ref = D.rk4_step(x_ref, cmd, wind, dt, V)
        x_nb = P.rk4(x_nb, PV, cmd, wind, dt)
    # rounding differences accumulate over 300 steps; far below any physical scale
    np.testing.assert_allclose(x_nb, x_ref, rtol=1e-9, atol=1e-10)
    assert x_ref[2] > V.sonar_height_m + 1e-3          # it did leave the floor



def test_numpy_advance_is_a_drop_in_for_the_compiled_delay_line() -> None:
    """sim.dynamics.numpy_advance (the benchmarks' reference plant) steps the same delay line
    as the compiled plant.advance: same state after 10 control periods of 10 steps with a
    12-step transport delay (tolerance: rounding over 100 RK4 steps)."""
    nr = 13
    ring_nb, ring_np = np.zeros((nr, 4)), np.zeros((nr, 4))
    x_nb = x_np = D.rest_state(V)
    ref = D.numpy_advance(V)
    wind = np.array([0.2, 0.0, 0.0])
    rows, n_ring = np.zeros(1, dtype=np.int64), np.array([nr], dtype=np.int64)
    x_np = x_np.reshape(1, 17).copy()
    for k in range(10):
        cmd = np.full(4, 4.8) + 0.5 * np.sin(k + np.arange(4))
        x_nb = P.advance_one(x_nb, PV, cmd, wind, ring_nb, 10 * k, 10, 1e-3)
        ref(x_np, PV[None], cmd[None], wind[None], ring_np[None], n_ring, rows, 10 * k, 10,
            1e-3)
    x_np = x_np[0]
    np.testing.assert_allclose(x_np, x_nb, rtol=1e-9, atol=1e-10)
    np.testing.assert_array_equal(ring_np, ring_nb)
    assert x_np[2] > V.sonar_height_m                  # the commands reached the rotors

def _free(v: VehicleParams) -> VehicleParams:
    return dataclasses.replace(v, drag_xy_n_s_m=0.0, drag_z_n_s_m=0.0)


def test_torque_free_spin_conserves_angular_momentum_and_energy() -> None:
    v = _free(dataclasses.replace(V, ixy_kg_m2=0.002, ixz_kg_m2=0.003, iyz_kg_m2=-0.001))
    p = pack_params(v)
    J = v.inertia_kg_m2
    x = D.rest_state(v)
    x[2] = 1000.0                                        # far from the floor
    x[10:13] = [3.0, -5.0, 7.0]                          # not about a principal axis
    L0 = rotation_from_quaternion(x[6:10]) @ J @ x[10:13]
    E0 = 0.5 * x[10:13] @ J @ x[10:13]
    zero, still = np.zeros(4), np.zeros(3)
    for _ in range(3000):                                # 3 s at 1 kHz, rotors stopped
        x = P.rk4(x, p, zero, still, 1e-3)
    L = rotation_from_quaternion(x[6:10]) @ J @ x[10:13]
    E = 0.5 * x[10:13] @ J @ x[10:13]
    # RK4 local error O(dt^5) with |w| dt ~ 0.01: drift well below 1e-7 relative
    np.testing.assert_allclose(L, L0, rtol=1e-7, atol=1e-9)
    assert abs(E - E0) / E0 < 1e-7
    assert not np.allclose(x[10:13], [3.0, -5.0, 7.0], atol=0.1)   # the rates did precess


def test_free_fall_is_a_parabola() -> None:
    v = _free(V)
    p = pack_params(v)
    x = D.rest_state(v)
    x[2] = 50.0
    x[3:6] = [1.0, -2.0, 3.0]
    t = 2.0
    for _ in range(2000):
        x = P.rk4(x, p, np.zeros(4), np.zeros(3), 1e-3)
    # RK4 is exact for a constant acceleration: rounding only
    np.testing.assert_allclose(x[0:3], [t, -2 * t, 50.0 + 3 * t - 0.5 * GRAVITY_M_S2 * t * t],
                               atol=1e-9)
    np.testing.assert_allclose(x[3:6], [1.0, -2.0, 3.0 - GRAVITY_M_S2 * t], atol=1e-9)


def test_at_rest_the_sonar_height_is_0_11_m_and_the_accelerometer_reads_g() -> None:
    x = D.rest_state(V)
    ring = np.zeros((13, 4))
    for k in range(300):                                 # 3 s on the floor, rotors stopped
        x = P.advance_one(x, PV, np.zeros(4), np.zeros(3), ring, 10 * k, 10, 1e-3)
    assert abs(x[2] - 0.11) < 1e-6                       # the gear is preloaded for exactly this
    np.testing.assert_allclose(euler_zyx_from_quaternion(x[6:10]), 0.0, atol=1e-6)
    np.testing.assert_allclose(P.specific_force(x, PV, np.zeros(3)), [0, 0, GRAVITY_M_S2],
                               atol=1e-6)


def test_lift_off_and_touchdown() -> None:
    # without the centre-of-mass offset an open-loop vehicle stays level
    v = dataclasses.replace(V, com_offset_x_m=0.0, com_offset_y_m=0.0, yaw_cant_m=0.0)
    p = pack_params(v)
    x = D.rest_state(v)
    ring = np.zeros((13, 4))
    up = np.full(4, 1.15 * v.hover_thrust_n / 4)
    k = 0
    for _ in range(100):                                 # 1 s above hover thrust: lift-off
        x = P.advance_one(x, p, up, np.zeros(3), ring, 10 * k, 10, 1e-3)
        k += 1
    assert x[2] > 0.25 and x[5] > 0.1
    for _ in range(300):                                 # rotors stopped: fall, touch down
        x = P.advance_one(x, p, np.zeros(4), np.zeros(3), ring, 10 * k, 10, 1e-3)
        k += 1
    assert abs(x[2] - 0.11) < 1e-3 and abs(x[5]) < 1e-3   # back at rest on the gear


def test_motor_lag_and_transport_delay() -> None:
    x = D.rest_state(V)
    x[2] = 100.0
    nd = round(V.motor_delay_s / 1e-3)
    ring = np.zeros((nd + 1, 4))
    cmd = np.array([2.0, 3.0, 4.0, 9.0])                 # rotor 4 above thrust_max_n
    f = []
    for s in range(100):
        x = P.advance_one(x, PV, cmd, np.zeros(3), ring, s, 1, 1e-3)
        f.append(x[13:17].copy())
    f = np.array(f)
    t = 1e-3 * np.arange(1, 101)
    target = np.minimum(cmd, V.thrust_max_n)
    expect = target * np.clip(1 - np.exp(-(t - V.motor_delay_s) / V.motor_tau_s), 0, None)[:, None]
    # exact first-order response after the delay; RK4 of a linear ODE: ~1e-9 error
    np.testing.assert_allclose(f, expect, atol=1e-8)


def test_ground_effect_factor_is_cheeseman_bennett_bounded() -> None:
    R = V.rotor_radius_m
    h = np.array([0.1, 0.2, 0.5, 2.0])
    k = D.ground_effect_factor(h, R, 1.3)
    expect = np.minimum(1 / (1 - (R / (4 * h)) ** 2), 1.3)
    np.testing.assert_allclose(k, expect, rtol=1e-12)
    assert D.ground_effect_factor(0.01, R, 1.3) == 1.3    # the formula diverges: bounded
    assert abs(D.ground_effect_factor(10.0, R, 1.3) - 1.0) < 1e-4


def test_centre_of_mass_offset_gives_the_documented_disturbance_torque() -> None:
    x = D.rest_state(V)
    x[2] = 100.0                                         # out of ground effect
    x[13:17] = V.hover_thrust_n / 4
    xdot, _ = D.plant_derivative(0.0, x, x[13:17], np.zeros(3), V)
    tau = V.inertia_kg_m2 @ xdot[10:13]                  # at rest: no gyroscopic term
    # at 100 m the ground effect is still 1 + (R/4h)^2 ~ 1 + 1.4e-7: hence rtol 1e-6
    np.testing.assert_allclose(tau, V.disturbance_torque_hover_n_m_B(), rtol=1e-6, atol=1e-12)
    assert abs(tau[0]) > 0.03                            # big enough to show in the PD hover


def test_params_are_checked() -> None:
    with pytest.raises(ConfigError, match="mass_kg"):
        VehicleParams(mass_kg=-1.0)
    with pytest.raises(ConfigError, match="cannot lift"):
        VehicleParams(thrust_max_n=3.0)
    b = V.b_coefficients()
    assert 8 < b["b_phi"] < 12 and 8 < b["b_theta"] < 12 and 0.1 < b["b_psi"] < 1


def test_hard_world_plant_rotor_scatter_and_torque_agree_with_numpy_reference() -> None:
    """Rotor scatter and an external torque (the hard world's) in both implementations."""
    v = dataclasses.replace(V, rotor_thrust_scale=(0.97, 1.02, 1.01, 0.985),
                            rotor_tau_scale=(0.9, 1.1, 1.05, 0.95))
    pv = pack_params(v)
    rng = np.random.default_rng(2)
    for _ in range(30):
        x = _random_state(rng, False)
        cmd = rng.random(4) * 7
        wind = np.concatenate([rng.normal(size=3), 0.02 * rng.normal(size=3)])
        ref, _ = D.plant_derivative(0.0, x, cmd, wind, v)
        np.testing.assert_allclose(P.derivative(x, pv, cmd, wind), ref, rtol=1e-11, atol=1e-9)
    # the torque enters as J^-1 tau: compare with and without it (same state)
    x = _random_state(rng, False)
    tau = np.array([0.01, -0.02, 0.005])
    w3 = rng.normal(size=3)
    d0 = P.derivative(x, pv, np.full(4, 3.0), w3)
    d1 = P.derivative(x, pv, np.full(4, 3.0), np.concatenate([w3, tau]))
    np.testing.assert_allclose(d1[10:13] - d0[10:13], np.linalg.solve(v.inertia_kg_m2, tau),
                               rtol=1e-9)
    # the truth's b are the effective ones: a stronger rotor 2 raises b_phi by half its excess
    b0, b1 = V.b_coefficients(), dataclasses.replace(
        V, rotor_thrust_scale=(1.0, 1.04, 1.0, 1.0)).b_coefficients()
    assert b1["b_phi"] / b0["b_phi"] == pytest.approx(1.02, rel=2e-3)   # the arm offset: 1e-3
    assert b1["b_theta"] == pytest.approx(b0["b_theta"], rel=1e-12)


def test_thrust_to_mass_truth_carries_the_rotors_mean_strength() -> None:
    """With rotor thrust scatter (hard world) the commands give mean(scale) times the thrust,
    so the identifiable thrust-to-mass is mean(scale) / m (the hard samples' height fit is
    within 0.1 % of it, 11-21 sigma off plain 1 / m); identical rotors: exactly 1 / m."""
    v = VehicleParams()
    assert v.identifiable()["thrust_to_mass"]["value"] == 1.0 / v.mass_kg
    s = dataclasses.replace(v, rotor_thrust_scale=(1.02, 1.0, 0.98, 1.04))
    assert abs(s.identifiable()["thrust_to_mass"]["value"] * s.mass_kg - 1.01) < 1e-12
    assert abs(s.identifiable()["mass_eff"]["value"] * 1.01 - s.mass_kg) < 1e-12


def test_batched_advance_gives_each_member_its_own_flight_bit_for_bit() -> None:
    """One call of the plant kernel advances several members (other parameters, delays,
    wind, some members left out); each member's state and delay line equal, to the bit, the
    same member advanced alone (a batch of one) and plain rk4 steps through its delay line."""
    rng = np.random.default_rng(7)
    vs = [V, dataclasses.replace(V, mass_kg=V.mass_kg * 1.1), dataclasses.replace(V, yaw_cant_m=0.0)]
    ps = np.array([pack_params(v) for v in vs])
    nrs = np.array([13, 1, 7], dtype=np.int64)
    xs = np.array([_random_state(rng, near_ground=(i == 1)) for i in range(3)])
    rings = np.zeros((3, 13, 4))
    wind = rng.normal(size=(3, 6))                      # wind and an external torque
    alone = [(xs[i].copy(), np.zeros((nrs[i], 4))) for i in range(3)]
    by_rk4 = [(xs[i].copy(), np.zeros((nrs[i], 4))) for i in range(3)]
    for k in range(30):
        rows = np.array([0, 2] if k % 3 == 2 else [0, 1, 2], dtype=np.int64)
        cmd = 4.0 + rng.random((rows.size, 4))
        P.advance(xs, ps, cmd, wind, rings, nrs, rows, 10 * k, 10, 1e-3)
        for j, i in enumerate(rows.tolist()):
            x1, r1 = alone[i]
            alone[i] = (P.advance_one(x1, ps[i], cmd[j], wind[i], r1, 10 * k, 10, 1e-3), r1)
            x2, r2 = by_rk4[i]
            for s in range(10 * k, 10 * k + 10):
                r2[s % nrs[i]] = cmd[j]
                x2 = P.rk4(x2, ps[i], r2[(s - nrs[i] + 1) % nrs[i]], wind[i], 1e-3)
            by_rk4[i] = (x2, r2)
    for i in range(3):
        np.testing.assert_array_equal(xs[i], alone[i][0])
        np.testing.assert_array_equal(xs[i], by_rk4[i][0])
        np.testing.assert_array_equal(rings[i, :nrs[i]], alone[i][1])


def test_rotation_scalars_are_the_matrix_the_kernels_inline() -> None:
    """``taqs.rotation.rotation_scalars`` (the one statement the EKF and plant kernels inline):
    compiled it gives Python's bits (no fastmath: the same operations in the same order), and it
    is ``rotation_from_quaternion`` to 2e-15 (that one normalises the quaternion again: a
    division per component moves each by an ulp, a matrix entry by a few ulps of 1)."""
    rng = np.random.default_rng(3)
    q = rng.normal(size=(200, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    R = rotation_from_quaternion(q)
    for qi, Ri in zip(q, R):
        rows = np.array(rotation_scalars(*qi.tolist()))
        np.testing.assert_array_equal(np.array(P._rotation(*qi.tolist())), rows)
        np.testing.assert_allclose(rows, Ri.reshape(9), rtol=0, atol=2e-15)
