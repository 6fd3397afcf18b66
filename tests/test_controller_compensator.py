"""The robust compensator: its realization (eq. 12) equals -F(p) Delta, continuous and as
discretised in the controller; bumpless start; fed the applied (saturated) input."""

from __future__ import annotations

import math

import control
import numpy as np
from scipy.integrate import solve_ivp

from taqs.controller import (
    CompensatorGains, ControllerGains, NominalVehicle, RobustController, Setpoint, StateEstimate,
    compensator_state_space,
)
from taqs.controller._analysis import compensator_filter

B_N = NominalVehicle().b_phi_n      # 13.0 rad/s^2 per N
B_TRUE = 0.7 * B_N                  # true gain 30 % off nominal (rho = 0.3 < 1)
G1, G2 = 4.0, 20.0                  # the paper's roll pair


def q_dist(t: np.ndarray | float) -> np.ndarray | float:
    """Known disturbance acceleration, rad/s^2 (constant offset plus two tones)."""
    return 2.0 + 3.0 * np.sin(2.0 * t) + 1.5 * np.cos(7.0 * t + 0.3)


def test_continuous_realization_equals_minus_f_delta() -> None:
    """Closed loop x'' = b u + q, u = u_PD + u_SC (continuous): u_SC(t) = -F Delta(t) with
    Delta = ((b - b^N) u + q) / b^N computed from the simulated u."""
    A, B, C, D = compensator_state_space(G1, G2, B_N)
    kp, kd = 6.0, 2.0

    def u_of(x: float, v: float, z: np.ndarray, on: bool = True) -> tuple[float, float]:
        u_sc = float((C @ z)[0] + D[0, 0] * x) if on else 0.0
        return -kp * x - kd * v + u_sc, u_sc

    def rhs(t: float, s: np.ndarray, on: bool = True) -> np.ndarray:
        x, v, z = s[0], s[1], s[2:]
        u, _ = u_of(x, v, z, on)
        dz = A @ z + B @ np.array([x, u])
        return np.concatenate([[v, B_TRUE * u + q_dist(t)], dz])

    t = np.linspace(0.0, 6.0, 6001)
    sol = solve_ivp(rhs, (0, 6), np.zeros(4), t_eval=t, rtol=1e-11, atol=1e-13, method="DOP853")
    pd_only = solve_ivp(rhs, (0, 6), np.zeros(4), t_eval=t, rtol=1e-9, atol=1e-12,
                        args=(False,))
    u, u_sc = np.array([u_of(s[0], s[1], s[2:]) for s in sol.y.T]).T
    delta = ((B_TRUE - B_N) * u + q_dist(t)) / B_N
    ref = -control.forced_response(compensator_filter(G1, G2), t, delta).outputs
    # forced_response interpolates Delta linearly between the 1 ms samples: error O(h^2) ~1e-7
    # of max|Delta|; the ODE solver adds ~1e-10. Tolerance 1e-5 of max|Delta|.
    err = np.max(np.abs(u_sc - ref))
    assert err < 1e-5 * np.max(np.abs(delta)), err
    # and it really compensates: the late error is well below PD alone's on the same plant
    late = t > 4
    assert np.max(np.abs(sol.y[0][late])) < 0.7 * np.max(np.abs(pd_only.y[0][late]))


def test_transfer_functions_of_the_realization() -> None:
    """From (x, u) to u_SC: u_SC = F (b^N u - p^2 x) / b^N exactly (frequency response)."""
    A, B, C, D = compensator_state_space(G1, G2, B_N)
    sys = control.ss(A, B, C, D)
    w = np.logspace(-2, 3, 60)
    s = 1j * w
    F = G1 * G2 / ((s + G1) * (s + G2))
    H = np.array([sys(si) for si in s])[:, 0, :]         # (n, 2): columns x, u
    # identities in exact arithmetic; float evaluation of the resolvent: 1e-10 relative
    assert np.allclose(H[:, 0], -F * s**2 / B_N, rtol=1e-10, atol=1e-12)
    assert np.allclose(H[:, 1], F, rtol=1e-10, atol=1e-12)
    # F is symmetric in g1, g2 while the realization is not: the map must be too
    A2, B2, C2, D2 = compensator_state_space(G2, G1, B_N)
    H2 = np.array([control.ss(A2, B2, C2, D2)(si) for si in s])[:, 0, :]
    assert np.allclose(H, H2, rtol=1e-10, atol=1e-12)


