"""PX4 FRD/NED to the profile's FLU/z-up: closed-form cases, round trips, consistency."""

from __future__ import annotations

import numpy as np
import pytest

from taqs.flightlog._px4_frames import (
    euler_zyx_from_quaternion, px4_to_taqs, wrap_angle,
)
from taqs.rotation import quaternion_from_euler_zyx, rotation_from_quaternion

# every conversion is a handful of float64 operations on O(1) numbers: 1e-12 is far above
# rounding (1e-16 relative) and far below any sign or axis mistake (O(1))
TOL = 1e-12


def _random_px4_euler(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.column_stack([rng.uniform(-np.pi, np.pi, n),
                            rng.uniform(-1.5, 1.5, n),  # away from the pitch singularity
                            rng.uniform(-np.pi, np.pi, n)])


def _same_rotation(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    return np.abs(np.sum(q1 * q2, axis=-1))  # |<q1, q2>| = 1 for the same rotation


def test_body_vectors_closed_form() -> None:
    # PX4's accelerometer at rest, level: (0, 0, -g) in FRD -> (0, 0, +g) in FLU (profile)
    assert np.allclose(px4_to_taqs("body", [0.0, 0.0, -9.81]), [0.0, 0.0, 9.81], atol=TOL)
    # a right-hand roll (right wing down) is the same about +x in both; pitch up in FRD (+y
    # right) is a negative rotation about +y left; yaw right (+z down) is negative about +z up
    assert np.allclose(px4_to_taqs("body", [0.1, 0.2, 0.3]), [0.1, -0.2, -0.3], atol=TOL)


def test_world_vectors_closed_form() -> None:
    north, east, down = np.eye(3)
    # heading north at the start: W x = north, y = west, z = up
    assert np.allclose(px4_to_taqs("world", north), [1, 0, 0], atol=TOL)
    assert np.allclose(px4_to_taqs("world", east), [0, -1, 0], atol=TOL)
    assert np.allclose(px4_to_taqs("world", down), [0, 0, -1], atol=TOL)
    # heading east at the start (PX4 yaw +90 deg): east becomes W's +x, north its +y (left)
    yaw0 = np.pi / 2
    assert np.allclose(px4_to_taqs("world", east, yaw0_rad=yaw0), [1, 0, 0], atol=TOL)
    assert np.allclose(px4_to_taqs("world", north, yaw0_rad=yaw0), [0, 1, 0], atol=TOL)


def test_position_origin() -> None:
    o = np.array([3.0, -2.0, -1.5])
    assert np.allclose(px4_to_taqs("position", o, origin_ned_m=o, yaw0_rad=0.7), 0.0, atol=TOL)
    # 2 m above the origin (NED z = -2) is W z = +2, whatever the heading
    p = px4_to_taqs("position", o + [0, 0, -2.0], origin_ned_m=o, yaw0_rad=-2.1)
    assert np.allclose(p, [0, 0, 2.0], atol=TOL)


def test_euler_closed_form() -> None:
    # nose up in PX4 (pitch +0.2) is nose down negative in the profile (positive pitch tilts
    # the thrust to +x = nose down); roll keeps its sign; yaw is measured from the start heading
    e = px4_to_taqs("euler", [0.1, 0.2, 0.5], yaw0_rad=0.5)
    assert np.allclose(e, [0.1, -0.2, 0.0], atol=TOL)
    e = px4_to_taqs("euler", [0.0, 0.0, 0.5 + 0.3], yaw0_rad=0.5)  # turned right by 0.3
    assert np.allclose(e, [0.0, 0.0, -0.3], atol=TOL)  # is -0.3 about z up


@pytest.mark.parametrize("kind,dim", [("body", 3), ("world", 3), ("position", 3),
                                      ("quaternion", 4), ("euler", 3), ("yaw", None),
                                      ("yaw_rate", None)])
def test_round_trip(kind: str, dim: int | None) -> None:
    rng = np.random.default_rng(7)
    n = 200
    if kind == "quaternion":
        v = quaternion_from_euler_zyx(_random_px4_euler(rng, n))
    elif kind == "euler":
        v = _random_px4_euler(rng, n)
    elif dim is None:
        v = rng.uniform(-np.pi, np.pi, n)
    else:
        v = rng.normal(size=(n, dim)) * 10
    kw = {"yaw0_rad": 1.234, "origin_ned_m": (5.0, -3.0, -0.4)}
    back = px4_to_taqs(kind, px4_to_taqs(kind, v, **kw), inverse=True, **kw)  # type: ignore[arg-type]
    if kind == "quaternion":
        assert np.all(_same_rotation(back, v) > 1 - TOL)
    elif kind in ("yaw", "euler"):
        assert np.allclose(wrap_angle(back - v), 0.0, atol=TOL)
    else:
        assert np.allclose(back, v, atol=TOL)


def test_quaternion_and_euler_paths_agree() -> None:
    """q -> profile quaternion -> Euler equals PX4 Euler -> profile Euler (two paths)."""
    rng = np.random.default_rng(3)
    e_px4 = _random_px4_euler(rng, 500)
    q_px4 = quaternion_from_euler_zyx(e_px4)  # PX4 uses the same ZYX convention in NED/FRD
    yaw0 = -0.8
    e1 = euler_zyx_from_quaternion(px4_to_taqs("quaternion", q_px4, yaw0_rad=yaw0))
    e2 = px4_to_taqs("euler", e_px4, yaw0_rad=yaw0)
    assert np.allclose(wrap_angle(e1 - e2), 0.0, atol=1e-9)  # arcsin near |pitch|=1.5: 1e-9


def test_rotation_consistent_with_vectors() -> None:
    """R_WB v_B equals the world conversion of R_NF v_FRD: attitude and vectors agree."""
    rng = np.random.default_rng(11)
    q_px4 = quaternion_from_euler_zyx(_random_px4_euler(rng, 300))
    v_frd = rng.normal(size=(300, 3))
    yaw0 = 2.5
    R_NF = rotation_from_quaternion(q_px4)
    R_WB = rotation_from_quaternion(px4_to_taqs("quaternion", q_px4, yaw0_rad=yaw0))
    lhs = np.einsum("nij,nj->ni", R_WB, px4_to_taqs("body", v_frd))
    rhs = px4_to_taqs("world", np.einsum("nij,nj->ni", R_NF, v_frd), yaw0_rad=yaw0)
    assert np.allclose(lhs, rhs, atol=TOL)


def test_shape_errors() -> None:
    with pytest.raises(ValueError, match="last axis of 3"):
        px4_to_taqs("body", np.zeros((5, 2)))
    with pytest.raises(ValueError, match="last axis of 4"):
        px4_to_taqs("quaternion", np.zeros((5, 3)))
    with pytest.raises(ValueError, match="unknown kind"):
        px4_to_taqs("nope", [0.0])  # type: ignore[arg-type]
