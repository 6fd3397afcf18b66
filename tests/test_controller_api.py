"""Controller step API: parameters, geometry, mixer identities and saturation, cut-off, start."""

from __future__ import annotations

import math

import numpy as np
import pytest

from taqs.controller import (
    AttitudeGains, CompensatorGains, ControllerGains, Mixer, NominalVehicle, PositionGains,
    RobustController, RotorGeometry, Setpoint, StateEstimate,
)
from taqs.errors import ConfigError

RNG_SEED = 20261213


# -- parameters ---------------------------------------------------------------------------
def test_paper_gains_are_the_defaults() -> None:
    g = ControllerGains()
    assert (g.attitude.k1p, g.attitude.k1d, g.attitude.k3p) == (6.0, 2.0, 4.0)
    assert (g.compensator.g11, g.compensator.g12, g.compensator.g32) == (4.0, 20.0, 30.0)
    assert (g.position.kxp, g.position.kxd, g.position.kzp, g.position.kzd) == \
        (0.49, 4.9, 2.5, 45.0)


def test_gains_metadata_round_trip_and_nested_dict() -> None:
    g = ControllerGains(position=PositionGains(kzd=7.5), attitude=AttitudeGains(k2p=3.25),
                        compensator=CompensatorGains(g31=11.0))
    md = g.to_metadata()
    assert all(isinstance(v, str) for v in md.values())
    back = ControllerGains.from_metadata({"taqs.controller": md, "taqs.flight": {"case": "x"}})
    assert back.to_dict() == g.to_dict()
    nested = ControllerGains.from_dict({"position": {"kzd": "7.5"}, "attitude": {"k2p": 3.25},
                                        "compensator": {"g31": 11}})
    assert nested.to_dict() == g.to_dict()
    flat = ControllerGains.from_dict({"kzd": 7.5, "k2p": 3.25, "g31": 11.0})
    assert flat.to_dict() == g.to_dict()


@pytest.mark.parametrize("bad", [{"kzz": 1.0}, {"position": {"k1p": 1.0}}, {"kxp": "fast"},
                                 {"kxp": -1.0}, {"c_sat": 1.0}, {"g11": 0.0}])
def test_gains_from_dict_rejects_bad_input(bad: dict) -> None:
    with pytest.raises(ConfigError):
        ControllerGains.from_dict(bad, source="gains.json")


def test_metadata_ignores_unknown_keys_unless_strict() -> None:
    md = {"kxp": "0.7", "note": "tuned"}
    assert ControllerGains.from_metadata(md).position.kxp == 0.7
    with pytest.raises(ConfigError, match="note"):
        ControllerGains.from_metadata(md, strict=True)


def test_nominal_vehicle_derives_b_n_and_reads_metadata() -> None:
    v = NominalVehicle()
    assert np.allclose(v.b_n, [0.325 / 0.025, 0.325 / 0.025, 0.016 / 0.045])
    md = {"taqs.vehicle": {"mass_kg": "1.2", "arm_length_m": "0.3", "frame": "plus",
                           "ixx_kg_m2": "0.02", "iyy_kg_m2": "0.03", "izz_kg_m2": "0.04"}}
    w = NominalVehicle.from_metadata(md)
    assert w.mass_kg == 1.2 and math.isclose(w.b_theta_n, 0.3 / 0.03)
    with pytest.raises(ConfigError, match="mass_kg"):
        NominalVehicle.from_metadata({"mass_kg": "-1"})
    with pytest.raises(ConfigError):
        NominalVehicle(thrust_min_n=9.0, thrust_max_n=8.0)


