"""Replay of flights in normalised units (PX4 imports): allocation, unit conversion, gains,
references, and the open loop on the real X500 flight (replay/_normalised.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from taqs.controller import NominalVehicle, RotorGeometry
from taqs.flightlog import Flight, import_ulog
from taqs.replay import References, Trajectory, replay_flight
from taqs.replay import normalised_replay_inputs, px4_allocation, rescaled_gains
from taqs.errors import ConfigError

X500 = (Path(__file__).resolve().parent.parent / "data" / "real" / "ulog"
        / "auterion_x500v2_fmuv6xrt_mission_failsafe_badmsgid.ulg")

#: a per-unit model of the X500's size (the report's identification of the flight gives
#: about these: b 15.6 / 9.5 / 12.6 per unit, thrust_to_mass 18.3 m/s^2 per unit)
PARAMS = {"parameters": {"b_phi": {"value": 15.6, "std": 3.3}, "b_theta": {"value": 9.5},
                         "b_psi": {"value": 12.6}, "thrust_to_mass": {"value": 18.3},
                         "delay": {"value": 0.032}, "tau_m": {"value": 0.02},
                         "d_phi": {"value": 0.9}, "d_theta": {"value": -0.25},
                         "d_psi": {"value": 0.0}}}


@pytest.fixture(scope="module")
def x500() -> Flight:
    return import_ulog(X500)


def test_px4_allocation_is_the_one_px4_flew_on_the_x500(x500: Flight) -> None:
    """PX4's normalised pseudo-inverse, computed from the log's CA_ROTOR geometry, is the
    motor commands' dependence on the torque and thrust setpoints fitted from the log."""
    geom = RotorGeometry.from_metadata(x500.metadata)
    A, D = px4_allocation(geom)
    ctl = x500.topics["/control"]
    ctl = ctl[ctl["armed"]]
    u = ctl[[f"u{i}_n" for i in range(1, 5)]].to_numpy(float)
    f = ctl[[f"thrust{i}_n" for i in range(1, 5)]].to_numpy(float)
    # the importer holds the 10 Hz motor samples onto the 50 Hz setpoints: fit on the rows
    # where a new motor sample arrived, away from the 0 and 1 limits (PX4's desaturation)
    fresh = np.r_[True, np.any(np.diff(f, axis=0) != 0.0, axis=1)]
    ok = fresh & (f.min(axis=1) > 0.05) & (f.max(axis=1) < 0.95)
    assert ok.sum() > 500
    fit, *_ = np.linalg.lstsq(u[ok], f[ok], rcond=None)
    # measured max difference 0.001 (the log's float32 commands); 0.01 is 1.4 % of 0.707,
    # far below a wrong normalisation (roll scaled by yaw's rule gives 1.0, not 0.707)
    np.testing.assert_allclose(fit.T, A, atol=0.01)
    # u = M f of the geometry is D times PX4's u (X frame, arms sqrt(2), k_f 0.05)
    np.testing.assert_allclose(D, [2.0, 2.0, 4.0, 4.0], rtol=1e-9)


def test_units_and_gains_keep_the_identified_model_and_the_papers_poles() -> None:
    geom = RotorGeometry.x(arm_length_m=0.25, k_f_m=0.016)
    md = {"taqs.vehicle": {**geom.to_metadata(), "control_units": "normalised",
                           "hover_thrust_normalised": "0.54"}}
    p2, md2, units = normalised_replay_inputs(PARAMS, md, geom)
    _, D = px4_allocation(geom)
    # one normalised unit of u_i through PX4's allocation is D_i units of the geometry's u:
    # the same angular acceleration either way (exact up to rounding)
    b = np.array([15.6, 9.5, 12.6])
    np.testing.assert_allclose(units.b_replay * D[:3], b, rtol=1e-12)
    assert p2["parameters"]["b_phi"]["value"] == pytest.approx(15.6 / D[0], rel=1e-12)
    assert p2["parameters"]["b_phi"]["std"] == pytest.approx(3.3 / D[0], rel=1e-12)
    assert PARAMS["parameters"]["b_phi"]["value"] == 15.6      # the input is not modified
    # hover: the virtual mass m g / D_4 per rotor is the normalised hover thrust g / ttm
    assert units.mass_virtual * 9.81 / D[3] == pytest.approx(9.81 / 18.3, rel=1e-12)
    nominal = NominalVehicle.from_metadata(md2)
    np.testing.assert_allclose(nominal.b_n, units.b_replay, rtol=1e-12)
    assert (nominal.thrust_min_n, nominal.thrust_max_n) == (0.0, 1.0)
    from taqs.controller import ControllerGains
    paper = ControllerGains()
    g = rescaled_gains(paper, units)
    bn = NominalVehicle().b_n
    for i, (kp, kd, kp0, kd0) in enumerate(zip(g.attitude.kp, g.attitude.kd,
                                               paper.attitude.kp, paper.attitude.kd)):
        # s^2 + b kd s + b kp: the paper's coefficients on its own vehicle (exact)
        assert units.b_replay[i] * kp == pytest.approx(bn[i] * kp0, rel=1e-12)
        assert units.b_replay[i] * kd == pytest.approx(bn[i] * kd0, rel=1e-12)
    assert g.compensator == paper.compensator and g.position == paper.position


