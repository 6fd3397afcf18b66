"""The batched replay's per-step bookkeeping compiled (numba): what the controller sees and
the injected torque's moved rotor arms, one call per step for every member.

Each is the member-by-member twin of what :func:`replay.replay_closed_loop` does for one
flight, the same operations in the same order with ``math``'s functions (the libm calls of
``taqs.rotation`` and of numpy's ufuncs on x86-64): a member's bits are those of its flight
flown alone (``tests/test_replay_batch.py``).
"""

from __future__ import annotations

import math

from numba import njit

__all__ = ["estimates", "kernels", "move_arms", "replay_kernels"]


@njit(cache=True)
def estimates(x, rows, fb, use_fb, k, xs, eul, est):
    """What the controller sees at step ``k``, for the members ``rows`` (A,) of the plant
    states ``x`` (B, 17): ``est`` (12, A) rows position (m, W), velocity (m/s, W), ZYX Euler
    angles (rad), body rates (rad/s, B), plus the feedback error ``fb[i, k]`` ((B, n, 12),
    when ``use_fb``). Also records the flown step: ``xs[i, k]`` (B, n, 17) the state and
    ``eul[i, k]`` (B, n, 3) its Euler angles (``rotation.euler_zyx_from_unit_quaternion``)."""
    for j in range(rows.shape[0]):
        i = rows[j]
        xi = x[i]
        for q in range(17):
            xs[i, k, q] = xi[q]
        w, qx, qy, qz = xi[6], xi[7], xi[8], xi[9]
        qyy = qy * qy
        s = 2.0 * (qx * qz - w * qy)
        if s < -1.0:
            s = -1.0
        elif s > 1.0:
            s = 1.0
        phi = math.atan2(2.0 * (qy * qz + w * qx), 1.0 - 2.0 * (qx * qx + qyy))
        theta = -math.asin(s)
        psi = math.atan2(2.0 * (qx * qy + w * qz), 1.0 - 2.0 * (qyy + qz * qz))
        eul[i, k, 0] = phi
        eul[i, k, 1] = theta
        eul[i, k, 2] = psi
        for q in range(6):
            est[q, j] = xi[q]
        est[6, j] = phi
        est[7, j] = theta
        est[8, j] = psi
        for q in range(3):
            est[9 + q, j] = xi[10 + q]
        if use_fb:
            for q in range(12):
                est[q, j] += fb[i, k, q]


@njit(cache=True)
def move_arms(p, tau, has_tau, x, rows, k, base, ix0, iy0, i_cant):
    """The injected torque ``tau[i, k]`` (N m, B; ``tau`` (B, n, 3)) of step ``k`` as moved
    rotor arms, for the members ``rows`` that have one (``has_tau``) and the thrust to act
    through (the motor states of the plant states ``x`` (B, 17) summed, N, above 0.5): the
    packed parameters ``p`` (B, N_PARAMS) at the four arms' x (``ix0 + 3 m``) and y (``iy0 +
    3 m``) and the yaw cant (``i_cant``) from their unmoved values ``base`` (B, 9): x of the
    four arms, y, then the cant."""
    for j in range(rows.shape[0]):
        i = rows[j]
        t = ((x[i, 13] + x[i, 14]) + x[i, 15]) + x[i, 16]     # numpy's sum of the four
        if not (has_tau[i] and t > 0.5):
            continue
        tx, ty, tz = tau[i, k, 0], tau[i, k, 1], tau[i, k, 2]
        dx = ty / t
        dy = tx / t
        for m in range(4):
            p[i, ix0 + 3 * m] = base[i, m] - dx
            p[i, iy0 + 3 * m] = base[i, 4 + m] + dy
        p[i, i_cant] = base[i, 8] + tz / t


def kernels() -> list:
    """The two kernels with the signatures the batched replay calls them with
    (``jit.Kernel``, for ``jit.compile_ahead``)."""
    from numba import types as nt

    from taqs.jit import Kernel

    f2, f3 = nt.Array(nt.float64, 2, "C"), nt.Array(nt.float64, 3, "C")
    i1, b1 = nt.Array(nt.int64, 1, "C"), nt.Array(nt.boolean, 1, "C")
    return [Kernel("replay.estimates", estimates,
                   (f2, i1, f3, nt.boolean, nt.int64, f3, f3, f2)),
            Kernel("replay.move_arms", move_arms,
                   (f2, f3, b1, f2, i1, nt.int64, f2, nt.int64, nt.int64, nt.int64))]


def replay_kernels() -> list:
    """The closed-loop replays' compiled kernels besides the plant's (``sim.plant_kernels``):
    the batch controller's step and the loop's bookkeeping, with the signatures the replays
    call them with (``jit.Kernel``, for ``jit.compile_ahead``)."""
    from taqs.controller import batch_kernels

    return batch_kernels() + kernels()
