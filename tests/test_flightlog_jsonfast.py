"""The fixed-layout JSON fast path against the generic decoder (``json.loads`` semantics).

Equal means bit-equal: the fast path must give exactly the generic path's columns, or decline
(``None``) so that the generic path decides -- on every irregular or hostile value.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from taqs import flightlog
from taqs.flightlog import _jsoncodec as jsoncodec, _jsonfast as jsonfast
from taqs.flightlog._mcap_scan import ChannelPayloads
from taqs.flightlog import registered_type

IMU = "sensor_msgs/msg/Imu"


def _payloads(msgs: list[bytes]) -> ChannelPayloads:
    lengths = np.array([len(m) for m in msgs], np.int64)
    starts = np.zeros(len(msgs), np.int64)
    starts[1:] = np.cumsum(lengths)[:-1]
    data = np.frombuffer(b"".join(msgs), np.uint8).copy()
    return ChannelPayloads(data, starts, lengths, starts.copy())


def _imu(sec: int, nsec: int, gx: str, extra: str = "") -> bytes:
    return ('{"header":{"stamp":{"sec":' + str(sec) + ',"nanosec":' + str(nsec) + '},'
            '"frame_id":"base_link"},"orientation":{"x":0.0,"y":0.0,"z":0.0,"w":1.0},'
            '"orientation_covariance":[-1.0,0.0,0.0,0.0,0.0,0.0,0.0,0.0,0.0],'
            '"angular_velocity":{"x":' + gx + ',"y":-0.25,"z":3e-05},'
            '"angular_velocity_covariance":[0.0,0.0,0.0,0.0,0.0,0.0,0.0,0.0,0.0],'
            '"linear_acceleration":{"x":1,"y":-0.0,"z":9.81' + extra + '},'
            '"linear_acceleration_covariance":[0.0,0.0,0.0,0.0,0.0,0.0,0.0,0.0,0.0]}').encode()


def _generic(mtype, pay):
    jsonfast.FAST_PATH = False
    try:
        return jsoncodec.decode_channel(mtype, pay)
    finally:
        jsonfast.FAST_PATH = True


def _same(a, b) -> None:
    np.testing.assert_array_equal(a.stamp_ns, b.stamp_ns)
    assert set(a.columns) == set(b.columns)
    for c in a.columns:
        assert a.columns[c].dtype == b.columns[c].dtype, c
        # bit-equal, signed zeros included
        assert a.columns[c].tobytes() == b.columns[c].tobytes(), c


def test_floats_are_bit_exact() -> None:
    rng = np.random.default_rng(3)
    vals = list(rng.normal(size=300) * 10.0 ** rng.integers(-30, 30, size=300))
    vals += [0.0, -0.0, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308, 1e308, 0.1,
             9007199254740993.0, 123456789012345678.0, 1e22, 1e23, 2.0**-1074 * 3]
    msgs = [_imu(1700000000 + i, i * 1000, repr(float(v))) for i, v in enumerate(vals)]
    msgs.append(_imu(1, 0, "0.5", extra="0"))  # a number's text may change (9.81 -> 9.810)
    mt = registered_type(IMU)
    pay = _payloads(msgs)
    fast = jsonfast.decode_fixed_layout(mt, pay)
    assert fast is not None
    want = np.array([json.loads(m)["angular_velocity"]["x"] for m in msgs])
    assert fast.columns["gyro_x_rad_s"].tobytes() == want.tobytes()
    _same(fast, _generic(mt, pay))


@pytest.mark.parametrize("bad", [
    _imu(1, 0, "0.5").replace(b'"sec":1,', b'"sec":null,'),  # null in an integer field
    _imu(1, 0, "NaN"),                         # not JSON
    _imu(1, 0, "1e999"),                       # overflows to inf
    _imu(99999999999, 0, "0.5"),               # a stamp after 2262
    _imu(-1, 0, "0.5"),                        # before 1970
    _imu(1, 1_000_000_000, "0.5"),             # nanoseconds out of range
    _imu(1, 0, "0.5").replace(b"sec\":1,", b"sec\":1.5,"),       # float in an int field
    _imu(1, 0, "0.5").replace(b"sec\":1,", b"sec\":12345678901234567890,"),  # overflows int64
    _imu(1, 0, "0.5").replace(b"base_link", b"imu_link"),       # a changed string
    _imu(1, 0, "0.5").replace(b'"y":-0.25,', b'"y": -0.25,'),  # whitespace
    _imu(1, 0, "0.5").replace(b"[-1.0,0.0,", b"[-1.0,"),        # an array of another length
    _imu(1, 0, "01.5"),                        # a leading zero: invalid JSON
    _imu(1, 0, "1."),                          # invalid JSON
    _imu(1, 0, "0.5")[:-1],                    # truncated
])
def test_irregular_payloads_go_to_the_generic_path(bad: bytes) -> None:
    mt = registered_type(IMU)
    good = [_imu(1, i, "0.5") for i in range(3)]
    pay = _payloads(good + [bad])
    assert jsonfast.decode_fixed_layout(mt, pay) is None
    # and as the first message (the template) too
    assert jsonfast.decode_fixed_layout(mt, _payloads([bad] + good)) is None


@pytest.mark.parametrize("log", ["samples/hover_robust_json.mcap", "peer/takeoff_landing_json.mcap"])
def test_read_flight_is_unchanged(data_dir: Path, log: str) -> None:
    fast, slow = _fast_and_generic(data_dir / log)
    assert set(fast.topics) == set(slow.topics)
    for k in fast.topics:
        assert fast.topics[k].equals(slow.topics[k]), k
    assert fast.findings == slow.findings


def test_the_writer_layout_takes_the_fast_path(tmp_path: Path) -> None:
    from taqs.flightlog._mcap_scan import scan_mcap
    from taqs.flightlog._synthetic import synthetic_flight

    f = synthetic_flight(5.0, np.random.default_rng(1))
    path = tmp_path / "s.mcap"
    flightlog.write_flight(f, path, encoding="json")
    sc = scan_mcap(path)
    hits = 0
    for cid, pay in sc.payloads.items():
        mt = registered_type(f.types[sc.channels[cid].topic])
        assert mt is not None
        fast = jsonfast.decode_fixed_layout(mt, pay)
        if fast is not None:
            hits += 1
            _same(fast, _generic(mt, pay))
    assert hits == len(sc.payloads)


def _rewrite(src: Path, dst: Path, edit) -> None:
    """``src``'s messages into a new zstd-chunked MCAP (small chunks), each payload through
    ``edit(topic, index, payload) -> payload``."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    with open(src, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        msgs = [(ch.topic, ch.id, m.log_time, m.data) for _, ch, m in reader.iter_messages()]
    assert summary is not None
    count: dict[str, int] = {}
    with open(dst, "wb") as out:
        w = Writer(out, chunk_size=16384, compression=CompressionType.ZSTD)
        w.start()
        ids = {}
        for ch in summary.channels.values():
            sc = summary.schemas[ch.schema_id]
            sid = w.register_schema(sc.name, sc.encoding, sc.data)
            ids[ch.id] = w.register_channel(ch.topic, ch.message_encoding, sid)
        for topic, cid, lt, data in msgs:
            i = count[topic] = count.get(topic, -1) + 1
            w.add_message(ids[cid], log_time=lt, data=edit(topic, i, data), publish_time=lt)
        w.finish()


