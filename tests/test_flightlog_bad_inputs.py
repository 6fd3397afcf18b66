"""Bad inputs generated from good logs: each gets its finding or error, and only project errors."""

from __future__ import annotations

import io
import json
import struct
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType, Writer

from taqs import flightlog
from taqs.flightlog._synthetic import synthetic_flight
from taqs.errors import DataQualityError, LogUnusableError, MissingFieldError, TaqsError

Msg = tuple[str, int, int, bytes]  # topic, log_time, publish_time, data


def rewrite(src: Path, dst: Path, *, schema_fn: Callable[[str, str, bytes], bytes] | None = None,
            msg_fn: Callable[[int, Msg], list[Msg]] | None = None, chunked: bool = True,
            compression: CompressionType = CompressionType.ZSTD, summary: bool = True,
            chunk_size: int = 1 << 20, drop_topics: tuple[str, ...] = ()) -> Path:
    """Copy an MCAP log through the mcap library, editing schemas and messages on the way."""
    with open(src, "rb") as fh:
        reader = make_reader(fh)
        summ = reader.get_summary()
        msgs = [(ch.topic, m.log_time, m.publish_time, m.data, sc, ch)
                for sc, ch, m in reader.iter_messages(log_time_order=False)]
        metadata = list(reader.iter_metadata())
    out = io.BytesIO()
    kw = {} if summary else dict(index_types=IndexType.NONE, repeat_channels=False,
                                 repeat_schemas=False, use_statistics=False,
                                 use_summary_offsets=False)
    w = Writer(out, chunk_size=chunk_size, compression=compression, use_chunking=chunked, **kw)
    w.start(profile="ros2", library="test")
    chan: dict[str, int] = {}
    for ch in summ.channels.values():
        if ch.topic in drop_topics:
            continue
        sc = summ.schemas[ch.schema_id]
        data = schema_fn(ch.topic, sc.name, sc.data) if schema_fn else sc.data
        sid = w.register_schema(sc.name, sc.encoding, data)
        chan[ch.topic] = w.register_channel(ch.topic, ch.message_encoding, sid)
    for md in metadata:
        w.add_metadata(md.name, md.metadata)
    for i, (topic, lt, pt, data, _, _) in enumerate(msgs):
        if topic not in chan:
            continue
        for t2, lt2, pt2, d2 in (msg_fn(i, (topic, lt, pt, data)) if msg_fn else
                                 [(topic, lt, pt, data)]):
            w.add_message(chan[t2], log_time=lt2, data=d2, publish_time=pt2)
    w.finish()
    dst.write_bytes(out.getvalue())
    return dst


@pytest.fixture(scope="module")
def small_logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("small")
    f = synthetic_flight(6.0, np.random.default_rng(7))
    out = {}
    for enc in ("ros2", "json"):
        out[enc] = d / f"small_{enc}.mcap"
        flightlog.write_flight(f, out[enc], encoding=enc)
    return out


def _read(path: Path, **kw) -> flightlog.Flight:
    try:
        return flightlog.read_flight(path, **kw)
    except TaqsError:
        raise
    except Exception as exc:  # pragma: no cover - the failure this file guards against
        pytest.fail(f"non-project exception {type(exc).__name__}: {exc}")


@pytest.mark.parametrize("variant", [
    dict(chunked=False), dict(summary=False), dict(compression=CompressionType.LZ4),
    dict(compression=CompressionType.NONE), dict(chunked=False, summary=False),
    dict(chunk_size=4096),
])
def test_container_variants_read_the_same(tmp_path: Path, peer_ros2: Path, variant) -> None:
    ref = flightlog.read_flight(peer_ros2)
    got = _read(rewrite(peer_ros2, tmp_path / "v.mcap", **variant))
    assert got.equals(ref)
    assert not [f for f in got.findings if f.severity == "error"]


