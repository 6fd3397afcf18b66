"""The compiled TAQS plant (numba): the same model as :mod:`sim.dynamics`, written in scalars.

:mod:`sim.dynamics` is the readable numpy reference; this module is what the closed loop runs
(the 1 kHz RK4 in numpy costs about 40x more). ``tests/test_sim_dynamics.py`` checks that the
two agree to rounding error, derivative by derivative and along whole trajectories.

Parameters reach the compiled code as the flat vector of :func:`sim._params.pack_params`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from taqs.rotation import rotation_scalars
from taqs.sim._params import P

__all__ = ["advance", "advance_one", "batch_of_one", "derivative", "rk4", "rotor_thrusts", "specific_force"]

# indices into the packed parameter vector, frozen as module constants for numba
_MASS, _G = P["mass"], P["g"]
_J = (P["jxx"], P["jxy"], P["jxz"], P["jyy"], P["jyz"], P["jzz"])
_JI = P["ji00"]
_R1 = P["r1x"]
_S1 = P["s1"]
_KF, _YC, _RAD, _GEMAX = P["kf"], P["yaw_cant"], P["rotor_radius"], P["ge_max"]
_TAU, _FMIN, _FMAX, _DXY, _DZ = P["motor_tau"], P["fmin"], P["fmax"], P["drag_xy"], P["drag_z"]
_FOOT, _SPAN, _GK, _GC, _GMU, _GCV = (P["foot_len"], P["gear_span"], P["gear_k"], P["gear_c"],
                                      P["gear_mu"], P["gear_cv"])
_TS1, _TT1 = P["ts1"], P["tt1"]
_JXX, _JXY, _JXZ, _JYY, _JYZ, _JZZ = _J


#: R_WB of the unit quaternion (w, x, y, z), row by row (9 floats), inlined where it is called
_rotation = njit(cache=True, inline="always")(rotation_scalars)


@njit(cache=True, inline="always")
def _rotors(x, p, r20, r21, r22, thrust):
    """Actual rotor thrusts into ``thrust`` (4,) (ground effect per hub); returns their sum
    (N) and their torque about the centre of mass (N m, B), reaction and cant included."""
    fz = 0.0
    tx = 0.0
    ty = 0.0
    tz = 0.0
    rad = p[_RAD]
    for i in range(4):
        rx = p[_R1 + 3 * i]
        ry = p[_R1 + 3 * i + 1]
        rz = p[_R1 + 3 * i + 2]
        h = x[2] + r20 * rx + r21 * ry + r22 * rz
        h = max(h, 1e-6)
        a = rad / (4.0 * h)
        a2 = a * a
        if a2 < 1.0:
            k = 1.0 / max(1.0 - a2, 1e-12)
            k = min(k, p[_GEMAX])
        else:
            k = p[_GEMAX]
        fi = x[13 + i] * p[_TS1 + i]          # the rotor's own strength (scatter)
        ti = k * fi
        thrust[i] = ti
        fz += ti
        tx += ry * ti
        ty -= rx * ti
        tz += p[_S1 + i] * p[_KF] * fi
    tz += p[_YC] * fz
    return fz, tx, ty, tz


@njit(cache=True, inline="always")
def _gear(x, p, r00, r01, r02, r10, r11, r12, r20, r21, r22, tx, ty, tz):
    """The landing gear's contact force (N, W), summed over the feet below the floor, and the
    torque ``tx, ty, tz`` (N m, B) with each foot's torque added in turn."""
    wx, wy, wz = x[10], x[11], x[12]
    a = p[_SPAN]
    L = p[_FOOT]
    cwx = 0.0
    cwy = 0.0
    cwz = 0.0
    for j in range(4):
        if j == 0:
            cx, cy = a, 0.0
        elif j == 1:
            cx, cy = -a, 0.0
        elif j == 2:
            cx, cy = 0.0, a
        else:
            cx, cy = 0.0, -a
        cz = -L
        pz = x[2] + r20 * cx + r21 * cy + r22 * cz
        if pz >= 0.0:
            continue
        # foot velocity: v + R (w x c)
        ox = wy * cz - wz * cy
        oy = wz * cx - wx * cz
        oz = wx * cy - wy * cx
        vx = x[3] + r00 * ox + r01 * oy + r02 * oz
        vy = x[4] + r10 * ox + r11 * oy + r12 * oz
        vz = x[5] + r20 * ox + r21 * oy + r22 * oz
        nf = -p[_GK] * pz - p[_GC] * vz
        nf = max(nf, 0.0)
        ftx = -p[_GCV] * vx
        fty = -p[_GCV] * vy
        cap = p[_GMU] * nf
        nrm = math.sqrt(ftx * ftx + fty * fty)
        if nrm > cap:
            s = cap / nrm
            ftx *= s
            fty *= s
        cwx += ftx
        cwy += fty
        cwz += nf
        # torque c x (R^T F)
        gx = r00 * ftx + r10 * fty + r20 * nf
        gy = r01 * ftx + r11 * fty + r21 * nf
        gz = r02 * ftx + r12 * fty + r22 * nf
        tx += cy * gz - cz * gy
        ty += cz * gx - cx * gz
        tz += cx * gy - cy * gx
    return cwx, cwy, cwz, tx, ty, tz


