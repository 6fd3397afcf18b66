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
    """The replay builds the controller's StateEstimate without its shape check (a fifth of a
    step); the numbers must be exactly those of the checked constructor."""
    from taqs.controller import StateEstimate
    from taqs.replay._closed_loop import _estimate, euler_from_quat

    rng = np.random.default_rng(3)
    x = rng.normal(size=17)
    x[6:10] /= np.linalg.norm(x[6:10])
    e = rng.normal(size=12) * 1e-2
    eul = euler_from_quat(x[6:10])
    want = StateEstimate(x[0:3] + e[0:3], x[3:6] + e[3:6], np.array(eul) + e[6:9],
                         x[10:13] + e[9:12])
    got = _estimate(x.tolist(), euler_from_quat(x.tolist()[6:10]), e.tolist())
    plain = _estimate(x.tolist(), eul, None)
    assert isinstance(got, StateEstimate)
    for name in ("position_m_W", "velocity_m_s_W", "euler_rad", "body_rates_rad_s"):
        assert np.array_equal(getattr(got, name), getattr(want, name))
        assert getattr(got, name).dtype == np.float64 and getattr(got, name).shape == (3,)
    assert np.array_equal(plain.euler_rad, np.array(eul))
    assert np.array_equal(plain.position_m_W, x[0:3])