def _bit_equal(a: flightlog.Flight, b: flightlog.Flight) -> None:
    assert set(a.topics) == set(b.topics)
    for k in a.topics:
        fa, fb = a.topics[k], b.topics[k]
        assert list(fa.columns) == list(fb.columns), k
        assert fa.index.to_numpy().tobytes() == fb.index.to_numpy().tobytes(), k
        for c in fa.columns:
            assert fa[c].dtype == fb[c].dtype, (k, c)
            assert fa[c].to_numpy().tobytes() == fb[c].to_numpy().tobytes(), (k, c)
    assert a.findings == b.findings



def _fast_equals_generic(path: Path, monkeypatch):
    """Read ``path`` on the fast path and on the generic one, check them bit-equal; returns the
    fast read and the chunk decoder it made (created at the first JSON channel)."""
    from taqs.flightlog import _reader as reader

    made = []
    real = reader._json_direct
    monkeypatch.setattr(reader, "_json_direct", lambda cat: made.append(real(cat)) or made[-1])
    fast, slow = _fast_and_generic(path)
    _bit_equal(fast, slow)
    return fast, made[0].real


def _fast_and_generic(path: Path):
    """``path`` read on the fast path, then on the generic one (the switch restored after)."""
    fast = flightlog.read_flight(path)
    jsonfast.FAST_PATH = False
    try:
        slow = flightlog.read_flight(path)
    finally:
        jsonfast.FAST_PATH = True
    return fast, slow