@njit(cache=True, inline="always")
def _rigid_body(x, p, qw, qx, qy, qz, tx, ty, tz, out):
    """Attitude kinematics and Euler's equation ``J w' = tau - w x J w`` into ``out[6:13]``."""
    wx, wy, wz = x[10], x[11], x[12]
    out[6] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    out[7] = 0.5 * (qw * wx + qy * wz - qz * wy)
    out[8] = 0.5 * (qw * wy - qx * wz + qz * wx)
    out[9] = 0.5 * (qw * wz + qx * wy - qy * wx)
    jxx, jxy, jxz, jyy, jyz, jzz = p[_JXX], p[_JXY], p[_JXZ], p[_JYY], p[_JYZ], p[_JZZ]
    hx = jxx * wx + jxy * wy + jxz * wz
    hy = jxy * wx + jyy * wy + jyz * wz
    hz = jxz * wx + jyz * wy + jzz * wz
    ex = tx - (wy * hz - wz * hy)
    ey = ty - (wz * hx - wx * hz)
    ez = tz - (wx * hy - wy * hx)
    out[10] = p[_JI] * ex + p[_JI + 1] * ey + p[_JI + 2] * ez
    out[11] = p[_JI + 3] * ex + p[_JI + 4] * ey + p[_JI + 5] * ez
    out[12] = p[_JI + 6] * ex + p[_JI + 7] * ey + p[_JI + 8] * ez


def _forces_py(x, p, wind, out, thrust):
    """Write xdot into ``out`` (17,), actual thrusts into ``thrust`` (4,); return specific force."""
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    qw /= n
    qx /= n
    qy /= n
    qz /= n
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = _rotation(qw, qx, qy, qz)
    m = p[_MASS]
    fz, tx, ty, tz = _rotors(x, p, r20, r21, r22, thrust)
    if wind.shape[0] >= 6:                   # external torque (N m, B): turbulence
        tx += wind[3]
        ty += wind[4]
        tz += wind[5]
    # drag on the air-relative velocity in B
    ux = x[3] - wind[0]
    uy = x[4] - wind[1]
    uz = x[5] - wind[2]
    bx = r00 * ux + r10 * uy + r20 * uz
    by = r01 * ux + r11 * uy + r21 * uz
    bz = r02 * ux + r12 * uy + r22 * uz
    fbx = -p[_DXY] * bx
    fby = -p[_DXY] * by
    fbz = fz - p[_DZ] * bz
    cwx, cwy, cwz, tx, ty, tz = _gear(x, p, r00, r01, r02, r10, r11, r12, r20, r21, r22,
                                      tx, ty, tz)
    # Newton in W
    out[0] = x[3]
    out[1] = x[4]
    out[2] = x[5]
    out[3] = (r00 * fbx + r01 * fby + r02 * fbz + cwx) / m
    out[4] = (r10 * fbx + r11 * fby + r12 * fbz + cwy) / m
    out[5] = (r20 * fbx + r21 * fby + r22 * fbz + cwz) / m - p[_G]
    _rigid_body(x, p, qw, qx, qy, qz, tx, ty, tz, out)
    # specific force in B: (F_B + R^T F_contact) / m
    sx = (fbx + r00 * cwx + r10 * cwy + r20 * cwz) / m
    sy = (fby + r01 * cwx + r11 * cwy + r21 * cwz) / m
    sz = (fbz + r02 * cwx + r12 * cwy + r22 * cwz) / m
    return sx, sy, sz


#: the forces as a kernel of their own (the simulator's sensors call it) and inlined into
#: :func:`_stages` (the one place the replay's plant evaluates them)
_forces = njit(cache=True)(_forces_py)
_forces_inline = njit(cache=True, inline="always")(_forces_py)


