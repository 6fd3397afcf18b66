"""Long logs in bounded memory: the pieces are exact where the one-pass code was.

The windowed writer and the part-by-part FlightWriter write the one-pass file byte for byte;
the reader decoding in batches gives the one-batch columns bit for bit; the JSON scan's
exact conversion of 17-18 digit mantissas equals ``json.loads``; float32 trajectory storage
differs from float64 by float32 rounding only; ``taqs simulate --imu-rate`` writes the IMU
at the rate asked. Memory and speed themselves are measured in ``benchmarks/`` (``long``,
``smoother_memory``, ``read``), not here.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from taqs.cli.main import main
from taqs.errors import ConfigError
from taqs.flightlog import FlightWriter, read_flight, write_flight
from taqs.flightlog import _jsonnum as jsonnum, _mcap_scan as mcap_scan, _writer as writer
from taqs.flightlog._synthetic import synthetic_flight


@pytest.fixture(scope="module")
def flight():
    return synthetic_flight(20.0, np.random.default_rng(11))


@pytest.mark.parametrize("encoding", ["ros2", "json"])
def test_windows_and_parts_write_the_one_pass_file(flight, tmp_path, monkeypatch,
                                                    encoding) -> None:
    one = tmp_path / "one.mcap"
    write_flight(flight, one, encoding=encoding)
    monkeypatch.setattr(writer, "WINDOW_MESSAGES", 700)  # ~25 windows, chunks across them
    win = tmp_path / "win.mcap"
    write_flight(flight, win, encoding=encoding, chunk_size=1 << 14)
    ref = tmp_path / "ref.mcap"
    monkeypatch.setattr(writer, "WINDOW_MESSAGES", 1 << 30)
    write_flight(flight, ref, encoding=encoding, chunk_size=1 << 14)
    assert win.read_bytes() == ref.read_bytes()
    parts = tmp_path / "parts.mcap"
    with FlightWriter(parts, flight, encoding) as w:
        for lo in np.arange(0.0, 21.0, 3.0):
            w.write(dataclasses.replace(flight, topics={
                t: df[(df.index >= lo) & (df.index < lo + 3.0)] for t, df in flight.topics.items()}))
    assert parts.read_bytes() == one.read_bytes()


def test_flight_writer_refuses_other_topics_and_leaves_no_file(flight, tmp_path) -> None:
    out = tmp_path / "p.mcap"
    with pytest.raises(ConfigError, match="topics differ"):
        with FlightWriter(out, flight) as w:
            w.write(dataclasses.replace(flight, topics={"/imu": flight.topics["/imu"]}))
    assert not out.exists()


@pytest.mark.parametrize("encoding", ["ros2", "json"])
def test_batched_decoding_gives_the_same_columns(flight, tmp_path, monkeypatch,
                                                 encoding) -> None:
    p = tmp_path / "f.mcap"
    write_flight(flight, p, encoding=encoding, chunk_size=1 << 14)
    whole = read_flight(p)
    monkeypatch.setattr(mcap_scan, "FLUSH_BYTES", 1 << 15)  # many batches per channel
    batched = read_flight(p)
    assert set(whole.topics) == set(batched.topics)
    for t, df in whole.topics.items():
        other = batched.topics[t]
        assert df.index.to_numpy().tobytes() == other.index.to_numpy().tobytes(), t
        for c in df.columns:
            assert df[c].dtype == other[c].dtype, (t, c)
            assert df[c].to_numpy().tobytes() == other[c].to_numpy().tobytes(), (t, c)
    assert [f.code for f in whole.findings] == [f.code for f in batched.findings]


def _texts(rng: np.random.Generator) -> list[str]:
    out = [repr(float(v)) for v in rng.normal(size=3000) * 10.0 ** rng.integers(-6, 17, 3000)]
    for _ in range(3000):
        i = int(rng.integers(2**53, 10**17))
        out += [f"{i}.0", f"{i // 10}.{i % 10}", f"{i}e-{int(rng.integers(1, 23))}"]
    # exact midpoints between neighbouring doubles above 2^53 (odd integers): ties to even
    out += [f"{2**53 + 2 * k + 1}.0" for k in range(200)]
    return out


def test_exact_conversion_of_long_mantissas_equals_json_loads() -> None:
    """Every number the compiled conversion accepts is the correctly rounded double (bit
    equal to ``json.loads``); the ones it declines go to the slow path (counted)."""
    texts = _texts(np.random.default_rng(5))
    accepted = 0
    for t in texts:
        d = np.frombuffer(t.encode(), np.uint8)
        ok, p, neg, w, nd, e10, _ = jsonnum.parse_number(d, 0, d.size)
        assert ok and p == d.size, t
        good, v = jsonnum.eisel_lemire(w, e10) if nd <= 19 else (False, 0.0)
        if good:
            accepted += 1
            want = json.loads(t)
            assert (-v if neg else v) == want, t
    assert accepted > 0.9 * len(texts)  # the fast path takes the common case


def test_float32_storage_rounds_only(data_dir: Path) -> None:
    """float32 storage: the same run, rows rounded to float32 (relative 2^-24); ``auto``
    keeps float64 for a sample flight (below 2^19 samples)."""
    from taqs.estimation import EkfConfig, run_ekf

    fl = read_flight(data_dir / "samples" / "hover_robust.mcap")
    topics = {k: v.loc[v.index < 20.0] for k, v in fl.topics.items()}
    cfg = EkfConfig(noise_adaptation_iterations=0)
    a = run_ekf(topics, cfg)
    b = run_ekf(topics, cfg, storage="float32")
    assert a.states.position_m_W.dtype == np.float64
    assert b.states.position_m_W.dtype == np.float32
    for name in ("position_m_W", "velocity_m_s_W", "quaternion_WB", "sigma", "gyro_bias_rad_s",
                 "accel_bias_m_s2"):  # the stored rows: float64 rounded to float32, nothing else
        x, y = getattr(a.states, name), getattr(b.states, name)
        np.testing.assert_array_equal(x.astype(np.float32), y, err_msg=name)
    # Euler angles and body rates are derived from the rounded rows: within a few float32
    # quaternion steps (6e-8) of the float64 ones
    np.testing.assert_allclose(b.states.euler_rad, a.states.euler_rad, rtol=0, atol=1e-6)
    np.testing.assert_allclose(b.states.body_rates_rad_s, a.states.body_rates_rad_s, rtol=0,
                               atol=1e-6)
    assert b.health.verdict == a.health.verdict


def test_simulate_writes_the_imu_at_the_rate_asked(tmp_path, capsys) -> None:
    out = tmp_path / "fast.mcap"
    assert main(["simulate", "hover", "--duration", "4", "--imu-rate", "500",
                 "--out", str(out)]) == 0
    fl = read_flight(out)
    dt = np.diff(fl.topics["/imu"].index.to_numpy())
    np.testing.assert_allclose(dt, 0.002, atol=1e-9)  # whole-nanosecond stamps
    assert len(fl.topics["/ground_truth"]) == 401  # the loop's topics stay at 100 Hz
    assert fl.metadata["taqs.flight"]["imu_resampled_hz"] == "500.0"
    assert (tmp_path / "fast.truth.json").exists()
    assert main(["simulate", "hover", "--imu-rate", "150", "--out",
                 str(tmp_path / "x.mcap")]) == 4
    assert "--imu-rate" in capsys.readouterr().err
