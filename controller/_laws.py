"""The control laws as pure functions (paper eq. 4 to 9), used by the controller.

Each law takes floats (the default, ``xp=SCALAR``: ``math`` and builtins, what
:class:`controller.RobustController` steps with) or same-shape float arrays with
``xp=ARRAY`` (numpy ufuncs: :class:`controller.BatchController`, one member per element).
Both run the same arithmetic in the same order; only the elementary functions (sin, asin,
the saturations) come from ``xp``, so a member of a batch gets the scalar law's numbers (to
the bit where numpy's ufuncs and ``math`` agree, as they do on x86-64 without AVX-512).

Conventions: W z-up, ZYX Euler angles (phi, theta, psi); positive pitch tilts the thrust to +x,
positive roll to -y (docs/log-profile.md), so ``x'' ~ g theta`` and ``y'' ~ -g phi`` near hover.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from taqs.rotation import wrap_angle_scalar

__all__ = [
    "ARRAY",
    "SCALAR",
    "LawOps",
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


class LawOps:
    """The elementary functions a law is written with: floats (:data:`SCALAR`) or arrays
    (:data:`ARRAY`, elementwise). Subclasses set them; each is the other's exact analogue."""

    sin: Any = None
    cos: Any = None
    asin: Any = None
    sat: Any = None          # sat(d, c): sgn(d) min(|d|, c), NaN -> 0
    maximum: Any = None      # maximum(a, b): the larger (NaN in a stays NaN)
    nonzero: Any = None      # nonzero(v, eps): v, or +-eps where |v| <= eps
    ratio: Any = None        # ratio(num, den, eps): num / den, or +-inf where |den| <= eps
    positive_or: Any = None  # positive_or(v, alt): v where v > 0, else alt
    wrap: Any = None         # wrap(a): the angle wrapped to [-pi, pi)


def _nonzero(v: float, eps: float) -> float:
    return v if abs(v) > eps else math.copysign(eps, v)


def _ratio(num: float, den: float, eps: float) -> float:
    return num / den if abs(den) > eps else math.copysign(math.inf, num * den)


class _ScalarOps(LawOps):
    sin = staticmethod(math.sin)
    cos = staticmethod(math.cos)
    asin = staticmethod(math.asin)
    sat = staticmethod(sat)
    maximum = staticmethod(max)
    nonzero = staticmethod(_nonzero)
    ratio = staticmethod(_ratio)
    positive_or = staticmethod(lambda v, alt: v if v > 0.0 else alt)
    wrap = staticmethod(wrap_angle_scalar)


def _sat_array(d: np.ndarray, c: float) -> np.ndarray:
    return np.where(d != d, 0.0, np.minimum(np.maximum(d, -c), c))


def _nonzero_array(v: np.ndarray, eps: float) -> np.ndarray:
    big = np.abs(v) > eps
    return v if big.all() else np.where(big, v, np.copysign(eps, v))


def _ratio_array(num: np.ndarray, den: np.ndarray, eps: float) -> np.ndarray:
    small = np.abs(den) <= eps
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(small, np.copysign(math.inf, num * den), num / np.where(small, 1.0, den))


def _wrap_array(a: np.ndarray) -> np.ndarray:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class _ArrayOps(LawOps):
    sin = staticmethod(np.sin)
    cos = staticmethod(np.cos)
    asin = staticmethod(np.arcsin)
    sat = staticmethod(_sat_array)
    maximum = staticmethod(np.maximum)
    nonzero = staticmethod(_nonzero_array)
    ratio = staticmethod(_ratio_array)
    positive_or = staticmethod(lambda v, alt: np.where(v > 0.0, v, alt))
    wrap = staticmethod(_wrap_array)


#: the laws on floats (``math``, builtins)
SCALAR: LawOps = _ScalarOps()
#: the laws on float arrays, elementwise (numpy)
ARRAY: LawOps = _ArrayOps()


def position_simplified(ex_m: float, ey_m: float, evx_m_s: float, evy_m_s: float,
                        kxp: float, kxd: float, kyp: float, kyd: float,
                        c_sat: float, g_m_s2: float, *, xp: LawOps = SCALAR
                        ) -> tuple[float, float]:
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
    theta_d = -xp.asin(xp.sat((kxp * ex_m + kxd * evx_m_s) / g_m_s2, c))
    phi_d = xp.asin(xp.sat((kyp * ey_m + kyd * evy_m_s) / g_m_s2, c))
    return phi_d, theta_d


