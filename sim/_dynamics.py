"""The TAQS plant in plain numpy: the reference the compiled plant (``sim.plant``) is tested against.

State ``x`` (17,), all SI:

====== =========================================================
index  quantity
====== =========================================================
0:3    position of the centre of mass, m, W (z up: height above the floor)
3:6    velocity, m/s, W
6:10   attitude quaternion q_WB (w, x, y, z), maps B to W
10:13  body rates omega, rad/s, B
13:17  free-air rotor thrusts f1..f4 (the motor states), N
====== =========================================================

Forces and torques:

- Rotor i produces ``k_ge(h_i) f_i`` along +z_B at its hub ``r_i`` (relative to the centre of
  mass, so the centre-of-mass offset gives a torque), with ``k_ge`` the Cheeseman-Bennett
  ground-effect factor ``1 / (1 - (R / 4 h)^2)`` of the hub's height ``h_i`` above the floor,
  bounded by ``ground_effect_max``; a reaction torque ``spin_i k_f f_i`` about z_B, and a yaw
  torque ``c_yaw T`` of slightly canted motors.
- Motors: ``f_i' = (sat(f_cmd_i) - f_i) / tau_m``; the transport delay is applied to the
  command by the caller (a delay line of whole plant steps).
- Linear drag ``-D v_rel_B`` on the air-relative velocity in B (wind in W).
- Landing gear: four feet at ``(+-a, 0, -L)``, ``(0, +-a, -L)`` in B; each foot below the floor
  gets a spring-damper normal force and a viscous friction force capped by Coulomb's ``mu N``.
- Rigid body: Newton in W, Euler in B with the full inertia tensor,
  ``J omega' = tau - omega x J omega`` (the gyroscopic and centrifugal coupling the paper's c_i
  stand for).
"""

from __future__ import annotations

import numpy as np

from taqs.rotation import rotation_from_quaternion
from taqs.sim._params import GRAVITY_M_S2, VehicleParams

__all__ = [
    "N_STATE",
    "S_POS",
    "S_QUAT",
    "S_RATE",
    "S_THRUST",
    "S_VEL",
    "ground_effect_factor",
    "numpy_advance",
    "plant_derivative",
    "rest_state",
    "rk4_step",
]

N_STATE = 17
#: the plant state's layout (named slices of the 17-vector): position m (W), velocity m/s (W),
#: attitude quaternion q_WB (w, x, y, z), body rates rad/s (B), rotor thrusts N
S_POS, S_VEL, S_QUAT, S_RATE, S_THRUST = (slice(0, 3), slice(3, 6), slice(6, 10),
                                          slice(10, 13), slice(13, 17))


def ground_effect_factor(h_m: np.ndarray | float, rotor_radius_m: float,
                         bound: float) -> np.ndarray:
    """Cheeseman-Bennett thrust ratio ``T_IGE / T_OGE = 1 / (1 - (R / 4h)^2)``, bounded.

    Parameters
    ----------
    h_m : array_like
        Height of the rotor hub above the floor, m.
    rotor_radius_m : float
        Propeller radius R, m.
    bound : float
        Upper bound of the ratio (the formula diverges at h = R/4; it is only valid for
        h/R above about 0.5).
    """
    h = np.maximum(np.asarray(h_m, dtype=float), 1e-6)
    r2 = (rotor_radius_m / (4.0 * h)) ** 2
    with np.errstate(divide="ignore"):
        k = np.where(r2 < 1.0, 1.0 / np.maximum(1.0 - r2, 1e-12), np.inf)
    return np.minimum(k, bound)


def _feet_B(v: VehicleParams) -> np.ndarray:
    a, L = v.gear_half_span_m, v.gear_foot_length_m
    return np.array([[a, 0.0, -L], [-a, 0.0, -L], [0.0, a, -L], [0.0, -a, -L]])