# -- geometry and mixer -------------------------------------------------------------------
def test_plus_allocation_gives_the_profile_identities() -> None:
    geo = RotorGeometry.plus(0.325, 0.016)
    rng = np.random.default_rng(RNG_SEED)
    f = rng.uniform(0.0, 8.0, size=(50, 4))
    u = geo.u_from_thrust(f)
    f1, f2, f3, f4 = f.T
    # exact integer-coefficient identities: only float rounding (1e-12 N)
    assert np.allclose(u[:, 0], f2 - f4, atol=1e-12)
    assert np.allclose(u[:, 1], f1 - f3, atol=1e-12)
    assert np.allclose(u[:, 2], f1 - f2 + f3 - f4, atol=1e-12)
    assert np.allclose(u[:, 3], f1 + f2 + f3 + f4, atol=1e-12)
    # u1 = tau_x / l, u2 = tau_y / l from r x f with the profile's rotor positions
    r = np.array([[-0.325, 0, 0], [0, 0.325, 0], [0.325, 0, 0], [0, -0.325, 0]])
    tau = sum(np.cross(r[i], [0, 0, f[0, i]]) for i in range(4))
    assert np.allclose([tau[0] / 0.325, tau[1] / 0.325], u[0, :2], atol=1e-12)


def test_geometry_from_metadata_plus_x_and_custom() -> None:
    plus = RotorGeometry.from_metadata({"taqs.vehicle": {"arm_length_m": "0.325",
                                                         "frame": "plus", "k_f_m": "0.016"}})
    assert np.allclose(plus.allocation_matrix, RotorGeometry.plus().allocation_matrix)
    x = RotorGeometry.from_metadata({"arm_length_m": "0.3", "frame": "x"})
    f = np.array([1.0, 2.0, 3.0, 4.0])
    s = 1 / math.sqrt(2)
    assert np.allclose(x.u_from_thrust(f), [(-1 + 2 + 3 - 4) * s, (1 + 2 - 3 - 4) * s,
                                            1 - 2 + 3 - 4, 10], atol=1e-12)
    custom = RotorGeometry.from_metadata(plus.to_metadata())
    assert np.allclose(custom.allocation_matrix, plus.allocation_matrix)
    hexa = {"arm_length_m": "0.3", "rotor_count": "6"}
    for i in range(6):
        a = i * math.pi / 3
        hexa |= {f"rotor{i+1}_x_m": str(0.3 * math.cos(a)), f"rotor{i+1}_y_m":
                 str(0.3 * math.sin(a)), f"rotor{i+1}_spin": str((-1) ** i)}
    h = RotorGeometry.from_metadata(hexa)
    assert h.n_rotors == 6
    u = np.array([0.3, -0.2, 0.1, 12.0])
    assert np.allclose(h.allocation_matrix @ (h.mixing_matrix @ u), u, atol=1e-12)
    with pytest.raises(ConfigError, match="rotor1_y_m"):
        RotorGeometry.from_metadata({"arm_length_m": "0.3", "rotor1_x_m": "0.3"})
    with pytest.raises(ConfigError, match="frame"):
        RotorGeometry.from_metadata({"arm_length_m": "0.3", "frame": "octo"})


def test_mixer_exact_inside_limits() -> None:
    mixer = Mixer(RotorGeometry.plus(), 0.0, 8.0)
    u = [0.5, -0.3, 0.2, 14.7]
    f, sat = mixer.mix(u)
    assert not sat
    assert np.allclose(mixer.applied_u(f), u, atol=1e-12)