def position_heading(ex_m: float, ey_m: float, evx_m_s: float, evy_m_s: float, psi: float,
                     kxp: float, kxd: float, kyp: float, kyd: float,
                     c_sat: float, g_m_s2: float, *, xp: LawOps = SCALAR
                     ) -> tuple[float, float]:
    """The simplified law written in the heading frame, valid at any yaw (not in the paper).

    The PD accelerations ``a = (kxp ex + kxd evx, kyp ey + kyd evy)`` (W) are turned by
    ``-psi`` into the heading frame, where ``x_H'' ~ g theta`` and ``y_H'' ~ -g phi``. At
    ``psi = 0`` it equals :func:`position_simplified`; the x and y gains should then be equal.
    """
    c = 1.0 - c_sat
    ax, ay = kxp * ex_m + kxd * evx_m_s, kyp * ey_m + kyd * evy_m_s
    cp, sp = xp.cos(psi), xp.sin(psi)
    theta_d = -xp.asin(xp.sat((cp * ax + sp * ay) / g_m_s2, c))
    phi_d = xp.asin(xp.sat((-sp * ax + cp * ay) / g_m_s2, c))
    return phi_d, theta_d


def position_full(ex_m: float, ey_m: float, evx_m_s: float, evy_m_s: float,
                  axd_m_s2: float, ayd_m_s2: float, phi: float, theta: float, psi: float,
                  thrust_n: float, mass_kg: float, kxp: float, kxd: float, kyp: float,
                  kyd: float, c_sat: float, *, xp: LawOps = SCALAR) -> tuple[float, float]:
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
    sphi, cphi = xp.sin(phi), xp.cos(phi)
    spsi, cpsi = xp.sin(psi), xp.cos(psi)
    f = thrust_n
    num_x = mass_kg * (kxp * ex_m + kxd * evx_m_s - axd_m_s2) + f * sphi * spsi
    num_y = (mass_kg * (kyp * ey_m + kyd * evy_m_s - ayd_m_s2)
             + f * cphi * xp.sin(theta) * spsi)
    den_x = f * cphi * cpsi
    den_y = f * cpsi
    arg_x = xp.ratio(num_x, den_x, 1e-9)
    arg_y = xp.ratio(num_y, den_y, 1e-9)
    return xp.asin(xp.sat(arg_y, c)), -xp.asin(xp.sat(arg_x, c))


def height_thrust(ez_m: float, evz_m_s: float, azd_m_s2: float, phi: float, theta: float,
                  mass_kg: float, kzp: float, kzd: float, g_m_s2: float, *,
                  xp: LawOps = SCALAR) -> float:
    """Total thrust of the height law, dimensionally consistent form of eq. 5, N.

    ``u4 = m (-kzp ez - kzd evz + z_d'' + g) / (cos phi cos theta)``, so that on a point mass
    ``e'' + kzd e' + kzp e = 0``. The tilt factor is capped at ``1/0.2``.
    """
    tilt = xp.maximum(xp.cos(phi) * xp.cos(theta), _MIN_TILT_COS)
    return mass_kg * (-kzp * ez_m - kzd * evz_m_s + azd_m_s2 + g_m_s2) / tilt


def euler_rates_zyx(phi: float, theta: float, p: float, q: float, r: float, *,
                    xp: LawOps = SCALAR) -> tuple[float, float, float]:
    """ZYX Euler-angle rates (phi', theta', psi') from body rates (p, q, r), rad/s.

    ``phi' = p + (q sin phi + r cos phi) tan theta``, ``theta' = q cos phi - r sin phi``,
    ``psi' = (q sin phi + r cos phi) / cos theta``.
    """
    sphi, cphi = xp.sin(phi), xp.cos(phi)
    ct = xp.nonzero(xp.cos(theta), 1e-6)
    a = q * sphi + r * cphi
    return p + a * xp.sin(theta) / ct, q * cphi - r * sphi, a / ct


#: angle wrapped to [-pi, pi), rad (the shared ``taqs.rotation`` form)
wrap_angle = wrap_angle_scalar
