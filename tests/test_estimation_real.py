"""The EKF on a real PX4 flight (Holybro X500, GNSS and magnetometer, no sonar, no flow).

Reference: PX4's own estimate (``vehicle_attitude``, imported as ``/state_estimate``) in
flight (more than 1 m above the start). Issue target: attitude within 1 deg RMS. Measured
(docs/estimation.md): smoothed roll 0.5, pitch 1.0 deg; the forward filter alone is 3 to 5 deg
off in roll (1 Hz GNSS fixes cannot hold the tilt between them). The asserted tolerances sit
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
