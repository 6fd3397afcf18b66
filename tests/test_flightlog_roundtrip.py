"""write_flight -> read_flight round trips, both encodings, and the type registry."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from taqs import flightlog
from taqs.flightlog._synthetic import synthetic_flight
from taqs.errors import ConfigError

ENCODINGS = ["ros2", "json"]


def _assert_same(a: flightlog.Flight, b: flightlog.Flight) -> None:
    assert a.t0_ns == b.t0_ns
    assert a.metadata == b.metadata
    assert a.types == b.types
    assert set(a.topics) == set(b.topics)
    for k in a.topics:
        pd.testing.assert_frame_equal(a.topics[k], b.topics[k], check_exact=True)
    assert a.equals(b)


@pytest.mark.parametrize("encoding", ENCODINGS)
@pytest.mark.parametrize("peer", ["hover_robust_ros2.mcap", "takeoff_landing_json.mcap"])
def test_peer_round_trip(tmp_path: Path, data_dir: Path, peer: str, encoding: str) -> None:
    src = flightlog.read_flight(data_dir / "peer" / peer)
    out = tmp_path / "out.mcap"
    flightlog.write_flight(src, out, encoding=encoding)
    back = flightlog.read_flight(out)
    assert back.encoding == encoding
    if peer.endswith("json.mcap") and encoding == "ros2":
        # sensor_msgs/Range holds float32: the JSON peer's sonar values round to float32
        for c in ("range_m", "min_range_m", "max_range_m"):
            a = src.topics["/sonar"][c].to_numpy()
            b = back.topics["/sonar"][c].to_numpy()
            np.testing.assert_array_equal(b, a.astype(np.float32).astype(np.float64))
            back.topics["/sonar"][c] = a
    _assert_same(src, back)


@pytest.mark.parametrize("encoding", ENCODINGS)
def test_synthetic_round_trip_with_nan_inf(tmp_path: Path, encoding: str) -> None:
    rng = np.random.default_rng(1)
    f = synthetic_flight(3.0, rng)
    imu = f.topics["/imu"]
    imu.iloc[5, 0] = np.nan
    imu.iloc[6, 1] = np.inf
    imu.iloc[7, 2] = -np.inf
    f.topics["/state_estimate"]["thrust1_n"] = np.nan
    out = tmp_path / "s.mcap"
    flightlog.write_flight(f, out, encoding=encoding)
    back = flightlog.read_flight(out)
    _assert_same(f, back)
    assert back.findings_for("/imu", "non_finite")


def test_outputs_are_valid_for_the_mcap_library(tmp_path: Path) -> None:
    """Our ros2 files decode with mcap-ros2-support (schemas as rosbag2 writes them)."""
    f = synthetic_flight(1.0, np.random.default_rng(2))
    out = tmp_path / "r.mcap"
    flightlog.write_flight(f, out, "ros2")
    with open(out, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        n = 0
        for _, ch, msg, dec in reader.iter_decoded_messages(topics=["/control"]):
            row = f.topics["/control"].iloc[n]
            assert dec.thrust[2] == row["thrust3_n"] and dec.armed == bool(row["armed"])
            assert msg.log_time == f.t0_ns + round(f.topics["/control"].index[n] * 1e9)
            n += 1
        assert n == len(f.topics["/control"])
        summary = reader.get_summary()
        assert summary is not None and all(c.compression == "zstd"
                                           for c in summary.chunk_indexes)
        assert {m.name for m in reader.iter_metadata()} == {"taqs.vehicle", "taqs.flight"}


def test_write_is_atomic_and_checks_columns(tmp_path: Path) -> None:
    f = synthetic_flight(1.0, np.random.default_rng(3), topics=["/imu"])
    out = tmp_path / "a.mcap"
    out.write_bytes(b"old")
    bad = flightlog.Flight(topics={"/imu": f.topics["/imu"].drop(columns=["gyro_x_rad_s"])},
                           t0_ns=f.t0_ns, types=dict(f.types))
    with pytest.raises(ConfigError, match="gyro_x_rad_s"):
        flightlog.write_flight(bad, out)
    assert out.read_bytes() == b"old"
    assert list(tmp_path.iterdir()) == [out]  # no temporary left behind
    with pytest.raises(ConfigError, match="encoding"):
        flightlog.write_flight(f, out, encoding="yaml")
    unknown = flightlog.Flight(topics={"/odd": f.topics["/imu"]}, t0_ns=0)
    with pytest.raises(ConfigError, match="/odd"):
        flightlog.write_flight(unknown, out)


EKF_DEF = """std_msgs/Header header
geometry_msgs/Vector3 innovation
float64[3] variance
float64 nis
uint8 sensor
bool accepted
int32 count
uint32 flags
string note
"""
EKF_COLS = [("innov_x_m", "innovation.x"), ("innov_y_m", "innovation.y"),
            ("innov_z_m", "innovation.z"), ("var2_m2", "variance[2]"), ("nis", "nis"),
            ("sensor", "sensor"), ("accepted", "accepted"), ("count", "count"),
            ("flags", "flags"), ("note", "note")]


@pytest.mark.parametrize("encoding", ENCODINGS)
def test_registered_type_round_trip(tmp_path: Path, encoding: str) -> None:
    mt = flightlog.register_message_type("taqs_test_msgs/msg/EkfInnovation", EKF_DEF, EKF_COLS)
    assert flightlog.registered_type("taqs_test_msgs/EkfInnovation") is mt
    n = 50
    rng = np.random.default_rng(4)
    df = pd.DataFrame({
        "innov_x_m": rng.normal(size=n), "innov_y_m": rng.normal(size=n),
        "innov_z_m": rng.normal(size=n), "var2_m2": rng.random(n), "nis": rng.random(n) * 5,
        "sensor": rng.integers(0, 3, n).astype(np.uint8), "accepted": rng.random(n) > 0.5,
        "count": rng.integers(-5, 5, n).astype(np.int32),
        "flags": rng.integers(0, 2**31, n).astype(np.uint32),
        "note": [f"n{i}" * (i % 3) for i in range(n)],
    }, index=pd.Index(np.arange(n) * 20_000_000 / 1e9, name="t_s"))  # on the ns grid
    f = synthetic_flight(1.0, rng, topics=["/imu"])
    f.topics["/ekf/innovation"] = df
    f.types["/ekf/innovation"] = mt.name
    out = tmp_path / "e.mcap"
    flightlog.write_flight(f, out, encoding=encoding)
    # a registered type is decoded when it is passed; the default set stays fixed
    assert "/ekf/innovation" not in flightlog.read_flight(out).topics
    assert mt.name not in flightlog.default_message_types()
    back = flightlog.read_flight(out, types={**flightlog.default_message_types(), mt.name: mt})
    _assert_same(f, back)
    assert back.topics["/ekf/innovation"]["count"].dtype == np.int32
    if encoding == "ros2":
        with open(out, "rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            msgs = [d for _, _, _, d in reader.iter_decoded_messages(topics=["/ekf/innovation"])]
        assert [m.note for m in msgs] == list(df["note"])
        assert [m.nis for m in msgs] == list(df["nis"])


def test_register_rejects_bad_definitions() -> None:
    with pytest.raises(ConfigError, match="no primitive field"):
        flightlog.register_message_type("taqs_test_msgs/msg/Bad", EKF_DEF, [("x", "innovation.w")])
    with pytest.raises(ConfigError, match="header"):
        flightlog.register_message_type("taqs_test_msgs/msg/Bad", "float64 x\n", [("x", "x")])
    with pytest.raises(ConfigError, match="pkg/msg/Name"):
        flightlog.register_message_type("Bad", EKF_DEF, [("nis", "nis")])
    with pytest.raises(ConfigError, match="already registered"):
        flightlog.register_message_type("sensor_msgs/msg/Imu", "std_msgs/Header header\n"
                                        "float64 x\n", [("x", "x")])


@pytest.mark.parametrize("encoding", ENCODINGS)
def test_written_file_validates_with_the_mcap_library(tmp_path: Path, encoding: str) -> None:
    """CRCs (chunks, data section, summary), statistics and indexes as the spec asks."""
    from mcap.reader import SeekingReader
    from mcap.stream_reader import StreamReader

    f = synthetic_flight(8.0, np.random.default_rng(5))
    out = tmp_path / "v.mcap"
    flightlog.write_flight(f, out, encoding=encoding, chunk_size=32 << 10)
    with open(out, "rb") as fh:
        reader = SeekingReader(fh, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        n = sum(len(df) for df in f.topics.values())
        assert summary.statistics.message_count == n
        assert len(summary.chunk_indexes) > 5
        by_topic = {c.topic: summary.statistics.channel_message_counts[c.id]
                    for c in summary.channels.values()}
        assert by_topic == {k: len(v) for k, v in f.topics.items()}
        # indexed, time-ordered iteration (uses the chunk and message indexes)
        times = [m.log_time for _, _, m in reader.iter_messages(log_time_order=True)]
        assert len(times) == n and times == sorted(times)
        seqs = [m.sequence for _, c, m in reader.iter_messages(topics=["/imu"])]
        assert seqs == list(range(len(f.topics["/imu"])))
    with open(out, "rb") as fh:  # the streaming reader checks every record and CRC
        records = list(StreamReader(fh, validate_crcs=True).records)
    assert type(records[-1]).__name__ == "Footer"


def test_empty_topics_and_empty_flight(tmp_path: Path) -> None:
    f = synthetic_flight(1.0, np.random.default_rng(6), topics=["/imu", "/sonar"])
    f.topics["/sonar"] = f.topics["/sonar"].iloc[:0]
    out = tmp_path / "e.mcap"
    flightlog.write_flight(f, out)
    back = flightlog.read_flight(out)
    _assert_same(f, back)
    empty = flightlog.Flight(metadata={"taqs.flight": {"case": "hover"}})
    flightlog.write_flight(empty, out)
    back = flightlog.read_flight(out)
    assert back.topics == {} and back.metadata == empty.metadata
