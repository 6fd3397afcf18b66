"""Closed- and open-loop replay on the simulator's plant configured from identified parameters."""

from __future__ import annotations

import numpy as np
import pytest

from taqs.controller import ControllerGains, NominalVehicle, PositionGains, RobustController
from taqs.replay import (
    References, ReplayConfig, Trajectory, design_poles, identified_model, pd_pole_placement,
    replay_closed_loop, replay_open_loop,
)
from taqs.sim import GRAVITY_M_S2
from taqs.errors import ConfigError

MD = {"taqs.vehicle": {"mass_kg": "1.5", "arm_length_m": "0.325", "k_f_m": "0.016",
                       "ixx_kg_m2": "0.025", "iyy_kg_m2": "0.025", "izz_kg_m2": "0.045"}}
B_TRUE = {"b_phi": 11.0, "b_theta": 12.0, "b_psi": 0.3}


def _params(**extra: float) -> dict:
    p = {k: {"value": v, "std": 0.01 * v, "unit": "rad/s^2/N"} for k, v in B_TRUE.items()}
    p["tau_m"] = {"value": 0.03, "std": 0.001, "unit": "s"}
    p["delay"] = {"value": 0.01, "std": 0.001, "unit": "s"}
    for k, v in extra.items():
        p[k] = {"value": v, "std": 0.0, "unit": "rad/s^2"}
    return {"parameters": p}


def _hover_refs(duration_s: float = 20.0, z_m: float = 0.5) -> tuple[References, Trajectory]:
    t = np.arange(0.0, duration_s, 0.04)
    pos = np.zeros((t.size, 3))
    pos[:, 2] = z_m
    z = np.zeros(t.size)
    refs = References(t, pos, np.zeros_like(pos), np.zeros_like(pos), z, z, z, t,
                      np.zeros((t.size, 3)), np.ones(t.size, bool))
    tr = np.arange(0.0, duration_s, 0.01)
    st = np.zeros((tr.size, 12))
    st[:, 2] = z_m
    hover = np.full((tr.size, 4), 1.5 * GRAVITY_M_S2 / 4)
    return refs, Trajectory.from_states(tr, st, thrust_n=hover, label="recorded")


def _controller(use_sc: bool = True) -> RobustController:
    gains = ControllerGains(position=PositionGains(kzd=5.0, kzp=4.0))  # a stable height loop
    return RobustController(gains, NominalVehicle.from_metadata(MD), use_compensator=use_sc)


def test_the_model_has_the_identified_input_gains() -> None:
    from taqs.sim._plant import derivative

    m = identified_model(_params(), MD)
    assert m.sources["ixx_kg_m2"] == "identified" and m.sources["mass_kg"] == "metadata"
    assert m.vehicle.ixx_kg_m2 == pytest.approx(0.325 / 11.0, rel=1e-12)
    x = np.zeros(17)
    x[2] = 50.0                       # far from the ground: no ground effect (factor 1 + 1e-6)
    x[6] = 1.0
    f0 = 1.5 * GRAVITY_M_S2 / 4
    for ch, thrusts in enumerate(([f0, f0 + 0.5, f0, f0 - 0.5],      # u1 = f2 - f4 = 1 N
                                  [f0 + 0.5, f0, f0 - 0.5, f0],      # u2 = f1 - f3 = 1 N
                                  [f0 + 0.25, f0 - 0.25, f0 + 0.25, f0 - 0.25])):  # u3 = 1 N
        x[13:17] = thrusts
        d = derivative(x, m.packed, np.array(thrusts), np.zeros(3))
        # body rates are zero, so omega' = J^-1 tau exactly; ground effect leaves 1e-5
        assert d[10 + ch] == pytest.approx(list(B_TRUE.values())[ch], rel=1e-4)
        others = [d[10 + k] for k in range(3) if k != ch]
        assert np.max(np.abs(others)) < 1e-9


def test_b_scale_and_bad_parameters() -> None:
    m = identified_model(_params(), MD, b_scale=(1.3, 1.0, 0.7))
    assert m.b == pytest.approx([11.0 * 1.3, 12.0, 0.3 * 0.7], rel=1e-12)
    bad = _params()
    bad["parameters"]["b_phi"]["value"] = -1.0
    with pytest.raises(ConfigError, match="b_phi"):
        identified_model(bad, MD)
    nominal = identified_model(None, MD)
    assert nominal.b == pytest.approx([13.0, 13.0, 0.016 / 0.045], rel=1e-12)
    assert nominal.sources["ixx_kg_m2"] == "metadata"


def test_open_loop_reproduces_a_recording_of_the_same_model_exactly() -> None:
    refs, rec = _hover_refs(12.0)
    m = identified_model(_params(d_phi=0.8), MD)
    flown = replay_closed_loop(rec, refs, m, _controller())
    assert flown.success
    ol = replay_open_loop(flown.trajectory, flown.trajectory.t_s, flown.thrust_cmd_n,
                          flown.armed, m, horizon_s=1.0)
    assert ol.n_windows >= 10
    # same plant, same inputs, windows started from the exact state and motor history:
    # only rounding differs (1e-9 rad/s)
    for ch in ol.comparison.channels:
        assert ch.max_abs < 1e-9, ch


