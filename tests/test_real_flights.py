"""Real PX4 flights told truthfully (issue 14): the report's figures against PX4's own record.

Flights: the two added for the issue (an octocopter with GNSS; a v1.9 quad whose PX4 never had a
local position) and the X500 mission. The references come from the raw ULog read here with
pyulog, not through the importer:

- duration: the ULog's span (header start to last message; the first message when the header
  says 0);
- airborne: PX4's land detector (``vehicle_land_detected.landed`` false);
- height: the barometer's rise (``vehicle_air_data``, ISA height, 1 s running median: raw
  samples spike by metres in rotor wash) above its first two seconds;
- attitude: ``vehicle_attitude`` (the report's EKF-against-onboard comparison).

Tolerances, from the issue's "Done when": duration 2 %, airborne 25 %, max height 40 % or
1.5 m, roll and pitch 1.5 deg RMS. Measured (this commit; docs/deviations.md): see the table
in each test's comment. The 9 Hz-IMU rangefinder log cannot be replayed (a 9 Hz IMU does not
carry the attitude): its run must be called diverged, never ok.

The paper's claims on the X500 and the octocopter go through ``pipeline.run_flight`` (one
module-scoped run each, the filter only): who flew (PX4), which claims are judged on the
recording, and the replay's verdict ("not run: model not identified" when no b is); the replay
path itself runs on the X500 with b given.
"""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from pyulog import ULog

from taqs import estimation
from taqs.estimation._events import baro_height_m
from taqs.flightlog import Flight
from taqs.flightlog import import_ulog
from taqs.report import build_report
from taqs.report import prepare_inputs
from taqs.cli.main import main

ULOG = Path(__file__).resolve().parent.parent / "data" / "real" / "ulog"
FSYRH = "fsyrh_cubeorange_octocoax12001_v1.14_log61_gps.ulg"
TOOPAZO = "toopazo_fmuv5_quad4060_v1.9dev_housefly_log149.ulg"
X500 = "auterion_x500v2_fmuv6xrt_mission_failsafe_badmsgid.ulg"
RANGEFINDER = "auterion_fmuv3_quad_uavcan_rangefinder.ulg"
FLOWN = (FSYRH, TOOPAZO, X500)


def _px4_reference(path: Path) -> dict[str, float]:
    with contextlib.redirect_stdout(io.StringIO()):
        u = ULog(str(path), message_name_filter_list=["vehicle_land_detected",
                                                     "vehicle_air_data"])
    first = min(int(d.data["timestamp"][0]) for d in u.data_list)
    start = u.start_timestamp if u.start_timestamp > 0 else first
    out = {"duration_s": (u.last_timestamp - start) / 1e6}
    ld = u.get_dataset("vehicle_land_detected").data
    t = np.append(ld["timestamp"].astype(np.int64), u.last_timestamp) / 1e6
    out["airborne_s"] = float(np.sum(np.diff(t)[~ld["landed"].astype(bool)]))
    ad = u.get_dataset("vehicle_air_data").data
    tb = ad["timestamp"].astype(np.int64) / 1e6
    h = baro_height_m(ad["baro_pressure_pa"].astype(float),
                      float(np.median(ad["baro_pressure_pa"][tb < tb[0] + 1.0])))
    med = pd.Series(h, index=pd.to_timedelta(tb, unit="s")).rolling("1s").median().to_numpy()
    out["baro_rise_m"] = float(med.max() - np.median(h[tb < tb[0] + 2.0]))
    return out


@pytest.fixture(scope="module")
def reports() -> dict[str, tuple[Flight, dict[str, Any], Any]]:
    out = {}
    for name in FLOWN + (RANGEFINDER,):
        flight = import_ulog(ULOG / name)
        inp = prepare_inputs(flight, identify=False, replay=False)
        out[name] = (flight, build_report(inp).summary, inp)
    return out


@pytest.mark.parametrize("name", FLOWN + (RANGEFINDER,))
def test_report_duration_is_the_ulogs(reports, name: str) -> None:
    # measured: 78.87 / 78.90 s, 43.32 / 43.34, 95.82 / 96.66, 43.94 / 43.97 (a stale stamp
    # made one flight 136.6 s instead of 92.5 before)
    ref = _px4_reference(ULOG / name)
    got = reports[name][1]["flight"]["duration_s"]
    assert abs(got / ref["duration_s"] - 1.0) < 0.02, (got, ref["duration_s"])


