"""The compiled kernels against the filterpy reference: the same numbers to 1e-9.

The forward pass (filterpy ``ExtendedKalmanFilter.predict``/``update`` with ``residual=`` and
its Joseph form, against the numba loop) and the RTS backward pass (NumPy against numba) run
on the first seconds of a peer log, through take-off, with every sensor. Tolerance 1e-9
absolute on states (m, m/s, quaternion, biases) and covariances: the two differ only in
floating-point summation order (~1e-15 per operation), which a stable filter keeps far below
1e-9 over a few thousand steps.
"""

from __future__ import annotations

import numpy as np
import pytest

from taqs.estimation import EkfConfig, run_ekf
from taqs.estimation import _kernels as kn
from taqs.estimation import _reference as ref
from taqs.estimation._events import build_events, imu_from_table, initial_state

TOL = 1e-9


@pytest.fixture(scope="module")
def segment(peer_ros2):
    from taqs.flightlog import read_flight

    flight = read_flight(peer_ros2)
    # 0 .. 6 s: on the ground, take-off at 1.7 s, climb to hover; every sensor present
    return {k: v.loc[v.index < 6.0] for k, v in flight.topics.items()}


def _setup(topics):
    cfg = EkfConfig()
    imu = imu_from_table(topics["/imu"], cfg)
    init = initial_state(imu, topics.get("/mag"), topics.get("/sonar"), cfg)
    ev = build_events(topics, imu, cfg)
    params = kn.pack_params(cfg, init.declination_rad)
    return imu, init, ev, params


def test_forward_and_backward_agree_with_filterpy(segment) -> None:
    imu, init, ev, params = _setup(segment)
    t, g, a = imu.t_s, imu.gyro_rad_s, imu.accel_m_s2
    qs = imu.q_shock
    xr, Pr, ir, yr, nr, sr = ref.forward_reference(init.x0, init.P0, t, g, a, qs, ev.k, ev.kind,
                                                   ev.z, ev.aux, params)
    n, m = t.size, ev.k.size
    xk, Pk = np.empty((n, 16)), np.empty((n, 15, 15))
    yk, nk, sk = np.full((m, 3), np.nan), np.full(m, np.nan), np.zeros(m, np.int64)
    ik = np.ones(n)
    kn.forward_pass(init.x0.copy(), init.P0.copy(), t, g, a, qs, ev.k, ev.kind, ev.z, ev.aux,
                    params, 0, n, 0, np.zeros(len(kn.SENSOR_NAMES)), xk, Pk, ik, yk, nk, sk)
    assert set(np.unique(ev.kind)) >= {kn.SONAR, kn.FLOW, kn.MAG, kn.POSITION, kn.ZUPT}
    np.testing.assert_array_equal(sk, sr)
    np.testing.assert_allclose(xk, xr, atol=TOL, rtol=0)
    np.testing.assert_allclose(Pk, Pr, atol=TOL, rtol=0)
    np.testing.assert_allclose(yk, yr, atol=TOL, rtol=0)
    np.testing.assert_allclose(nk, nr, atol=TOL, rtol=0)
    np.testing.assert_array_equal(ik, ir)
    ref.backward_reference(t, g, a, qs, params, xr, Pr, ir)
    kn.backward_pass(t, g, a, qs, params, xk, Pk, ik, n - 1, 0)
    np.testing.assert_allclose(xk, xr, atol=TOL, rtol=0)
    np.testing.assert_allclose(Pk, Pr, atol=TOL, rtol=0)


def test_run_ekf_backends_agree(segment) -> None:
    # the public entry point, noise adaptation and chunked (resumable) kernels included
    short = {k: v.loc[v.index < 3.0] for k, v in segment.items()}
    a = run_ekf(short, backend="numba")
    b = run_ekf(short, backend="filterpy")
    for f in ("position_m_W", "velocity_m_s_W", "quaternion_WB", "gyro_bias_rad_s",
              "accel_bias_m_s2", "sigma"):
        np.testing.assert_allclose(getattr(a.states, f), getattr(b.states, f), atol=TOL, rtol=0)
    assert a.noise == pytest.approx(b.noise, abs=1e-12)


def test_drag_and_mag_vector_updates_agree_with_filterpy(data_dir) -> None:
    # the rotor-drag and 3-axis magnetometer updates (imported PX4 logs) on the X500's take-off
    # and hover, 0 .. 12 s: a fixed drag coefficient, fused between the 1 Hz fixes too, so
    # most drag events are used
    from taqs.flightlog import import_ulog

    flight = import_ulog(data_dir / "real/ulog/auterion_x500v2_fmuv6xrt_mission_failsafe_badmsgid.ulg")
    topics = {k: v.loc[v.index < 12.0] for k, v in flight.topics.items()}
    # on the 1 Hz /position fixes (GNSS and baro off: their gaps are what leaves the
    # magnetometer unaided here; the profile-1.1 updates have their own test below)
    cfg = EkfConfig.for_imported_px4(drag_aiding=True, drag_learn=False,
                                     unaided_gap_s=0.3, mag_vector=True, gnss_aiding=False,
                                     baro_aiding=False, fake_position_when_unaided=False)
    imu = imu_from_table(topics["/imu"], cfg)
    init = initial_state(imu, topics.get("/mag"), None, cfg)
    ev = build_events(topics, imu, cfg)
    params = kn.pack_params(cfg, init.declination_rad, init.mag_field_W_t)
    params[kn._DRAGCY] = -0.5  # a hover offset: exercised in both paths
    sk = _forward_both_and_compare(init, imu, ev, params)
    drag = ev.kind == kn.DRAG
    assert (sk[drag] == kn.USED).sum() > 20  # the updates did run
    assert (sk[ev.kind == kn.MAG_VECTOR] == kn.USED).sum() > 10