def test_pd_leaves_the_trim_error_and_the_compensator_removes_it() -> None:
    d_phi = 1.0                                    # rad/s^2 of constant roll disturbance
    refs, rec = _hover_refs(25.0)
    m = identified_model(_params(d_phi=d_phi), MD)
    cfg = ReplayConfig(t_start_s=0.0)
    pd = replay_closed_loop(rec, refs, m, _controller(False), config=cfg, controller_name="pd")
    sc = replay_closed_loop(rec, refs, m, _controller(True), config=cfg)
    late = pd.trajectory.t_s > 15.0
    # PD on phi'' = b u + d: steady state x = d / (b kp) (k1p = 6 N/rad), the position loop's
    # roll setpoint drifts with the y error, so compare the attitude *tracking* error
    e_pd = (pd.trajectory.euler_rad[late, 0] - pd.attitude_setpoint_rad[late, 0]).mean()
    e_sc = (sc.trajectory.euler_rad[late, 0] - sc.attitude_setpoint_rad[late, 0]).mean()
    expected = d_phi / (B_TRUE["b_phi"] * 6.0)
    # the disturbance acts through the rotor moment arm with a 1e-4 ground-effect spread
    assert e_pd == pytest.approx(expected, rel=0.05)
    assert abs(e_sc) < 0.02 * abs(expected)


def test_pole_placement_places_the_poles() -> None:
    b_n = np.array([13.0, 13.0, 0.356])
    kp, kd = np.array([6.0, 6.0, 4.0]), np.array([2.0, 2.0, 2.0])
    poles = design_poles(b_n, kp, kd)
    b_id = np.array([10.0, 11.0, 0.3])
    kp2, kd2 = pd_pole_placement(b_id, poles)
    got = design_poles(b_id, kp2, kd2)
    for i in range(3):
        assert np.sort_complex(got[i]) == pytest.approx(np.sort_complex(poles[i]), rel=1e-9)
    # the identified b smaller than nominal: the gains grow by b_n / b
    assert kp2 == pytest.approx(kp * b_n / b_id, rel=1e-12)
    with pytest.raises(ConfigError):
        pd_pole_placement(np.array([1.0, -1.0, 1.0]), poles)


def test_replay_window_and_config_checks() -> None:
    refs, rec = _hover_refs(5.0)
    m = identified_model(_params(), MD)
    with pytest.raises(ConfigError, match="multiple"):
        ReplayConfig(control_rate_hz=100.0, plant_rate_hz=150.0)
    with pytest.raises(ConfigError, match="empty window"):
        replay_closed_loop(rec, refs, m, _controller(), config=ReplayConfig(t_start_s=10.0))
    r = replay_closed_loop(rec, refs, m, _controller(), config=ReplayConfig(t_end_s=3.0))
    assert r.trajectory.t_s[-1] <= 3.0 + 1e-9
    assert r.realtime_factor > 0 and r.success


def test_the_loops_state_estimate_is_the_checked_one_to_the_bit() -> None:
    """The replay computes what the controller sees in a compiled kernel (the state's Euler
    angles plus the feedback error, the flown state recorded); the numbers must be exactly
    those of ``euler_from_quat`` and the checked StateEstimate, member by member (200 random
    states, some members not stepped)."""
    from taqs.controller import StateEstimate
    from taqs.replay._batch_kernel import estimates
    from taqs.replay._closed_loop import euler_from_quat

    rng = np.random.default_rng(3)
    b, n, k = 200, 3, 1
    x = rng.normal(size=(b, 17))
    x[:, 6:10] /= np.linalg.norm(x[:, 6:10], axis=1)[:, None]
    fb = rng.normal(size=(b, n, 12)) * 1e-2
    rows = np.arange(0, b, 2, dtype=np.int64)
    for use_fb in (True, False):
        xs, eul = np.zeros((b, n, 17)), np.zeros((b, n, 3))
        est = np.empty((12, rows.size))
        estimates(x, rows, fb, use_fb, k, xs, eul, est)
        for j, i in enumerate(rows.tolist()):
            e = fb[i, k] if use_fb else np.zeros(12)
            ang = euler_from_quat(x[i, 6:10])
            want = StateEstimate(x[i, 0:3] + e[0:3], x[i, 3:6] + e[3:6], np.array(ang) + e[6:9],
                                 x[i, 10:13] + e[9:12])
            got = np.concatenate([want.position_m_W, want.velocity_m_s_W, want.euler_rad,
                                  want.body_rates_rad_s])
            assert np.array_equal(est[:, j], got)
            assert np.array_equal(eul[i, k], np.array(ang)) and np.array_equal(xs[i, k], x[i])
        assert not xs[1].any() and not eul[1].any()          # a member not in rows