@pytest.mark.parametrize("name", FLOWN)
def test_airborne_time_and_max_height_follow_px4_and_the_barometer(reports, name: str) -> None:
    # measured: airborne 68.5 / 74.5 s (land detector), 11.6 / 13.5, 88.4 / 89.1; max height
    # 7.9 / 10.0 m (baro rise), 0.24 / 0.22, 19.3 / 19.4 -- PX4's own estimate said 7.0, NaN
    # ("0 s airborne", "max height -" before the per-axis validity) and 16
    ref = _px4_reference(ULOG / name)
    fl = reports[name][1]["flight"]
    assert abs(fl["airborne_s"] / ref["airborne_s"] - 1.0) < 0.25, (fl["airborne_s"], ref)
    dh = abs(fl["max_height_m"] - ref["baro_rise_m"])
    assert dh < max(0.4 * ref["baro_rise_m"], 1.5), (fl["max_height_m"], ref)
    assert fl["height_source"].startswith("the EKF's fused height")


@pytest.mark.parametrize("name", FLOWN)
def test_ekf_attitude_speed_and_height_are_bounded_and_ok(reports, name: str) -> None:
    # measured roll / pitch RMS against vehicle_attitude (deg): 0.70 / 0.68, 0.10 / 0.14 (the
    # quad PX4 never positioned: fused on raw GNSS and the barometer), 0.24 / 0.32
    _, summary, inp = reports[name]
    ch = summary["ekf"]["vs_onboard"]["channels"]
    assert ch["phi_deg"]["rms"] < 1.5 and ch["theta_deg"]["rms"] < 1.5, ch
    assert summary["ekf"]["health"]["verdict"] == "ok"
    est = inp.ekf.estimate
    speed = np.linalg.norm(est.velocity_m_s_W, axis=1)
    assert speed.max() < 15.0  # hover and slow mission flights: 7.8, 0.2 (hover), 5.3 m/s
    rise = _px4_reference(ULOG / name)["baro_rise_m"]
    z = est.position_m_W[:, 2]
    assert z.min() > -3.0 and z.max() < rise + 5.0  # no runaway (was -423 ... -686 m)


def test_rate_comparison_uses_px4s_rate_loop_signal(reports) -> None:
    # the EKF's rates low-passed at IMU_GYRO_CUTOFF before the comparison with
    # vehicle_angular_velocity (the raw gyro against PX4's filtered rates gave 11-16 deg/s)
    d = reports[FSYRH][1]["ekf"]["vs_onboard"]
    assert "IMU_GYRO_CUTOFF" in d["rates_note"] and "40 Hz" in d["rates_note"]
    flight = reports[FSYRH][0]
    est = reports[FSYRH][2].ekf.estimate
    from taqs.replay import Trajectory
    from taqs.report._sec_ekf import rate_loop_signal, state_comparison

    ref = Trajectory.from_frame(flight.topics["/state_estimate"], topic="/state_estimate")
    raw = state_comparison(est, ref).as_dict()["channels"]
    filt = state_comparison(rate_loop_signal(est, flight)[0], ref).as_dict()["channels"]
    for c in ("p_rad_s", "q_rad_s"):
        assert filt[c]["rms"] < raw[c]["rms"], (c, filt[c]["rms"], raw[c]["rms"])


def test_a_9hz_imu_log_is_never_called_ok(reports) -> None:
    # the rangefinder log's IMU is logged at 9 Hz: no attitude propagation can follow it (roll
    # 20-40 deg off PX4's); the verdict says so instead of a number called ok
    summary = reports[RANGEFINDER][1]
    assert summary["ekf"]["health"]["verdict"] == "diverged"
    assert summary["ekf"]["status"] == "partial"


def _without(flight: Flight, drop: tuple[str, ...]) -> Flight:
    topics = {k: v for k, v in flight.topics.items() if k not in drop}
    return Flight(topics=topics, t0_ns=flight.t0_ns, metadata=flight.metadata, findings=[],
                  types={k: flight.types[k] for k in topics}, encoding=None, source=None)