def test_chunk_path_is_bit_identical_to_the_generic_path(tmp_path: Path, monkeypatch) -> None:
    """Every profile topic, NaNs (written as null), a field dropped from a few /flow messages
    and a cut last chunk: the chunk decoder and the generic path give the same bits; the
    channel off its layout is the only one read again."""
    from taqs.flightlog._synthetic import synthetic_flight

    f = synthetic_flight(12.0, np.random.default_rng(4))
    f.topics["/sonar"].iloc[::7, f.topics["/sonar"].columns.get_loc("range_m")] = np.nan
    gt = f.topics["/ground_truth"]
    gt.loc[gt.index[::3], [c for c in gt.columns if "thrust" in c]] = np.nan
    src = tmp_path / "src.mcap"
    flightlog.write_flight(f, src, encoding="json")

    def edit(topic: str, i: int, data: bytes) -> bytes:
        if topic == "/flow" and i % 50 == 17:  # drop flow_y: the generic path reads NaN
            doc = json.loads(data)
            del doc["flow_y"]
            return json.dumps(doc, separators=(",", ":")).encode()
        return data

    full = tmp_path / "edited.mcap"
    _rewrite(src, full, edit)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full.read_bytes()[: int(full.stat().st_size * 0.8)])
    fast, dec = _fast_equals_generic(cut, monkeypatch)
    assert any(x.code == "truncated" for x in fast.findings)
    flow_y = fast.topics["/flow"]["flow_y_rad_s"].to_numpy()
    assert np.isnan(flow_y).sum() == len(range(17, len(flow_y), 50))  # dropped: NaN, as generic
    assert np.isnan(fast.topics["/sonar"]["range_m"]).sum() > 10
    topics = {dec.channel_of[t]: None for t in range(len(dec.layouts))}
    assert len(topics) == len(f.topics)  # every channel claimed ...
    assert len(dec.demoted) == 1  # ... and only /flow given up


def test_a_channel_that_changes_layout_midway_is_demoted(tmp_path: Path, monkeypatch) -> None:
    """A wanted value turning into a string halfway through a long log: the chunks already
    decoded are dropped and the whole channel read the generic way (same answer)."""
    from taqs.flightlog import _reader as reader
    from taqs.flightlog._synthetic import synthetic_flight

    f = synthetic_flight(20.0, np.random.default_rng(5), topics=["/imu", "/baro"])
    src = tmp_path / "src.mcap"
    flightlog.write_flight(f, src, encoding="json")
    path = tmp_path / "late.mcap"

    def edit(topic: str, i: int, data: bytes) -> bytes:
        if topic == "/baro" and i == 300:
            doc = json.loads(data)
            doc["fluid_pressure"] = "101325"
            return json.dumps(doc, separators=(",", ":")).encode()
        return data

    _rewrite(src, path, edit)
    fast, dec = _fast_equals_generic(path, monkeypatch)
    baro = next(c for c, ch in reader.scan_mcap(path).channels.items() if ch.topic == "/baro")
    assert dec.demoted == {baro}  # given up after 300 good messages; /imu kept
    assert len(dec.layouts) == 2


def test_numbers_match_python_float() -> None:
    """The kernel's number parser and Eisel-Lemire conversion against ``float()``: random
    doubles' reprs, %e forms of every exponent, integers, exact midpoints between doubles
    (ties to even) and the edges (largest, smallest normal, 2^53 + 1). Subnormals and more than
    19 digits go to the slow path (checked: declined, never wrong)."""
    from decimal import Decimal

    rng = np.random.default_rng(9)
    raw = rng.integers(0, 2**63, size=20000, dtype=np.int64).view(np.float64)
    toks = [repr(float(v)) for v in raw[np.isfinite(raw)]]
    toks += ["%.*e" % (int(k), v) for k, v in zip(rng.integers(0, 19, 5000),
                                                   rng.normal(size=5000) * 10.0 **
                                                   rng.integers(-300, 300, 5000))]
    toks += [str(int(x)) for x in rng.integers(-10**18, 10**18, 2000)]
    for v in rng.normal(size=500) * 10.0 ** rng.integers(-20, 20, 500):
        mid = (Decimal(float(v)) + Decimal(float(np.nextafter(v, np.inf)))) / 2
        toks += [format(mid, ".16e"), format(mid, ".17e"), format(mid, "f")[:22]]
    toks += ["9007199254740993", "1.7976931348623157e308", "2.2250738585072014e-308", "5e-324",
             "1e23", "0.0", "-0.0", "0", "1e-400", "1e400", "0.000123", "123456789012345678901"]
    bufs = [t.encode() for t in toks]
    lengths = np.array([len(b) for b in bufs], np.int64)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    data = np.frombuffer(b"".join(bufs) + bytes(8), np.uint8)
    from taqs.flightlog._jsonnum import eisel_lemire, parse_number
    from numba import njit

    @njit
    def convert(data, starts, lengths):  # pragma: no cover - compiled
        out = np.zeros(starts.size)
        ok = np.zeros(starts.size, np.bool_)
        for i in range(starts.size):
            good, p, neg, w, nd, q, _ = parse_number(data, starts[i], starts[i] + lengths[i])
            if good and p == starts[i] + lengths[i] and nd <= 19:
                ok[i], v = eisel_lemire(w, q)
                out[i] = -v if neg else v
        return out, ok

    out, ok = convert(data, starts, lengths)
    want = np.array([float(t) for t in toks])
    assert ok.mean() > 0.97
    bad = [toks[i] for i in np.flatnonzero(ok & (out.view(np.int64) != want.view(np.int64)))]
    assert bad == []
    declined = {toks[i] for i in np.flatnonzero(~ok)}
    assert {"5e-324", "1e-400", "1e400", "123456789012345678901"} <= declined
