"""The toolkit end to end on the real X500 flight: import, EKF replay against PX4's attitude,
identification of the roll, pitch and yaw channels with a held-out fit, and the report.

What the flight can and cannot show is in docs/ulog-import.md: no sonar and no flow, GNSS at
0.6 Hz and spoofed from t ~ 31 s (jumps of 1100 km from 45 s), magnetometer at 2 Hz, motor
commands at 10 Hz, torque setpoints at 50 Hz, closed-loop hover and mission flight with no
excitation manoeuvre.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from estimation import run_ekf
from flightlog import Flight, import_ulog, read_flight, write_flight
from flightlog.px4_frames import wrap_angle
from taqs.cli.main import main

X500 = (Path(__file__).resolve().parent.parent / "data" / "real" / "ulog"
        / "auterion_x500v2_fmuv6xrt_mission_failsafe_badmsgid.ulg")


@pytest.fixture(scope="module")
def x500_mcap(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("x500") / "x500.mcap"
    write_flight(import_ulog(X500), out)
    return out


@pytest.fixture(scope="module")
def x500_flight(x500_mcap: Path) -> Flight:
    return read_flight(x500_mcap)


def _attitude_error_deg(flight: Flight, t_max_s: float) -> np.ndarray:
    res = run_ekf(flight)
    assert res.success, res.message
    s = res.states
    st = flight.topics["/state_estimate"]
    t = st.index.to_numpy()
    sel = (t > 1.0) & (t < t_max_s)
    e = np.column_stack([np.interp(t[sel], s.t_s, np.unwrap(s.euler_rad[:, k]))
                         for k in range(3)])
    ref = st[["phi_rad", "theta_rad", "psi_rad"]].to_numpy()[sel]
    return np.degrees(wrap_angle(e - ref))


@pytest.mark.slow
def test_ekf_replay_matches_px4_attitude_while_gnss_is_good(x500_flight: Flight) -> None:
    # the toolkit's EKF (IMU + 2 Hz magnetometer + GNSS fixes as /position) against PX4's
    # EKF2 (vehicle_attitude), over the first 30 s (take-off, climb; GNSS not yet spoofed).
    # Measured: rms 0.3 / 0.6 / 3 deg (roll / pitch / yaw). Bounds: 1.5 deg on roll and
    # pitch (two independent filters on one IMU: a sign or axis error in the import gives
    # tens of degrees), 6 deg on yaw (a 2 Hz magnetometer versus PX4's GNSS-aided heading)
    err = _attitude_error_deg(x500_flight, 30.0)
    rms = np.sqrt(np.mean(err ** 2, axis=0))
    assert rms[0] < 1.5 and rms[1] < 1.5 and rms[2] < 6.0, rms


@pytest.mark.slow
def test_identification_and_report_run_on_the_real_flight(x500_mcap: Path,
                                                          tmp_path: Path) -> None:
    params = tmp_path / "params.json"
    assert main(["identify-params", str(x500_mcap), "--out", str(params), "-q"]) == 0
    doc = json.loads(params.read_text())
    identified = 0
    for name in ("b_phi", "b_theta", "b_psi"):
        p = doc["parameters"][name]
        assert p["unit"] == "rad/s^2/unit"  # normalised torque commands, as imported
        if p["value"] is None:  # too little excitation in this flight: said, not guessed
            assert p["status"] == "not_identified"
            continue
        identified += 1
        # the control effectiveness is positive: a torque command about +x/+y/+z of FLU
        # accelerates the rates about +x/+y/+z (a frame-sign error in /control or /imu
        # makes it negative); at least 3 standard errors from zero
        assert p["value"] > 3.0 * p["std"] > 0.0, (name, p)
    assert identified >= 1  # b_psi at least (measured: 12.7 +- 1.1)
    fit = doc["fit"]
    for ch in ("phi", "theta", "psi"):  # the held-out fit is reported for each channel
        assert any(ch in k for k in fit), fit.keys()
    report = tmp_path / "report.html"
    summary = tmp_path / "summary.json"
    # --no-replay: replay_open_loop fails on this flight when b_phi/b_theta are not
    # identified (replay.metrics.compare_trajectories on empty arrays, 2026-12-13): reported
    # to the lead; the identification and EKF sections are what this flight supports
    assert main(["report", str(x500_mcap), "--out", str(report), "--summary", str(summary),
                 "--params", str(params), "--what-if", "none", "--no-replay", "-q"]) == 0
    s = json.loads(summary.read_text())
    assert s["ekf"]["status"] == "ok"
    assert report.stat().st_size > 10_000
