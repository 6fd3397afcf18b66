"""ULog import on the real logs of data/real/ulog and on corrupt variants made here."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from pyulog import ULog

from taqs.flightlog import Flight, read_flight, write_flight
from taqs.flightlog import profile_columns
from taqs.flightlog import registered_type
from taqs.flightlog._px4_frames import px4_to_taqs
from taqs.rotation import quaternion_from_euler_zyx
from taqs.flightlog._ulog import EXIT_NOT_MULTICOPTER, NotMulticopterError, import_ulog
from taqs.errors import LogUnusableError

ULOG_DIR = Path(__file__).resolve().parent.parent / "data" / "real" / "ulog"
X500 = ULOG_DIR / "auterion_x500v2_fmuv6xrt_mission_failsafe_badmsgid.ulg"
RANGEFINDER = ULOG_DIR / "auterion_fmuv3_quad_uavcan_rangefinder.ulg"
APPENDED = ULOG_DIR / "pyulog_sample_appended_multiple_fmuv4pro.ulg"
OLD_2016 = ULOG_DIR / "pyulog_sample_auavx21_bench_first600k.ulg"
FIXED_WING = ULOG_DIR / "auterion_bad_format_not_utf8_fixedwing.ulg"

#: what each real log must do without --force: "import" or "refuse" (not a multicopter)
EXPECTED = {
    "auterion_x500v2_fmuv6xrt_mission_failsafe_badmsgid.ulg": "import",
    "auterion_fmuv3_quad_uavcan_rangefinder.ulg": "import",
    "pyulog_sample_appended_multiple_fmuv4pro.ulg": "import",
    "pyulog_sample_auavx21_bench_first600k.ulg": "import",
    "auterion_bad_actuator_armed_size_cuav7nano_bench.ulg": "refuse",  # MAV_TYPE 0, bench
    "auterion_bad_format_not_utf8_fixedwing.ulg": "refuse",            # MAV_TYPE 1
    "pyulog_sample_log_small_cubeorange_vtol.ulg": "refuse",           # MAV_TYPE 22
    "fsyrh_cubeorange_octocoax12001_v1.14_log61_gps.ulg": "import",
    "toopazo_fmuv5_quad4060_v1.9dev_housefly_log149.ulg": "import",
}


@pytest.fixture(scope="module")
def x500() -> Flight:
    return import_ulog(X500)


def test_every_bundled_ulog_is_listed() -> None:
    assert sorted(p.name for p in ULOG_DIR.glob("*.ulg")) == sorted(EXPECTED)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_every_ulog_imports_or_is_refused_cleanly(name: str) -> None:
    path = ULOG_DIR / name
    if EXPECTED[name] == "refuse":
        with pytest.raises(NotMulticopterError) as ei:
            import_ulog(path)
        msg = str(ei.value)
        assert "\n" not in msg and name in msg and "not a multicopter" in msg and "MAV_TYPE" in msg
        assert ei.value.exit_code == EXIT_NOT_MULTICOPTER
        flight = import_ulog(path, force=True)
        assert flight.findings_for(code="ulog_not_multicopter")
    else:
        flight = import_ulog(path)
    assert len(flight.require("/imu")) > 100
    for topic, df in flight.topics.items():
        # /rates_setpoint is outside the profile (docs/deviations.md): its registered type's
        cols = profile_columns(topic) if topic != "/rates_setpoint" else \
            registered_type(flight.types[topic]).column_names
        assert list(df.columns) == cols
        assert df.index.name == "t_s" and df.index.dtype == np.float64
        assert bool(np.all(np.diff(df.index.to_numpy()) >= 0)), topic
    # t = 0 is the log's start (the ULog header's; the first stamp when the header has 0):
    # every kept stamp is at or after it, and the first topics begin within 5 s of it (the
    # rangefinder log's header starts 4.3 s before its first sensor message)
    first = min(float(df.index[0]) for df in flight.topics.values())
    assert 0.0 <= first < 5.0
    span = max(float(df.index[-1]) for df in flight.topics.values())
    assert span <= float(flight.metadata["taqs.flight"]["log_duration_s"]) + 1.0
    assert flight.metadata["taqs.vehicle"]["control_units"] == "normalised"
    for f in flight.findings:
        assert "\n" not in f.message


def test_x500_contents(x500: Flight) -> None:
    assert set(x500.topics) == {"/imu", "/mag", "/position", "/control", "/setpoint",
                                "/state_estimate", "/baro", "/gnss", "/rates_setpoint"}
    codes = {f.code for f in x500.findings}
    assert {"ulog_parser_warning", "ulog_corrupt"} <= codes  # the unregistered msg_id 32812
    fl = x500.metadata["taqs.flight"]
    assert fl["px4_version"].startswith("v1.17.0") and fl["time_base"].startswith("utc")
    # the fleet groups flights by vehicle_id: the flight computer's hardware id (sys_uuid)
    assert x500.metadata["taqs.vehicle"]["vehicle_id"] == \
        "px4-PX4_FMU_V6XRT-000900000000000000008292b37f290f080e"
    assert 90.0 < float(fl["armed_s"]) < 100.0  # the README's "about 94 s armed"
    # t0 is UTC (2026-03-20, boot_time_utc_us + first stamp), not seconds since boot
    assert pd.Timestamp(x500.t0_ns, unit="ns").year == 2026


def test_rates_setpoint_survives_an_mcap_round_trip(x500: Flight, tmp_path: Path) -> None:
    """An imported flight saved as MCAP reads back its /rates_setpoint with the default types
    (RatesSetpoint is one of the toolkit's own types, not a registration a caller must repeat)."""
    out = tmp_path / "x500.mcap"
    write_flight(x500, out)
    back = read_flight(out)
    assert "/rates_setpoint" in back.topics
    a, b = x500.topics["/rates_setpoint"], back.topics["/rates_setpoint"]
    assert list(b.columns) == list(a.columns) and len(b) == len(a)
    # float64 through CDR: bit-equal values (NaN where PX4 logged no thrust)
    np.testing.assert_array_equal(a.to_numpy(), b.to_numpy())


def test_x500_imu_at_rest_reads_plus_g_in_flu(x500: Flight) -> None:
    imu = x500.topics["/imu"]
    rest = imu.loc[:1.0]  # the first second, on the ground before arming
    acc = rest[["accel_x_m_s2", "accel_y_m_s2", "accel_z_m_s2"]].mean().to_numpy()
    gyro = rest[["gyro_x_rad_s", "gyro_y_rad_s", "gyro_z_rad_s"]].abs().mean().to_numpy()
    # |a| within 0.1 m/s^2 of g (calibration and a slightly tilted ground), +z up in FLU;
    # the tilt (phi ~ 0.024 rad) puts ~0.25 m/s^2 on y
    assert abs(np.linalg.norm(acc) - 9.81) < 0.1 and acc[2] > 9.7
    assert np.all(gyro < 0.02)  # at rest: noise of a few mrad/s
    # the attitude estimate agrees with the accelerometer's tilt (specific force = R^T (0,0,g)):
    st = x500.topics["/state_estimate"].loc[:1.0]
    phi, theta = st["phi_rad"].mean(), st["theta_rad"].mean()
    g_b = 9.81 * np.array([-np.sin(theta), np.cos(theta) * np.sin(phi),
                           np.cos(theta) * np.cos(phi)])
    assert np.allclose(acc, g_b, atol=0.1)  # 0.1 m/s^2 ~ 0.6 deg of tilt


def test_x500_world_frame_at_start(x500: Flight) -> None:
    st = x500.topics["/state_estimate"]
    first = st.dropna(subset=["x_m"]).iloc[0]
    # W's origin is under the vehicle at the start and its x axis along the initial heading;
    # the row is interpolated at an attitude stamp a few ms from the origin sample, with the
    # vehicle on the ground (|v| < 0.05 m/s): within 1 mm
    assert abs(first["x_m"]) < 1e-3 and abs(first["y_m"]) < 1e-3 and abs(first["z_m"]) < 1e-3
    assert abs(st["psi_rad"].iloc[0]) < 0.02
    # the flight climbs: the mission went to ~16 m above the start (z up)
    assert st["z_m"].max() > 10.0


def test_x500_attitude_round_trips_to_the_px4_rotation(x500: Flight) -> None:
    raw = ULog(str(X500), message_name_filter_list=["vehicle_attitude"])
    va = raw.get_dataset("vehicle_attitude").data
    q_px4 = np.column_stack([va[f"q[{i}]"] for i in range(4)]).astype(np.float64)
    st = x500.topics["/state_estimate"]
    assert len(st) == len(q_px4)
    yaw0 = float(x500.metadata["taqs.flight"]["px4_yaw0_rad"])
    eul = st[["phi_rad", "theta_rad", "psi_rad"]].to_numpy()
    back = quaternion_from_euler_zyx(px4_to_taqs("euler", eul, yaw0_rad=yaw0, inverse=True))
    order = np.argsort(va["timestamp_sample"], kind="stable")
    dot = np.abs(np.sum(back * (q_px4[order] / np.linalg.norm(q_px4[order], axis=1,
                                                               keepdims=True)), axis=1))
    # float32 quaternions: the rotation matches to ~1e-7 rad; 1e-9 on 1 - |<q, q'>| is ~4e-5 rad
    assert np.all(1.0 - dot < 1e-9)
    # and the rates are there: PX4's vehicle_angular_velocity, FRD -> FLU
    assert st["p_rad_s"].notna().mean() > 0.99


def test_x500_control_is_normalised_and_signed_in_flu(x500: Flight) -> None:
    c = x500.topics["/control"]
    armed = c[c["armed"]]
    assert armed["u4_n"].between(0.0, 1.0).all()
    assert 0.4 < armed["u4_n"].median() < 0.65  # hover thrust ~0.53 (hover_thrust_estimate)
    for i in range(1, 4):
        assert armed[f"u{i}_n"].abs().max() <= 1.0
    # thrusts (0..1 motor commands) follow the torque commands with the X500's geometry:
    # rotor 1 is front right (FLU y < 0): a positive roll torque (u1, about +x) lowers it
    ok = armed[["thrust1_n", "u1_n", "u2_n", "u3_n", "u4_n"]].dropna()
    coef = np.linalg.lstsq(ok[["u1_n", "u2_n", "u3_n", "u4_n"]].to_numpy(),
                           ok["thrust1_n"].to_numpy(), rcond=None)[0]
    assert coef[0] < -0.2 and coef[1] < -0.2 and coef[2] < -0.2 and coef[3] > 0.8


def test_import_write_read_is_the_same_flight(x500: Flight, tmp_path: Path) -> None:
    for enc in ("ros2", "json"):
        out = tmp_path / f"x500_{enc}.mcap"
        write_flight(x500, out, encoding=enc)
        back = read_flight(out)
        assert back.equals(x500), enc  # values bit for bit, index, dtypes, metadata, types


def test_x500_gnss_position_drops_the_spoofed_fixes(x500: Flight) -> None:
    """From t ~ 45 s the receiver reports fixes 1100 km away (a GPS spoofing test): the
    importer keeps the fixes that a multicopter can reach, and they agree with PX4's estimate."""
    jump = x500.findings_for(code="ulog_gnss_jump")
    assert len(jump) == 1 and jump[0].t_start_s is not None and 40.0 < jump[0].t_start_s < 50.0
    pos = x500.require("/position")
    st = x500.topics["/state_estimate"].dropna(subset=["x_m"])
    before = pos.loc[:30.0]  # from ~31 s the fixes already drift away from PX4's estimate
    px4 = np.column_stack([np.interp(before.index, st.index, st[c]) for c in ("x_m", "y_m")])
    # GNSS vs PX4's fused estimate before the spoofing: within 1 m (GNSS eph ~0.4 m; the
    # origin is PX4's first local position, which sits ~0.3 m from the first fix)
    assert np.abs(before[["x_m", "y_m"]].to_numpy() - px4).max() < 1.0
    assert pos["x_m"].abs().max() < 100.0  # nothing of the 1100 km jump is left


def test_rangefinder_log(tmp_path: Path) -> None:
    fl = import_ulog(RANGEFINDER)
    sonar = fl.require("/sonar")
    assert len(sonar) == 361
    inside = sonar["range_m"].between(sonar["min_range_m"], sonar["max_range_m"])
    assert inside.mean() > 0.9 and sonar["range_m"].max() < 13.0  # README: 0.44-12.7 m
    assert fl.findings_for(code="ulog_range_not_sonar")  # it is a laser
    assert fl.findings_for(code="ulog_starts_airborne")
    # three actuator_outputs instances: 0 all zero, 2 constant aux PWM; 1 the UAVCAN motors
    assert "actuator_outputs[1] (UAVCAN raw)" in fl.metadata["taqs.flight"]["px4_source_control"]
    assert fl.findings_for(code="ulog_rate_low", topic="/imu")  # sensor_combined at 8.6 Hz
    assert "rotor_count" not in fl.metadata["taqs.vehicle"]  # v1.9: no CA_ROTOR parameters


def test_2016_field_names() -> None:
    fl = import_ulog(OLD_2016)
    # 2016 layout: the magnetometer rides in sensor_combined; controls in actuator_controls_0
    assert fl.metadata["taqs.flight"]["px4_source_mag"] == "sensor_combined.magnetometer_ga"
    assert fl.metadata["taqs.flight"]["px4_source_control"].startswith("actuator_controls_0")
    mag = fl.require("/mag")
    norm = np.linalg.norm(mag.to_numpy(), axis=1)
    assert np.all((norm > 20e-6) & (norm < 70e-6))  # the Earth's field: 25 to 65 uT
    # the bench vehicle is moved by hand: rates from the old vehicle_attitude.rollspeed...
    assert fl.topics["/state_estimate"]["p_rad_s"].notna().all()
    drop = fl.findings_for(code="ulog_dropout")
    assert len(drop) == 3 and all(f.t_start_s is not None and f.t_start_s >= 0 for f in drop)


def test_appended_data() -> None:
    fl = import_ulog(APPENDED)
    assert fl.findings_for(code="ulog_appended_data")
    # the appended part is read: the file's 2373 sensor_combined messages all arrive
    assert len(fl.topics["/imu"]) == 2373


def test_out_of_order_stamps_are_sorted_with_a_finding() -> None:
    fl = import_ulog(FIXED_WING, force=True)
    ooo = fl.findings_for(code="ulog_out_of_order", topic="/imu")
    assert ooo and "2 backward time steps" in ooo[0].message
    assert bool(np.all(np.diff(fl.topics["/imu"].index.to_numpy()) >= 0))
    assert fl.findings_for(code="ulog_corrupt")  # a format definition that is not UTF-8


@pytest.mark.parametrize("make,needle", [
    (lambda good: b"", "empty file"),
    (lambda good: b"this is not a ulog at all" * 10, "bad magic"),
    (lambda good: good[:10], "pyulog cannot parse it"),
    (lambda good: good[:16], "holds no data messages"),  # the header alone
])
def test_unusable_files_fail_with_one_line(tmp_path: Path, make, needle: str) -> None:
    bad = tmp_path / "bad.ulg"
    bad.write_bytes(make(APPENDED.read_bytes()))
    with pytest.raises(LogUnusableError) as ei:
        import_ulog(bad)
    assert needle in str(ei.value) and "\n" not in str(ei.value) and str(bad) in str(ei.value)
    assert ei.value.exit_code == 2


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(LogUnusableError, match="no such file"):
        import_ulog(tmp_path / "nope.ulg")


def test_truncated_mid_message_imports() -> None:
    """A log cut inside a message (power loss): every complete message is imported."""
    fl = import_ulog(OLD_2016)  # the first 600000 bytes of pyulog's sample.ulg
    assert len(fl.topics["/imu"]) > 2000


def test_flipped_bytes_import_with_findings(tmp_path: Path) -> None:
    """Bytes flipped in the data section (no CRC in ULog): pyulog resyncs, we report it."""
    b = bytearray(APPENDED.read_bytes())
    rng = np.random.default_rng(0)
    for p in rng.integers(len(b) // 3, len(b), 200):
        b[p] ^= 0xFF
    bad = tmp_path / "flipped.ulg"
    bad.write_bytes(bytes(b))
    fl = import_ulog(bad)
    codes = {f.code for f in fl.findings}
    assert {"ulog_corrupt", "ulog_parser_warning", "ulog_bad_stamp"} <= codes
    imu = fl.require("/imu")
    # the corrupt stamp is dropped: the IMU keeps its real rate (~247 Hz) over a sane span
    assert imu.index[-1] - imu.index[0] < 15.0
    assert bool(np.all(np.diff(imu.index.to_numpy()) >= 0))


def test_x500_geometry_drives_the_allocation(x500: Flight) -> None:
    """The X500's CA_ROTOR* layout, read by controller.RotorGeometry, allocates as PX4 did."""
    from taqs.controller import RotorGeometry

    geo = RotorGeometry.from_metadata(x500.metadata)
    assert geo.frame == "x" and geo.n_rotors == 4
    P = geo.mixing_matrix  # rotor thrusts per unit u1..u4
    # rotor 1 = PX4 motor 0, front right (FLU x > 0, y < 0), CCW propeller (spin -1): a
    # positive u1 (roll about +x: left side up) lowers it, a positive u2 (about +y: nose down)
    # lowers it, a positive u3 (yaw about +z) lowers it, u4 raises it
    assert P[0, 0] < 0 and P[0, 1] < 0 and P[0, 2] < 0 and P[0, 3] > 0
    # rotor 2 = motor 1, rear left, CCW: roll and pitch raise it, yaw lowers it
    assert P[1, 0] > 0 and P[1, 1] > 0 and P[1, 2] < 0
    c = x500.topics["/control"]
    a = c[c["armed"] & (c["u4_n"] > 0.3)]
    a = a[["thrust1_n", "thrust2_n", "thrust3_n", "thrust4_n",
           "u1_n", "u2_n", "u3_n", "u4_n"]].dropna()
    T, U = a.iloc[:, :4].to_numpy(), a.iloc[:, 4:].to_numpy()
    # PX4's allocation, fitted from the log (motor commands on torque/thrust setpoints), has
    # the geometry's sign for every rotor and axis
    A = np.linalg.lstsq(U, T, rcond=None)[0].T
    assert np.array_equal(np.sign(A[:, :3]), np.sign(P[:, :3]))
    # and u = M f from the logged motor commands follows the logged u1..u4 (positively; the
    # motor commands are 10 Hz held values, the setpoints 50 Hz, so roll, the smallest
    # input, correlates least: 0.46 measured)
    u_geo = geo.u_from_thrust(T)
    r = [np.corrcoef(u_geo[:, k], U[:, k])[0, 1] for k in range(4)]
    assert r[0] > 0.3 and min(r[1:]) > 0.8


@pytest.mark.parametrize("name", ["auterion_bad_actuator_armed_size_cuav7nano_bench.ulg",
                                  "auterion_bad_format_not_utf8_fixedwing.ulg"])
def test_corrupt_files_import_with_a_finding_when_forced(name: str) -> None:
    fl = import_ulog(ULOG_DIR / name, force=True)
    assert fl.findings_for(code="ulog_corrupt") and len(fl.require("/imu")) > 1000


def test_directory_and_progress(tmp_path: Path) -> None:
    with pytest.raises(LogUnusableError, match="not a regular file"):
        import_ulog(tmp_path)
    calls: list[tuple[int, int]] = []
    import_ulog(APPENDED, progress=lambda d, t: calls.append((d, t)))
    assert calls[-1][0] == calls[-1][1] and [d for d, _ in calls] == list(range(1, len(calls) + 1))


def test_x500_torque_commands_accelerate_the_body_rates_the_same_way(x500: Flight) -> None:
    """Independent of sysid: on the real flight, the angular acceleration about each FLU axis
    (gyro, low-passed at 10 Hz) rises with the torque command about that axis, 40 ms later
    (motor response). A sign error between /imu and /control makes a gain negative.
    Measured: gains 16.9 / 9.5 / 13.4 rad/s^2 per unit, held-out VAF 15 / 11 / 7 %."""
    from scipy.signal import butter, filtfilt

    imu, c = x500.topics["/imu"], x500.topics["/control"]
    armed = c.index[c["armed"].to_numpy()]
    t = np.arange(armed[0] + 2.0, armed[-1] - 2.0, 0.005)
    b, a = butter(2, 10.0 / 100.0)
    n = t.size
    for axis, u in (("x", "u1_n"), ("y", "u2_n"), ("z", "u3_n")):
        w = filtfilt(b, a, np.interp(t, imu.index, imu[f"gyro_{axis}_rad_s"]))
        dw = np.gradient(w, t)
        uf = filtfilt(b, a, np.interp(t - 0.04, c.index, c[u]))
        X = np.column_stack([uf, np.ones(n)])
        k = int(0.75 * n)
        coef = np.linalg.lstsq(X[:k], dw[:k], rcond=None)[0]
        r = dw[k:] - X[k:] @ coef
        vaf = 1.0 - r.var() / dw[k:].var()
        # a positive gain of the expected order (5 to 40) that also predicts held-out data
        assert 5.0 < coef[0] < 40.0 and vaf > 0.03, (axis, coef, vaf)


# ---------------------------------------------------------------- issue 14: real flights

TOOPAZO = ULOG_DIR / "toopazo_fmuv5_quad4060_v1.9dev_housefly_log149.ulg"
FSYRH = ULOG_DIR / "fsyrh_cubeorange_octocoax12001_v1.14_log61_gps.ulg"


@pytest.fixture(scope="module")
def toopazo() -> Flight:
    return import_ulog(TOOPAZO)


def test_height_kept_when_the_horizontal_estimate_is_invalid(toopazo: Flight) -> None:
    # PX4 v1.9 never had a horizontal position here (xy_valid, v_xy_valid false throughout)
    # but z_valid is set: z is kept (it was NaN in every row), x, y and vx, vy are NaN
    st = toopazo.topics["/state_estimate"]
    assert st["x_m"].isna().all() and st["y_m"].isna().all()
    assert st["vx_m_s"].isna().all() and st["vy_m_s"].isna().all()
    assert st["z_m"].notna().mean() > 0.99
    codes = [f.message for f in toopazo.findings if f.code == "ulog_estimate_invalid"]
    assert any("xy_valid" in m for m in codes) and any("v_xy_valid" in m for m in codes)


def test_px4_frames_keep_nan_on_its_own_axes() -> None:
    v = np.array([[np.nan, np.nan, -2.0], [1.0, 2.0, np.nan]])
    p = px4_to_taqs("position", v, yaw0_rad=0.7, origin_ned_m=(0.0, 0.0, -1.0))
    assert np.isnan(p[0, :2]).all() and p[0, 2] == pytest.approx(1.0)
    assert np.isfinite(p[1, :2]).all() and np.isnan(p[1, 2])
    w = px4_to_taqs("world", v, yaw0_rad=0.7)
    assert np.isnan(w[0, :2]).all() and w[0, 2] == pytest.approx(2.0)


def test_gnss_and_baro_kept_without_a_px4_reference(toopazo: Flight) -> None:
    # ref_lat = 0 throughout: no /position, but every fix of vehicle_gps_position is in /gnss
    assert "/position" not in toopazo.topics
    g = toopazo.topics["/gnss"]
    assert len(g) >= 200 and (g["status"] >= 0).all()
    assert g["latitude_deg"].between(40.8, 40.9).all()  # the README's site, 3D fixes
    assert toopazo.findings_for(code="ulog_gnss_without_reference")
    b = toopazo.topics["/baro"]
    assert len(b) > 2000 and b["pressure_pa"].between(90_000, 105_000).all()
    assert toopazo.types["/gnss"] == "sensor_msgs/msg/NavSatFix"
    assert toopazo.types["/baro"] == "sensor_msgs/msg/FluidPressure"


def test_profile_1_1_topics_round_trip_through_mcap(toopazo: Flight, tmp_path: Path) -> None:
    for enc in ("ros2", "json"):
        out = tmp_path / f"t_{enc}.mcap"
        write_flight(toopazo, out, encoding=enc)
        back = read_flight(out)
        for topic in ("/gnss", "/baro"):
            a, b = toopazo.topics[topic], back.topics[topic]
            np.testing.assert_allclose(b.to_numpy(float), a.to_numpy(float), rtol=0,
                                       atol=1e-9, equal_nan=True)


def test_t0_is_the_log_start_and_stale_messages_are_dropped() -> None:
    # a trajectory_setpoint stamped 44 s before the log's start (as on one of the issue's
    # flights) is dropped with a warning; t = 0 stays the start; an in-span table is untouched
    from taqs.flightlog import _ulog_topics as conv
    from taqs.flightlog._ulog import _drop_outside_span

    start, end = 100_000_000_000, 192_500_000_000
    stale = conv.Table(np.array([start - 44_000_000_000, start + 5, start + 10], np.int64),
                       {"x_m": np.array([1.0, 2.0, 3.0])}, "trajectory_setpoint")
    late = conv.Table(np.array([start + 1, end + 5_000_000_000], np.int64),
                      {"x_m": np.array([1.0, 2.0])}, "vehicle_gps_position")
    fine = conv.Table(np.array([start + 1, end], np.int64), {"x_m": np.array([1.0, 2.0])},
                      "sensor_combined")
    notes = conv.Notes()
    out = _drop_outside_span({"/setpoint": stale, "/gnss": late, "/imu": fine}, start, end,
                             notes)
    assert out["/setpoint"].stamp_ns.tolist() == [start + 5, start + 10]
    assert out["/setpoint"].columns["x_m"].tolist() == [2.0, 3.0]
    assert out["/gnss"].stamp_ns.tolist() == [start + 1]
    assert out["/imu"] is fine
    msgs = [(sev, code, msg) for sev, code, _, msg, _, _ in notes.items]
    assert len(msgs) == 2 and all(s == "warning" and c == "ulog_stamp_outside_log"
                                  for s, c, _ in msgs)
    assert "44 s early" in msgs[0][2]


def test_real_flight_t0_and_duration_are_the_ulogs(toopazo: Flight) -> None:
    # toopazo's first GNSS message is stamped 0.2 s before the header's start: dropped with an
    # info finding, t = 0 is the start, the flight spans the ULog's 43.34 s
    raw = ULog(str(TOOPAZO), message_name_filter_list=["sensor_combined"])
    f = toopazo.findings_for(code="ulog_stamp_outside_log")
    assert len(f) == 1 and f[0].severity == "info" and f[0].topic == "/gnss"
    dur = (raw.last_timestamp - raw.start_timestamp) / 1e6
    assert float(toopazo.metadata["taqs.flight"]["log_duration_s"]) == pytest.approx(dur, abs=1e-3)
    end = max(float(df.index[-1]) for df in toopazo.topics.values())
    assert end == pytest.approx(dur, abs=0.01)
