"""read_flight on the peer logs (an independent recorder): the profile as written."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from taqs import flightlog
from taqs.flightlog import PROFILE_TOPICS, PROFILE_TYPES
from taqs.errors import MissingTopicError

ROOT = Path(__file__).resolve().parent.parent


def _get(obj, path: str):
    for part in path.split("."):
        m = re.match(r"(\w+)(?:\[(\d+)\])?$", part)
        name, idx = m.group(1), m.group(2)
        obj = obj[name] if isinstance(obj, dict) else getattr(obj, name)
        if idx is not None:
            obj = obj[int(idx)]
    return obj


def _reference(path: Path, json_enc: bool):
    """Per-topic stamps and column values decoded by the mcap library, message by message."""
    out: dict[str, tuple[list[int], dict[str, list]]] = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        it = reader.iter_messages() if json_enc else reader.iter_decoded_messages()
        for item in it:
            if json_enc:
                _, ch, msg = item
                dec = json.loads(msg.data)
            else:
                _, ch, msg, dec = item
            mt = PROFILE_TYPES[PROFILE_TOPICS[ch.topic].type]
            stamps, cols = out.setdefault(ch.topic, ([], {c: [] for c in mt.column_names}))
            st = _get(dec, "header.stamp")
            stamps.append(_get(st, "sec") * 10**9 + _get(st, "nanosec"))
            for c, p in mt.columns:
                v = _get(dec, p)
                cols[c].append(np.nan if v is None else v)
    return out


@pytest.mark.parametrize("name,json_enc", [("hover_robust_ros2.mcap", False),
                                           ("takeoff_landing_json.mcap", True)])
def test_peer_log_matches_mcap_library(name: str, json_enc: bool) -> None:
    path = ROOT / "data" / "peer" / name
    flight = flightlog.read_flight(path)
    ref = _reference(path, json_enc)
    # a version-1 log: every topic but profile 1.1's /baro and /gnss
    assert set(flight.topics) == set(PROFILE_TOPICS) - {"/baro", "/gnss"} == set(ref)
    assert flight.encoding == ("json" if json_enc else "ros2")
    t0 = min(min(s) for s, _ in ref.values())
    assert flight.t0_ns == t0
    for topic, (stamps, cols) in ref.items():
        df = flight.topics[topic]
        assert df.index.name == "t_s"
        # the index is exactly (stamp - t0) / 1e9 in float64
        np.testing.assert_array_equal(df.index.to_numpy(),
                                      (np.array(stamps, np.int64) - t0) / 1e9)
        assert list(df.columns) == list(cols)
        for c, vals in cols.items():
            # exact: both decode the same bytes (float32 fields widen exactly to float64)
            np.testing.assert_array_equal(df[c].to_numpy(), np.array(vals, dtype=df[c].dtype),
                                          err_msg=f"{topic} {c}")
    assert flight.types["/imu"] == "sensor_msgs/msg/Imu"
    assert flight.metadata["taqs.vehicle"]["frame"] == "plus"
    assert flight.metadata["taqs.flight"]["controller"] == "robust"


def test_dtypes_and_columns_follow_architecture(peer_ros2: Path) -> None:
    """Columns exactly as the table in docs/architecture.md; quality uint8, armed bool."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    table = {}
    for line in text.splitlines():
        m = re.match(r"\| (`/[^|]+) \| `([^|]*)`", line)
        if m:
            for topic in re.findall(r"`(/\w+)`", m.group(1)):
                table[topic] = m.group(2).split()
    assert set(table) == set(PROFILE_TOPICS)
    flight = flightlog.read_flight(peer_ros2)
    for topic, cols in table.items():
        assert flightlog.profile_columns(topic) == cols
        if topic in ("/baro", "/gnss"):  # profile 1.1: not in the (version 1) peer log
            continue
        assert list(flight.topics[topic].columns) == cols
        for c in cols:
            want = {"quality": np.uint8, "armed": np.bool_}.get(c, np.float64)
            assert flight.topics[topic][c].dtype == want, (topic, c)


def test_topics_subset_and_require(peer_json: Path) -> None:
    flight = flightlog.read_flight(peer_json, topics=["/imu", "/sonar"])
    assert set(flight.topics) == {"/imu", "/sonar"}
    assert flight.require("/imu", needed_by="ekf-replay") is flight.topics["/imu"]
    with pytest.raises(MissingTopicError) as exc:
        flight.require("/control", needed_by="identify")
    assert exc.value.exit_code == 3
    assert "/control" in str(exc.value) and "identify" in str(exc.value)


def test_peer_findings(peer_ros2: Path) -> None:
    """The peer logs carry no-echo sonar readings and quality-0 flow, and nothing worse."""
    flight = flightlog.read_flight(peer_ros2, strict=True)
    codes = {f.code for f in flight.findings}
    assert {"sonar_no_echo", "flow_quality_zero"} <= codes
    assert not [f for f in flight.findings if f.severity == "error"]
    no_echo = flight.findings_for("/sonar", "sonar_no_echo")[0]
    sonar = flight.topics["/sonar"]
    n = int((~np.isfinite(sonar.range_m) | (sonar.range_m < sonar.min_range_m)
             | (sonar.range_m > sonar.max_range_m)).sum())
    assert no_echo.message.startswith(f"{n} of {len(sonar)}")
