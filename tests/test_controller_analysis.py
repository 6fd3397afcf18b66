"""Controller analysis: A_H, pole placement, F and gamma (Theorem 1), sampled loops, and the
height law's closed loop on a point mass."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal
from scipy.integrate import solve_ivp

from taqs.controller import (
    AttitudeGains, CompensatorGains, ControllerGains, NominalVehicle, PositionGains, height_thrust,
)
from taqs.controller._analysis import (
    PlantModel, attitude_loop, attitude_matrices, compensator_filter, filter_bandwidth,
    gamma_theorem1, height_loop, horizontal_loop, is_hurwitz, place_attitude_gains,
    place_position_gains,
)
from taqs.controller._loops import sampled_plant
from taqs.errors import ConfigError

VEH = NominalVehicle()


def test_a_h_is_hurwitz_for_the_paper_gains() -> None:
    _, B, K, A_H = attitude_matrices(AttitudeGains(), VEH.b_n)
    assert K[0, 3] == 2.0 and B[3, 0] == VEH.b_phi_n and B[5, 2] == VEH.b_psi_n
    assert is_hurwitz(A_H)
    # per channel: roots of p^2 + b kd p + b kp (1e-9: eigen-solver on a 6x6 block matrix)
    eig = np.sort_complex(np.linalg.eigvals(A_H))
    expect = np.sort_complex(np.concatenate([np.roots([1, b * kd, b * kp]) for b, kp, kd in
                                             zip(VEH.b_n, [6, 6, 4], [2, 2, 2])]))
    assert np.allclose(eig, expect, atol=1e-9)
    # without derivative action the loop is only marginally stable: not Hurwitz
    _, _, _, A0 = attitude_matrices(AttitudeGains(k1d=0.0), VEH.b_n)
    assert not is_hurwitz(A0)


def test_pole_placement_hits_its_poles() -> None:
    poles = [(-8.0, -12.0), (-6 + 4j, -6 - 4j), (-2.0, -2.0)]
    gains = place_attitude_gains(poles, VEH.b_n)
    _, _, _, A_H = attitude_matrices(gains, VEH.b_n)
    eig = np.sort_complex(np.linalg.eigvals(A_H))
    # 1e-6: a repeated pole (-2, -2) is found by the eigen-solver to ~sqrt(eps)
    assert np.allclose(eig, np.sort_complex(np.array(poles, complex).ravel()), atol=1e-6)
    pg = place_position_gains((-0.5, -2.0), (-3 + 1j, -3 - 1j))
    assert math.isclose(pg.kxp, 1.0) and math.isclose(pg.kxd, 2.5)
    assert math.isclose(pg.kzp, 10.0) and math.isclose(pg.kzd, 6.0)
    with pytest.raises(ConfigError):
        place_position_gains((0.5, -2.0), (-1, -1))


def test_filter_and_bandwidth() -> None:
    F = compensator_filter(4.0, 20.0)
    assert math.isclose(float(F.dcgain()), 1.0)
    wb = filter_bandwidth(4.0, 20.0)
    # python-control's definition: |F(j wb)| = -3 dB = 10^(-3/20) (root found to ~1e-6)
    assert math.isclose(abs(F(1j * wb)), 10 ** (-3 / 20), rel_tol=1e-4)
    assert filter_bandwidth(20.0, 4.0) == pytest.approx(wb, rel=1e-9)
    assert filter_bandwidth(40.0, 200.0) > 9 * wb


def test_gamma_matches_an_independent_impulse_response() -> None:
    att, comp = AttitudeGains(), CompensatorGains()
    res = gamma_theorem1(att, comp, VEH.b_n)
    assert res.success and res.tail < 1e-6
    # row x1 (roll angle) has one input: (b / (p^2 + b kd p + b kp)) (1 - F); scipy impulse
    b, kp, kd, g1, g2 = VEH.b_phi_n, 6.0, 2.0, 4.0, 20.0
    num = np.polymul([b], [1.0, g1 + g2, 0.0])
    den = np.polymul([1.0, b * kd, b * kp], [1.0, g1 + g2, g1 * g2])
    t = np.linspace(0, 12, 120001)
    _, y = signal.impulse((num, den), T=t)
    # both trapezoid-integrate |g| on fine grids: agree to 1e-4 relative
    assert res.row_sums[0] == pytest.approx(np.trapezoid(np.abs(y), t), rel=1e-4)
    assert res.gamma == pytest.approx(res.row_sums.max())


def test_gamma_falls_as_the_filter_gains_grow() -> None:
    att = AttitudeGains()
    gammas, angle_rows = [], []
    for s in (1.0, 2.0, 4.0, 8.0):
        comp = CompensatorGains(g11=4 * s, g12=20 * s, g21=5 * s, g22=20 * s, g31=8 * s,
                                g32=30 * s)
        res = gamma_theorem1(att, comp, VEH.b_n)
        assert res.success
        gammas.append(res.gamma)
        angle_rows.append(res.row_sums[:3].max())
    assert all(a > b for a, b in zip(gammas, gammas[1:])), gammas
    # the angle rows fall about as 1/min g_i2 (Theorem 1's bound): x8 gains, > x4 smaller;
    # the rate rows, which set gamma, fall more slowly (0.92 -> 0.46)
    assert angle_rows[-1] < angle_rows[0] / 4
    assert gammas[-1] < 0.6 * gammas[0]
    # growing g_i1 alone (g_i1 >> g_i2) also lowers it
    g_a = gamma_theorem1(att, CompensatorGains(g11=20, g21=20, g31=30), VEH.b_n).gamma
    g_b = gamma_theorem1(att, CompensatorGains(g11=200, g21=200, g31=300), VEH.b_n).gamma
    assert g_b < g_a


def test_sampled_height_loop_matches_the_closed_form() -> None:
    """No lag, no delay: ZOH double integrator with state feedback, poles of
    [[1 - kp T^2/2, T - kd T^2/2], [-kp T, 1 - kd T]]."""
    pg = PositionGains(kzp=2.5, kzd=45.0)
    la = height_loop(pg, PlantModel(motor_time_constant_s=0.0), rate_hz=25.0)
    T, kp, kd = 0.04, 2.5, 45.0
    M = np.array([[1 - kp * T**2 / 2, T - kd * T**2 / 2], [-kp * T, 1 - kd * T]])
    assert np.allclose(np.sort_complex(la.poles_z), np.sort_complex(np.linalg.eigvals(M)),
                       atol=1e-12)
    # one pole near z = -0.8: barely damped at the Nyquist frequency
    assert la.stable and la.min_damping < 0.08


def test_sampled_plant_delay_is_exact() -> None:
    """A pure integrator with delay d: x[k+1] = x[k] + (T - tau) u[k-N] + tau u[k-N-1]."""
    Phi, G = sampled_plant(np.zeros((1, 1)), np.ones(1), 0.01, 0.013)
    assert np.allclose(Phi, 1.0)
    assert np.allclose([g[0] for g in G], [0.0, 0.007, 0.003], atol=1e-14)


def test_paper_height_gains_at_25_hz_are_barely_damped_and_not_delay_robust() -> None:
    """The documented finding (docs/controller.md): kzd = 45 at 25 Hz with a 30 to 40 ms
    motor lag is stable but barely damped; 10 ms of delay makes it unstable."""
    pg = ControllerGains().position
    for tau in (0.030, 0.035, 0.040):
        la = height_loop(pg, PlantModel(motor_time_constant_s=tau))
        assert la.stable and la.min_damping < 0.1
        assert not height_loop(pg, PlantModel(motor_time_constant_s=tau, delay_s=0.01)).stable
    # the suggested gains (docs/controller.md) are damped over the same range
    for tau in (0.030, 0.040):
        for d in (0.0, 0.01):
            la = height_loop(PositionGains(kzp=6.0, kzd=5.0),
                             PlantModel(motor_time_constant_s=tau, delay_s=d))
            assert la.stable and la.min_damping > 0.6


def test_attitude_and_horizontal_loops_with_the_paper_gains() -> None:
    plant = PlantModel.from_vehicle(VEH)
    g = ControllerGains()
    for ch in (0, 1, 2):
        for sc in (False, True):
            la = attitude_loop(g, VEH, plant, channel=ch, use_compensator=sc)
            assert la.stable
    # ideal actuator, fast sampling: discrete poles approach the design poles exp(p T)
    fast = attitude_loop(g, VEH, PlantModel.from_vehicle(VEH, motor_time_constant_s=0.0),
                         channel=0, rate_hz=10000.0, use_compensator=False)
    assert np.allclose(np.sort(fast.poles_s.real), np.sort(fast.design_poles_s.real), rtol=2e-3)
    hx = horizontal_loop(g, VEH, plant)
    hy = horizontal_loop(g, VEH, plant, axis="y")
    assert hx.stable and hy.stable
    # the slow position pole of p^2 + 4.9 p + 0.49 (-0.102 rad/s) survives the cascade
    assert np.min(np.abs(hx.poles_s.real)) == pytest.approx(0.102, abs=2e-3)


def test_height_law_closed_loop_on_a_point_mass() -> None:
    """z'' = u4 cos(phi) cos(theta) / m - g with the height law (continuous, fixed tilt):
    e = z - z_d obeys e'' + kzd e' + kzp e = 0 exactly."""
    m, g, kzp, kzd = 1.5, 9.81, 2.5, 4.0
    phi, theta = 0.2, -0.15

    def zd(t: float) -> tuple[float, float, float]:
        return 0.5 + 0.2 * math.sin(t), 0.2 * math.cos(t), -0.2 * math.sin(t)

    def rhs(t: float, s: np.ndarray) -> list[float]:
        z, vz = s
        r, rv, ra = zd(t)
        u4 = height_thrust(z - r, vz - rv, ra, phi, theta, m, kzp, kzd, g)
        return [vz, u4 * math.cos(phi) * math.cos(theta) / m - g]

    e0, de0 = 0.3, -0.1
    t = np.linspace(0, 8, 401)
    sol = solve_ivp(rhs, (0, 8), [0.5 + e0, 0.2 + de0], t_eval=t, rtol=1e-11, atol=1e-12)
    e = sol.y[0] - np.array([zd(ti)[0] for ti in t])
    r1, r2 = np.roots([1.0, kzd, kzp]).real
    c2 = (de0 - r1 * e0) / (r2 - r1)
    c1 = e0 - c2
    expect = c1 * np.exp(r1 * t) + c2 * np.exp(r2 * t)
    assert np.max(np.abs(e - expect)) < 1e-7   # ODE tolerance 1e-11 over 8 s