def _attitude_rms_deg(traj, se) -> list[float]:
    """Roll and pitch RMS (deg) of ``traj`` against PX4's vehicle_attitude (``se``)."""
    rms = []
    for col, j in (("phi_rad", 0), ("theta_rad", 1)):
        ok = np.isfinite(se[col].to_numpy())
        ref = np.interp(traj.t_s, se.index.to_numpy()[ok], se[col].to_numpy()[ok])
        e = np.degrees(np.angle(np.exp(1j * (traj.euler_rad[:, j] - ref))))
        rms.append(float(np.sqrt(np.mean(e ** 2))))
    return rms


@pytest.mark.parametrize("name", (TOOPAZO, FSYRH))
def test_removing_the_aiding_is_never_called_ok(reports, name: str) -> None:
    flight = reports[name][0]
    se = flight.topics["/state_estimate"]
    unaided = _without(flight, ("/gnss", "/position"))
    res = estimation.run_ekf(unaided)
    h = res.health
    assert h.verdict == "degraded", h.summary()
    assert {"horizontal position", "horizontal velocity"} <= h.unobservable
    span = next(d for d in h.degraded if "horizontal position" in d.states)
    assert span.t_end_s - span.t_start_s > 0.9 * flight.duration_s
    assert res.consistency["fake_position"].n_used > 100  # EKF2's fake position held
    v = np.linalg.norm(res.filtered.velocity_m_s_W, axis=1)
    assert v.max() < 15.0  # bounded: measured 1.2 (quad), 10.7 m/s (octocopter in wind)
    rms, rms_s = _attitude_rms_deg(res.filtered, se), _attitude_rms_deg(res.states, se)
    # the smoothed attitude (the toolkit's estimate, what the aided check above compares) is
    # within the 1.5 deg: measured 1.25 / 0.15 (quad), 0.59 / 0.85 deg (octocopter;
    # 0.68 / 1.80 before EKF2's accelerometer-bias inhibition under fake position)
    assert max(rms_s) < 1.5, rms_s
    if name == TOOPAZO:  # the hover keeps its attitude unaided: measured 1.26 / 0.15 deg
        assert max(rms) < 1.5, rms
    else:
        # the octocopter flown by hand at up to 8 m/s, filtered (causal, like PX4's): measured
        # 1.32 / 2.30 deg (1.39 / 2.57 before the bias inhibition, 1.54 / 3.95 before EKF2's
        # 0.5 m fake-position noise on the ground). The fake position holding a vehicle that
        # flies 35 m is absorbed as pitch until the smoother sees the whole flight
        # (docs/estimation.md, "No aiding"); 0.2 deg margin over the measured pitch
        assert rms[0] < 1.5 and rms[1] < 2.5, rms
    # and without the barometer the height is declared unobservable as well
    res2 = estimation.run_ekf(_without(flight, ("/gnss", "/position", "/baro")), smooth=False)
    assert res2.health.verdict != "ok" and "height" in res2.health.unobservable


def test_ekf_replay_strict_exits_8_when_not_ok(tmp_path: Path, capsys) -> None:
    src = str(ULOG / TOOPAZO)
    out = tmp_path / "est.mcap"
    assert main(["ekf-replay", src, "--out", str(out), "--no-smooth", "--strict"]) == 0
    from taqs.flightlog import read_flight

    md = read_flight(out).metadata["taqs.ekf"]
    assert md["health"] == "ok" and json.loads(md["health.json"])["verdict"] == "ok"
    assert "mag_declination_rad" in md  # W's heading is known for a PX4 import
    out2 = tmp_path / "unaided.mcap"
    code = main(["ekf-replay", src, "--out", str(out2), "--no-smooth", "--strict",
                 "--set", "gnss_aiding=false"])
    assert code == 8
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "degraded" in err[0] and "horizontal position" in err[0]
    assert read_flight(out2).metadata["taqs.ekf"]["health"] == "degraded"  # written anyway


