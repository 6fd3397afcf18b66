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
    path = data_dir / log
    fast = flightlog.read_flight(path)
    jsonfast.FAST_PATH = False
    try:
        slow = flightlog.read_flight(path)
    finally:
        jsonfast.FAST_PATH = True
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
