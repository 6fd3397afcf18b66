"""The vectorised CDR decoder against the generic one and against hand-built payloads."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from taqs.flightlog import _cdr as cdr
from taqs.flightlog._columns import IMU, POINT_STAMPED, RANGE
from taqs.flightlog._mcap_scan import ChannelPayloads
from taqs.flightlog._msgdef import ros2msg_schema_text


def _payloads(items: list[bytes]) -> ChannelPayloads:
    data = np.frombuffer(b"".join(items), np.uint8).copy()
    lengths = np.array([len(x) for x in items], np.int64)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    return ChannelPayloads(data, starts, lengths, np.arange(len(items), dtype=np.int64))


def _decode(mt, items):
    leaves = {p: mt.leaves[p] for _, p in mt.columns}
    return cdr.decode_channel(mt.types, mt.name, mt, leaves, _payloads(items))


def test_big_endian_point_stamped() -> None:
    """A CDR_BE payload built by hand: 00 00 header, fields big-endian, aligned from byte 4."""
    frame = b"map\0"
    body = struct.pack(">iI", 12, 345) + struct.pack(">I", len(frame)) + frame
    body += b"\0" * ((-len(body)) % 8)  # align the doubles to 8 (relative to byte 4)
    body += struct.pack(">ddd", 1.5, -2.25, 3.0)
    res = _decode(POINT_STAMPED, [b"\x00\x00\x00\x00" + body])
    assert res.stamp_ns.tolist() == [12 * 10**9 + 345]
    assert res.columns["x_m"].tolist() == [1.5] and res.columns["y_m"].tolist() == [-2.25]


def test_frame_ids_of_different_lengths_match_the_generic_decoder() -> None:
    """Several layouts in one channel (frame_id lengths vary): grouped, each vectorised."""
    rng = np.random.default_rng(0)
    items, expected = [], []
    for i in range(60):
        vals = {p: float(rng.normal()) for _, p in IMU.columns}
        vals["header.stamp.sec"], vals["header.stamp.nanosec"] = 100 + i, 7 * i
        frame = ["", "b", "imu_link", "a_much_longer_frame_id"][i % 4]
        items.append(cdr.encode_one(IMU, vals, {"header.frame_id": frame}))
        expected.append([vals[p] for _, p in IMU.columns])
    res = _decode(IMU, items)
    np.testing.assert_array_equal(np.column_stack([res.columns[c] for c in IMU.column_names]),
                                  np.array(expected))
    assert res.stamp_ns.tolist() == [(100 + i) * 10**9 + 7 * i for i in range(60)]
    assert res.undecodable == []


def test_encoding_matches_mcap_ros2_serializer() -> None:
    """Our vectorised encoder writes the bytes mcap-ros2-support's serializer writes."""
    from types import SimpleNamespace as NS

    from mcap_ros2._dynamic import serialize_dynamic

    enc = serialize_dynamic(RANGE.name, ros2msg_schema_text(RANGE))[RANGE.name]
    stamps = np.array([1_708_730_000_123_456_789], np.int64)
    cols = {"range_m": np.array([0.75]), "min_range_m": np.array([0.03]),
            "max_range_m": np.array([4.0])}
    ours = cdr.encode_messages(RANGE, stamps, cols, "sonar")[0]
    theirs = enc(NS(header=NS(stamp=NS(sec=1_708_730_000, nanosec=123_456_789),
                              frame_id="sonar"), radiation_type=0, field_of_view=0.0,
                    min_range=0.03, max_range=4.0, range=0.75))
    assert ours == theirs


@pytest.mark.parametrize("n", [1, 7])
def test_vectorised_encoder_equals_generic_encoder(n: int) -> None:
    rng = np.random.default_rng(n)
    cols = {c: rng.normal(size=n) for c in RANGE.column_names}
    stamps = np.arange(n, dtype=np.int64) * 50_000_000 + 10**18
    fast = cdr.encode_messages(RANGE, stamps, cols, "sonar")
    for i in range(n):
        vals = {p: float(np.float32(cols[c][i])) for c, p in RANGE.columns}
        vals["header.stamp.sec"] = int(stamps[i] // 10**9)
        vals["header.stamp.nanosec"] = int(stamps[i] % 10**9)
        assert fast[i] == cdr.encode_one(RANGE, vals, {"header.frame_id": "sonar"})
