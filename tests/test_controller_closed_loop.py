"""The whole controller on a simple plant: the paper's model (eq. 1 to 3, decoupled Euler
double integrators with the true b_i) checks signs and frames end to end."""

from __future__ import annotations

import math

import numpy as np

from taqs.controller import (
    ControllerGains, NominalVehicle, PositionGains, RobustController, Setpoint, StateEstimate,
    euler_rates_zyx,
)


def body_rates_from_euler_rates(phi: float, theta: float, dphi: float, dtheta: float,
                                dpsi: float) -> tuple[float, float, float]:
    """Inverse of the ZYX kinematics (written independently of the controller's)."""
    p = dphi - dpsi * math.sin(theta)
    q = dtheta * math.cos(phi) + dpsi * math.sin(phi) * math.cos(theta)
    r = -dtheta * math.sin(phi) + dpsi * math.cos(phi) * math.cos(theta)
    return p, q, r


def test_euler_rate_kinematics_round_trip() -> None:
    rng = np.random.default_rng(7)
    for _ in range(50):
        phi, theta = rng.uniform(-1.2, 1.2, 2)
        rates = rng.normal(size=3)
        back = euler_rates_zyx(phi, theta, *body_rates_from_euler_rates(phi, theta, *rates))
        assert np.allclose(back, rates, atol=1e-12)


def fly(ctrl: RobustController, x0: np.ndarray, eta0: np.ndarray, setpoint, t_end: float,
        b_true: np.ndarray, mass: float = 1.5, dist: np.ndarray | None = None) -> dict:
    """100 Hz controller, u held, plant by RK4 at 1 kHz (model of paper eq. 1 to 3)."""
    g = 9.81
    s = np.concatenate([x0, np.zeros(3), eta0, np.zeros(3)])   # pos, vel, eta, eta'
    dist = np.zeros(3) if dist is None else dist

    def f(s: np.ndarray, u: np.ndarray) -> np.ndarray:
        phi, th, psi = s[6:9]
        ft = u[3]
        acc = np.array([ft * (math.cos(phi) * math.sin(th) * math.cos(psi)
                              + math.sin(phi) * math.sin(psi)) / mass,
                        -ft * (math.sin(phi) * math.cos(psi)
                               - math.cos(phi) * math.sin(th) * math.sin(psi)) / mass,
                        ft * math.cos(phi) * math.cos(th) / mass - g])
        return np.concatenate([s[3:6], acc, s[9:12], b_true * u[:3] + dist])

    log: dict[str, list] = {"t": [], "pos": [], "eta": [], "sat": []}
    n = int(round(t_end * 100))
    for k in range(n):
        t = 0.01 * k
        phi, th = s[6], s[7]
        st = StateEstimate(s[0:3], s[3:6], s[6:9], np.array(body_rates_from_euler_rates(
            phi, th, *s[9:12])))
        sp = setpoint(t)
        if k == 0:
            ctrl.reset(t, st)
        out = ctrl.step(t, st, sp)
        u = out.u_n
        h = 0.001
        for _ in range(10):
            k1 = f(s, u)
            k2 = f(s + 0.5 * h * k1, u)
            k3 = f(s + 0.5 * h * k2, u)
            k4 = f(s + h * k3, u)
            s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        log["t"].append(t)
        log["pos"].append(s[0:3].copy())
        log["eta"].append(s[6:9].copy())
        log["sat"].append(out.saturated)
    return {k: np.array(v) for k, v in log.items()}