def _fly_roll(rate_hz: float, t_end: float, q_fun, b_true: float, *, phi0: float = 0.0,
              p0: float = 0.0, gains: ControllerGains | None = None,
              substeps: int = 20) -> dict[str, np.ndarray]:
    """Roll channel x'' = b u1 + q(t) flown by RobustController at rate_hz (u ZOH), RK4
    substeps in between. Other axes at rest on their references."""
    ctrl = RobustController(gains or ControllerGains(), NominalVehicle(),
                            attitude_rate_hz=rate_hz, position_rate_hz=rate_hz / 4)
    T = 1.0 / rate_hz
    sp = Setpoint.hold((0.0, 0.0, 1.0))
    phi, p = phi0, p0
    n = int(round(t_end * rate_hz))
    out = {k: np.zeros(n) for k in ("t", "phi", "u", "u_sc", "u_pd")}

    def acc(t: float, u: float) -> float:
        return b_true * u + q_fun(t)

    for k in range(n):
        t = k * T
        st = StateEstimate(np.array([0.0, 0.0, 1.0]), np.zeros(3), np.array([phi, 0.0, 0.0]),
                           np.array([p, 0.0, 0.0]))
        if k == 0:
            ctrl.reset(t, st)
        o = ctrl.step(t, st, sp)
        assert not o.saturated
        u = float(o.u_n[0])
        out["t"][k], out["phi"][k], out["u"][k] = t, phi, u
        out["u_sc"][k], out["u_pd"][k] = o.u_sc_n[0], o.u_pd_n[0]
        h = T / substeps
        for j in range(substeps):
            tj = t + j * h
            k1x, k1v = p, acc(tj, u)
            k2x, k2v = p + 0.5 * h * k1v, acc(tj + 0.5 * h, u)
            k3x, k3v = p + 0.5 * h * k2v, acc(tj + 0.5 * h, u)
            k4x, k4v = p + h * k3v, acc(tj + h, u)
            phi += h / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
            p += h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return out


def _discrete_error(rate_hz: float) -> tuple[float, float]:
    r = _fly_roll(rate_hz, 5.0, q_dist, B_TRUE)
    t = r["t"]
    # Delta(t) on a fine grid: u is held (ZOH) between samples, q is known
    tf = np.linspace(0.0, t[-1], 50 * len(t) + 1)
    u_zoh = r["u"][np.minimum((tf * rate_hz + 1e-9).astype(int), len(t) - 1)]
    delta = ((B_TRUE - B_N) * u_zoh + q_dist(tf)) / B_N
    ref = -control.forced_response(compensator_filter(G1, G2), tf, delta).outputs
    ref_k = np.interp(t, tf, ref)
    return float(np.max(np.abs(r["u_sc"] - ref_k))), float(np.max(np.abs(delta)))


def test_discretised_compensator_in_the_controller_equals_minus_f_delta() -> None:
    """The controller's ZOH-discretised compensator at 100 Hz against -F Delta of the same
    flight. The u path is exact (u is held); the sampled x path lags half a sample, so the
    error is first order in T: stated tolerance 2 % of max|Delta| at 100 Hz, and halving T
    must halve the error (ratio 1.6 to 2.5)."""
    e100, dmax = _discrete_error(100.0)
    e200, _ = _discrete_error(200.0)
    assert e100 < 0.02 * dmax, (e100, dmax)
    assert 1.6 < e100 / e200 < 2.5, (e100, e200)


def test_bumpless_start_on_an_undisturbed_plant() -> None:
    """Armed while rolling (phi = 0.1 rad, p = 0.5 rad/s) on the nominal plant with no
    disturbance: Delta = 0, so u_SC must stay near 0 from the first step (the O(T) sampling
    residue only, < 1 % of the PD effort); a filter started at rest (z = 0) would kick."""
    r = _fly_roll(100.0, 2.0, lambda t: 0.0, B_N, phi0=0.1, p0=0.5)
    assert r["u_sc"][0] == 0.0
    assert np.max(np.abs(r["u_sc"])) < 0.01 * np.max(np.abs(r["u_pd"]))
    # the kick a cold filter gives: u_sc(0) = -g1 g2 x(0) / b^N (direct feedthrough of x)
    kick = G1 * G2 * 0.1 / B_N
    assert kick > 50 * np.max(np.abs(r["u_sc"]))


def test_compensator_is_fed_the_applied_input_under_saturation() -> None:
    """A constant error the plant cannot follow (state frozen): with the applied input fed
    back, u_SC settles where the mixer saturates instead of winding up."""
    ctrl = RobustController(ControllerGains(compensator=CompensatorGains()), NominalVehicle())
    st = StateEstimate(np.array([0.0, 0.0, 1.0]), np.zeros(3), np.array([0.05, 0.0, 0.0]),
                       np.zeros(3))
    sp = Setpoint.hold((0.0, 0.0, 1.0))
    ctrl.reset(0.0, st)
    u_sc = []
    for k in range(3000):
        o = ctrl.step(0.01 * k, st, sp)
        u_sc.append(o.u_sc_n[0])
    # roll authority with the collective free (attitude priority): |f2 - f4| <= 8 N;
    # u_sc stays bounded near minus that (PD adds -0.3 N) and stops moving
    assert o.saturated
    assert abs(u_sc[-1]) < 10.0
    assert abs(u_sc[-1] - u_sc[-500]) < 1e-6
    assert math.isclose(o.u_n[0], -8.0, abs_tol=1e-9)
