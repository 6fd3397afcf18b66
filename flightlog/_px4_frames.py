"""PX4's frames (body FRD, world NED) to the profile's (body FLU, world z-up), in one function.

PX4 logs body vectors in FRD (x forward, y right, z down), world vectors in the local NED
frame of its estimator (x north, y east, z down, origin at the estimator's reference), and
attitude as the quaternion ``q = [w, x, y, z]`` that rotates FRD into NED (Hamilton
convention, ``v_N = R(q) v_FRD``). The TAQS profile uses body FLU and a world frame W with
z up whose x axis is the vehicle's heading and whose origin is under the vehicle at the
start of the log (``docs/log-profile.md``).

With ``F = diag(1, -1, -1)`` (a half turn about x; it maps FRD to FLU and NED to
north-west-up) and ``psi0`` the PX4 heading (NED yaw) of the vehicle at the start:

- body vectors: ``v_B = F v_FRD``
- world vectors (velocity, acceleration): ``v_W = Rz(psi0) F v_NED``
- world positions: ``p_W = Rz(psi0) F (p_NED - p0_NED)``
  (horizontal and vertical stay apart: NaN in x/y, an invalid horizontal estimate, leaves z)
- attitude: ``R_WB = Rz(psi0) F R_NF F``, i.e. the quaternion ``q_z(psi0) * [w, x, -y, -z]``
- Euler angles (ZYX both sides): ``(phi, theta, psi) = (roll, -pitch, wrap(psi0 - yaw))``
- heading rates (yaw speed, yaw acceleration about the world vertical): ``-yaw_rate``

:func:`px4_to_taqs` is the only place these conventions live; everything in the ULog
importer goes through it, and ``inverse=True`` undoes it (the round trip is tested).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from taqs.rotation import euler_zyx_from_quaternion, wrap_angle

__all__ = [
    "FrameKind",
    "euler_zyx_from_quaternion",
    "px4_to_taqs",
    "wrap_angle",
]

FrameKind = Literal["body", "world", "position", "quaternion", "euler", "yaw", "yaw_rate"]

_F = np.diag([1.0, -1.0, -1.0])


def _rz(yaw_rad: float) -> NDArray[np.float64]:
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _qmul(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Hamilton product of quaternions ``[w, x, y, z]``, broadcast over leading axes."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def _canonical(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unit quaternions with ``w >= 0`` (q and -q are the same rotation)."""
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        q = q / n
    sign = np.where(q[..., :1] < 0.0, -1.0, 1.0)
    return q * sign


def _per_axis(v: NDArray[np.float64],
              f: Callable[[NDArray[np.float64]], NDArray[np.float64]]) -> NDArray[np.float64]:
    """``f`` (a map that keeps the horizontal pair and the vertical axis apart, as ``Rz F``
    does) applied so that NaN stays on its own axes: an invalid x/y never erases a valid z."""
    bad_h = np.isnan(v[..., :2]).any(axis=-1)
    bad_z = np.isnan(v[..., 2])
    out = f(np.where(np.isnan(v), 0.0, v))
    out[..., :2][bad_h] = np.nan
    out[..., 2][bad_z] = np.nan
    return out


def px4_to_taqs(kind: FrameKind, values: ArrayLike, *, yaw0_rad: float = 0.0,
                origin_ned_m: ArrayLike = (0.0, 0.0, 0.0),
                inverse: bool = False) -> NDArray[np.float64]:
    """Convert PX4 (FRD body, NED world) quantities to the TAQS profile (FLU body, W z-up).

    Parameters
    ----------
    kind : {"body", "world", "position", "quaternion", "euler", "yaw", "yaw_rate"}
        ``body``: a vector in the body frame, shape (..., 3) (gyro rad/s, specific force
        m/s^2, magnetic field, torque); ``world``: a free vector in NED, shape (..., 3)
        (velocity m/s, acceleration m/s^2); ``position``: a point in NED (m), shape (..., 3);
        ``quaternion``: PX4's ``q`` (FRD to NED, ``[w, x, y, z]``), shape (..., 4), returned
        as ``q_WB`` (FLU to W) with ``w >= 0``; ``euler``: PX4's ZYX ``(roll, pitch, yaw)``
        (rad), shape (..., 3), returned as the profile's ``(phi, theta, psi)``; ``yaw``: a
        heading (rad), any shape; ``yaw_rate``: a rate or acceleration of the heading about
        the vertical (rad/s, rad/s^2), any shape.
    values : array_like
        The PX4 quantity (or, with ``inverse=True``, the TAQS one). NaN stays NaN.
    yaw0_rad : float
        PX4 heading (NED yaw, rad) of the vehicle at the start: the direction of W's x axis.
    origin_ned_m : array_like, shape (3,)
        NED position (m) of W's origin; used by ``position`` only.
    inverse : bool
        Convert TAQS to PX4 instead.

    Returns
    -------
    ndarray of float64, the shape of ``values``.
    """
    v = np.asarray(values, dtype=np.float64)
    if kind in ("body", "world", "position", "euler") and v.shape[-1:] != (3,):
        raise ValueError(f"px4_to_taqs: {kind} values need a last axis of 3, got shape {v.shape}")
    if kind == "quaternion" and v.shape[-1:] != (4,):
        raise ValueError(f"px4_to_taqs: quaternion values need a last axis of 4, got shape {v.shape}")
    yaw0 = float(yaw0_rad)
    if kind == "body":
        return v @ _F.T  # F is its own inverse
    if kind == "world":
        M = _rz(yaw0) @ _F
        return _per_axis(v, lambda u: u @ (M.T if not inverse else M))  # M^-1 = M^T
    if kind == "position":
        M = _rz(yaw0) @ _F
        o = np.asarray(origin_ned_m, dtype=np.float64)
        if o.shape != (3,):
            raise ValueError(f"px4_to_taqs: origin_ned_m must have shape (3,), got {o.shape}")
        return _per_axis(v, lambda u: (u - o) @ M.T if not inverse else u @ M + o)
    if kind == "quaternion":
        qz = np.array([np.cos(0.5 * yaw0), 0.0, 0.0, np.sin(0.5 * yaw0)])
        flip = np.array([1.0, 1.0, -1.0, -1.0])
        if not inverse:
            return _canonical(_qmul(qz, v * flip))
        qz_inv = qz * np.array([1.0, -1.0, -1.0, -1.0])
        return _canonical(_qmul(qz_inv, v) * flip)
    if kind == "euler":
        out = v.copy()
        out[..., 1] = -v[..., 1]
        out[..., 2] = wrap_angle(yaw0 - v[..., 2])  # same form both ways
        return out
    if kind == "yaw":
        return wrap_angle(yaw0 - v)
    if kind == "yaw_rate":
        return -v
    raise ValueError(f"px4_to_taqs: unknown kind {kind!r}")