def test_closed_loop_returns_to_the_setpoint_with_correct_signs() -> None:
    """From an offset of (0.3, -0.2, -0.1) m and a 0.2 rad yaw error, with b 20 % above
    nominal and a constant disturbance acceleration: every axis converges. Gains with a
    faster, better-damped position loop than the paper's (docs/controller.md) so that the
    test runs 12 s."""
    veh = NominalVehicle()
    gains = ControllerGains(position=PositionGains(kxp=1.0, kxd=2.0, kyp=1.0, kyd=2.0,
                                                   kzp=6.0, kzd=5.0))
    ctrl = RobustController(gains, veh)
    target = np.array([0.0, 0.0, 0.5])
    log = fly(ctrl, target + [0.3, -0.2, -0.1], np.array([0.0, 0.0, 0.2]),
              lambda t: Setpoint.hold(target), 12.0, 1.2 * veh.b_n,
              dist=np.array([0.5, -0.5, 0.05]))
    err = log["pos"][-1] - target
    # position poles -1 (double): after 12 s the error is below e^-10 (1 + 10)... of 0.3 m
    # plus what the attitude residual leaves; 1 cm bounds both
    assert np.all(np.abs(err) < 0.01), err
    assert np.all(np.abs(log["eta"][-1]) < 0.01)
    # moving the wrong way first would show as a growing error: the x error never grows
    ex = np.abs(log["pos"][:, 0])
    assert ex.max() <= 0.3 + 1e-3


def test_compensator_removes_the_attitude_offset_of_a_constant_disturbance() -> None:
    """Constant disturbance acceleration on roll and pitch (a centre-of-mass offset): PD alone
    leaves an angle offset q/(b kp); with the compensator it is removed."""
    veh = NominalVehicle()
    target = np.array([0.0, 0.0, 0.5])
    dist = np.array([2.0, -2.0, 0.0])
    offsets = {}
    for sc in (False, True):
        ctrl = RobustController(ControllerGains(position=PositionGains(
            kxp=0.0, kxd=0.0, kyp=0.0, kyd=0.0, kzp=6.0, kzd=5.0)), veh, use_compensator=sc)
        log = fly(ctrl, target, np.zeros(3), lambda t: Setpoint.hold(target), 4.0, veh.b_n,
                  dist=dist)
        offsets[sc] = log["eta"][-1][:2]
    pd_expected = dist[:2] / (veh.b_n[:2] * 6.0)      # q / (b kp) = 0.0256 rad
    assert np.allclose(offsets[False], pd_expected, rtol=0.02)   # settled within 2 %
    assert np.all(np.abs(offsets[True]) < 0.02 * np.abs(pd_expected))


def test_full_and_heading_laws_at_nonzero_yaw() -> None:
    """Held at psi_d = 1.2 rad (69 deg): the full law (eq. 4) and the heading-frame law return
    to the setpoint; the simplified law, written for psi near 0, turns the error sideways and
    does not converge in the same time."""
    veh = NominalVehicle()
    gains = ControllerGains(position=PositionGains(kxp=1.0, kxd=2.0, kyp=1.0, kyd=2.0,
                                                   kzp=6.0, kzd=5.0))
    target = np.array([0.0, 0.0, 0.5])
    final = {}
    for law in ("full", "heading", "simplified"):
        ctrl = RobustController(gains, veh, position_law=law)
        log = fly(ctrl, target + [0.3, -0.2, 0.0], np.array([0.0, 0.0, 1.2]),
                  lambda t: Setpoint.hold(target, yaw_rad=1.2), 12.0, veh.b_n)
        final[law] = np.abs(log["pos"][-1] - target).max()
    assert final["full"] < 0.01 and final["heading"] < 0.01, final
    assert final["simplified"] > 5 * max(final["full"], final["heading"]), final


def test_heading_law_equals_simplified_at_zero_yaw() -> None:
    from taqs.controller import position_heading, position_simplified
    rng = np.random.default_rng(3)
    for _ in range(20):
        e = rng.normal(0, 1, 4)
        a = position_simplified(*e, 0.5, 2.0, 0.5, 2.0, 0.5, 9.81)
        b = position_heading(*e, 0.0, 0.5, 2.0, 0.5, 2.0, 0.5, 9.81)
        assert np.allclose(a, b, atol=1e-15)
