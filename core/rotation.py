"""Angles and rotations every package shares (one place): wrapping, quaternion <-> Euler,
quaternion -> rotation matrix.

Conventions (``docs/architecture.md``): Euler ZYX, ``R_WB = Rz(psi) Ry(theta) Rx(phi)``;
quaternions ``q_WB = [w, x, y, z]`` (Hamilton). The numba kernels compile the scalar forms
here (``numba.njit(wrap_angle_scalar)``) rather than restating them.

>>> round(wrap_angle_scalar(3 * math.pi / 2), 12) == round(-math.pi / 2, 12)
True
>>> euler_zyx_from_unit_quaternion([1.0, 0.0, 0.0, 0.0])
(0.0, -0.0, 0.0)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["euler_zyx_from_quaternion", "euler_zyx_from_unit_quaternion",
           "quaternion_from_euler_zyx", "rotation_from_quaternion", "rotation_scalars",
           "wrap_angle", "wrap_angle_scalar"]


def rotation_scalars(qw: float, qx: float, qy: float, qz: float
                     ) -> tuple[float, float, float, float, float, float, float, float, float]:
    """``R_WB`` of the unit quaternion ``q_WB = (w, x, y, z)`` row by row (9 floats: r00, r01,
    r02, r10, ..., r22); plain arithmetic, the one statement the compiled kernels inline."""
    return (1.0 - 2.0 * (qy * qy + qz * qz), 2.0 * (qx * qy - qw * qz), 2.0 * (qx * qz + qw * qy),
            2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qx * qx + qz * qz), 2.0 * (qy * qz - qw * qx),
            2.0 * (qx * qz - qw * qy), 2.0 * (qy * qz + qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy))


def wrap_angle_scalar(a: float) -> float:
    """One angle (rad) wrapped to [-pi, pi) (plain arithmetic: numba compiles it as it is)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@overload
def wrap_angle(a: float) -> float: ...
@overload
def wrap_angle(a: ArrayLike) -> NDArray[np.float64]: ...
def wrap_angle(a):  # type: ignore[no-untyped-def]
    """Angles (rad) wrapped to [-pi, pi): a float for a float, else a float64 array.
    NaN stays NaN."""
    if isinstance(a, float | int) and not isinstance(a, bool):
        return wrap_angle_scalar(float(a))
    return (np.asarray(a, dtype=np.float64) + np.pi) % (2.0 * np.pi) - np.pi


def euler_zyx_from_quaternion(q: ArrayLike) -> NDArray[np.float64]:
    """ZYX Euler angles ``(phi, theta, psi)`` (rad) of quaternions ``[w, x, y, z]``.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Normalised here (q and -q give the same angles).

    Returns
    -------
    ndarray, shape (..., 3)
        roll, pitch in [-pi/2, pi/2], yaw in (-pi, pi].
    """
    qa = np.asarray(q, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        qa = qa / np.linalg.norm(qa, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(qa, -1, 0)
    phi = np.arctan2(2 * (y * z + w * x), 1 - 2 * (x * x + y * y))
    theta = -np.arcsin(np.clip(2 * (x * z - w * y), -1.0, 1.0))
    psi = np.arctan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z))
    return np.stack([phi, theta, psi], axis=-1)


def rotation_from_quaternion(q: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrices ``R_WB`` (``v_W = R_WB v_B``) of quaternions ``q_WB = [w, x, y, z]``.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Normalised here (q and -q give the same matrix).

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    qa = np.asarray(q, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        qa = qa / np.linalg.norm(qa, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(qa, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def quaternion_from_euler_zyx(euler_rad: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternions ``q_WB = [w, x, y, z]`` of ZYX Euler angles: ``Rz(psi) Ry(theta)
    Rx(phi)`` (half-angle products; the sign is not canonicalised, q and -q are one rotation).

    Parameters
    ----------
    euler_rad : array_like, shape (..., 3)
        ``(phi, theta, psi)`` in rad.

    Returns
    -------
    ndarray, shape (..., 4)

    >>> quaternion_from_euler_zyx([0.0, 0.0, math.pi]).round(12).tolist()
    [0.0, 0.0, 0.0, 1.0]
    """
    e = np.asarray(euler_rad, dtype=np.float64)
    cr, sr = np.cos(e[..., 0] / 2), np.sin(e[..., 0] / 2)
    cp, sp = np.cos(e[..., 1] / 2), np.sin(e[..., 1] / 2)
    cy, sy = np.cos(e[..., 2] / 2), np.sin(e[..., 2] / 2)
    return np.stack([cy * cp * cr + sy * sp * sr, cy * cp * sr - sy * sp * cr,
                     cy * sp * cr + sy * cp * sr, sy * cp * cr - cy * sp * sr], axis=-1)


def euler_zyx_from_unit_quaternion(q: Sequence[float] | NDArray[np.float64]
                                   ) -> tuple[float, float, float]:
    """:func:`euler_zyx_from_quaternion` of one unit quaternion, in plain floats (the fast
    path of step-by-step loops)."""
    w, x, y, z = q.tolist() if isinstance(q, np.ndarray) else (float(v) for v in q)
    theta = -math.asin(max(-1.0, min(1.0, 2.0 * (x * z - w * y))))
    return (math.atan2(2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)), theta,
            math.atan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z)))