@pytest.mark.parametrize("enc", ["ros2", "json"])
def test_truncation_at_many_offsets(tmp_path: Path, small_logs: dict[str, Path], enc: str) -> None:
    data = small_logs[enc].read_bytes()
    full = flightlog.read_flight(small_logs[enc])
    rows_full = {k: len(v) for k, v in full.topics.items()}
    cut_path = tmp_path / "cut.mcap"
    prev_rows = 0
    for cut in np.linspace(200, len(data) - 1, 23).astype(int).tolist():
        cut_path.write_bytes(data[:cut])
        try:
            f = _read(cut_path)
        except LogUnusableError:
            continue  # cut before any complete message
        tr = f.findings_for(code="truncated")
        if not tr:  # cut in the summary section, after all the data
            assert len(f.findings_for(code="truncated_summary")) == 1
            assert f.equals(full)
            continue
        assert len(tr) == 1 and tr[0].severity == "error"
        assert "truncated at byte" in tr[0].message
        rows = sum(len(v) for v in f.topics.values())
        assert rows >= prev_rows  # a longer prefix never yields fewer messages
        prev_rows = rows
        if rows:
            t_end = max(float(v.index.max()) for v in f.topics.values() if len(v))
            assert f"data ends at t = {t_end:.3f} s" in tr[0].message
            # every message read is the same as in the full log (a prefix of each topic)
            for k, v in f.topics.items():
                assert len(v) <= rows_full[k]
                np.testing.assert_array_equal(v.to_numpy(dtype=float),
                                              full.topics[k].iloc[:len(v)].to_numpy(dtype=float))
        with pytest.raises(DataQualityError, match="truncated"):
            flightlog.read_flight(cut_path, strict=True)
    assert prev_rows > 0.9 * sum(rows_full.values())


def test_truncation_keeps_complete_messages_of_the_cut_chunk(tmp_path: Path,
                                                            small_logs: dict[str, Path]) -> None:
    """One single chunk cut in the middle: its complete messages are recovered."""
    src = rewrite(small_logs["ros2"], tmp_path / "one.mcap", chunk_size=1 << 30)
    data = src.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    f = _read(cut)
    assert 0 < sum(len(v) for v in f.topics.values())
    assert f.findings_for(code="truncated")


@pytest.mark.parametrize("enc", ["ros2", "json"])
def test_flipped_byte_in_a_chunk(tmp_path: Path, small_logs: dict[str, Path], enc: str) -> None:
    src = rewrite(small_logs[enc], tmp_path / "c.mcap", chunk_size=64 << 10)
    data = bytearray(src.read_bytes())
    full = flightlog.read_flight(src)
    # find the 3rd chunk record and flip a byte in its compressed data
    with open(src, "rb") as fh:
        idx = make_reader(fh).get_summary().chunk_indexes
    ci = idx[2]
    data[ci.chunk_start_offset + ci.chunk_length - 50] ^= 0x5A
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(bytes(data))
    f = _read(bad)
    cc = f.findings_for(code="corrupt_chunk")
    assert len(cc) == 1
    a = (ci.message_start_time - f.t0_ns) / 1e9
    b = (ci.message_end_time - f.t0_ns) / 1e9
    assert cc[0].t_start_s == pytest.approx(a, abs=1e-9) and cc[0].t_end_s == pytest.approx(b, abs=1e-9)
    assert f"{a:.3f} to {b:.3f} s lost" in cc[0].message
    lost = sum(len(v) for v in full.topics.values()) - sum(len(v) for v in f.topics.values())
    assert lost > 0
    # the rest is intact: rows outside the lost range equal the full log's
    imu, imu_full = f.topics["/imu"], full.topics["/imu"]
    outside = (imu_full.index < a) | (imu_full.index > b)
    assert set(imu_full.index[outside]) <= set(imu.index)  # (stamps at a or b: either chunk)
    assert not set(imu.index) & set(imu_full.index[(imu_full.index > a) & (imu_full.index < b)])
    np.testing.assert_array_equal(imu.to_numpy(), imu_full.loc[imu.index].to_numpy())
    with pytest.raises(DataQualityError):
        flightlog.read_flight(bad, strict=True)


