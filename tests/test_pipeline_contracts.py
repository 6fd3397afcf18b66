"""The typed contracts the single-flight pipeline rests on (quick, no EKF runs)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from taqs.flightlog import Flight, read_flight, write_flight
from taqs.flightlog._columns import PROFILE_TYPES, VEHICLE_STATE_COLUMNS
from taqs.flightlog._records import flight_record, vehicle_record
from taqs.flightlog._synthetic import synthetic_flight
from taqs.flightlog._toolkit_types import STATUS_COLUMNS, default_message_types
from taqs.pipeline import choose_state_source, ekf_verdict
from taqs.replay import identified_model, param_value
from taqs.sysid import load_params
from taqs.errors import MissingTopicError
from taqs.rotation import (
    euler_zyx_from_quaternion, euler_zyx_from_unit_quaternion, quaternion_from_euler_zyx, wrap_angle,
)


def _status_flight(n: int = 20) -> Flight:
    flight = synthetic_flight(1.0, np.random.default_rng(1), topics=["/imu"])
    idx = pd.Index(np.arange(n) * 0.05, name="t_s")
    cols = {c: (np.zeros(n, bool) if c == "smoothed" else np.linspace(0, 1, n))
            for c, _ in STATUS_COLUMNS}
    flight.topics["/ekf/status"] = pd.DataFrame(cols, index=idx)
    flight.types["/ekf/status"] = "taqs_msgs/msg/EkfStatus"
    return flight


def test_the_toolkits_own_topics_are_read_without_importing_estimation(tmp_path: Path) -> None:
    path = tmp_path / "est.mcap"
    write_flight(_status_flight(), path)
    code = ("import sys, taqs.flightlog as fl; f = fl.read_flight(sys.argv[1]); "
            "assert 'taqs.estimation' not in sys.modules, 'estimation imported'; "
            "print(len(f.topics['/ekf/status']))")
    # run outside the repository: its folders must not stand in for the installed package
    out = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True,
                         text=True, check=False, timeout=300, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "20"


def test_read_flight_decodes_the_types_it_is_given(tmp_path: Path) -> None:
    path = tmp_path / "est.mcap"
    write_flight(_status_flight(), path)
    assert "/ekf/status" in read_flight(path).topics
    only_profile = read_flight(path, types=PROFILE_TYPES)
    assert "/ekf/status" not in only_profile.topics and "/imu" in only_profile.topics
    assert any(f.code == "ignored_topic" for f in only_profile.findings)
    assert "taqs_msgs/msg/EkfInnovation" in default_message_types()


def test_registering_a_type_does_not_change_what_read_flight_decodes(tmp_path: Path) -> None:
    """No import-time or call-time global changes the default set (``ekf-replay --layout``
    registers PoseStamped for writing; a later read in the same process is unaffected)."""
    from taqs.estimation import register_pose_type

    before = set(default_message_types())
    register_pose_type()
    assert set(default_message_types()) == before
    assert "geometry_msgs/msg/PoseStamped" not in before


def test_metadata_records_are_typed() -> None:
    md = {"taqs.flight": {"case": " Square ", "controller": "PD", "source": "px4_ulog"},
          "taqs.vehicle": {"vehicle_id": " x500 ", "control_units": "normalized"}}
    f, v = flight_record(md), vehicle_record(md)
    assert (f.case, f.controller, f.flown_controller, f.imported_px4) == \
        ("square", "pd", "pd", True)
    assert (v.vehicle_id, v.control_units, v.normalised, bool(v)) == ("x500", "normalised",
                                                                      True, True)
    empty = flight_record({})
    assert (empty.case, empty.flown_controller, empty.imported_px4) == (None, "robust", False)
    assert not vehicle_record({})


def test_replay_takes_identified_params_and_only_the_schemas_names() -> None:
    doc = {"schema": "taqs.params/1", "parameters": {
        "b_phi": {"value": 20.0, "std": 0.2, "unit": "rad/s^2/N"},
        "b_theta": {"value": 21.0, "std": 0.2, "unit": "rad/s^2/N"},
        "b_psi": {"value": 1.2, "std": 0.02, "unit": "rad/s^2/N"},
        "tau_m": {"value": 0.04, "std": 0.002, "unit": "s"},
        "delay": {"value": 0.01, "std": 0.001, "unit": "s"}}}
    typed = load_params(doc)
    a, b = identified_model(typed), identified_model(doc)
    np.testing.assert_array_equal(a.packed, b.packed)
    assert a.vehicle.motor_tau_s == pytest.approx(0.04) and a.sources["motor_tau_s"] == \
        "identified"
    # names sysid never writes are not looked up any more (the alias table is gone)
    assert param_value({"parameters": {"tau_m_s": {"value": 0.05}}}, "tau_m") is None
    assert identified_model({"parameters": {"motor_tau_s": 0.05}}).sources["motor_tau_s"] != \
        "identified"


def _consistency(**sensors: tuple[bool, int, float]) -> SimpleNamespace:
    return SimpleNamespace(consistency={
        k: SimpleNamespace(pseudo=p, n_used=n, within_bounds=w, n_rejected=1)
        for k, (p, n, w) in sensors.items()})


def test_the_ekf_verdict_judges_every_real_sensor_it_fused() -> None:
    res = _consistency(mag=(False, 100, 0.95), mag_vector=(False, 100, 0.5),
                       position_z=(False, 40, 0.93), zupt=(True, 30, 0.1),
                       sonar=(False, 0, float("nan")))
    v = ekf_verdict(res)  # type: ignore[arg-type]
    assert v.sensors == ("mag", "mag_vector", "position_z")   # pseudo and unused left out
    assert not v.consistent                                  # mag_vector: 50 % inside
    ok = ekf_verdict(_consistency(mag=(False, 100, 0.95), zupt=(True, 30, 0.1)))  # type: ignore[arg-type]
    assert ok.consistent and ok.as_dict()["sensors"]["mag"]["rejected"] == 1


def test_the_state_source_rule() -> None:
    rng = np.random.default_rng(0)
    profile = synthetic_flight(1.0, rng)
    px4_like = synthetic_flight(1.0, rng, topics=["/imu", "/control", "/position",
                                                  "/state_estimate"])
    bare = synthetic_flight(1.0, rng, topics=["/imu", "/control"])
    assert choose_state_source(profile).kind == "ekf"
    assert choose_state_source(px4_like).kind == "onboard"
    assert choose_state_source(bare).kind == "ekf"           # nothing else to use
    assert choose_state_source(px4_like, "ekf").kind == "ekf"
    assert choose_state_source(profile, "onboard").label == "/state_estimate"
    diverged = SimpleNamespace(success=False, states=SimpleNamespace(smoothed=True))
    src = choose_state_source(profile, estimation=diverged, ekf_ran=True)  # type: ignore[arg-type]
    assert src.kind == "onboard" and "diverged" in src.reason
    with pytest.raises(MissingTopicError):
        choose_state_source(bare, estimation=diverged, ekf_ran=True)  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        choose_state_source(profile, "truth")


def test_one_rotation_convention() -> None:
    from taqs.estimation._rotation import R_from_euler_zyx, euler_zyx_from_quat, quat_to_R

    rng = np.random.default_rng(3)
    e = np.column_stack([rng.uniform(-1.4, 1.4, 50), rng.uniform(-1.4, 1.4, 50),
                         rng.uniform(-3.1, 3.1, 50)])
    q = np.array([quaternion_from_euler_zyx(row) for row in e])
    # tolerance: round-off of a rotation matrix round trip (~1e-15 rad), with margin
    np.testing.assert_allclose(euler_zyx_from_quaternion(q), e, atol=1e-12)
    np.testing.assert_allclose(euler_zyx_from_quaternion(-q), e, atol=1e-12)
    for qk, ek in zip(q[:5], e[:5]):
        np.testing.assert_allclose(euler_zyx_from_unit_quaternion(qk), ek, atol=1e-12)
        np.testing.assert_allclose(euler_zyx_from_quat(qk), ek, atol=1e-12)
        # the one Euler -> quaternion (taqs.rotation) is R_WB = Rz(psi) Ry(theta) Rx(phi)
        np.testing.assert_allclose(quat_to_R(qk), R_from_euler_zyx(*ek), atol=1e-12)
    assert wrap_angle(3 * np.pi / 2) == pytest.approx(-np.pi / 2)
    np.testing.assert_allclose(wrap_angle([0.0, 2 * np.pi + 0.1, -np.pi]), [0.0, 0.1, -np.pi],
                               atol=1e-12)
    assert np.isnan(wrap_angle(float("nan")))
    assert len(VEHICLE_STATE_COLUMNS) == 16 and VEHICLE_STATE_COLUMNS[-1] == "thrust4_n"