def test_mixer_saturation_priorities() -> None:
    mixer = Mixer(RotorGeometry.plus(), 0.0, 8.0)
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(300):
        u = rng.uniform([-12, -12, -12, -5], [12, 12, 12, 40])
        f, _sat = mixer.mix(u)
        assert min(f) >= 0.0 and max(f) <= 8.0
    # roll/pitch kept whole by shifting the collective; yaw sacrificed first
    f, sat = mixer.mix([6.0, 0.0, 4.0, 4.0])
    ua = mixer.applied_u(f)
    assert sat and math.isclose(ua[0], 6.0, abs_tol=1e-12)
    assert ua[3] >= 6.0 - 1e-12  # needs f2 >= 6: collective raised to fit roll
    assert abs(ua[2]) < 4.0
    # roll too large for any collective: scaled with pitch, direction kept
    f, sat = mixer.mix([10.0, 5.0, 0.0, 14.0])
    ua = mixer.applied_u(f)
    assert sat and math.isclose(ua[0] / ua[1], 2.0, rel_tol=1e-9) and ua[0] <= 8.0 + 1e-12
    # yaw alone saturates: u1, u2, u4 untouched, u3 scaled in [0, 1]
    f, sat = mixer.mix([0.0, 0.0, 20.0, 14.0])
    ua = mixer.applied_u(f)
    assert sat and np.allclose([ua[0], ua[1], ua[3]], [0.0, 0.0, 14.0], atol=1e-12)
    assert math.isclose(ua[2], 14.0, abs_tol=1e-9)  # f1 = f3 = 7, f2 = f4 = 0
    # thrust priority: u4 kept, roll scaled
    tm = Mixer(RotorGeometry.plus(), 0.0, 8.0, priority="thrust")
    ua = tm.applied_u(tm.mix([6.0, 0.0, 0.0, 4.0])[0])
    assert math.isclose(ua[3], 4.0, abs_tol=1e-12) and math.isclose(ua[0], 2.0, abs_tol=1e-12)


# -- controller behaviour -----------------------------------------------------------------
def _hover_state(z: float = 0.5) -> StateEstimate:
    return StateEstimate(np.array([0.0, 0.0, z]), np.zeros(3), np.zeros(3), np.zeros(3))


def test_bumpless_start_compensator_output_starts_at_zero() -> None:
    ctrl = RobustController()
    state = StateEstimate(np.array([0.0, 0.0, 0.5]), np.zeros(3), np.array([0.05, -0.03, 0.1]),
                          np.array([0.2, -0.1, 0.05]))
    ctrl.reset(3.0, state)
    out = ctrl.step(3.0, state, Setpoint.hold((0.0, 0.0, 0.5)))
    assert np.all(out.u_sc_n == 0.0)
    # the state set at arming: z2 = x, z1 = x' - g2 x (Euler rates; yaw reference rate 0)
    z = ctrl.compensator_state
    assert np.allclose(z[:, 1], state.euler_rad, atol=1e-15)
    assert math.isclose(z[0, 0], 0.2 + (-0.1 * math.sin(0.05) + 0.05 * math.cos(0.05))
                        * math.tan(-0.03) - 20.0 * 0.05, rel_tol=1e-12)
    # (that u_sc then stays near 0 on an undisturbed plant: test_controller_compensator.py)
    assert out.armed and np.allclose(out.u_n[:3], out.u_pd_n, atol=1e-12)


def test_landing_cutoff_stops_rotors_only_when_descending_below() -> None:
    ctrl = RobustController()
    st = _hover_state(0.11)
    ctrl.reset(0.0, st)
    # take-off phase: z_d = 0.11 < 0.2 but not descending after a high reference: armed
    out = ctrl.step(0.0, st, Setpoint.hold((0, 0, 0.11)))
    assert out.armed and out.u_n[3] > 10.0
    ctrl.step(0.01, st, Setpoint(np.array([0, 0, 0.3]), np.array([0, 0, 0.1]), np.zeros(3)))
    # descending through 0.25 m: still armed
    out = ctrl.step(0.02, st, Setpoint(np.array([0, 0, 0.25]), np.array([0, 0, -0.1]),
                                       np.zeros(3)))
    assert out.armed
    out = ctrl.step(0.03, st, Setpoint(np.array([0, 0, 0.19]), np.array([0, 0, -0.1]),
                                       np.zeros(3)))
    assert not out.armed and np.all(out.thrust_n == 0.0) and np.all(out.u_n == 0.0)
    # latched until reset
    out = ctrl.step(0.04, st, Setpoint.hold((0, 0, 0.5)))
    assert not out.armed
    ctrl.reset(0.05, st)
    assert ctrl.step(0.05, st, Setpoint.hold((0, 0, 0.5))).armed


