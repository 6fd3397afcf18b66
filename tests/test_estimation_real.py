"""The EKF on a real PX4 flight (Holybro X500, GNSS and magnetometer, no sonar, no flow).

Reference: PX4's own estimate (``vehicle_attitude``, imported as ``/state_estimate``) in
flight (more than 1 m above the start). Issue target: attitude within 1 deg RMS. Measured
(docs/estimation.md): smoothed roll 0.5, pitch 1.0 deg; the forward filter alone is 4.7 deg
off in roll over the flight because of a 39 s GNSS outage (spoofed fixes dropped), 0.4 / 0.7
deg while GNSS is there. The asserted tolerances sit
just above the measured values (the replay is deterministic), so a regression fails.
"""

from __future__ import annotations

import numpy as np
import pytest

from estimation import EkfConfig, run_ekf
from estimation.consistency import truth_on_time_base

X500 = "real/ulog/auterion_x500v2_fmuv6xrt_mission_failsafe_badmsgid.ulg"


@pytest.fixture(scope="module")
def x500(data_dir):
    from flightlog import import_ulog

    return import_ulog(data_dir / X500)


def _rms_vs_px4(traj, px4) -> np.ndarray:
    T, valid = truth_on_time_base(px4, traj.t_s)
    fly = valid & (T[:, 2] > 1.0)
    e = (traj.euler_rad - T[:, 6:9] + np.pi) % (2 * np.pi) - np.pi
    return np.degrees(np.sqrt(np.mean(e[fly] ** 2, axis=0)))


def test_smoothed_attitude_agrees_with_px4_in_flight(x500) -> None:
    res = run_ekf(x500, EkfConfig.for_imported_px4(), smooth=True)
    assert res.success, res.message
    assert "sonar" not in res.consistency and "flow" not in res.consistency
    roll, pitch, yaw = _rms_vs_px4(res.states, x500.topics["/state_estimate"])
    assert roll < 0.7 and pitch < 1.1, (roll, pitch)  # target 1 deg; measured 0.5 / 1.0
    assert yaw < 3.0, yaw  # 2 Hz magnetometer only (PX4 also fuses GNSS heading)
    assert np.sqrt(roll ** 2 + pitch ** 2) < 1.3


def test_forward_filter_agrees_with_px4_while_gnss_is_there(x500) -> None:
    res = run_ekf(x500, EkfConfig.for_imported_px4(), smooth=False)
    t_fix = x500.topics["/position"].index.to_numpy()
    gap = int(np.argmax(np.diff(t_fix)))
    assert np.diff(t_fix)[gap] > 30  # the outage of this log
    px4 = x500.topics["/state_estimate"]
    T, valid = truth_on_time_base(px4, res.states.t_s)
    t = res.states.t_s
    with_gnss = valid & (T[:, 2] > 1.0) & ((t < t_fix[gap]) | (t > t_fix[gap + 1]))
    e = (res.states.euler_rad - T[:, 6:9] + np.pi) % (2 * np.pi) - np.pi
    roll, pitch = np.degrees(np.sqrt(np.mean(e[with_gnss, :2] ** 2, axis=0)))
    assert roll < 0.6 and pitch < 0.9, (roll, pitch)  # measured 0.40 / 0.67
    # in the outage the filter knows it is lost: its roll sigma grows past 2 deg
    out = (t > t_fix[gap] + 20) & (t < t_fix[gap + 1])
    assert np.degrees(res.states.sigma[out, 6]).max() > 2.0
