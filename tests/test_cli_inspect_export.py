"""``taqs inspect`` and ``taqs export``: output, exit codes, the merged table's alignment."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from taqs import flightlog
from taqs.flightlog._merge import MAX_GAP_PERIODS, align_flight
from taqs.flightlog._synthetic import synthetic_flight
from taqs.cli.main import main


def test_inspect_text(peer_ros2: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["inspect", str(peer_ros2)]) == 0
    out = capsys.readouterr().out
    assert "/imu" in out and "sensor_msgs/msg/Imu" in out and "100.00" in out
    assert "sonar_no_echo" in out and "time span: 67.990 s" in out


def test_inspect_json(peer_json: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["inspect", str(peer_json), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    imu = doc["topics"]["/imu"]
    assert imu["count"] == 9000 and imu["type"] == "sensor_msgs/msg/Imu"
    assert imu["rate_hz"] == pytest.approx(100.0, rel=1e-9)  # 9000 stamps 10 ms apart
    assert doc["encoding"] == "json"
    assert {f["code"] for f in doc["findings"]} >= {"flow_quality_zero"}
    assert all(set(f) == {"severity", "code", "topic", "message", "t_start_s", "t_end_s"}
               for f in doc["findings"])


@pytest.mark.parametrize("content,code", [(b"", 2), (b"just text\n" * 20, 2),
                                          (b"\x89MCAP0\r\n", 2)])
def test_inspect_unusable(tmp_path: Path, content: bytes, code: int,
                          capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "bad.mcap"
    p.write_bytes(content)
    assert main(["inspect", str(p)]) == code
    err = capsys.readouterr().err
    assert err.startswith(f"taqs: error: {p}: ") and err.count("\n") == 1
    assert "Traceback" not in err


def test_inspect_missing_field_and_strict(tmp_path: Path, peer_ros2: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    from test_flightlog_bad_inputs import rewrite  # the log-editing helper

    old = b"geometry_msgs/Vector3 linear_acceleration\n"
    bad = rewrite(peer_ros2, tmp_path / "noacc.mcap", schema_fn=lambda topic, name, d: d.replace(
        old, b"geometry_msgs/Vector3 linear_accelerXtion\n"))
    data = peer_ros2.read_bytes()
    assert main(["inspect", str(bad)]) == 3
    err = capsys.readouterr().err
    assert err == (f"taqs: error: {bad}: /imu: schema sensor_msgs/msg/Imu has no field "
                   "linear_acceleration\n")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    assert main(["inspect", str(cut)]) == 0
    assert "truncated at byte" in capsys.readouterr().out
    assert main(["inspect", "--strict", str(cut)]) == 5


def test_inspect_conformance_file(data_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = data_dir / "real" / "mcap_conformance" / "OneMessage" / "OneMessage.mcap"
    assert main(["inspect", str(p), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["topics"]["example"]["count"] == 1


def test_help_has_examples(capsys: pytest.CaptureFixture[str]) -> None:
    for cmd in ("inspect", "export"):
        with pytest.raises(SystemExit) as exc:
            main([cmd, "--help"])
        assert exc.value.code == 0
        out = capsys.readouterr().out
        assert "examples:" in out and f"taqs {cmd} " in out
    assert "linear interpolation" in out and "previous-value hold" in out


@pytest.mark.parametrize("fmt", ["parquet", "csv"])
def test_export_tables(tmp_path: Path, peer_ros2: Path, fmt: str,
                       capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "tables"
    assert main(["export", str(peer_ros2), "--out", str(out), "--format", fmt]) == 0
    flight = flightlog.read_flight(peer_ros2)
    names = {p.name for p in out.iterdir()}
    assert names == {f"{t.strip('/')}.{fmt}" for t in flight.topics} | {f"merged.{fmt}"}
    read = pd.read_parquet if fmt == "parquet" else pd.read_csv
    imu = read(out / f"imu.{fmt}")
    assert list(imu.columns) == ["t_s"] + flightlog.profile_columns("/imu")
    # parquet is exact; CSV keeps shortest round-trip reprs, so exact too
    np.testing.assert_array_equal(imu["gyro_x_rad_s"], flight.topics["/imu"]["gyro_x_rad_s"])
    merged = read(out / f"merged.{fmt}")
    assert len(merged) == len(flight.topics["/imu"])
    np.testing.assert_array_equal(merged["t_s"], flight.topics["/imu"].index)
    assert "sonar.range_m" in merged.columns and "control.armed" in merged.columns


def test_export_needs_imu_for_merged(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = synthetic_flight(1.0, np.random.default_rng(0), topics=["/sonar"])
    log = tmp_path / "s.mcap"
    flightlog.write_flight(f, log)
    assert main(["export", str(log), "--out", str(tmp_path / "o")]) == 3
    assert "/imu" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # nothing half-written
    assert main(["export", str(log), "--out", str(tmp_path / "o"), "--no-merged"]) == 0
    assert (tmp_path / "o" / "sonar.parquet").exists()
    capsys.readouterr()
    assert main(["export", str(log), "--out", str(tmp_path / "p"), "--no-merged",
                 "--topics", "/sonar", "/flow"]) == 3  # a topic asked for by name is absent
    assert "/flow" in capsys.readouterr().err


def _alignment_flight() -> flightlog.Flight:
    f = synthetic_flight(2.0, np.random.default_rng(3), topics=["/imu", "/sonar", "/setpoint",
                                                                "/flow", "/control"])
    # /flow starts late and has a long dropout; /sonar stops early
    flow = f.topics["/flow"]
    f.topics["/flow"] = flow[(flow.index >= 0.4) & ~((flow.index > 1.0) & (flow.index < 1.5))]
    f.topics["/sonar"] = f.topics["/sonar"][f.topics["/sonar"].index <= 1.6]
    return f


def test_merged_alignment_rules() -> None:
    f = _alignment_flight()
    m = align_flight(f)
    tq = f.topics["/imu"].index.to_numpy()
    # linear interpolation, exact against np.interp inside the span (rtol 1e-12: the same
    # formula up to rounding order)
    s = f.topics["/sonar"]
    ref = np.interp(tq, s.index.to_numpy(), s["range_m"].to_numpy())
    inside = tq <= s.index.max()
    np.testing.assert_allclose(m["sonar.range_m"].to_numpy()[inside], ref[inside], rtol=1e-12)
    assert np.isnan(m["sonar.range_m"].to_numpy()[~inside]).all()  # never extrapolated
    # flow: nothing before its first sample, nothing across the 0.5 s dropout
    fl = m["flow.flow_x_rad_s"].to_numpy()
    assert np.isnan(fl[tq < 0.4]).all() and np.isnan(fl[(tq > 1.0) & (tq < 1.48)]).all()
    assert np.isfinite(fl[(tq >= 0.4) & (tq <= 1.0)]).all()
    # quality is held, as a nullable integer; missing where no sample is held
    q = m["flow.quality"]
    assert str(q.dtype) == "UInt8" and q[tq < 0.4].isna().all()
    # setpoint: previous-value hold
    sp = f.topics["/setpoint"]
    j = np.searchsorted(sp.index.to_numpy(), tq, side="right") - 1
    np.testing.assert_array_equal(m["setpoint.x_m"].to_numpy(), sp["x_m"].to_numpy()[j])
    assert str(m["control.armed"].dtype) == "boolean"
    period = 1 / 25
    assert MAX_GAP_PERIODS * period < 0.5  # the dropout above is longer than the hold limit
