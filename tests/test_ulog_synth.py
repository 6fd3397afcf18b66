"""ULog import on synthetic ULogs written here: field-name variants of each PX4 release, the
optical-flow sign convention, multi-instance selection, any rotor layout.

No public real log has optical flow (data/real/README.md), so the flow path is checked
against PX4's documented convention on files written by the small ULog writer below.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from taqs.controller import RotorGeometry
from taqs.flightlog._px4_frames import px4_to_taqs
from taqs.rotation import quaternion_from_euler_zyx
from taqs.flightlog import import_ulog

# --------------------------------------------------------------------------- a ULog writer

_TYPES = {"uint64_t": "<u8", "int64_t": "<i8", "float": "<f4", "double": "<f8",
          "int32_t": "<i4", "uint32_t": "<u4", "uint16_t": "<u2", "int16_t": "<i2",
          "uint8_t": "u1", "int8_t": "i1", "bool": "?"}


def _msg(kind: str, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), ord(kind)) + payload


def _keyed(key: str, value: bytes) -> bytes:
    k = key.encode()
    return struct.pack("<B", len(k)) + k + value


def write_ulog(path: Path, topics: dict[str, list[tuple[str, str]]],
               data: list[tuple[str, int, dict[str, np.ndarray]]],
               params: dict[str, float | int], info: dict[str, str] | None = None) -> None:
    """Write a ULog (version 1): ``topics`` name -> [(type, field)] after ``timestamp``;
    ``data`` (name, multi_id, {field: array}) with ``timestamp`` (us) and array fields given
    as (n, k) arrays; ``params`` ints become int32_t, floats float."""
    out = bytearray(b"ULog\x01\x12\x35\x01" + struct.pack("<Q", 0))
    for k, v in (info or {"sys_name": "PX4", "ver_hw": "SYNTH"}).items():
        out += _msg("I", _keyed(f"char[{len(v)}] {k}", v.encode()))
    for name, fields in topics.items():
        spec = "uint64_t timestamp;" + "".join(f"{t} {f};" for t, f in fields)
        out += _msg("F", f"{name}:{spec}".encode())
    for k, v in params.items():
        if isinstance(v, int):
            out += _msg("P", _keyed(f"int32_t {k}", struct.pack("<i", v)))
        else:
            out += _msg("P", _keyed(f"float {k}", struct.pack("<f", v)))
    msg_ids: dict[tuple[str, int], int] = {}
    for name, multi_id, _ in data:
        if (name, multi_id) not in msg_ids:
            mid = len(msg_ids)
            msg_ids[(name, multi_id)] = mid
            out += _msg("A", struct.pack("<BH", multi_id, mid) + name.encode())
    rows: list[tuple[int, int, bytes]] = []
    for name, multi_id, cols in data:
        fields = [("uint64_t", "timestamp")] + topics[name]
        dt = []
        for t, f in fields:
            base, _, rest = t.partition("[")
            shape = (int(rest[:-1]),) if rest else ()
            dt.append((f, _TYPES[base], shape) if shape else (f, _TYPES[base]))
        n = len(cols["timestamp"])
        arr = np.zeros(n, dtype=np.dtype(dt))
        for f, v in cols.items():
            arr[f] = v
        for i in range(n):
            rows.append((int(arr["timestamp"][i]), msg_ids[(name, multi_id)], arr[i].tobytes()))
    rows.sort(key=lambda r: r[0])  # the logger writes in time order
    for _, mid, payload in rows:
        out += _msg("D", struct.pack("<H", mid) + payload)
    path.write_bytes(bytes(out))


# --------------------------------------------------------------------------- a known motion

N = 400
T_US = 1_000_000 + np.arange(N, dtype=np.int64) * 5_000  # 200 Hz from t = 1 s
EUL_PX4 = np.array([0.1, -0.2, 1.0])        # roll, pitch, yaw (rad), NED/FRD, constant
Q_PX4 = quaternion_from_euler_zyx(EUL_PX4)
V_FRD = np.array([1.5, -0.5, 0.1])           # body velocity (m/s), FRD
W_FRD = np.array([0.05, 0.3, -0.2])          # body rates (rad/s), FRD
D_M = 2.0                                    # distance to the ground along the optical axis
DT_FLOW_US = 40_000
MAG_GA = np.array([0.21, -0.05, 0.42])       # gauss, FRD
ACC_FRD = np.array([0.3, -0.1, -9.7])        # m/s^2, FRD


def _const(v: np.ndarray, n: int) -> np.ndarray:
    return np.tile(np.asarray(v, dtype=np.float64), (n, 1))


def _pixel_flow_frd(n: int) -> np.ndarray:
    """PX4's integrated flow: positive for a RH rotation about the body axis, FRD:
    (omega_x - v_y/d, omega_y + v_x/d) dt (EKF2 negates it to a LOS rate)."""
    dt = DT_FLOW_US * 1e-6
    return _const([(W_FRD[0] - V_FRD[1] / D_M) * dt, (W_FRD[1] + V_FRD[0] / D_M) * dt], n)


def _expected_profile_flow() -> tuple[float, float]:
    """The profile: flow_x = -v_x/d + omega_y, flow_y = -v_y/d - omega_x, all FLU."""
    v = px4_to_taqs("body", V_FRD)
    w = px4_to_taqs("body", W_FRD)
    return -v[0] / D_M + w[1], -v[1] / D_M - w[0]


HEXA = {  # a hexarotor, PX4 numbering, FRD positions (m) and moment coefficients
    "CA_ROTOR_COUNT": 6,
    **{f"CA_ROTOR{i}_PX": float(0.3 * np.cos(np.deg2rad(30 + 60 * i))) for i in range(6)},
    **{f"CA_ROTOR{i}_PY": float(0.3 * np.sin(np.deg2rad(30 + 60 * i))) for i in range(6)},
    **{f"CA_ROTOR{i}_KM": (0.05 if i % 2 == 0 else -0.05) for i in range(6)},
}


def _v117(tmp_path: Path) -> Path:
    """A v1.17-style hexarotor log: new field names, two magnetometers, two range sensors."""
    f = [("float", "xyz[0]")]
    topics = {
        "sensor_combined": [("float[3]", "gyro_rad"), ("uint32_t", "gyro_integral_dt"),
                            ("int32_t", "accelerometer_timestamp_relative"),
                            ("float[3]", "accelerometer_m_s2"),
                            ("uint32_t", "accelerometer_integral_dt")],
        "vehicle_attitude": [("uint64_t", "timestamp_sample"), ("float[4]", "q")],
        "vehicle_angular_velocity": [("uint64_t", "timestamp_sample"), ("float[3]", "xyz")],
        "vehicle_local_position": [("uint64_t", "timestamp_sample"), ("float", "x"),
                                   ("float", "y"), ("float", "z"), ("float", "vx"),
                                   ("float", "vy"), ("float", "vz"), ("float", "heading"),
                                   ("bool", "xy_valid"), ("bool", "z_valid")],
        "vehicle_magnetometer": [("uint64_t", "timestamp_sample"),
                                 ("float[3]", "magnetometer_ga")],
        "distance_sensor": [("float", "min_distance"), ("float", "max_distance"),
                            ("float", "current_distance"), ("uint8_t", "type"),
                            ("uint8_t", "orientation")],
        "vehicle_optical_flow": [("uint64_t", "timestamp_sample"), ("float[2]", "pixel_flow"),
                                 ("float[3]", "delta_angle"), ("float", "distance_m"),
                                 ("uint32_t", "integration_timespan_us"), ("uint8_t", "quality")],
        "vehicle_torque_setpoint": [("uint64_t", "timestamp_sample"), ("float[3]", "xyz")],
        "vehicle_thrust_setpoint": [("uint64_t", "timestamp_sample"), ("float[3]", "xyz")],
        "actuator_motors": [("uint64_t", "timestamp_sample"), ("float[12]", "control")],
        "actuator_armed": [("bool", "armed")],
        "trajectory_setpoint": [("float[3]", "position"), ("float[3]", "velocity"),
                                ("float[3]", "acceleration"), ("float[3]", "jerk"),
                                ("float", "yaw"), ("float", "yawspeed")],
    }
    del f
    n, t = N, T_US
    nf = N // 8
    tf = T_US[::8] + DT_FLOW_US  # flow: timestamp_sample at the end of each window
    data = [
        ("sensor_combined", 0, {"timestamp": t, "gyro_rad": _const(W_FRD, n),
                                "accelerometer_m_s2": _const(ACC_FRD, n)}),
        ("vehicle_attitude", 0, {"timestamp": t + 100, "timestamp_sample": t,
                                 "q": _const(Q_PX4, n)}),
        ("vehicle_angular_velocity", 0, {"timestamp": t, "timestamp_sample": t,
                                         "xyz": _const(W_FRD, n)}),
        ("vehicle_local_position", 0, {"timestamp": t[::2], "timestamp_sample": t[::2],
                                       "x": np.full(n // 2, 3.0), "y": np.full(n // 2, -1.0),
                                       "z": np.full(n // 2, -0.5), "vx": np.full(n // 2, 0.2),
                                       "vy": np.zeros(n // 2), "vz": np.zeros(n // 2),
                                       "heading": np.full(n // 2, EUL_PX4[2]),
                                       "xy_valid": np.ones(n // 2, bool),
                                       "z_valid": np.ones(n // 2, bool)}),
        # instance 0: few samples; instance 1: most samples and the one to pick
        ("vehicle_magnetometer", 0, {"timestamp": t[::40], "timestamp_sample": t[::40],
                                     "magnetometer_ga": _const(-MAG_GA, n // 40)}),
        ("vehicle_magnetometer", 1, {"timestamp": t[::4], "timestamp_sample": t[::4],
                                     "magnetometer_ga": _const(MAG_GA, n // 4)}),
        # instance 0 looks forward (more samples), instance 1 down: the downward one is /sonar
        ("distance_sensor", 0, {"timestamp": t[::2], "min_distance": np.full(n // 2, 0.1),
                                "max_distance": np.full(n // 2, 40.0),
                                "current_distance": np.full(n // 2, 12.0),
                                "type": np.zeros(n // 2), "orientation": np.zeros(n // 2)}),
        ("distance_sensor", 1, {"timestamp": t[::10], "min_distance": np.full(n // 10, 0.2),
                                "max_distance": np.full(n // 10, 4.0),
                                "current_distance": np.full(n // 10, D_M),
                                "type": np.ones(n // 10), "orientation": np.full(n // 10, 25)}),
        ("vehicle_optical_flow", 0, {"timestamp": tf + 500, "timestamp_sample": tf,
                                     "pixel_flow": _pixel_flow_frd(nf),
                                     "delta_angle": _const(W_FRD * DT_FLOW_US * 1e-6, nf),
                                     "distance_m": np.full(nf, D_M),
                                     "integration_timespan_us": np.full(nf, DT_FLOW_US),
                                     "quality": np.full(nf, 200)}),
        ("vehicle_torque_setpoint", 0, {"timestamp": t[::4], "timestamp_sample": t[::4],
                                        "xyz": _const([0.1, 0.2, 0.3], n // 4)}),
        ("vehicle_thrust_setpoint", 0, {"timestamp": t[::4], "timestamp_sample": t[::4],
                                        "xyz": _const([0.0, 0.0, -0.55], n // 4)}),
        ("actuator_motors", 0, {"timestamp": t[::20], "timestamp_sample": t[::20],
                                "control": np.column_stack([_const(np.linspace(0.4, 0.65, 6),
                                                                   n // 20),
                                                            np.full((n // 20, 6), np.nan)])}),
        ("actuator_armed", 0, {"timestamp": t[::100], "armed": np.array([0, 1, 1, 1], bool)}),
        ("trajectory_setpoint", 0, {"timestamp": t[::8],
                                    "position": _const([3.0, -1.0, -2.5], nf),
                                    "velocity": _const([1.0, 0.0, 0.0], nf),
                                    "acceleration": _const([np.nan] * 3, nf),
                                    "jerk": _const([np.nan] * 3, nf),
                                    "yaw": np.full(nf, EUL_PX4[2] + 0.5),
                                    "yawspeed": np.full(nf, 0.1)}),
    ]
    p = tmp_path / "v117.ulg"
    write_ulog(p, topics, data, {"MAV_TYPE": 13, **HEXA})
    return p


def _v2016(tmp_path: Path) -> Path:
    """A 2016-style quad log: old field names, magnetometer in sensor_combined, old flow."""
    topics = {
        "sensor_combined": [("float[3]", "gyro_rad"), ("float", "gyro_integral_dt"),
                            ("int32_t", "accelerometer_timestamp_relative"),
                            ("float[3]", "accelerometer_m_s2"),
                            ("float", "accelerometer_integral_dt"),
                            ("int32_t", "magnetometer_timestamp_relative"),
                            ("float[3]", "magnetometer_ga")],
        "vehicle_attitude": [("float", "rollspeed"), ("float", "pitchspeed"),
                             ("float", "yawspeed"), ("float[4]", "q")],
        "vehicle_local_position": [("float", "x"), ("float", "y"), ("float", "z"),
                                   ("float", "vx"), ("float", "vy"), ("float", "vz"),
                                   ("float", "yaw"), ("bool", "xy_valid"), ("bool", "z_valid")],
        "optical_flow": [("float", "pixel_flow_x_integral"), ("float", "pixel_flow_y_integral"),
                         ("float", "gyro_x_rate_integral"), ("float", "gyro_y_rate_integral"),
                         ("float", "gyro_z_rate_integral"), ("float", "ground_distance_m"),
                         ("uint32_t", "integration_timespan"), ("uint8_t", "quality")],
        "actuator_controls_0": [("uint64_t", "timestamp_sample"), ("float[8]", "control")],
        "trajectory_setpoint": [("float", "x"), ("float", "y"), ("float", "z"), ("float", "yaw"),
                                ("float", "yawspeed"), ("float", "vx"), ("float", "vy"),
                                ("float", "vz"), ("float", "acc_x"), ("float", "acc_y"),
                                ("float", "acc_z")],
        "vehicle_status": [("uint8_t", "arming_state"), ("bool", "is_rotary_wing")],
    }
    n, t = N, T_US
    nf = N // 8
    mag_rel = np.where(np.arange(n) % 4 == 0, 0, -(np.arange(n) % 4) * 5000)  # new every 4th
    pf = _pixel_flow_frd(nf)
    data = [
        ("sensor_combined", 0, {"timestamp": t, "gyro_rad": _const(W_FRD, n),
                                "accelerometer_m_s2": _const(ACC_FRD, n),
                                "magnetometer_timestamp_relative": mag_rel,
                                "magnetometer_ga": _const(MAG_GA, n)}),
        ("vehicle_attitude", 0, {"timestamp": t, "rollspeed": np.full(n, W_FRD[0]),
                                 "pitchspeed": np.full(n, W_FRD[1]),
                                 "yawspeed": np.full(n, W_FRD[2]), "q": _const(Q_PX4, n)}),
        ("vehicle_local_position", 0, {"timestamp": t[::2], "x": np.full(n // 2, 3.0),
                                       "y": np.full(n // 2, -1.0), "z": np.full(n // 2, -0.5),
                                       "vx": np.zeros(n // 2), "vy": np.zeros(n // 2),
                                       "vz": np.zeros(n // 2), "yaw": np.full(n // 2, 1.0),
                                       "xy_valid": np.ones(n // 2, bool),
                                       "z_valid": np.ones(n // 2, bool)}),
        ("optical_flow", 0, {"timestamp": T_US[::8] + DT_FLOW_US,
                             "pixel_flow_x_integral": pf[:, 0],
                             "pixel_flow_y_integral": pf[:, 1],
                             "ground_distance_m": np.full(nf, D_M),
                             "integration_timespan": np.full(nf, DT_FLOW_US),
                             "quality": np.full(nf, 255)}),
        ("actuator_controls_0", 0, {"timestamp": t[::4], "timestamp_sample": t[::4],
                                    "control": _const([0.1, 0.2, 0.3, 0.55, 0, 0, 0, 0],
                                                      n // 4)}),
        ("trajectory_setpoint", 0, {"timestamp": t[::8], "x": np.full(nf, 3.0),
                                    "y": np.full(nf, -1.0), "z": np.full(nf, -2.5),
                                    "yaw": np.full(nf, 1.5), "yawspeed": np.full(nf, 0.1),
                                    "vx": np.full(nf, 1.0), "vy": np.zeros(nf),
                                    "vz": np.zeros(nf), "acc_x": np.zeros(nf),
                                    "acc_y": np.zeros(nf), "acc_z": np.zeros(nf)}),
        ("vehicle_status", 0, {"timestamp": t[::100], "arming_state": np.array([1, 2, 2, 2]),
                               "is_rotary_wing": np.ones(4, bool)}),
    ]
    p = tmp_path / "v2016.ulg"
    write_ulog(p, topics, data, {"MAV_TYPE": 2, "SYS_AUTOSTART": 4001})
    return p


# tolerances: inputs are float32 in the file; O(1) values carry ~1e-7 relative error, so 1e-5
# absolute is well above rounding and far below any sign or axis mistake
TOL = 1e-5


@pytest.mark.parametrize("make", [_v117, _v2016], ids=["v1.17", "2016"])
def test_field_name_variants_give_the_same_profile_values(tmp_path: Path, make) -> None:
    fl = import_ulog(make(tmp_path))
    imu = fl.require("/imu")
    assert np.allclose(imu.iloc[:, :3].to_numpy(), px4_to_taqs("body", W_FRD), atol=TOL)
    assert np.allclose(imu.iloc[:, 3:].to_numpy(), px4_to_taqs("body", ACC_FRD), atol=TOL)
    # gauss -> tesla, FRD -> FLU (the 2016 magnetometer rides in sensor_combined: 1 in 4 rows)
    mag = fl.require("/mag")
    assert np.allclose(mag.to_numpy(), px4_to_taqs("body", MAG_GA) * 1e-4, atol=1e-9)
    assert len(mag) == N // 4
    st = fl.require("/state_estimate")
    # attitude: roll kept, pitch negated, yaw relative to the start heading (constant: 0)
    assert np.allclose(st[["phi_rad", "theta_rad", "psi_rad"]].to_numpy(),
                       [EUL_PX4[0], -EUL_PX4[1], 0.0], atol=TOL)
    assert np.allclose(st[["p_rad_s", "q_rad_s", "r_rad_s"]].dropna().to_numpy(),
                       px4_to_taqs("body", W_FRD), atol=TOL)
    # the origin is the first local position: the vehicle stays there
    assert np.allclose(st[["x_m", "y_m", "z_m"]].dropna().to_numpy(), 0.0, atol=TOL)
    # /control: u1..u3 the FLU torques, u4 the thrust along +z_B, normalised
    c = fl.require("/control")
    assert np.allclose(c[["u1_n", "u2_n", "u3_n", "u4_n"]].to_numpy(),
                       [0.1, -0.2, -0.3, 0.55], atol=TOL)
    assert not c["armed"].iloc[0] and c["armed"].iloc[-1]
    # /setpoint: 2 m above the origin, 1 m/s north = along the heading rotated (heading 1 rad)
    sp = fl.require("/setpoint")
    assert np.allclose(sp[["x_m", "y_m", "z_m"]].to_numpy(), [0.0, 0.0, 2.0], atol=TOL)
    v_w = px4_to_taqs("world", [1.0, 0.0, 0.0], yaw0_rad=EUL_PX4[2])
    assert np.allclose(sp[["vx_m_s", "vy_m_s", "vz_m_s"]].to_numpy(), v_w, atol=TOL)
    assert np.allclose(sp["yaw_rad"], -0.5, atol=TOL) and np.allclose(sp["yaw_rate_rad_s"], -0.1)


@pytest.mark.parametrize("make", [_v117, _v2016], ids=["vehicle_optical_flow", "optical_flow"])
def test_flow_in_the_profile_convention(tmp_path: Path, make) -> None:
    fl = import_ulog(make(tmp_path))
    flow = fl.require("/flow")
    fx, fy = _expected_profile_flow()
    assert np.allclose(flow["flow_x_rad_s"], fx, atol=TOL)
    assert np.allclose(flow["flow_y_rad_s"], fy, atol=TOL)
    assert np.allclose(flow["integration_time_s"], DT_FLOW_US * 1e-6)
    # the stamp is the middle of the integration window (the window ends at the PX4 stamp)
    t0_us = T_US.min()
    mid = (T_US[::8] + DT_FLOW_US // 2 - t0_us) * 1e-6
    assert np.allclose(flow.index.to_numpy(), mid, atol=1e-9)
    # a forward velocity alone reads negative flow_x (the ground texture moves backwards)
    assert fx < 0 or W_FRD[1] != 0


def test_sensor_optical_flow_is_rotated_by_sens_flow_rot(tmp_path: Path) -> None:
    topics = {"sensor_combined": [("float[3]", "gyro_rad"), ("float[3]", "accelerometer_m_s2")],
              "sensor_optical_flow": [("uint64_t", "timestamp_sample"), ("float[2]", "pixel_flow"),
                                      ("uint32_t", "integration_timespan_us"),
                                      ("uint8_t", "quality")]}
    nf = N // 8
    body = _pixel_flow_frd(nf)
    # SENS_FLOW_ROT = 2 (yaw 90): body = Rz(90) sensor, so sensor = Rz(-90) body
    sensor = np.column_stack([body[:, 1], -body[:, 0]])
    data = [("sensor_combined", 0, {"timestamp": T_US, "gyro_rad": _const(W_FRD, N),
                                    "accelerometer_m_s2": _const(ACC_FRD, N)}),
            ("sensor_optical_flow", 0, {"timestamp": T_US[::8] + DT_FLOW_US,
                                        "timestamp_sample": T_US[::8] + DT_FLOW_US,
                                        "pixel_flow": sensor,
                                        "integration_timespan_us": np.full(nf, DT_FLOW_US),
                                        "quality": np.full(nf, 100)})]
    p = tmp_path / "sof.ulg"
    write_ulog(p, topics, data, {"MAV_TYPE": 2, "SENS_FLOW_ROT": 2})
    flow = import_ulog(p).require("/flow")
    fx, fy = _expected_profile_flow()
    assert np.allclose(flow["flow_x_rad_s"], fx, atol=TOL)
    assert np.allclose(flow["flow_y_rad_s"], fy, atol=TOL)


def test_sensor_gyro_and_accel_without_sensor_combined(tmp_path: Path) -> None:
    fields = [("uint64_t", "timestamp_sample"), ("float", "x"), ("float", "y"), ("float", "z")]
    topics = {"sensor_gyro": fields, "sensor_accel": fields}
    data = [("sensor_gyro", 0, {"timestamp": T_US, "timestamp_sample": T_US,
                                "x": np.full(N, W_FRD[0]), "y": np.full(N, W_FRD[1]),
                                "z": np.full(N, W_FRD[2])}),
            ("sensor_accel", 0, {"timestamp": T_US + 1000, "timestamp_sample": T_US + 1000,
                                 "x": np.full(N, ACC_FRD[0]), "y": np.full(N, ACC_FRD[1]),
                                 "z": np.full(N, ACC_FRD[2])})]
    p = tmp_path / "raw.ulg"
    write_ulog(p, topics, data, {"MAV_TYPE": 2})
    fl = import_ulog(p)
    imu = fl.require("/imu")
    assert fl.metadata["taqs.flight"]["px4_source_imu"] == "sensor_gyro+sensor_accel"
    assert np.allclose(imu.iloc[:, :3].to_numpy(), px4_to_taqs("body", W_FRD), atol=TOL)
    acc = imu.iloc[:, 3:].dropna().to_numpy()  # accel interpolated at the gyro's stamps
    assert len(acc) == N - 1 and np.allclose(acc, px4_to_taqs("body", ACC_FRD), atol=TOL)


def test_multi_instance_selection(tmp_path: Path) -> None:
    fl = import_ulog(_v117(tmp_path))
    # vehicle_magnetometer: instance 1 (more samples), not instance 0 (sign-flipped here)
    assert np.allclose(fl.topics["/mag"].to_numpy(), px4_to_taqs("body", MAG_GA) * 1e-4,
                       atol=1e-9)
    # distance_sensor: the downward instance 1, though the forward instance 0 has more samples
    sonar = fl.require("/sonar")
    assert np.allclose(sonar["range_m"], D_M) and len(sonar) == N // 10
    assert fl.findings_for(code="ulog_range_not_sonar") == []  # type 1: ultrasound
    sel = [f.message for f in fl.findings_for(code="ulog_instance_selected")]
    assert any("vehicle_magnetometer has 2 instances; used instance 1" in m for m in sel)
    assert any("distance_sensor has 2 instances; used instance 1" in m for m in sel)


def test_any_rotor_layout_hexarotor(tmp_path: Path) -> None:
    fl = import_ulog(_v117(tmp_path))
    md = fl.metadata["taqs.vehicle"]
    assert md["rotor_count"] == "6" and md["frame"] == "custom"
    assert np.isclose(float(md["arm_length_m"]), 0.3) and np.isclose(float(md["k_f_m"]), 0.05)
    for i in range(6):  # FRD -> FLU: y negated; PX4 motor i is the profile's rotor i + 1
        assert np.isclose(float(md[f"rotor{i + 1}_x_m"]), HEXA[f"CA_ROTOR{i}_PX"])
        assert np.isclose(float(md[f"rotor{i + 1}_y_m"]), -HEXA[f"CA_ROTOR{i}_PY"])
        assert int(md[f"rotor{i + 1}_spin"]) == (-1 if HEXA[f"CA_ROTOR{i}_KM"] > 0 else 1)
    geo = RotorGeometry.from_metadata(fl.metadata)
    assert geo.n_rotors == 6
    P = geo.mixing_matrix  # (6, 4): rotor thrusts for u1..u4
    y = geo.positions_m_B[:, 1]
    x = geo.positions_m_B[:, 0]
    # a positive roll input (torque about +x FLU) raises the left rotors (y > 0) ...
    assert np.all(np.sign(P[:, 0]) == np.sign(y))
    # ... a positive pitch input (about +y, nose down) raises the rear rotors (x < 0) ...
    off = np.abs(x) > 1e-6  # the two rotors on the y axis take no share of pitch
    assert np.all(np.sign(P[off, 1]) == -np.sign(x[off])) and np.allclose(P[~off, 1], 0, atol=1e-6)
    # ... a positive yaw input raises the rotors whose reaction torque is about +z
    assert np.all(np.sign(P[:, 2]) == geo.spin)
    # /control keeps the first four motor commands (held at the torque-setpoint stamps)
    c = fl.topics["/control"]
    assert np.allclose(c[["thrust1_n", "thrust2_n", "thrust3_n", "thrust4_n"]].to_numpy(),
                       np.linspace(0.4, 0.65, 6)[:4], atol=TOL)


def test_not_a_multicopter_by_vehicle_status(tmp_path: Path) -> None:
    """No MAV_TYPE: vehicle_status.is_rotary_wing decides."""
    topics = {"sensor_combined": [("float[3]", "gyro_rad"), ("float[3]", "accelerometer_m_s2")],
              "vehicle_status": [("bool", "is_rotary_wing")]}
    data = [("sensor_combined", 0, {"timestamp": T_US, "gyro_rad": _const(W_FRD, N),
                                    "accelerometer_m_s2": _const(ACC_FRD, N)}),
            ("vehicle_status", 0, {"timestamp": T_US[:2], "is_rotary_wing": np.zeros(2, bool)})]
    p = tmp_path / "fw.ulg"
    write_ulog(p, topics, data, {"SYS_AUTOSTART": 2100})
    from taqs.flightlog import NotMulticopterError
    with pytest.raises(NotMulticopterError, match="is_rotary_wing=0"):
        import_ulog(p)
    assert import_ulog(p, force=True).findings_for(code="ulog_not_multicopter")