def test_the_moved_rotor_arms_are_the_formula_to_the_bit() -> None:
    """The injected torque tau = r x T as moved arms (compiled): x_i - tau_y / T,
    y_i + tau_x / T, cant + tau_z / T for a member with a torque and T > 0.5 N, exactly, T
    the motor states' sum as numpy sums them (20,000 random states: the kernel's sum in its
    order is numpy's); nothing moves without thrust, without a torque, or outside ``rows``."""
    from taqs.replay._batch_kernel import move_arms
    from taqs.sim import PARAM_INDEX as P

    rng = np.random.default_rng(5)
    b, n, k = 5, 4, 2
    p0 = rng.normal(size=(b, len(P)))
    tau = rng.normal(size=(b, n, 3))
    x = rng.uniform(0.0, 5.0, (b, 17))
    x[1, 13:17] = 0.1                                   # 0.4 N: too little thrust
    thrust = x[:, 13:17].sum(axis=1)
    has = np.array([True, True, True, False, True])
    ix = [P["r1x"] + 3 * m for m in range(4)]
    iy = [P["r1y"] + 3 * m for m in range(4)]
    base = np.concatenate([p0[:, ix], p0[:, iy], p0[:, [P["yaw_cant"]]]], axis=1).copy()
    p = p0.copy()
    move_arms(p, tau, has, x, np.array([0, 1, 2, 3], dtype=np.int64), k, base,
              P["r1x"], P["r1y"], P["yaw_cant"])
    for i in range(b):
        want = p0[i].copy()
        if i in (0, 2):
            tx, ty, tz = tau[i, k].tolist()
            t = float(thrust[i])
            want[ix] = p0[i, ix] - ty / t
            want[iy] = p0[i, iy] + tx / t
            want[P["yaw_cant"]] = p0[i, P["yaw_cant"]] + tz / t
        assert np.array_equal(p[i], want), i
    # the kernel's thrust is numpy's sum to the bit: a unit torque about x moves y by 1 / T
    xs = rng.uniform(0.0, 5.0, (20_000, 17))
    n_x = xs.shape[0]
    pp = np.zeros((n_x, len(P)))
    one = np.zeros((n_x, 1, 3))
    one[:, 0, 0] = 1.0
    move_arms(pp, one, np.ones(n_x, dtype=bool), xs, np.arange(n_x, dtype=np.int64), 0,
              np.zeros((n_x, 9)), P["r1x"], P["r1y"], P["yaw_cant"])
    assert np.array_equal(pp[:, P["r1y"]], 1.0 / xs[:, 13:17].sum(axis=1))
    assert np.array_equal(pp[:, P["r1y"]], np.array([1.0 / float(r[13:17].sum()) for r in xs]))


def test_the_open_loops_motor_lag_is_the_row_recurrence_to_the_bit() -> None:
    """``_lagged`` (plain floats, column by column) gives exactly the row recurrence
    ``acc = a acc + (1 - a) cmd[k]`` it replaced, NaN included, and for no lag (tau 0)."""
    import math

    from taqs.replay._open_loop import _lagged

    def rows(cmd, dt, tau, init):
        a = math.exp(-dt / tau) if tau > 0 else 0.0
        out, acc = np.empty_like(cmd), np.asarray(init, float).copy()
        for k in range(cmd.shape[0]):
            acc = a * acc + (1.0 - a) * cmd[k]
            out[k] = acc
        return out

    rng = np.random.default_rng(2)
    cmd = rng.uniform(0.0, 8.0, (3000, 4))
    cmd[100, 2] = np.nan
    init = rng.uniform(0.0, 8.0, 4)
    for tau in (0.03, 0.0):
        got = _lagged(cmd, 0.01, tau, init)
        assert got.shape == cmd.shape and got.flags["C_CONTIGUOUS"]
        assert np.array_equal(got, rows(cmd, 0.01, tau, init), equal_nan=True)
    assert _lagged(np.zeros((0, 4)), 0.01, 0.03, init).shape == (0, 4)


def test_a_controller_without_step_values_flies_the_same() -> None:
    """A controller with only ``reset``/``step`` (no ``step_values`` fast path) gets a
    StateEstimate per step, its own numbers (not a view of the loop's buffer), and the replay
    is the same to the bit as with the RobustController's fast path."""
    refs, rec = _hover_refs(4.0)
    model = identified_model(_params(), MD)
    seen = []

    class Plain:
        def __init__(self) -> None:
            self.inner = _controller()

        def reset(self, *a, **k):
            return self.inner.reset(*a, **k)

        def step(self, t_s, state, setpoint):
            seen.append((state, state.position_m_W.copy()))
            return self.inner.step(t_s, state, setpoint)

    fast = replay_closed_loop(rec, refs, model, _controller())
    plain = replay_closed_loop(rec, refs, model, Plain())
    assert np.array_equal(fast.trajectory.states, plain.trajectory.states)
    assert np.array_equal(fast.u_n, plain.u_n)
    assert len(seen) == fast.trajectory.t_s.size
    assert all(np.array_equal(s.position_m_W, p) for s, p in seen)   # never overwritten
