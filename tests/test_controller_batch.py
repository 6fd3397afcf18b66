"""BatchController against RobustController: every member, every step, every output field.

Tolerance: 1e-12 relative (and 1e-12 absolute for values near 0). The batch runs the position
loop with the reference text (controller._step with numpy ufuncs) and the attitude loop and
mixer compiled (controller._batch_kernel, math's libm calls): where numpy's sin/cos/asin are
libm's (x86-64 without AVX-512, checked on a probe) every member must agree to the bit; the
tolerance leaves room for a numpy whose SIMD sin/asin differ from libm by an ulp.
"""

from __future__ import annotations

import numpy as np
import pytest

from taqs.controller import (
    AttitudeGains, BatchController, CompensatorGains, ControllerGains, NominalVehicle,
    PositionGains, RobustController, Setpoint, StateEstimate,
)
from taqs.errors import ConfigError

RTOL = ATOL = 1e-12
FIELDS = ("thrust_n", "u_n", "attitude_setpoint_rad", "u_pd_n", "u_sc_n", "u_cmd_n")


def _gains(rng: np.random.Generator) -> ControllerGains:
    s = lambda v: float(v * rng.uniform(0.7, 1.3))  # noqa: E731
    return ControllerGains(
        position=PositionGains(kxp=s(0.49), kxd=s(4.9), kyp=s(0.49), kyd=s(4.9), kzp=s(2.5),
                               kzd=s(45.0)),
        attitude=AttitudeGains(k1p=s(6.0), k1d=s(2.0), k2p=s(6.0), k2d=s(2.0), k3p=s(4.0),
                               k3d=s(2.0)),
        compensator=CompensatorGains(g11=s(4.0), g12=s(20.0), g21=s(4.0), g22=s(20.0),
                                     g31=s(4.0), g32=s(30.0)))


def _flight(rng: np.random.Generator, n: int, b: int) -> tuple[np.ndarray, np.ndarray]:
    """Step times (a late step and an irregular one) and per-member random-walk states with
    big excursions (the mixer saturates), shape (n, b, 12)."""
    t = 0.01 * np.arange(n)
    t[n // 3:] += 0.013                       # one interval off the nominal period
    walk = np.cumsum(rng.normal(0.0, 0.02, (n, b, 12)), axis=0)
    walk[:, :, 2] += 1.0
    walk[n // 2: n // 2 + 10, :, 6:9] *= 25.0   # large attitude errors: saturation
    return t, walk


def _setpoint(k: int, n: int) -> Setpoint:
    """Up to 1 m, hold, then a descent through the landing cut-off."""
    z = min(0.05 + 0.01 * k, 1.0) if k < 0.8 * n else max(1.0 - 0.02 * (k - 0.8 * n), 0.0)
    vz = -0.5 if k >= 0.8 * n else 0.1
    return Setpoint(np.array([0.3, -0.2, z]), np.array([0.1, 0.0, vz]),
                    np.array([0.0, 0.05, 0.0]), 0.1 + 0.001 * k, 0.02, 0.0)


def _numpy_is_libm() -> bool:
    """numpy's sin, cos and arcsin give math's bits on a probe of 10,000 values."""
    import math

    v = np.random.default_rng(0).uniform(-1.0, 1.0, 10_000)
    return all(np.array_equal(f(v), np.array([g(a) for a in v.tolist()]))
               for f, g in ((np.sin, math.sin), (np.cos, math.cos), (np.arcsin, math.asin)))


def _compare(members: list[RobustController], n: int, seed: int) -> int:
    rng = np.random.default_rng(seed)
    t, states = _flight(rng, n, len(members))
    batch = BatchController(members)
    exact = _numpy_is_libm()
    for m in members:
        m.reset(0.0, None, armed=False)
    saturated = 0
    for k in range(n):
        if k == 5:
            batch.reset(float(t[k]), armed=True)
            for m in members:
                m.reset(float(t[k]), None, armed=True)
        sp = _setpoint(k, n)
        out = batch.step(float(t[k]), states[k], sp)
        for i, m in enumerate(members):
            s = states[k, i]
            ref = m.step(float(t[k]), StateEstimate(s[0:3], s[3:6], s[6:9], s[9:12]), sp)
            assert ref.armed == out.armed
            assert bool(out.saturated[i]) == ref.saturated
            saturated += ref.saturated
            for f in FIELDS:
                np.testing.assert_allclose(getattr(out, f)[i], getattr(ref, f), rtol=RTOL,
                                           atol=ATOL, err_msg=f"{f} member {i} step {k}")
                if exact:
                    np.testing.assert_array_equal(getattr(out, f)[i], getattr(ref, f),
                                                  err_msg=f"{f} member {i} step {k} (bits)")
    assert not batch.armed                    # the cut-off was reached
    return saturated


@pytest.mark.parametrize("law", ["simplified", "heading", "full"])
def test_batch_members_equal_their_own_controller(law: str) -> None:
    rng = np.random.default_rng(7)
    veh = NominalVehicle()
    members = [RobustController(_gains(rng), veh, use_compensator=bool(i % 3), position_law=law)
               for i in range(6)]
    assert _compare(members, 300, seed=11) > 0   # the saturating path was exercised


def test_batch_of_one_equals_the_controller() -> None:
    _compare([RobustController(ControllerGains(), NominalVehicle())], 300, seed=3)


def test_batch_select_and_non_finite_member() -> None:
    veh = NominalVehicle()
    members = [RobustController(ControllerGains(), veh) for _ in range(3)]
    batch = BatchController(members)
    batch.reset(0.0)
    st = np.zeros((3, 12))
    st[:, 2] = 1.0
    sp = Setpoint.hold((0.0, 0.0, 1.0))
    batch.step(0.0, st, sp)
    st[1, 4] = np.nan
    with pytest.raises(ConfigError) as err:
        batch.step(0.01, st, sp)
    assert err.value.members == (1,)  # type: ignore[attr-defined]
    batch.select([0, 2])
    out = batch.step(0.01, st[[0, 2]], sp)
    assert out.thrust_n.shape == (2, 4)


def test_batch_rejects_members_that_cannot_share_a_step() -> None:
    veh = NominalVehicle()
    with pytest.raises(ConfigError):
        BatchController([RobustController(ControllerGains(), veh),
                         RobustController(ControllerGains(), veh, position_law="full")])
    with pytest.raises(ConfigError):
        BatchController([])