@njit(cache=True, inline="always")
def _motor(x, p, cmd, out):
    """The motors' lag towards the saturated command into ``out[13:17]``."""
    for i in range(4):
        c = cmd[i]
        if c < p[_FMIN]:
            c = p[_FMIN]
        elif c > p[_FMAX]:
            c = p[_FMAX]
        out[13 + i] = (c - x[13 + i]) / (p[_TAU] * p[_TT1 + i])


@njit(cache=True)
def _stages(x, p, cmd, wind, k, xs, thrust, h, dt):
    """The RK4 stage derivatives of state ``x`` (17,) into the rows of ``k`` (1 or 4, 17),
    as many as ``k`` has rows (``xs`` (17,) and ``thrust`` (4,): scratch): ``k[0] = f(x)``,
    ``k[1] = f(x + h k[0])``, ``k[2] = f(x + h k[1])``, ``k[3] = f(x + dt k[2])``. One call
    site of the forces: they are compiled once, inlined here, for the derivative (one stage)
    and the RK4 step (four) alike."""
    for q in range(17):
        xs[q] = x[q]
    for st in range(k.shape[0]):     # a count from an array, not a literal: one compile
        if st > 0:
            c = h if st < 3 else dt
            kp = k[st - 1]
            for q in range(17):
                xs[q] = x[q] + c * kp[q]
        out = k[st]
        _forces_inline(xs, p, wind, out, thrust)
        _motor(xs, p, cmd, out)


@njit(cache=True)
def derivative(x, p, cmd, wind):
    """xdot (17,) of state ``x`` (17,) with delayed command ``cmd`` (4,, N) and wind (3,, m/s W)."""
    k = np.empty((1, 17))
    _stages(x, p, cmd, wind, k, np.empty(17), np.empty(4), 0.0, 0.0)
    return k[0]


@njit(cache=True)
def specific_force(x, p, wind):
    """What an ideal accelerometer at the centre of mass reads, (3,), m/s^2, B."""
    out = np.empty(17)
    thrust = np.empty(4)
    s = _forces(x, p, wind, out, thrust)
    return np.array([s[0], s[1], s[2]])


@njit(cache=True)
def rotor_thrusts(x, p):
    """Actual rotor thrusts (ground effect included), (4,), N."""
    out = np.empty(17)
    thrust = np.empty(4)
    _forces(x, p, np.zeros(3), out, thrust)
    return thrust


@njit(cache=True)
def rk4(x, p, cmd, wind, dt):
    """One RK4 step of ``dt`` s with ``cmd`` and ``wind`` held; renormalises the quaternion."""
    # Scalar loops, not array expressions: the same operations in the same order (so the same
    # bits), without the broadcast machinery numba would otherwise compile on a first run.
    h = 0.5 * dt
    n_x = x.shape[0]
    xs = np.empty(n_x)
    k1 = derivative(x, p, cmd, wind)
    for i in range(n_x):
        xs[i] = x[i] + h * k1[i]
    k2 = derivative(xs, p, cmd, wind)
    for i in range(n_x):
        xs[i] = x[i] + h * k2[i]
    k3 = derivative(xs, p, cmd, wind)
    for i in range(n_x):
        xs[i] = x[i] + dt * k3[i]
    k4 = derivative(xs, p, cmd, wind)
    w6 = dt / 6.0
    y = np.empty(n_x)
    for i in range(n_x):
        y[i] = x[i] + w6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    n = math.sqrt(y[6] ** 2 + y[7] ** 2 + y[8] ** 2 + y[9] ** 2)
    for i in range(6, 10):
        y[i] /= n
    return y