def plant_derivative(t_s: float, x: np.ndarray, f_cmd_n: np.ndarray, wind_m_s_W: np.ndarray,
                     params: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """Time derivative of the plant state.

    Parameters
    ----------
    t_s : float
        Time, s (the plant is time-invariant; kept for the ``f(t, x, u, params)`` contract).
    x : ndarray, shape (17,)
        State (see the module docstring).
    f_cmd_n : ndarray, shape (4,)
        Commanded rotor thrusts after the transport delay, N (saturated here).
    wind_m_s_W : ndarray, shape (3,) or (6,)
        Air velocity, m/s, W; optionally followed by an external torque, N m, B.
    params : VehicleParams
        The true vehicle.

    Returns
    -------
    xdot : ndarray, shape (17,)
    specific_force_m_s2_B : ndarray, shape (3,)
        Non-gravitational acceleration in B (what an ideal accelerometer at the centre of
        mass reads).
    """
    del t_s
    p, v, q, w, f = x[S_POS], x[S_VEL], x[S_QUAT], x[S_RATE], x[S_THRUST]
    q = q / np.linalg.norm(q)
    R = rotation_from_quaternion(q)
    m = params.mass_kg
    J = params.inertia_kg_m2
    r = params.rotor_positions_m_B                      # (4, 3)
    h = p[2] + (r @ R.T)[:, 2]                          # hub heights above the floor
    k_ge = ground_effect_factor(h, params.rotor_radius_m, params.ground_effect_max)
    fs = f * np.asarray(params.rotor_thrust_scale, float)   # each rotor's own strength
    thrust = k_ge * fs                                  # actual rotor thrusts
    F_B = np.array([0.0, 0.0, thrust.sum()])
    tau_B = np.cross(r, np.outer(thrust, [0.0, 0.0, 1.0])).sum(axis=0)
    tau_B = tau_B + np.array([0.0, 0.0, params.k_f_m * (params.rotor_spin @ fs)
                              + params.yaw_cant_m * thrust.sum()])
    wind_m_s_W = np.asarray(wind_m_s_W, float)
    if wind_m_s_W.shape[0] >= 6:                        # external torque, N m, B
        tau_B = tau_B + wind_m_s_W[3:6]
        wind_m_s_W = wind_m_s_W[:3]
    v_rel_B = R.T @ (v - wind_m_s_W)
    F_B = F_B - np.array([params.drag_xy_n_s_m, params.drag_xy_n_s_m,
                          params.drag_z_n_s_m]) * v_rel_B
    F_contact_W = np.zeros(3)
    for c in _feet_B(params):
        pos = p + R @ c
        if pos[2] >= 0.0:
            continue
        vel = v + R @ np.cross(w, c)
        n = max(0.0, -params.gear_stiffness_n_m * pos[2] - params.gear_damping_n_s_m * vel[2])
        ft = -params.gear_viscous_n_s_m * vel[:2]
        cap = params.gear_friction * n
        norm = np.hypot(ft[0], ft[1])
        if norm > cap:
            ft = ft * (cap / norm)
        Fc = np.array([ft[0], ft[1], n])
        F_contact_W += Fc
        tau_B = tau_B + np.cross(c, R.T @ Fc)
    F_W = R @ F_B + F_contact_W + np.array([0.0, 0.0, -m * GRAVITY_M_S2])
    xdot = np.empty(17)
    xdot[0:3] = v
    xdot[3:6] = F_W / m
    qw, qx, qy, qz = q
    ox, oy, oz = w
    xdot[6:10] = 0.5 * np.array([-qx * ox - qy * oy - qz * oz,
                                 qw * ox + qy * oz - qz * oy,
                                 qw * oy - qx * oz + qz * ox,
                                 qw * oz + qx * oy - qy * ox])
    xdot[10:13] = np.linalg.solve(J, tau_B - np.cross(w, J @ w))
    f_sat = np.clip(f_cmd_n, params.thrust_min_n, params.thrust_max_n)
    xdot[13:17] = (f_sat - f) / (params.motor_tau_s * np.asarray(params.rotor_tau_scale, float))
    specific = (F_B + R.T @ F_contact_W) / m
    return xdot, specific


def rk4_step(x: np.ndarray, f_cmd_n: np.ndarray, wind_m_s_W: np.ndarray, dt_s: float,
             params: VehicleParams) -> np.ndarray:
    """One classical Runge-Kutta step of ``dt_s`` with the inputs held; renormalises q."""
    k1, _ = plant_derivative(0.0, x, f_cmd_n, wind_m_s_W, params)
    k2, _ = plant_derivative(0.0, x + 0.5 * dt_s * k1, f_cmd_n, wind_m_s_W, params)
    k3, _ = plant_derivative(0.0, x + 0.5 * dt_s * k2, f_cmd_n, wind_m_s_W, params)
    k4, _ = plant_derivative(0.0, x + dt_s * k3, f_cmd_n, wind_m_s_W, params)
    out = x + dt_s / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    out[6:10] /= np.linalg.norm(out[6:10])
    return out


def rest_state(params: VehicleParams) -> np.ndarray:
    """The vehicle resting on the floor, rotors stopped: position (0, 0, 0.11), level, yaw 0."""
    x = np.zeros(N_STATE)
    x[2] = params.sonar_height_m
    x[6] = 1.0
    return x


def numpy_advance(params: VehicleParams):
    """A drop-in for the compiled ``sim._plant.advance`` that steps :func:`rk4_step` in plain
    numpy (the reference dynamics): same signature (a batch: states, parameters, commands,
    wind and delay lines as rows), same delay lines; the packed parameters ``p`` are ignored
    in favour of ``params``. For benchmarks and equivalence checks."""

    def advance(x, p, cmd, wind, rings, n_ring, rows, step0, n_steps, dt):
        for j, i in enumerate(rows.tolist()):
            nr = int(n_ring[i])
            ring = rings[i]
            xi = x[i].copy()
            for s in range(step0, step0 + n_steps):
                ring[s % nr] = cmd[j]
                xi = rk4_step(xi, ring[(s - (nr - 1)) % nr], wind[i], dt, params)
            x[i] = xi

    return advance
