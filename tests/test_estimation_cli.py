"""``taqs ekf-replay``: outputs, encodings, config precedence, exit codes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

from taqs import estimation
from taqs.flightlog import read_flight, write_flight
from taqs.cli._cmd_ekf_replay import load_config
from taqs.cli.main import main


@pytest.fixture(scope="module")
def short_json(peer_json, tmp_path_factory):
    """The first 15 s of the JSON peer log (take-off at 9.8 s), written back as JSON."""
    f = read_flight(peer_json)
    topics = {k: v.loc[v.index < 15.0] for k, v in f.topics.items()}
    path = tmp_path_factory.mktemp("ekf") / "short.mcap"
    write_flight(dataclasses.replace(f, topics=topics), path, encoding="json")
    return path


def test_replay_writes_estimate_innovations_and_table(short_json, tmp_path, capsys) -> None:
    out = tmp_path / "est.mcap"
    assert main(["ekf-replay", str(short_json), "--out", str(out), "--parquet"]) == 0
    text = capsys.readouterr().out
    assert "sonar" in text and "in 95% bounds" in text and "vs /ground_truth" in text
    est = read_flight(out)
    assert est.encoding == "json"  # the input's
    assert est.types["/state_estimate"] == "taqs_msgs/msg/VehicleState"
    for s in ("sonar", "flow", "mag", "position"):
        assert est.types[f"/ekf/innovation/{s}"] == "taqs_msgs/msg/EkfInnovation"
    se = est.topics["/state_estimate"]
    src = read_flight(short_json).topics["/imu"]
    np.testing.assert_allclose(se.index.to_numpy(), src.index.to_numpy(), atol=1e-9)
    # on the ground at the start: the profile's landed height, level
    assert abs(se["z_m"].iloc[0] - 0.11) < 0.005
    assert est.metadata["taqs.ekf"]["smoothed"] == "true"
    table = pd.read_parquet(out.with_suffix(".parquet"))
    assert {"t_s", "phi_rad", "bg_x_rad_s", "sigma_z_m"} <= set(table.columns)
    assert len(table) == len(se)


def test_encoding_argument_and_no_smooth(short_json, tmp_path) -> None:
    out = tmp_path / "est.mcap"
    assert main(["ekf-replay", str(short_json), "--out", str(out), "--encoding", "ros2",
                 "--no-smooth", "--csv"]) == 0
    est = read_flight(out)
    assert est.encoding == "ros2"
    assert est.metadata["taqs.ekf"]["smoothed"] == "false"
    assert out.with_suffix(".csv").exists()


def test_config_precedence_argument_file_default(tmp_path) -> None:
    toml = tmp_path / "noise.toml"
    toml.write_text("[ekf]\nsonar_sigma_m = 0.02\nflow_sigma_rad_s = 0.05\n")
    cfg = load_config(str(toml), ["sonar_sigma_m=0.03", "level_when_landed=false"])
    assert cfg.sonar_sigma_m == 0.03          # argument beats file
    assert cfg.flow_sigma_rad_s == 0.05       # file beats default
    assert cfg.mag_sigma_t == estimation.EkfConfig().mag_sigma_t  # default
    assert cfg.level_when_landed is False


def test_bad_config_is_exit_4(short_json, tmp_path, capsys) -> None:
    toml = tmp_path / "bad.toml"
    toml.write_text("sonar_sigma = 0.02\n")
    rc = main(["ekf-replay", str(short_json), "--out", str(tmp_path / "e.mcap"),
               "--config", str(toml)])
    assert rc == 4
    err = capsys.readouterr().err
    assert "bad.toml" in err and "sonar_sigma" in err and "Traceback" not in err
    rc = main(["ekf-replay", str(short_json), "--out", str(tmp_path / "e.mcap"),
               "--set", "sonar_sigma_m=-1"])
    assert rc == 4
    assert not (tmp_path / "e.mcap").exists()


def test_log_without_imu_is_exit_3(short_json, tmp_path, capsys) -> None:
    f = read_flight(short_json)
    path = tmp_path / "noimu.mcap"
    write_flight(dataclasses.replace(f, topics={k: v for k, v in f.topics.items()
                                                 if k != "/imu"}), path)
    rc = main(["ekf-replay", str(path), "--out", str(tmp_path / "e.mcap")])
    assert rc == 3
    assert "/imu" in capsys.readouterr().err


def test_defaults_follow_the_flight_not_the_file_suffix() -> None:
    """An imported PX4 flight keeps its PX4 EKF defaults after an MCAP round trip: the choice
    is made from the flight's metadata (taqs.flight source = px4_ulog), not from '.ulg'."""
    from taqs.flightlog import Flight

    px4 = Flight(topics={}, t0_ns=0, metadata={"taqs.flight": {"source": "px4_ulog"}},
                 findings=[], types={}, encoding="ros2", source="x.mcap")
    taqs = Flight(topics={}, t0_ns=0, metadata={}, findings=[], types={}, encoding="ros2",
                  source="y.mcap")
    assert estimation.EkfConfig.default_for(px4) == estimation.EkfConfig.for_imported_px4()
    assert estimation.EkfConfig.default_for(taqs) == estimation.EkfConfig()
    assert estimation.EkfConfig.for_imported_px4() != estimation.EkfConfig()