def test_all_chunks_corrupt_is_unusable(tmp_path: Path, small_logs: dict[str, Path]) -> None:
    data = bytearray(small_logs["ros2"].read_bytes())
    with open(small_logs["ros2"], "rb") as fh:
        idx = make_reader(fh).get_summary().chunk_indexes
    for ci in idx:
        data[ci.chunk_start_offset + ci.chunk_length - 20] ^= 0xFF
    bad = tmp_path / "all.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(LogUnusableError, match="corrupt"):
        _read(bad)


def test_required_topic_removed(tmp_path: Path, peer_ros2: Path) -> None:
    f = _read(rewrite(peer_ros2, tmp_path / "nf.mcap", drop_topics=("/flow",)))
    assert "/flow" not in f.topics
    mt = f.findings_for("/flow", "missing_topic")
    assert len(mt) == 1 and mt[0].severity == "warning"
    with pytest.raises(flightlog.Flight.require.__globals__["MissingTopicError"]):
        f.require("/flow", needed_by="ekf-replay")


@pytest.mark.parametrize("enc", ["ros2", "json"])
def test_schema_missing_a_field(tmp_path: Path, small_logs: dict[str, Path], enc: str) -> None:
    def schema_fn(topic: str, name: str, data: bytes) -> bytes:
        if topic != "/imu":
            return data
        if enc == "ros2":
            text = data.decode()
            main, rest = text.split("=" * 80, 1)
            main = main.replace("geometry_msgs/Vector3 linear_acceleration\n", "")
            return (main + "=" * 80 + rest).encode()
        doc = json.loads(data)
        del doc["properties"]["linear_acceleration"]
        return json.dumps(doc).encode()

    bad = rewrite(small_logs[enc], tmp_path / "s.mcap", schema_fn=schema_fn)
    with pytest.raises(MissingFieldError) as exc:
        _read(bad)
    assert str(exc.value) == (f"{bad}: /imu: schema sensor_msgs/msg/Imu has no field "
                              "linear_acceleration")
    assert exc.value.exit_code == 3 and exc.value.field == "linear_acceleration"
    # a reader that does not ask for /imu is not affected
    assert "/sonar" in _read(bad, topics=["/sonar"]).topics


