"""The EKF on a real PX4 flight (Holybro X500, GNSS and magnetometer, no sonar, no flow).

Reference: PX4's own estimate (``vehicle_attitude``, imported as ``/state_estimate``) in
flight (more than 1 m above the start). Issue target: attitude within 1 deg RMS. Measured
(docs/estimation.md, ``EkfConfig.for_imported_px4()``: 3-axis magnetometer and rotor drag
away from the fixes): forward filter roll 0.61, pitch 0.64, smoother 0.46 / 0.35 deg over the
whole flight, its 39 s GNSS outage included (before those aids the filter drifted 10 deg in
roll there); yaw 1.76 / 1.67 deg, most of it the 20 s after PX4's own 8.9 deg heading reset at
take-off. The asserted tolerances sit just above the measured values (the replay is
deterministic), so a regression fails.

These tests run the /position path (``LEGACY``: GNSS and baro off): the importer's /position
drops 21 of the sensor_gps fixes as jumps, which makes the 39 s outage they are about. The
profile-1.1 path (/gnss from vehicle_gps_position, /baro) has no outage on this flight; it is
measured in ``tests/test_real_flights.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

from taqs.estimation import EkfConfig, run_ekf
from taqs.estimation import truth_on_time_base

X500 = "real/ulog/auterion_x500v2_fmuv6xrt_mission_failsafe_badmsgid.ulg"
LEGACY = {"gnss_aiding": False, "baro_aiding": False, "fake_position_when_unaided": False}


@pytest.fixture(scope="module")
def x500(data_dir):
    from taqs.flightlog import import_ulog

    return import_ulog(data_dir / X500)


def _rms_vs_px4(traj, px4) -> np.ndarray:
    T, valid = truth_on_time_base(px4, traj.t_s)
    fly = valid & (T[:, 2] > 1.0)
    e = (traj.euler_rad - T[:, 6:9] + np.pi) % (2 * np.pi) - np.pi
    return np.degrees(np.sqrt(np.mean(e[fly] ** 2, axis=0)))


def test_smoothed_attitude_agrees_with_px4_in_flight(x500) -> None:
    res = run_ekf(x500, EkfConfig.for_imported_px4(**LEGACY), smooth=True)
    assert res.success, res.message
    assert "sonar" not in res.consistency and "flow" not in res.consistency
    roll, pitch, yaw = _rms_vs_px4(res.states, x500.topics["/state_estimate"])
    assert roll < 0.55 and pitch < 0.45, (roll, pitch)  # target 1 deg; measured 0.46 / 0.35
    assert yaw < 1.9, yaw  # measured 1.67: PX4's heading reset at take-off (see the docs)
    # the drag model was learned from the flight, with a physically sensible coefficient
    assert 0.1 < res.noise["drag_coefficient_1_s"] < 0.4, res.noise
    assert res.consistency["drag"].n_used > 200 and res.consistency["mag_vector"].n_used > 50


def test_forward_filter_agrees_with_px4_with_and_without_gnss(x500) -> None:
    res = run_ekf(x500, EkfConfig.for_imported_px4(**LEGACY), smooth=False)
    t_fix = x500.topics["/position"].index.to_numpy()
    gap = int(np.argmax(np.diff(t_fix)))
    assert np.diff(t_fix)[gap] > 30  # the outage of this log
    px4 = x500.topics["/state_estimate"]
    T, valid = truth_on_time_base(px4, res.states.t_s)
    t = res.states.t_s
    fly = valid & (T[:, 2] > 1.0)
    outage = (t > t_fix[gap]) & (t < t_fix[gap + 1])
    e = np.degrees((res.states.euler_rad - T[:, 6:9] + np.pi) % (2 * np.pi) - np.pi)
    roll, pitch = np.sqrt(np.mean(e[fly & ~outage, :2] ** 2, axis=0))
    assert roll < 0.35 and pitch < 0.5, (roll, pitch)  # measured 0.29 / 0.42 (was 0.40 / 0.67)
    roll, pitch = np.sqrt(np.mean(e[fly & outage, :2] ** 2, axis=0))
    assert roll < 1.0 and pitch < 1.0, (roll, pitch)  # measured 0.84 / 0.83 (was 6.9 / 1.7)
    roll, pitch = np.sqrt(np.mean(e[fly, :2] ** 2, axis=0))
    assert roll < 0.7 and pitch < 0.75, (roll, pitch)  # measured 0.61 / 0.64 (was 4.7 / 1.2)
    # in the outage the tilt stays held (sigma under 1 deg, was 3.7). Its sigma is somewhat
    # optimistic there: the roll error (against PX4, itself ~0.3 deg off ours in roll even
    # with GNSS) is within 3 sigma 87 % of the time (pitch 95 %), measured
    sig = np.degrees(res.states.sigma[:, 6:8])
    assert sig[outage].max() < 1.0
    inside = np.abs(e[fly & outage, :2]) < 3 * sig[fly & outage]
    assert inside[:, 0].mean() > 0.85 and inside[:, 1].mean() > 0.93, inside.mean(axis=0)


def test_without_the_new_aids_the_filter_drifts_in_the_outage(x500) -> None:
    # the aids are what holds the tilt: switched off, the outage drift is back
    res = run_ekf(x500, EkfConfig.for_imported_px4(mag_vector=False, drag_aiding=False,
                                                   **LEGACY), smooth=False)
    roll, _, _ = _rms_vs_px4(res.states, x500.topics["/state_estimate"])
    assert roll > 3.0, roll  # measured 4.7


def test_px4_bench_log_without_fixes_has_no_empty_sensor_traces(data_dir) -> None:
    # a PX4 log on the bench (no GNSS fix, never flown): the magnetometer goes 3-axis (no fixes
    # anywhere), the drag model cannot be learned (no aided velocity) and is never fused; no
    # sensor is listed without events unless it has skip counts (consumers reshape the traces)
    from taqs.flightlog import import_ulog

    flight = import_ulog(data_dir / "real/ulog/pyulog_sample_appended_multiple_fmuv4pro.ulg")
    res = run_ekf(flight)
    assert res.success, res.message
    assert "drag not learned" in res.message
    assert res.consistency["mag_vector"].n_used > 100 and "mag" not in res.consistency
    for name, tr in res.innovations.items():
        assert tr.t_s.size > 0 or sum(res.consistency[name].skipped.values()) > 0, name
    if "drag" in res.consistency:
        assert res.consistency["drag"].n_used == 0
