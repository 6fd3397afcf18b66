"""``identify-params`` end to end on bundled logs (peer recorder and simulator samples)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from taqs.flightlog import read_flight, write_flight
from taqs.cli.main import identify_params_main, main

DATA = Path(__file__).resolve().parent.parent / "data"


def test_cli_peer_log_writes_schema(tmp_path, peer_ros2, capsys) -> None:
    out = tmp_path / "PARAMS.json"
    assert main(["identify-params", str(peer_ros2), "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["schema"] == "taqs.params/1"
    sha = hashlib.sha256(peer_ros2.read_bytes()).hexdigest()
    (log,) = doc["source"]["logs"]
    assert (log["path"], log["sha256"]) == (str(peer_ros2), sha)
    # the states it was identified from, by the pipeline's rule (the profile: the EKF's)
    assert log["state_source"]["kind"] == "ekf" and log["state_source"]["reason"]
    p = doc["parameters"]
    # the peer vehicle's nominal b (taqs.vehicle b_phi_N = 11.4, b_theta_N = 12.6) is not
    # its truth; the robust design assumes |b - b_N| / b_N < 1: the estimate must be
    # positive and inside that band, with a finite interval
    for name, nominal in (("b_phi", 11.40), ("b_theta", 12.61), ("b_psi", 0.252)):
        assert 0 < p[name]["value"] < 2 * nominal and p[name]["std"] > 0
    assert p["a_phi1"]["unit"] == "rad/s^2/(N m)"
    assert doc["segments"] and doc["fit"]["phi"]["validation"]["output"]["vaf_pct"] > 50
    err = capsys.readouterr().err
    assert "b_phi" in err and "held-out VAF" in err


def test_gyro_and_truth_rates_agree_on_peer_log(tmp_path, peer_json) -> None:
    # the same flight through the gyro and through the recorder's true body rates: the two
    # estimates must agree within 3 combined standard errors (gyro noise handled honestly)
    outs = {}
    for src in ("gyro", "ground_truth"):
        out = tmp_path / f"{src}.json"
        assert main(["identify-params", str(peer_json), "--out", str(out), "-q",
                     "--rate-source", src]) == 0
        outs[src] = json.loads(out.read_text())["parameters"]
    for name in ("b_phi", "b_theta"):
        a, b = outs["gyro"][name], outs["ground_truth"][name]
        assert abs(a["value"] - b["value"]) < 3 * (a["std"] ** 2 + b["std"] ** 2) ** 0.5, name


def test_cli_grounded_log_exits_6_and_writes_nothing(tmp_path, peer_ros2, capsys) -> None:
    fl = read_flight(peer_ros2)
    for topic, df in list(fl.topics.items()):
        fl.topics[topic] = df[df.index < 2.0]       # before take-off: on the ground
    grounded = tmp_path / "grounded.mcap"
    write_flight(fl, grounded)
    out = tmp_path / "P.json"
    assert identify_params_main([str(grounded), "--out", str(out)]) == 6
    assert not out.exists()
    err = capsys.readouterr().err
    assert "never leaves the ground" in err and "nothing identified" in err


def test_cli_refuses_overwriting_input(peer_ros2) -> None:
    assert main(["identify-params", str(peer_ros2), "--out", str(peer_ros2)]) == 4


def test_simulated_identification_flight_against_truth(tmp_path) -> None:
    log = DATA / "samples" / "excitation.mcap"
    truth = json.loads((DATA / "samples" / "excitation.truth.json").read_text())["vehicle"]
    out = tmp_path / "P.json"
    assert main(["identify-params", str(log), "--out", str(out), "-q"]) == 0
    p = json.loads(out.read_text())["parameters"]
    for name in ("b_phi", "b_theta", "b_psi"):
        v, s, t = p[name]["value"], p[name]["std"], truth[name]
        # the bar for identification flights: 3 %; and the interval must hold it
        # (3 sigma here for one seed; the 2-sigma coverage is measured over 20 seeds in
        # benchmarks/bench_sysid_accuracy.py)
        assert abs(v / t - 1) < 0.03 and abs(v - t) < 3 * s, (name, v, s, t)
    assert abs(p["tau_m"]["value"] - truth["motor_tau_s"]) < 0.005


def test_cli_gravity_argument_is_checked_and_recorded(tmp_path, peer_ros2, capsys) -> None:
    """--gravity-m-s2 reaches the identification (method_settings) and a value outside
    (9.7, 9.9) m/s^2 is a bad argument (exit 4, one line naming it, nothing written)."""
    out = tmp_path / "p.json"
    assert main(["identify-params", str(peer_ros2), "--out", str(out), "--gravity-m-s2", "5",
                 "-q"]) == 4
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "gravity_m_s2" in err[0] and not out.exists()
    assert main(["identify-params", str(peer_ros2), "--out", str(out), "--gravity-m-s2", "9.81",
                 "-q"]) == 0
    assert json.loads(out.read_text())["method"]["gravity_m_s2"] == 9.81