def test_inspect_and_report_accept_a_ulog(tmp_path: Path, capsys) -> None:
    src = str(ULOG / TOOPAZO)
    assert main(["inspect", src, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert {"/imu", "/baro", "/gnss", "/state_estimate"} <= set(doc["topics"])
    html, summ = tmp_path / "r.html", tmp_path / "s.json"
    assert main(["report", src, "--out", str(html), "--summary", str(summ), "--no-identify",
                 "--no-replay", "-q"]) == 0
    s = json.loads(summ.read_text())
    assert s["ekf"]["health"]["verdict"] == "ok" and s["flight"]["ekf_health"] == "ok"
    assert "EKF ok" in html.read_text()


def test_boot_timed_logs_are_shown_as_time_since_boot(reports) -> None:
    # a log without UTC (no GNSS time, no boot_time_utc_us) was shown as "recorded 1970-01-01"
    from dataclasses import replace as _replace

    from taqs.report._sec_flight import log_summary

    flight, _, inp = reports[TOOPAZO]
    md = {k: dict(v) for k, v in flight.metadata.items()}
    md["taqs.flight"]["time_base"] = "boot (time since the flight computer booted)"
    boot = Flight(topics=flight.topics, t0_ns=16_721_753_000, metadata=md,
                  findings=[], types=flight.types, encoding=None, source=None)
    s = log_summary(_replace(inp, flight=boot))
    assert s["t0_utc"] is None and s["t0_since_boot_s"] == pytest.approx(16.721753)
    assert log_summary(inp)["t0_utc"].startswith("2020-12-14")  # GNSS time: UTC


#: the World Magnetic Model's declination (deg, east of true north) at the three sites and dates:
#: State College PA 2020-12, Shenzhen 2024-02, Chicago 2026-03
WMM_DECLINATION_DEG = {TOOPAZO: -11.3, FSYRH: -3.1, X500: -3.4}


@pytest.mark.parametrize("name", FLOWN)
def test_magnetic_declination_is_read_as_a_declination(reports, name: str) -> None:
    # the learned field direction is CCW from W's x (it was printed as a 102 deg
    # "declination"); with PX4's start heading it is the site's declination: measured -11.2,
    # -2.9, -4.0 deg; 1.5 deg covers the magnetometer's calibration and the site's anomaly
    import math

    from taqs.cli._cmd_ekf_replay import _declination

    flight, _, inp = reports[name]
    d = math.degrees(float(_declination(flight, inp.ekf.raw.declination_rad)
                           ["mag_declination_rad"]))
    assert abs(d - WMM_DECLINATION_DEG[name]) < 1.5, d


def test_no_accelerometer_warning_on_a_185hz_imu(tmp_path: Path, capsys) -> None:
    # the octocopter's IMU is logged at 185-200 Hz: identification used to warn "no
    # accelerometer, height and attitude" because the height was NaN (now kept per axis)
    main(["identify-params", str(ULOG / FSYRH), "--out", str(tmp_path / "p.json")])
    err = capsys.readouterr().err
    assert "no accelerometer" not in err and "height_not_identified" not in err


def test_fleet_table_carries_the_ekf_health(tmp_path: Path) -> None:
    import shutil

    src = tmp_path / "in"
    src.mkdir()
    shutil.copy(ULOG / TOOPAZO, src / TOOPAZO)
    out = tmp_path / "out"
    main(["batch", str(src), "--out", str(out), "--jobs", "1"])  # partial (no b): exit != 0
    table = pd.read_csv(out / "fleet.csv")
    assert table["ekf_health"].tolist() == ["ok"]


# ----------------------------------------------------------------- the replay on real flights

@pytest.fixture(scope="module")
def pipeline_runs() -> dict[str, Any]:
    """``pipeline.run_flight`` on the X500 and the octocopter (identification on; neither
    identifies a b_i: closed-loop hover and hand flying barely excite the attitude)."""
    from taqs.pipeline import run_flight

    return {n: run_flight(import_ulog(ULOG / n), what_if="none", smooth=False)
            for n in (X500, FSYRH)}


@pytest.mark.parametrize("name", (X500, FSYRH))
def test_real_flight_claims_say_who_flew_and_what_the_replay_used(pipeline_runs, name) -> None:
    run = pipeline_runs[name]
    c = run.claims.as_dict()
    assert c["status"] == "ok" and c["flown_by"] == "px4"
    # no b identified (normalised units, no nominal vehicle to stand in): the replay is not run
    # and says so, instead of a replay on a guessed model
    assert run.params is None and run.replay is None
    assert c["replay_verdict"].startswith("not run: model not identified")
    assert run.errors["replay"] == c["replay_verdict"]
    items = {i["id"]: i for i in c["items"]}
    for cid in ("hover_roll_pitch_robust", "hover_roll_pitch_pd"):  # the paper's controllers
        assert items[cid]["passed"] is None
    if name == X500:
        # PX4's mission as flown, judged against the paper's bands (p95, the EKF's filtered
        # trajectory against trajectory_setpoint): measured hover position 0.15 m (band 0.2:
        # pass), attitude tracking 2.4 deg (band 1: fail), square 0.60 m (fail), take-off and
        # landing height 0.29 m (band 0.04: fail); the bands are the paper's, the numbers
        # can move by the EKF's centimetres: each is asserted on its side of its band
        assert c["judged"] == 4 and c["passed"] == 1
        assert items["hover_position"]["passed"] is True
        # the mission holds still for 1.0 s after the 5 s settling (measured): a thin window,
        # shown with its duration
        assert items["hover_position"]["window_duration_s"] > 0.5
        assert "flown by PX4's controller" in items["hover_roll_pitch_robust"]["note"]
    else:
        # flown by hand in Altitude mode: no held position, a held height only in stretches
        # shorter than the 5 s settling: no window, and the note says why
        assert c["judged"] == 0
        note = items["hover_position"]["note"]
        assert "horizontal position setpoint over 0 %" in note, note


def test_replay_runs_on_a_real_flight_with_given_b(pipeline_runs) -> None:
    # the replay path of a PX4 flight once b is known (a PARAMS.json given): b from the
    # least-squares check of test_ulog_e2e (16.9 / 9.5 / 13.4 per normalised unit); the
    # claims then carry the replay's figures and say what the replay used
    import copy

    from taqs.pipeline import identify_flight, judge_claims, replay_on
    from taqs.sysid import load_params

    run = pipeline_runs[X500]
    ident = identify_flight(run.flight, run.state_source, run.estimation)
    doc = copy.deepcopy(dict(ident.document))
    for b, v in (("b_phi", 16.9), ("b_theta", 9.5), ("b_psi", 13.4)):
        doc["parameters"][b].update(value=v, std=0.1 * v, status="weak")
    suite = replay_on(run.flight, load_params(doc), run.trajectory, what_if="none",
                      monte_carlo=False)
    assert suite.closed_loop is not None and suite.normalised is not None
    cl = judge_claims(run.flight, run.trajectory, suite, replay_model="PARAMS.json given")
    items = {i["id"]: i for i in cl.as_dict()["items"]}
    assert cl.replay_verdict == "replayed"
    # the paper's controller on the X500's model and air, judged on the replay
    rp = items["hover_roll_pitch_robust"]
    assert rp["replay_measured"] is not None and np.isfinite(rp["replay_measured"])
    assert rp["replay_passed"] is not None


def test_rates_setpoint_is_imported_in_flu(reports) -> None:
    # vehicle_rates_setpoint -> /rates_setpoint (outside the profile: docs/deviations.md):
    # FRD -> FLU, so PX4's yaw-rate setpoint and our r_d have opposite signs
    with contextlib.redirect_stdout(io.StringIO()):
        u = ULog(str(ULOG / FSYRH), message_name_filter_list=["vehicle_rates_setpoint"])
    raw = u.get_dataset("vehicle_rates_setpoint").data
    rs = reports[FSYRH][0].topics["/rates_setpoint"]
    assert len(rs) == len(raw["timestamp"])
    np.testing.assert_allclose(rs["p_d_rad_s"].to_numpy(), raw["roll"], atol=1e-6)
    np.testing.assert_allclose(rs["q_d_rad_s"].to_numpy(), -raw["pitch"], atol=1e-6)
    np.testing.assert_allclose(rs["r_d_rad_s"].to_numpy(), -raw["yaw"], atol=1e-6)


def test_attitude_claims_not_judged_where_the_attitude_loop_was_open(pipeline_runs) -> None:
    # a PX4 flight on rate setpoints alone (Acro): no attitude setpoint, so the attitude
    # claims would be measured against zero; made from the X500 by erasing its attitude
    # setpoints
    from taqs.pipeline import judge_claims

    run = pipeline_runs[X500]
    ctl = run.flight.topics["/control"].copy()
    ctl[["phi_d_rad", "theta_d_rad", "psi_d_rad"]] = np.nan
    acro = Flight(topics={**run.flight.topics, "/control": ctl}, t0_ns=run.flight.t0_ns,
                  metadata=run.flight.metadata, findings=[], types=run.flight.types,
                  encoding=None, source=None)
    items = {i["id"]: i for i in judge_claims(acro, run.trajectory).as_dict()["items"]}
    a = items["hover_attitude_tracking"]
    assert a["applicable"] and a["passed"] is None and "rate setpoints alone" in a["note"]
    assert items["hover_position"]["passed"] is True  # the position claim is unaffected