def test_position_loop_runs_at_25_hz() -> None:
    ctrl = RobustController(use_compensator=False)
    st = _hover_state()
    ctrl.reset(0.0, st)
    theta_d = []
    for k in range(12):
        sp = Setpoint.hold((0.01 * k, 0.0, 0.5))  # reference moves every call
        theta_d.append(ctrl.step(0.01 * k, st, sp).attitude_setpoint_rad[1])
    changes = [k for k in range(1, 12) if theta_d[k] != theta_d[k - 1]]
    assert changes == [4, 8]


def test_step_rejects_time_going_backwards() -> None:
    ctrl = RobustController()
    st = _hover_state()
    ctrl.reset(0.0, st)
    ctrl.step(1.0, st, Setpoint.hold((0, 0, 0.5)))
    with pytest.raises(ConfigError, match="backwards"):
        ctrl.step(0.5, st, Setpoint.hold((0, 0, 0.5)))


def test_hover_at_reference_commands_weight() -> None:
    ctrl = RobustController(position_law="full")
    st = _hover_state()
    ctrl.reset(0.0, st)
    out = ctrl.step(0.0, st, Setpoint.hold((0, 0, 0.5)))
    v = NominalVehicle()
    assert np.allclose(out.thrust_n, v.mass_kg * v.g_m_s2 / 4, atol=1e-12)
    assert np.allclose(out.attitude_setpoint_rad, 0.0, atol=1e-15)


def test_step_rejects_non_finite_state_and_keeps_its_state() -> None:
    ctrl = RobustController()
    st = _hover_state()
    ctrl.reset(0.0, st)
    ctrl.step(0.0, st, Setpoint.hold((0, 0, 0.5)))
    z_before = ctrl.compensator_state.copy()
    bad = StateEstimate(np.array([0.0, 0.0, 0.5]), np.zeros(3), np.array([np.nan, 0, 0]),
                        np.zeros(3))
    with pytest.raises(ConfigError, match="non-finite"):
        ctrl.step(0.01, bad, Setpoint.hold((0, 0, 0.5)))
    assert np.array_equal(ctrl.compensator_state, z_before)
    assert np.all(np.isfinite(ctrl.step(0.02, st, Setpoint.hold((0, 0, 0.5))).thrust_n))


def test_mixer_per_rotor_limits_hold() -> None:
    lo, hi = [0.2, 0.0, 0.5, 0.1], [7.0, 8.0, 6.5, 7.5]
    for priority in ("attitude", "thrust"):
        mixer = Mixer(RotorGeometry.plus(), lo, hi, priority=priority)
        rng = np.random.default_rng(RNG_SEED)
        for _ in range(300):
            f, sat = mixer.mix(rng.uniform([-10, -10, -10, -2], [10, 10, 10, 35]))
            assert all(a - 1e-12 <= x <= b + 1e-12 for x, a, b in zip(f, lo, hi))
        f, sat = mixer.mix([0.1, 0.2, 0.05, 12.0])
        assert not sat and np.allclose(mixer.applied_u(f), [0.1, 0.2, 0.05, 12.0], atol=1e-12)


def test_zoh_discretisation_composes_over_split_intervals() -> None:
    """Exact ZOH: two 5 ms steps with the input held equal one 10 ms step (1e-13)."""
    from taqs.controller import compensator_state_space, discretize_zoh
    A, B, _, _ = compensator_state_space(4.0, 20.0, 13.0)
    Ad1, Bd1 = discretize_zoh(A, B, 0.005)
    Ad2, Bd2 = discretize_zoh(A, B, 0.010)
    w = np.array([0.03, -0.4])
    z = np.array([0.2, -0.1])
    two = Ad1 @ (Ad1 @ z + Bd1 @ w) + Bd1 @ w
    assert np.allclose(two, Ad2 @ z + Bd2 @ w, atol=1e-13)
    assert np.allclose(Ad2, np.array([[np.exp(-0.2), 0.0],
                                      [(np.exp(-0.2) - np.exp(-0.04)) / (4.0 - 20.0),
                                       np.exp(-0.04)]]), atol=1e-14)
