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
import pandas as pd
import pytest

from taqs.estimation import run_ekf
from taqs.flightlog import Flight, import_ulog, read_flight, write_flight
from taqs.flightlog._px4_frames import wrap_angle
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


def _attitude_error_deg(est: pd.DataFrame, onboard: pd.DataFrame,
                        t_max_s: float) -> np.ndarray:
    """EKF attitude minus PX4's, at PX4's stamps in (1 s, t_max_s), degrees."""
    t = onboard.index.to_numpy()
    sel = (t > 1.0) & (t < t_max_s)
    te = est.index.to_numpy()
    e = np.column_stack([np.interp(t[sel], te, np.unwrap(est[c].to_numpy()))
                         for c in ("phi_rad", "theta_rad", "psi_rad")])
    ref = onboard[["phi_rad", "theta_rad", "psi_rad"]].to_numpy()[sel]
    return np.degrees(wrap_angle(e - ref))


# the toolkit's EKF (IMU + 2 Hz magnetometer + GNSS fixes as /position) against PX4's EKF2
# (vehicle_attitude), over the first 30 s (take-off, climb; GNSS not yet spoofed). Measured:
# rms 0.41 / 0.23 / 2.75 deg (roll / pitch / yaw; the yaw mostly PX4's own 8.9 deg heading
# reset at take-off, docs/estimation.md). Bounds: 1 deg on roll and pitch (the target;
# two independent filters on one IMU: a sign or axis error in the import gives tens of
# degrees), 4 deg on yaw (a 2 Hz magnetometer against PX4's reset and GNSS-aided heading)
RMS_BOUND_DEG = (1.0, 1.0, 4.0)


@pytest.mark.slow
def test_ekf_replay_matches_px4_attitude_while_gnss_is_good(x500_flight: Flight) -> None:
    res = run_ekf(x500_flight)
    assert res.success, res.message
    err = _attitude_error_deg(res.states.to_frame(), x500_flight.topics["/state_estimate"], 30.0)
    rms = np.sqrt(np.mean(err ** 2, axis=0))
    assert np.all(rms < RMS_BOUND_DEG), rms


@pytest.mark.slow
def test_ekf_replay_command_on_the_ulog_itself(x500_flight: Flight, tmp_path: Path) -> None:
    """``taqs ekf-replay X500.ulg``: the command imports the ULog through import_ulog."""
    out = tmp_path / "est.mcap"
    assert main(["ekf-replay", str(X500), "--out", str(out)]) == 0
    ekf = read_flight(out)
    est = ekf.require("/state_estimate")
    # each file's t_s = 0 is its own first stamp (here the first IMU sample; in the imported
    # flight the first GNSS fix, 0.72 s earlier): compare on the absolute time
    est.index = est.index + (ekf.t0_ns - x500_flight.t0_ns) / 1e9
    err = _attitude_error_deg(est, x500_flight.topics["/state_estimate"], 30.0)
    assert np.all(np.sqrt(np.mean(err ** 2, axis=0)) < RMS_BOUND_DEG)


@pytest.mark.slow
def test_identification_and_report_run_on_the_real_flight(x500_mcap: Path,
                                                          tmp_path: Path) -> None:
    params = tmp_path / "params.json"
    # issue 12: this GPS mission has no excitation and its lagged-command fit leaves about
    # 0.7-0.8 rad/s^2 of coloured torque unexplained (wind): lagged commands are no valid
    # instruments, the setpoints too weak for a number -- no b, the honest exit 6, nothing
    # written (before: weak b's with held-out VAF -47 to -68 %)
    assert main(["identify-params", str(x500_mcap), "--out", str(params), "-q"]) == 6
    assert not params.exists()
    # the former numbers, on the lagged commands (at best weak, said so): still the check
    # that /control and /imu share the frame signs
    assert main(["identify-params", str(x500_mcap), "--out", str(params), "-q",
                 "--instruments", "lagged"]) == 0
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
    # the replay runs in rotor-command units (replay.normalised, docs/deviations.md)
    assert main(["report", str(x500_mcap), "--out", str(report), "--summary", str(summary),
                 "--params", str(params), "--what-if", "none", "-q"]) == 0
    s = json.loads(summary.read_text())
    assert s["ekf"]["status"] == "ok"
    rep = s["replay"]
    if any(doc["parameters"][n]["value"] is None for n in ("b_phi", "b_theta", "b_psi")):
        # a b_i not identified: the replay says so rather than borrowing a nominal value
        assert rep["status"] == "missing" and "not identified" in rep["reason"]
    else:
        assert rep["status"] == "ok"
        assert rep["normalised"]["u_scale"] == pytest.approx([2.0, 2.0, 4.0, 4.0], rel=1e-9)
        ol = rep["open_loop"]
        assert ol["success"] and ol["windows"] > 50
        # the model check over 1 s windows: the yaw rate is predicted better than its mean
        # (measured VAF 27 %); roll and pitch are not (VAF -185 / -198 %: the wind and the
        # unmodelled torques, about 1 rad/s^2 RMS, integrate over 1 s) -- so the bar is yaw's
        assert ol["vaf_percent"]["r_deg_s"] > 0.0, ol["vaf_percent"]
        cl = rep["closed_loop"]
        # the paper's controller flies the whole mission on the recorded references without
        # losing the vehicle; PX4 flew it, so the horizontal distance to the recording is
        # the two controllers' difference: measured RMS 0.68 / 0.49 m, bound 2 m
        assert cl["success"], cl["message"]
        assert cl["comparison"]["t_end_s"] - cl["comparison"]["t_start_s"] > 85.0
        for c in ("x_m", "y_m"):
            assert cl["comparison"]["channels"][c]["rms"] < 2.0, cl["comparison"]["channels"][c]
    assert report.stat().st_size > 10_000
