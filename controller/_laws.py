"""The control laws as pure functions of floats (paper eq. 4 to 9), used by the controller.

Conventions: W z-up, ZYX Euler angles (phi, theta, psi); positive pitch tilts the thrust to +x,
positive roll to -y (docs/log-profile.md), so ``x'' ~ g theta`` and ``y'' ~ -g phi`` near hover.
"""

from __future__ import annotations

import math

from taqs.rotation import wrap_angle_scalar

__all__ = [
    "euler_rates_zyx",
    "height_thrust",
    "position_full",
    "position_heading",
    "position_simplified",
    "sat",
    "wrap_angle",
]

_MIN_TILT_COS = 0.2   # below this, 1/(cos phi cos theta) is capped (78 deg of tilt)


def sat(d: float, c: float) -> float:
    """``sat_c(d) = sgn(d) min(|d|, c)`` (paper, before eq. 4); NaN maps to 0."""
    if d != d:  # NaN
        return 0.0
    return c if d > c else (max(d, -c))


def position_simplified(ex_m: float, ey_m: float, evx_m_s: float, evy_m_s: float,
                        kxp: float, kxd: float, kyp: float, kyd: float,
                        c_sat: float, g_m_s2: float) -> tuple[float, float]:
    """The simplified horizontal law flown in the paper's experiments (Section 5).

    ``theta_d = -arcsin sat_{1-c_sat}((kxp ex + kxd evx) / g)``,
    ``phi_d = arcsin sat_{1-c_sat}((kyp ey + kyd evy) / g)``, with ``e = xi - xi_d`` in W.
    Written for psi near 0 (W x axis = heading), as the paper flies it.

    Returns
    -------
    phi_d, theta_d : float
        Desired roll and pitch, rad.
    """
    c = 1.0 - c_sat
    theta_d = -math.asin(sat((kxp * ex_m + kxd * evx_m_s) / g_m_s2, c))
    phi_d = math.asin(sat((kyp * ey_m + kyd * evy_m_s) / g_m_s2, c))
    return phi_d, theta_d


def position_heading(ex_m: float, ey_m: float, evx_m_s: float, evy_m_s: float, psi: float,
                     kxp: float, kxd: float, kyp: float, kyd: float,
                     c_sat: float, g_m_s2: float) -> tuple[float, float]:
    """The simplified law written in the heading frame, valid at any yaw (not in the paper).

    The PD accelerations ``a = (kxp ex + kxd evx, kyp ey + kyd evy)`` (W) are turned by
    ``-psi`` into the heading frame, where ``x_H'' ~ g theta`` and ``y_H'' ~ -g phi``. At
    ``psi = 0`` it equals :func:`position_simplified`; the x and y gains should then be equal.
    """
    c = 1.0 - c_sat
    ax, ay = kxp * ex_m + kxd * evx_m_s, kyp * ey_m + kyd * evy_m_s
    cp, sp = math.cos(psi), math.sin(psi)
    theta_d = -math.asin(sat((cp * ax + sp * ay) / g_m_s2, c))
    phi_d = math.asin(sat((-sp * ax + cp * ay) / g_m_s2, c))
    return phi_d, theta_d


def position_full(ex_m: float, ey_m: float, evx_m_s: float, evy_m_s: float,
                  axd_m_s2: float, ayd_m_s2: float, phi: float, theta: float, psi: float,
                  thrust_n: float, mass_kg: float, kxp: float, kxd: float, kyp: float,
                  kyd: float, c_sat: float) -> tuple[float, float]:
    """The full horizontal law (paper eq. 4), with the current attitude and total thrust.

    ``theta_d = -arcsin sat((m kxp ex + m kxd evx - m x_d'' + f s_phi s_psi) / (f c_phi c_psi))``
    and ``phi_d = arcsin sat((m kyp ey + m kyd evy - m y_d'' + f c_phi s_theta s_psi) /
    (f c_psi))``. It inverts each translational equation for one angle, so it is singular at
    ``psi = +-90 deg``; there the saturation bounds the result.

    Parameters
    ----------
    thrust_n : float
        Total thrust f, N; must be positive (the caller substitutes m g otherwise).
    """
    c = 1.0 - c_sat
    sphi, cphi = math.sin(phi), math.cos(phi)
    spsi, cpsi = math.sin(psi), math.cos(psi)
    f = thrust_n
    num_x = mass_kg * (kxp * ex_m + kxd * evx_m_s - axd_m_s2) + f * sphi * spsi
    num_y = (mass_kg * (kyp * ey_m + kyd * evy_m_s - ayd_m_s2)
             + f * cphi * math.sin(theta) * spsi)
    den_x = f * cphi * cpsi
    den_y = f * cpsi
    arg_x = num_x / den_x if abs(den_x) > 1e-9 else math.copysign(math.inf, num_x * den_x)
    arg_y = num_y / den_y if abs(den_y) > 1e-9 else math.copysign(math.inf, num_y * den_y)
    return math.asin(sat(arg_y, c)), -math.asin(sat(arg_x, c))


def height_thrust(ez_m: float, evz_m_s: float, azd_m_s2: float, phi: float, theta: float,
                  mass_kg: float, kzp: float, kzd: float, g_m_s2: float) -> float:
    """Total thrust of the height law, dimensionally consistent form of eq. 5, N.

    ``u4 = m (-kzp ez - kzd evz + z_d'' + g) / (cos phi cos theta)``, so that on a point mass
    ``e'' + kzd e' + kzp e = 0``. The tilt factor is capped at ``1/0.2``.
    """
    tilt = max(math.cos(phi) * math.cos(theta), _MIN_TILT_COS)
    return mass_kg * (-kzp * ez_m - kzd * evz_m_s + azd_m_s2 + g_m_s2) / tilt


def euler_rates_zyx(phi: float, theta: float, p: float, q: float, r: float
                    ) -> tuple[float, float, float]:
    """ZYX Euler-angle rates (phi', theta', psi') from body rates (p, q, r), rad/s.

    ``phi' = p + (q sin phi + r cos phi) tan theta``, ``theta' = q cos phi - r sin phi``,
    ``psi' = (q sin phi + r cos phi) / cos theta``.
    """
    sphi, cphi = math.sin(phi), math.cos(phi)
    ct = math.cos(theta)
    ct = ct if abs(ct) > 1e-6 else math.copysign(1e-6, ct)
    a = q * sphi + r * cphi
    return p + a * math.sin(theta) / ct, q * cphi - r * sphi, a / ct


#: angle wrapped to [-pi, pi), rad (the shared ``taqs.rotation`` form)
wrap_angle = wrap_angle_scalar