@njit(cache=True)
def advance(x, p, cmd, wind, rings, n_ring, rows, step0, n_steps, dt):
    """Advance the members ``rows`` of a batch ``n_steps`` plant steps of ``dt`` s each, with
    each member's command through its own delay line; the states ``x`` change in place.

    One kernel for one flight (a batch of one) and for a Monte Carlo's members: each member
    is stepped with exactly the floating-point operations of a flight flown alone (the RK4
    of :func:`rk4`, member after member), so a member's bits do not depend on the batch.

    Parameters
    ----------
    x : ndarray (B, 17)
        The members' states at plant step ``step0`` (rows not in ``rows`` are left alone).
    p : ndarray (B, N_PARAMS)
        Packed parameters per member.
    cmd : ndarray (len(rows), 4)
        Commands issued now (N), held over the steps: row ``j`` is member ``rows[j]``'s.
    wind : ndarray (B, 3) or (B, 6)
        Wind over the steps, m/s, W, per member; optionally followed by an external torque,
        N m, B (the hard world's turbulence).
    rings : ndarray (B, n_max, 4)
        Delay lines of past commands (modified in place): member ``i`` uses its first
        ``n_ring[i]`` rows, a delay of ``n_ring[i] - 1`` plant steps.
    n_ring : ndarray (B,) of int64
    rows : ndarray (A,) of int64
        The members to advance.
    step0 : int
        Global index of the first plant step (indexes the rings).
    """
    h = 0.5 * dt
    w6 = dt / 6.0
    k = np.empty((4, 17))
    k1, k2, k3, k4 = k[0], k[1], k[2], k[3]
    xs = np.empty(17)
    thrust = np.empty(4)
    for j in range(rows.shape[0]):
        i = rows[j]
        xi = x[i]
        pi = p[i]
        wi = wind[i]
        ring = rings[i]
        nr = n_ring[i]
        nd = nr - 1
        for s in range(step0, step0 + n_steps):
            w = s % nr
            for c in range(4):
                ring[w, c] = cmd[j, c]
            # RK4 with the command and the wind held; the same operations as rk4()
            _stages(xi, pi, ring[(s - nd) % nr], wi, k, xs, thrust, h, dt)
            for q in range(17):
                xi[q] = xi[q] + w6 * (k1[q] + 2.0 * k2[q] + 2.0 * k3[q] + k4[q])
            n = math.sqrt(xi[6] ** 2 + xi[7] ** 2 + xi[8] ** 2 + xi[9] ** 2)
            for q in range(6, 10):
                xi[q] /= n


_ROW0 = np.zeros(1, dtype=np.int64)


def batch_of_one(x: np.ndarray, p: np.ndarray, n_ring: int
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One flight as :func:`advance`'s batch: ``(states, params, rings, n_ring, rows)``.

    ``states`` (1, 17) is a copy of ``x`` (17,) (advanced in place: ``states[0]`` is the
    flight's state), ``params`` (1, N_PARAMS) a view of ``p`` (a change to ``p`` reaches the
    plant), ``rings`` (1, n_ring, 4) a delay line of ``n_ring - 1`` steps holding the state's
    motor thrusts (the commands already on their way), ``rows`` the one member."""
    xb = np.array(x, dtype=float).reshape(1, 17)
    rings = np.tile(xb[0, 13:17], (1, n_ring, 1))
    return (xb, p.reshape(1, -1), rings, np.array([n_ring], dtype=np.int64),
            np.zeros(1, dtype=np.int64))


def advance_one(x: np.ndarray, p: np.ndarray, cmd: np.ndarray, wind: np.ndarray,
                ring: np.ndarray, step0: int, n_steps: int, dt: float) -> np.ndarray:
    """One flight's :func:`advance` (a batch of one, the same kernel): the state (17,) after
    ``n_steps`` steps from ``x`` (17,, not modified), the command ``cmd`` (4,, N) through the
    delay line ``ring`` (n_delay + 1, 4; modified in place), ``wind`` (3,) or (6,)."""
    xb = np.array(x, dtype=float).reshape(1, 17)
    rb = ring.reshape(1, ring.shape[0], 4)
    advance(xb, np.ascontiguousarray(p, dtype=float).reshape(1, -1),
            np.ascontiguousarray(cmd, dtype=float).reshape(1, 4),
            np.ascontiguousarray(wind, dtype=float).reshape(1, -1), rb,
            np.array([ring.shape[0]], dtype=np.int64), _ROW0, int(step0), int(n_steps),
            float(dt))
    return xb[0]


def kernels() -> list:
    """The compiled plant as the replay calls it (``jit.Kernel``, for ``jit.compile_ahead``):
    ``derivative`` (the disturbance) and ``advance`` (the closed and open loops)."""
    from numba import types as nt

    from taqs.jit import Kernel

    f1, f2 = nt.Array(nt.float64, 1, "C"), nt.Array(nt.float64, 2, "C")
    f3, i1 = nt.Array(nt.float64, 3, "C"), nt.Array(nt.int64, 1, "C")
    return [Kernel("sim.derivative", derivative, (f1, f1, f1, f1)),
            Kernel("sim.advance", advance,
                   (f2, f2, f2, f2, f3, i1, i1, nt.int64, nt.int64, nt.float64))]
