"""Rotations: unit quaternions (w, x, y, z), SO(3) exponential and logarithm, ZYX Euler angles.

Conventions (``docs/architecture.md``): a quaternion ``q_WB`` rotates body vectors into W,
``R_WB = Rz(psi) Ry(theta) Rx(phi)``. Attitude errors are local (body side):
``R = R_hat Exp(dtheta)``. Every function is a :func:`jitable` building block: compiled by
numba (``nopython``) inside the kernels that call it, plain Python when called from Python
(``f.py_func`` is ``f``).
"""

from __future__ import annotations

import math

import numpy as np
from numba.extending import register_jitable

from taqs.rotation import euler_zyx_from_quaternion

__all__ = [
    "R_from_euler_zyx",
    "euler_zyx_from_R",
    "euler_zyx_from_quat",
    "euler_zyx_from_quaternions",
    "quat_exp",
    "quat_from_R",
    "quat_multiply",
    "quat_to_R",
    "skew",
    "so3_exp",
    "so3_log",
    "so3_right_jacobian",
]

_SMALL = 1e-8


def jitable(fn):
    """A building block of the compiled kernels: compiled inside the kernel that calls it
    (numba's ``register_jitable``), plain Python when called from Python (``fn.py_func`` is
    ``fn``, as for a dispatcher). No dispatcher of its own: no Python wrapper, C wrapper or
    cache entry to build, which is most of what each small function costs numba on the first
    run (the kernels' cache holds the linked code); nor a C-callable wrapper (nothing calls one
    through it: about 30 ms of numba's first-run compile per function)."""
    register_jitable(no_cfunc_wrapper=True)(fn)
    fn.py_func = fn
    return fn


@jitable
def _mm3(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """3x3 matrix product without a BLAS call (small-matrix speed)."""
    C = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            C[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]
    return C


@jitable
def _mv3(A: np.ndarray, v: np.ndarray) -> np.ndarray:
    """3x3 matrix times 3-vector without a BLAS call."""
    out = np.empty(3)
    for i in range(3):
        out[i] = A[i, 0] * v[0] + A[i, 1] * v[1] + A[i, 2] * v[2]
    return out


@jitable
def _eye_plus(a: float, K: np.ndarray, b: float, KK: np.ndarray) -> np.ndarray:
    """``I + a K + b KK`` (3x3) in scalar loops (no array-expression kernels to compile)."""
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = (1.0 if i == j else 0.0) + a * K[i, j] + b * KK[i, j]
    return out


@jitable
def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrix ``[v]x`` of a 3-vector (``skew(a) @ b == cross(a, b)``)."""
    S = np.zeros((3, 3))
    S[0, 1] = -v[2]
    S[0, 2] = v[1]
    S[1, 0] = v[2]
    S[1, 2] = -v[0]
    S[2, 0] = -v[1]
    S[2, 1] = v[0]
    return S


@jitable
def so3_exp(phi: np.ndarray) -> np.ndarray:
    """Rotation matrix of the rotation vector ``phi`` (rad), Rodrigues' formula."""
    th2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
    K = skew(phi)
    if th2 < _SMALL * _SMALL:
        a = 1.0 - th2 / 6.0
        b = 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        a = math.sin(th) / th
        b = (1.0 - math.cos(th)) / th2
    return _eye_plus(a, K, b, _mm3(K, K))


@jitable
def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector (rad) of a rotation matrix; the inverse of :func:`so3_exp` (|angle| < pi)."""
    return _quat_log(quat_from_R(R))


@jitable
def _quat_log(q: np.ndarray) -> np.ndarray:
    w = q[0]
    sgn = 1.0
    if w < 0.0:
        sgn = -1.0
        w = -w
    n = math.sqrt(q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    out = np.empty(3)
    if n < _SMALL:
        k = 2.0 / w  # 2 atan2(n, w) / n to second order
    else:
        k = 2.0 * math.atan2(n, w) / n
    out[0] = k * (sgn * q[1])
    out[1] = k * (sgn * q[2])
    out[2] = k * (sgn * q[3])
    return out


@jitable
def so3_right_jacobian(phi: np.ndarray) -> np.ndarray:
    """Right Jacobian ``Jr(phi)``: ``Exp(phi + d) = Exp(phi) Exp(Jr(phi) d)`` to first order."""
    th2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
    K = skew(phi)
    if th2 < 1e-10:
        a = 0.5 - th2 / 24.0
        b = 1.0 / 6.0 - th2 / 120.0
    else:
        th = math.sqrt(th2)
        a = (1.0 - math.cos(th)) / th2
        b = (th - math.sin(th)) / (th2 * th)
    return _eye_plus(-a, K, b, _mm3(K, K))


@jitable
def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of quaternions (w, x, y, z)."""
    out = np.empty(4)
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2]
    out[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1]
    out[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]
    return out