def _cdr_stamp(data: bytes, stamp_ns: int) -> bytes:
    return data[:4] + struct.pack("<iI", stamp_ns // 10**9, stamp_ns % 10**9) + data[12:]


def _json_stamp(data: bytes, stamp_ns: int) -> bytes:
    m = json.loads(data)
    m["header"]["stamp"] = {"sec": stamp_ns // 10**9, "nanosec": stamp_ns % 10**9}
    return json.dumps(m).encode()


def _stamp_of(enc: str, data: bytes) -> int:
    if enc == "ros2":
        s, n = struct.unpack_from("<iI", data, 4)
    else:
        st = json.loads(data)["header"]["stamp"]
        s, n = st["sec"], st["nanosec"]
    return s * 10**9 + n


@pytest.mark.parametrize("enc", ["ros2", "json"])
def test_stamps_backwards_duplicates_and_gaps(tmp_path: Path, small_logs: dict[str, Path],
                                              enc: str) -> None:
    set_stamp = _cdr_stamp if enc == "ros2" else _json_stamp
    counter = {"imu": 0}

    def msg_fn(i: int, m: Msg) -> list[Msg]:
        topic, lt, pt, data = m
        if topic != "/imu":
            return [m]
        k = counter["imu"]
        counter["imu"] += 1
        st = _stamp_of(enc, data)
        if k == 100:
            return [(topic, lt, pt, set_stamp(data, st - 50_000_000))]  # 50 ms back
        if k == 200:
            return [m, m]  # duplicate
        if 300 <= k < 350:
            return []  # a 0.5 s gap
        if k in (400, 410, 420):
            return []  # single dropouts
        return [m]

    f = _read(rewrite(small_logs[enc], tmp_path / "t.mcap", msg_fn=msg_fn))
    imu = f.findings_for("/imu")
    codes = {x.code for x in imu}
    assert {"non_monotonic_stamp", "duplicate_stamp", "gap", "dropout"} <= codes
    gap = [x for x in imu if x.code == "gap"]
    assert len(gap) == 1 and gap[0].t_end_s - gap[0].t_start_s == pytest.approx(0.51, abs=1e-9)
    drop = [x for x in imu if x.code == "dropout"]
    # the three removed messages and the slot of the one stamped back
    assert "4 dropout(s), about 4 message(s) missing" in drop[0].message
    with pytest.raises(DataQualityError, match="non_monotonic_stamp"):
        flightlog.read_flight(tmp_path / "t.mcap", strict=True)


def test_nan_inf_and_null_values(tmp_path: Path, small_logs: dict[str, Path]) -> None:
    counter = {"n": 0}

    def msg_fn(i: int, m: Msg) -> list[Msg]:
        topic, lt, pt, data = m
        if topic != "/imu":
            return [m]
        counter["n"] += 1
        if counter["n"] in (10, 11):
            d = json.loads(data)
            d["angular_velocity"]["x"] = None
            return [(topic, lt, pt, json.dumps(d).encode())]
        if counter["n"] == 12:
            d = json.loads(data)
            d["linear_acceleration"]["z"] = float("inf")
            return [(topic, lt, pt, json.dumps(d).encode())]  # non-standard 'Infinity'
        return [m]

    f = _read(rewrite(small_logs["json"], tmp_path / "n.mcap", msg_fn=msg_fn))
    imu = f.topics["/imu"]
    assert np.isnan(imu["gyro_x_rad_s"].iloc[9:11]).all()
    assert np.isinf(imu["accel_z_m_s2"].iloc[11])
    nf = f.findings_for("/imu", "non_finite")
    assert len(nf) == 1 and "gyro_x_rad_s (2)" in nf[0].message and "accel_z_m_s2 (1)" in \
        nf[0].message
    assert not f.findings_for("/imu", "undecodable")


@pytest.mark.parametrize("enc", ["ros2", "json"])
def test_short_and_garbage_payloads(tmp_path: Path, small_logs: dict[str, Path], enc: str) -> None:
    counter = {"n": 0}

    def msg_fn(i: int, m: Msg) -> list[Msg]:
        topic, lt, pt, data = m
        if topic != "/sonar":
            return [m]
        counter["n"] += 1
        if counter["n"] == 5:
            return [(topic, lt, pt, data[: len(data) // 2])]
        if counter["n"] == 6:
            return [(topic, lt, pt, b"")]
        if counter["n"] == 7:
            return [(topic, lt, pt, b"\xff" * len(data))]
        return [m]

    src = small_logs[enc]
    full = flightlog.read_flight(src)
    f = _read(rewrite(src, tmp_path / "p.mcap", msg_fn=msg_fn))
    und = f.findings_for("/sonar", "undecodable")
    assert len(und) == 1 and und[0].severity == "error"
    assert und[0].message.startswith("3 of")
    assert len(f.topics["/sonar"]) == len(full.topics["/sonar"]) - 3
    assert len(f.topics["/imu"]) == len(full.topics["/imu"])


def test_sonar_no_echo_and_flow_quality_zero(tmp_path: Path) -> None:
    f = synthetic_flight(4.0, np.random.default_rng(9), topics=["/imu", "/sonar", "/flow"])
    s = f.topics["/sonar"]
    s.iloc[3, 0] = np.inf
    s.iloc[4, 0] = 0.01  # below min_range
    s.iloc[5, 0] = 9.0   # above max_range
    s.iloc[6, 0] = np.nan
    f.topics["/flow"]["quality"] = np.where(np.arange(len(f.topics["/flow"])) < 10, 0, 200) \
        .astype(np.uint8)
    out = tmp_path / "e.mcap"
    flightlog.write_flight(f, out)
    g = _read(out)
    ne = g.findings_for("/sonar", "sonar_no_echo")
    assert len(ne) == 1 and ne[0].message.startswith("4 of")
    assert ne[0].t_start_s == g.topics["/sonar"].index[3]
    assert not g.findings_for("/sonar", "non_finite")  # no echo is not a fault
    q0 = g.findings_for("/flow", "flow_quality_zero")
    assert len(q0) == 1 and q0[0].message.startswith("10 of")
    assert q0[0].t_end_s == g.topics["/flow"].index[9]


@pytest.mark.parametrize("content,match", [
    (b"", "empty file"),
    (b"hello, this is a text file\n" * 10, "not an MCAP file"),
    (b"\x89MCAP0\r\n", "truncated at byte 8"),
    # the magic, then garbage: not a cut file, a file that is not MCAP after its first 8 bytes
    (b"\x89MCAP0\r\n" + bytes([0xF4]) + bytes(range(256)) * 4,
     "no MCAP header record after the magic"),
    (b"\x89MCAP0\r", "not an MCAP file"),
    (b"ULog\x01\x12\x35\x01" + bytes(100), "a PX4 ULog, not an MCAP file"),
])
def test_unusable_files(tmp_path: Path, content: bytes, match: str) -> None:
    p = tmp_path / "x.mcap"
    p.write_bytes(content)
    with pytest.raises(LogUnusableError, match=match) as exc:
        _read(p)
    assert exc.value.exit_code == 2


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(LogUnusableError, match="cannot open"):
        _read(tmp_path / "nope.mcap")


def test_unknown_topics_are_ignored(tmp_path: Path, peer_ros2: Path) -> None:
    def msg_fn(i: int, m: Msg) -> list[Msg]:
        return [m]

    # an extra channel of an unknown type, and a profile topic with a wrong type
    src = rewrite(peer_ros2, tmp_path / "x.mcap", msg_fn=msg_fn)
    buf = io.BytesIO()
    w = Writer(buf)
    w.start()
    flight = flightlog.read_flight(src)
    del flight  # only to check the source reads
    sid = w.register_schema("other_msgs/msg/Thing", "ros2msg", b"int32 a\n")
    cid = w.register_channel("/thing", "cdr", sid)
    w.add_message(cid, log_time=1, data=b"\x00\x01\x00\x00\x01\x00\x00\x00", publish_time=1)
    sid2 = w.register_schema("other_msgs/msg/Thing2", "ros2msg", b"int32 a\n")
    cid2 = w.register_channel("/imu", "cdr", sid2)
    w.add_message(cid2, log_time=1, data=b"\x00\x01\x00\x00\x01\x00\x00\x00", publish_time=1)
    w.finish()
    p = tmp_path / "odd.mcap"
    p.write_bytes(buf.getvalue())
    f = _read(p)
    assert f.topics == {}
    codes = {x.code for x in f.findings}
    assert {"ignored_topic", "wrong_type"} <= codes


def test_corrupt_chunk_length_resyncs_through_the_summary(tmp_path: Path,
                                                          small_logs: dict[str, Path]) -> None:
    """A flipped byte in a chunk's record length: the chunk is lost, the chunks after it are
    found again through the summary's chunk index (not reported as a truncation)."""
    src = rewrite(small_logs["ros2"], tmp_path / "c.mcap", chunk_size=64 << 10)
    with open(src, "rb") as fh:
        idx = make_reader(fh).get_summary().chunk_indexes
    assert len(idx) > 4
    data = bytearray(src.read_bytes())
    ci = idx[2]
    data[ci.chunk_start_offset + 1 + 6] ^= 0x40  # a high byte of the u64 record length
    bad = tmp_path / "len.mcap"
    bad.write_bytes(bytes(data))
    full = flightlog.read_flight(src)
    f = _read(bad)
    assert not f.findings_for(code="truncated")
    cc = f.findings_for(code="corrupt_chunk")
    assert len(cc) == 1 and "corrupt record length" in cc[0].message
    assert cc[0].t_start_s == pytest.approx((ci.message_start_time - f.t0_ns) / 1e9, abs=1e-9)
    n_full = sum(len(v) for v in full.topics.values())
    n = sum(len(v) for v in f.topics.values())
    assert 0 < n_full - n and n > 0.6 * n_full  # one chunk of ~8 lost, the others kept
    assert float(f.topics["/imu"].index.max()) == float(full.topics["/imu"].index.max())