def test_run_ekf_backends_agree_on_an_imported_px4_log(data_dir) -> None:
    # the public path with the PX4 defaults: drag learned on its own pass, the 3-axis
    # magnetometer and its field refinement; the X500's first 42 s (the move at 3-4 m/s from
    # 31 s makes k identifiable; the fixes' 2-3 s gaps leave events unaided with a 1.2 s gap)
    from taqs.flightlog import import_ulog

    flight = import_ulog(data_dir / "real/ulog/auterion_x500v2_fmuv6xrt_mission_failsafe_badmsgid.ulg")
    topics = {k: v.loc[v.index < 42.0] for k, v in flight.topics.items()}
    cfg = EkfConfig.for_imported_px4(unaided_gap_s=1.2)
    a = run_ekf(topics, cfg, backend="numba")
    b = run_ekf(topics, cfg, backend="filterpy")
    assert "drag learned" in a.message and a.message == b.message
    assert a.consistency["drag"].n_used > 0 and a.consistency["mag_vector"].n_used > 0
    for f in ("position_m_W", "velocity_m_s_W", "quaternion_WB", "gyro_bias_rad_s",
              "accel_bias_m_s2", "sigma"):
        np.testing.assert_allclose(getattr(a.states, f), getattr(b.states, f), atol=TOL, rtol=0)
    assert a.noise == pytest.approx(b.noise, abs=1e-12)


TOOPAZO = "real/ulog/toopazo_fmuv5_quad4060_v1.9dev_housefly_log149.ulg"


@pytest.mark.parametrize("drop", [(), ("/baro",), ("/gnss",)],
                         ids=["baro+gnss", "gnss-height", "fake-position"])
def test_baro_gnss_and_fake_position_updates_agree_with_filterpy(data_dir, drop) -> None:
    # the profile-1.1 updates on the v1.9 quad's first 8 s (250 Hz IMU, 67 Hz baro, 5 Hz
    # GNSS): the barometric height with its offset variance, the GNSS fix with a lever arm
    # (its attitude columns in use), the GNSS height without a barometer, and EKF2's fake
    # position without GNSS; forward and backward passes to 1e-9 as the other updates
    from taqs.flightlog import import_ulog

    flight = import_ulog(data_dir / TOOPAZO)
    topics = {k: v.loc[v.index < 8.0] for k, v in flight.topics.items() if k not in drop}
    cfg = EkfConfig.for_imported_px4(gnss_lever_x_m=0.1, gnss_lever_y_m=-0.05,
                                     gnss_lever_z_m=0.2, drag_aiding=False)
    imu = imu_from_table(topics["/imu"], cfg)
    init = initial_state(imu, topics.get("/mag"), None, cfg)
    ev = build_events(topics, imu, cfg, gnss_heading_rad=0.3, z0_m=float(init.x0[2]))
    expect = {(): {kn.BARO, kn.GNSS}, ("/baro",): {kn.GNSS_Z, kn.GNSS},
              ("/gnss",): {kn.BARO, kn.FAKE_POSITION}}[drop]
    assert expect <= set(np.unique(ev.kind).tolist())
    params = kn.pack_params(cfg, init.declination_rad, init.mag_field_W_t)
    sk = _forward_both_and_compare(init, imu, ev, params)
    for code in expect:
        assert (sk[ev.kind == code] == kn.USED).sum() > 5  # the updates did run


def _forward_both_and_compare(init, imu, ev, params) -> np.ndarray:
    """The filterpy reference and the compiled kernels over the same events, forward and RTS
    backward, agreeing to TOL (NaN innovations where an event was skipped); the kernels'
    per-event status, for the caller's checks that the updates did run."""
    t, g, a, qs = imu.t_s, imu.gyro_rad_s, imu.accel_m_s2, imu.q_shock
    xr, Pr, ir, yr, nr, sr = ref.forward_reference(init.x0, init.P0, t, g, a, qs, ev.k, ev.kind,
                                                   ev.z, ev.aux, params)
    n, m = t.size, ev.k.size
    xk, Pk = np.empty((n, 16)), np.empty((n, 15, 15))
    yk, nk, sk = np.full((m, 3), np.nan), np.full(m, np.nan), np.zeros(m, np.int64)
    ik = np.ones(n)
    kn.forward_pass(init.x0.copy(), init.P0.copy(), t, g, a, qs, ev.k, ev.kind, ev.z, ev.aux,
                    params, 0, n, 0, np.zeros(len(kn.SENSOR_NAMES)), xk, Pk, ik, yk, nk, sk)
    np.testing.assert_array_equal(sk, sr)
    np.testing.assert_allclose(xk, xr, atol=TOL, rtol=0)
    np.testing.assert_allclose(Pk, Pr, atol=TOL, rtol=0)
    np.testing.assert_allclose(yk, yr, atol=TOL, rtol=0, equal_nan=True)
    np.testing.assert_allclose(nk, nr, atol=TOL, rtol=0, equal_nan=True)
    ref.backward_reference(t, g, a, qs, params, xr, Pr, ir)
    kn.backward_pass(t, g, a, qs, params, xk, Pk, ik, n - 1, 0)
    np.testing.assert_allclose(xk, xr, atol=TOL, rtol=0)
    np.testing.assert_allclose(Pk, Pr, atol=TOL, rtol=0)
    return sk