@jitable
def quat_exp(phi: np.ndarray) -> np.ndarray:
    """Unit quaternion of the rotation vector ``phi`` (rad)."""
    th2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
    out = np.empty(4)
    if th2 < _SMALL * _SMALL:
        out[0] = 1.0 - th2 / 8.0
        s = 0.5 - th2 / 48.0
    else:
        th = math.sqrt(th2)
        out[0] = math.cos(0.5 * th)
        s = math.sin(0.5 * th) / th
    out[1] = s * phi[0]
    out[2] = s * phi[1]
    out[3] = s * phi[2]
    return out


@jitable
def quat_to_R(q: np.ndarray) -> np.ndarray:
    """Rotation matrix ``R_WB`` of a unit quaternion ``q_WB`` (w, x, y, z)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    R = np.empty((3, 3))
    R[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[0, 1] = 2.0 * (x * y - w * z)
    R[0, 2] = 2.0 * (x * z + w * y)
    R[1, 0] = 2.0 * (x * y + w * z)
    R[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[1, 2] = 2.0 * (y * z - w * x)
    R[2, 0] = 2.0 * (x * z - w * y)
    R[2, 1] = 2.0 * (y * z + w * x)
    R[2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return R


@jitable
def quat_from_R(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w >= 0) of a rotation matrix (Shepperd's method)."""
    q = np.empty(4)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q[0] = 0.25 * s
        q[1] = (R[2, 1] - R[1, 2]) / s
        q[2] = (R[0, 2] - R[2, 0]) / s
        q[3] = (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q[0] = (R[2, 1] - R[1, 2]) / s
        q[1] = 0.25 * s
        q[2] = (R[0, 1] + R[1, 0]) / s
        q[3] = (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q[0] = (R[0, 2] - R[2, 0]) / s
        q[1] = (R[0, 1] + R[1, 0]) / s
        q[2] = 0.25 * s
        q[3] = (R[1, 2] + R[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q[0] = (R[1, 0] - R[0, 1]) / s
        q[1] = (R[0, 2] + R[2, 0]) / s
        q[2] = (R[1, 2] + R[2, 1]) / s
        q[3] = 0.25 * s
    if q[0] < 0.0:
        for i in range(4):
            q[i] = -q[i]
    nq = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    for i in range(4):
        q[i] = q[i] / nq
    return q


@jitable
def euler_zyx_from_R(R: np.ndarray) -> np.ndarray:
    """ZYX Euler angles ``(phi, theta, psi)`` (rad) of ``R_WB = Rz(psi) Ry(theta) Rx(phi)``."""
    out = np.empty(3)
    out[0] = math.atan2(R[2, 1], R[2, 2])
    out[1] = -math.asin(min(1.0, max(-1.0, R[2, 0])))
    out[2] = math.atan2(R[1, 0], R[0, 0])
    return out


@jitable
def R_from_euler_zyx(phi: float, theta: float, psi: float) -> np.ndarray:
    """``R_WB = Rz(psi) Ry(theta) Rx(phi)`` from ZYX Euler angles (rad)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    R = np.empty((3, 3))
    R[0, 0] = cp * ct
    R[0, 1] = cp * st * sf - sp * cf
    R[0, 2] = cp * st * cf + sp * sf
    R[1, 0] = sp * ct
    R[1, 1] = sp * st * sf + cp * cf
    R[1, 2] = sp * st * cf - cp * sf
    R[2, 0] = -st
    R[2, 1] = ct * sf
    R[2, 2] = ct * cf
    return R


@jitable
def euler_zyx_from_quat(q: np.ndarray) -> np.ndarray:
    """ZYX Euler angles ``(phi, theta, psi)`` (rad) of a unit quaternion ``q_WB``."""
    return euler_zyx_from_R(quat_to_R(q))


def euler_zyx_from_quaternions(q: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (N, 3) of unit quaternions (N, 4) (w, x, y, z), vectorised NumPy
    (``taqs.rotation.euler_zyx_from_quaternion``)."""
    return euler_zyx_from_quaternion(np.asarray(q, dtype=float).reshape(-1, 4))