def test_normalised_inputs_refuse_what_they_cannot_convert() -> None:
    geom = RotorGeometry.x()
    md = {"taqs.vehicle": {**geom.to_metadata(), "control_units": "normalised"}}
    with pytest.raises(ConfigError, match="needs its identified model"):
        normalised_replay_inputs(None, md, geom)
    bad = {"parameters": {**PARAMS["parameters"], "b_theta": {"value": None}}}
    with pytest.raises(ConfigError, match="b_theta is not identified"):
        normalised_replay_inputs(bad, md, geom)
    no_thrust = {"parameters": {k: v for k, v in PARAMS["parameters"].items()
                                if k != "thrust_to_mass"}}
    with pytest.raises(ConfigError, match="thrust_to_mass"):
        normalised_replay_inputs(no_thrust, md, geom)


def test_velocity_only_setpoints_become_integrated_positions() -> None:
    t = np.arange(0.0, 4.0, 0.5)
    pos = np.tile([1.0, 2.0, 3.0], (t.size, 1))
    pos[2:6] = np.nan                               # PX4 flies by velocity from 1.0 to 2.5 s
    vel = np.zeros((t.size, 3))
    vel[2:6, 2] = 0.8
    yaw = np.full(t.size, 0.3)
    yaw[4] = np.nan
    refs = References(t, pos, vel, np.zeros((t.size, 3)), yaw, np.zeros(t.size),
                      np.full(t.size, np.nan))
    rec = Trajectory(t, np.tile([1.1, 2.1, 2.5], (t.size, 1)), np.zeros((t.size, 3)),
                     np.zeros((t.size, 3)), np.zeros((t.size, 3)))
    out = refs.velocity_only_filled(rec)
    # z from the recorded 2.5 m at 1.0 s, 0.8 m/s (trapezoidal, exact for a constant rate)
    np.testing.assert_allclose(out.position_m_W[2:6, 2], 2.5 + 0.8 * (t[2:6] - 1.0))
    np.testing.assert_allclose(out.position_m_W[2:6, :2], [[1.1, 2.1]] * 4)
    np.testing.assert_array_equal(out.position_m_W[:2], pos[:2])     # finite rows kept
    assert out.yaw_rad[4] == 0.3 and np.all(out.yaw_acc_rad_s2 == 0.0)
    full = References(t, np.ones((t.size, 3)), vel, np.zeros((t.size, 3)), np.zeros(t.size),
                      np.zeros(t.size), np.zeros(t.size))
    assert full.velocity_only_filled(rec) is full                     # nothing to fill


def test_finite_filled_interpolates_invalid_estimates() -> None:
    t = np.arange(5.0)
    pos = np.column_stack([t, t, t])
    pos[2] = np.nan
    tr = Trajectory(t, pos, np.zeros((5, 3)), np.zeros((5, 3)), np.zeros((5, 3)))
    np.testing.assert_allclose(tr.finite_filled().position_m_W[2], [2.0, 2.0, 2.0])
    ok = Trajectory(t, np.zeros((5, 3)), np.zeros((5, 3)), np.zeros((5, 3)), np.zeros((5, 3)))
    assert ok.finite_filled() is ok


def test_open_loop_on_the_x500_is_the_identified_per_unit_model(x500: Flight) -> None:
    """The plant in rotor-command units, driven by the recorded setpoints through PX4's
    allocation, predicts the body rates the per-unit model b u + d predicts."""
    suite = replay_flight(x500, PARAMS, what_if="none", horizon_s=0.25, disturbance=False)
    assert suite.normalised is not None and "closed_loop" not in suite.errors
    ol = suite.open_loop
    assert ol is not None and ol.success and ol.n_windows > 250
    # the same windows, integrated directly: p' = b u(t - delay) + d from the recorded start
    ctl = x500.topics["/control"]
    tc = ctl.index.to_numpy(float)
    u = ctl[["u1_n", "u2_n", "u3_n"]].to_numpy(float)
    b = np.array([15.6, 9.5, 12.6])
    d = np.array([0.9, -0.25, 0.0])
    t = ol.t_s
    dt = float(t[1] - t[0])
    steps = round(0.25 / dt)
    ref = np.full_like(ol.predicted_rad_s, np.nan)
    for k0 in range(0, t.size, steps):
        sl = slice(k0, min(k0 + steps, t.size))
        if not np.isfinite(ol.predicted_rad_s[k0, 0]):
            continue
        # the replay holds the commands at the control rate (ZOH) after the delay
        uu = np.column_stack([np.interp(t[sl] - 0.032, tc, u[:, j]) for j in range(3)])
        acc = uu * b + d
        ref[sl] = ol.predicted_rad_s[k0] + np.vstack([np.zeros(3),
                                                      np.cumsum(acc, axis=0)[:-1] * dt])
    k = np.isfinite(ref[:, 0])
    err = ol.predicted_rad_s[k] - ref[k]
    scale = np.std(ol.recorded_rad_s[k], axis=0)
    # the plant adds the 20 ms motor lag, ZOH versus linear interpolation and the tilt of
    # the thrust; a wrong unit factor (D = 2 on roll) would give an error of the size of the
    # prediction itself: 25 % of the recorded rate spread is well between the two
    # (measured 0.14, 0.04, 0.03 of it for p, q, r)
    assert np.all(np.sqrt(np.mean(err ** 2, axis=0)) < 0.25 * scale), \
        (np.sqrt(np.mean(err ** 2, axis=0)), scale)
