"""The pieces of one controller step, written once for floats and for arrays of members.

:class:`controller.RobustController` calls them with floats (``xp=SCALAR``),
:class:`controller.BatchController` with one float array per quantity (``xp=ARRAY``, one
element per member of the batch, gains per member too): the control law has one text, so the
batched step cannot drift from the reference step. Only control flow (arming, the landing
cut-off, the position-loop clock, saturation in the mixer) lives in the two callers.

Channels are tuples of three (roll, pitch, yaw); the compensator state ``z`` is a list of six
``(z_11, z_12, z_21, z_22, z_31, z_32)``, updated in place.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from taqs.controller._compensator import bumpless_state
from taqs.controller._laws import (
    SCALAR, LawOps, euler_rates_zyx, height_thrust, position_full, position_heading,
    position_simplified,
)

__all__ = ["attitude_errors", "pd_channel", "position_targets", "propagate_channel",
           "sc_channel", "start_channel"]

_F = Any   # a float, or a float array (one element per member)


def position_targets(law: str, pos: Sequence[_F], vel: Sequence[_F], euler: Sequence[_F],
                     sp_pos: Sequence[_F], sp_vel: Sequence[_F], sp_acc: Sequence[_F],
                     gains: Sequence[_F], mass_kg: _F, g_m_s2: _F, hover_n: _F, *,
                     xp: LawOps = SCALAR) -> tuple[tuple[_F, _F], _F]:
    """One position-loop step: ((phi_d, theta_d) rad, u4 N).

    ``pos``/``vel`` the state's position (m) and velocity (m/s) in W, ``euler`` its ZYX
    angles (rad); ``sp_*`` the setpoint's (m, m/s, m/s^2, W); ``gains`` ``(kxp, kxd, kyp,
    kyd, kzp, kzd, c_sat)``; ``law`` ``"simplified"``, ``"heading"`` or ``"full"``.
    """
    px, py, pz = pos
    vx, vy, vz = vel
    phi, theta, psi = euler
    xd, yd, zd = sp_pos
    vxd, vyd, vzd = sp_vel
    axd, ayd, azd = sp_acc
    kxp, kxd, kyp, kyd, kzp, kzd, c_sat = gains
    u4 = height_thrust(pz - zd, vz - vzd, azd, phi, theta, mass_kg, kzp, kzd, g_m_s2, xp=xp)
    if law == "simplified":
        att_d = position_simplified(px - xd, py - yd, vx - vxd, vy - vyd,
                                    kxp, kxd, kyp, kyd, c_sat, g_m_s2, xp=xp)
    elif law == "heading":
        att_d = position_heading(px - xd, py - yd, vx - vxd, vy - vyd, psi,
                                 kxp, kxd, kyp, kyd, c_sat, g_m_s2, xp=xp)
    else:
        f = xp.positive_or(u4, hover_n)
        att_d = position_full(px - xd, py - yd, vx - vxd, vy - vyd, axd, ayd,
                              phi, theta, psi, f, mass_kg, kxp, kxd, kyp, kyd, c_sat, xp=xp)
    return att_d, u4


def attitude_errors(euler: Sequence[_F], rates: Sequence[_F], att_sp: Sequence[_F],
                    yaw_rate_d: _F, *, xp: LawOps = SCALAR
                    ) -> tuple[tuple[_F, _F, _F], tuple[_F, _F, _F]]:
    """The attitude loop's errors (x, x_dot) per channel: ``x = eta - eta_d`` (yaw wrapped),
    ``x_dot`` the ZYX Euler rates from the body ``rates`` (rad/s) less the reference rate (0
    for roll and pitch: derivative on measurement; ``yaw_rate_d`` for yaw)."""
    phi, theta, psi = euler
    p, q, r = rates
    phi_d, theta_d, psi_d = att_sp
    dphi, dtheta, dpsi = euler_rates_zyx(phi, theta, p, q, r, xp=xp)
    return ((phi - phi_d, theta - theta_d, xp.wrap(psi - psi_d)),
            (dphi, dtheta, dpsi - yaw_rate_d))


# The per-channel laws below are elementwise: the scalar step calls them once per channel,
# the batch once with (3, B) arrays (channel by member).

def pd_channel(kp: _F, kd: _F, x: _F, xdot: _F) -> _F:
    """The PD law of one channel (eq. 9): ``u_pd = -kp x - kd x_dot``, N."""
    return -kp * x - kd * xdot


def sc_channel(ksc: _F, z2: _F, x: _F) -> _F:
    """The compensator's output of one channel (eq. 12): ``u_sc = g1 g2 (z2 - x) / b^N``, N."""
    return ksc * (z2 - x)


def propagate_channel(co: Sequence[_F], z1: _F, z2: _F, x: _F, u: _F) -> tuple[_F, _F]:
    """One channel's compensator state (z1, z2) over one interval (ZOH of ``x`` and the applied
    ``u``); ``co`` = ``(a11, a12, a21, a22, bx1, bu1, bx2, bu2)``."""
    a11, a12, a21, a22, bx1, bu1, bx2, bu2 = co
    return (a11 * z1 + a12 * z2 + bx1 * x + bu1 * u,
            a21 * z1 + a22 * z2 + bx2 * x + bu2 * u)


def start_channel(x: _F, x_dot: _F, g2: _F) -> tuple[_F, _F]:
    """The bumpless start of one channel: (z1, z2) with ``u_sc = 0`` and zero slope."""
    return bumpless_state(x, x_dot, g2)
