"""Fuzzing the reader with mutated bytes of a small log: it returns or raises a project error."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from taqs import flightlog
from taqs.flightlog._synthetic import synthetic_flight
from taqs.errors import TaqsError


def _small(encoding: str, where: Path) -> bytes:
    """A 0.5 s log in chunks of 4 kB (a few), so that mutations hit one of several."""
    f = synthetic_flight(0.5, np.random.default_rng(11), topics=["/imu", "/sonar", "/flow"])
    p = where / f"seed_{encoding}.mcap"
    flightlog.write_flight(f, p, encoding=encoding, chunk_size=4096)
    return p.read_bytes()


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


@pytest.fixture(scope="module")
def seeds(workdir: Path) -> dict[str, bytes]:
    return {"ros2": _small("ros2", workdir), "json": _small("json", workdir)}

mutation = st.one_of(
    st.tuples(st.just("flip"), st.integers(0, 10**6), st.integers(0, 255)),
    st.tuples(st.just("cut"), st.integers(0, 10**6), st.just(0)),
    st.tuples(st.just("insert"), st.integers(0, 10**6), st.integers(0, 255)),
    st.tuples(st.just("delete"), st.integers(0, 10**6), st.integers(1, 64)),
)


def _mutate(data: bytes, muts: list[tuple[str, int, int]]) -> bytes:
    b = bytearray(data)
    for kind, pos, val in muts:
        if not b:
            break
        i = pos % len(b)
        if kind == "flip":
            b[i] ^= val or 1
        elif kind == "cut":
            del b[i:]
        elif kind == "insert":
            b[i:i] = bytes([val]) * (1 + pos % 9)
        else:
            del b[i:i + val]
    return bytes(b)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow],
          derandomize=True)
@given(enc=st.sampled_from(["ros2", "json"]), muts=st.lists(mutation, min_size=1, max_size=4),
       strict=st.booleans())
def test_mutated_logs_raise_only_project_errors(workdir: Path, seeds: dict[str, bytes], enc: str,
                                                muts, strict: bool) -> None:
    path = workdir / "mutated.mcap"
    path.write_bytes(_mutate(seeds[enc], muts))
    try:
        f = flightlog.read_flight(path, strict=strict)
    except TaqsError:
        return
    # what it returns is a well-formed Flight
    for topic, df in f.topics.items():
        assert df.index.name == "t_s" and df.index.dtype == np.float64
        assert list(df.columns) == flightlog.profile_columns(topic)
    for finding in f.findings:
        assert finding.severity in ("info", "warning", "error")
        assert finding.code in flightlog.FINDING_CODES


@pytest.mark.parametrize("enc", ["ros2", "json"])
def test_seed_reads_cleanly(workdir: Path, seeds: dict[str, bytes], enc: str) -> None:
    p = workdir / "seed.mcap"
    p.write_bytes(seeds[enc])
    f = flightlog.read_flight(p, strict=True)
    assert len(f.topics["/imu"]) == 51
