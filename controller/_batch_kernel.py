"""The batch controller's per-step arithmetic compiled (numba): one call per step, not ~70
numpy calls on arrays of a few members.

:class:`controller.BatchController` calls these with its channel-by-member arrays. Each is the
elementwise twin of the reference text (:mod:`controller._step` and :mod:`controller._laws`,
what :class:`controller.RobustController` steps with), written member by member with the same
operations in the same order, and ``math``'s functions, which on x86-64 are the libm calls
numpy's ufuncs and ``math`` make: a member's bits are those of its own controller
(``tests/test_controller_batch.py`` checks them to the bit). The control flow (arming, the
landing cut-off, the position-loop clock, the mixer's saturating path) stays in Python.
"""

from __future__ import annotations

import math

from numba import njit

__all__ = ["attitude_mix", "kernels"]


@njit(cache=True)
def attitude_mix(st, phi_d, theta_d, psi_d, yaw_rate_d, gains, z1, z2, use_sc, any_sc,
                 start, u4, P, lo_max, hi_min, x, xdot, u_pd, u_sc, u_cmd, thrust, prop, co,
                 last_x, last_u):
    """The attitude loop and the mixer's unsaturated thrusts of every member, after (when
    ``prop``) the compensator's propagation over the last interval.

    ``st`` (12, B) the state's rows (Euler angles in rows 6-8, body rates 9-11, rad, rad/s);
    ``phi_d``, ``theta_d`` (B,) and ``psi_d``, ``yaw_rate_d`` (floats) the attitude setpoint
    (rad, rad/s); ``gains`` (4, 3, B): kp, kd, ksc (``g1 g2 / b^N``), g2 per channel and
    member; ``z1``, ``z2`` (3, B) the compensator states (set to the bumpless start when
    ``start``); ``use_sc`` (B,) bool; ``u4`` (B,) N; ``P`` (4, n) pinv(M) transposed.
    Written: ``x``, ``xdot`` (3, B) the errors (rad, rad/s), ``u_pd``, ``u_sc`` (3, B) and
    ``u_cmd`` (4, B) N, ``thrust`` (B, n) the unsaturated thrusts ``pinv(M) u_cmd`` summed as
    :meth:`Mixer.mix` sums them (N). Returns True when every thrust lies in
    ``[lo_max, hi_min]`` (N; False for a NaN): the mixer's fast path covers the batch.

    The propagation (:func:`controller._step.propagate_channel` of every channel and member,
    ``z1``, ``z2`` in place): ``co`` (8, 3, B) the ZOH coefficients ``(a11, a12, a21, a22,
    bx1, bu1, bx2, bu2)`` over the interval, ``last_x``, ``last_u`` (3, B) the last step's
    errors (rad) and applied u1..u3 (N)."""
    b = st.shape[1]
    n = P.shape[1]
    inside = True
    if prop:
        for c in range(3):
            for i in range(b):
                a, d, xl, ul = z1[c, i], z2[c, i], last_x[c, i], last_u[c, i]
                z1[c, i] = co[0, c, i] * a + co[1, c, i] * d + co[4, c, i] * xl + co[5, c, i] * ul
                z2[c, i] = co[2, c, i] * a + co[3, c, i] * d + co[6, c, i] * xl + co[7, c, i] * ul
    for i in range(b):
        phi, theta, psi = st[6, i], st[7, i], st[8, i]
        p, q, r = st[9, i], st[10, i], st[11, i]
        # euler_rates_zyx
        sphi, cphi = math.sin(phi), math.cos(phi)
        ct = math.cos(theta)
        if not abs(ct) > 1e-6:
            ct = math.copysign(1e-6, ct)
        a = q * sphi + r * cphi
        x[0, i] = phi - phi_d[i]
        x[1, i] = theta - theta_d[i]
        x[2, i] = ((psi - psi_d) + math.pi) % (2.0 * math.pi) - math.pi
        xdot[0, i] = p + a * math.sin(theta) / ct
        xdot[1, i] = q * cphi - r * sphi
        xdot[2, i] = a / ct - yaw_rate_d
        for c in range(3):
            xc, xdc = x[c, i], xdot[c, i]
            upd = -gains[0, c, i] * xc - gains[1, c, i] * xdc
            usc = 0.0
            if any_sc:
                if start:
                    z1[c, i] = xdc - gains[3, c, i] * xc
                    z2[c, i] = xc
                if use_sc[i]:
                    usc = gains[2, c, i] * (z2[c, i] - xc)
            u_pd[c, i] = upd
            u_sc[c, i] = usc
            u_cmd[c, i] = upd + usc
        u_cmd[3, i] = u4[i]
        u1, u2, u3, uz = u_cmd[0, i], u_cmd[1, i], u_cmd[2, i], u_cmd[3, i]
        for j in range(n):
            f = ((u1 * P[0, j] + u2 * P[1, j]) + u3 * P[2, j]) + uz * P[3, j]
            thrust[i, j] = f
            if not (f >= lo_max and f <= hi_min):
                inside = False
    return inside


def kernels() -> list:
    """The kernel with the signature :class:`BatchController` calls it with (``jit.Kernel``,
    for ``jit.compile_ahead``)."""
    from numba import types as nt

    from taqs.jit import Kernel

    f1, f2 = nt.Array(nt.float64, 1, "C"), nt.Array(nt.float64, 2, "C")
    f3, b1 = nt.Array(nt.float64, 3, "C"), nt.Array(nt.boolean, 1, "C")
    return [Kernel("controller.attitude_mix", attitude_mix,
                   (f2, f1, f1, nt.float64, nt.float64, f3, f2, f2, b1, nt.boolean,
                    nt.boolean, f1, f2, nt.float64, nt.float64, f2, f2, f2, f2, f2, f2,
                    nt.boolean, f3, f2, f2))]
