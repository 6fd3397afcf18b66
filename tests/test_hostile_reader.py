"""Hostile MCAP files (decompression bombs, impossible offsets, bad record lengths) built from a
good log: each is a finding or a one-line exit 2, never an allocation of what the file claims.

Peak memory is measured in ``python -m benchmarks hostile``, not here; these tests assert what
the reader decompressed (``McapScan.decompressed_bytes``), which bounds what it holds.
"""

from __future__ import annotations

import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

from taqs import flightlog
from benchmarks.hostile import (
    MAGIC,
    OP_CHUNK,
    assemble,
    bomb,
    chunk_content,
    chunk_records,
    message_count,
    top_records,
)
from taqs.flightlog._limits import ReadLimits, parse_size
from taqs.flightlog._mcap_scan import scan_mcap
from taqs.flightlog._synthetic import synthetic_flight
from taqs.errors import ConfigError, LogUnusableError

OP_CHUNK_INDEX = 0x08


@pytest.fixture(scope="module")
def good(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("hostile")
    f = synthetic_flight(4.0, np.random.default_rng(3))
    p = d / "good.mcap"
    flightlog.write_flight(f, p, encoding="ros2", chunk_size=64 << 10)
    return p


def _codes(flight: flightlog.Flight, code: str) -> list[str]:
    return [f.message for f in flight.findings if f.code == code]


def _rows(flight: flightlog.Flight) -> int:
    return sum(len(df) for df in flight.topics.values())


@pytest.mark.parametrize("compression", ["zstd", "lz4"])
def test_bomb_declaring_its_size_is_refused_before_allocation(good: Path, tmp_path: Path,
                                                              compression: str) -> None:
    p = bomb(good, tmp_path / "b.mcap", 256 << 20, compression)
    assert p.stat().st_size < 3 << 20
    scan = scan_mcap(p)
    # the good chunks only: the bomb was never decompressed
    assert scan.decompressed_bytes < 4 * good.stat().st_size
    f = flightlog.read_flight(p)
    msgs = _codes(f, "corrupt_chunk")
    assert len(msgs) == 1 and f"declares {256 << 20} bytes decompressed" in msgs[0]
    assert "decompression bomb" in msgs[0]
    assert _rows(f) == _rows(flightlog.read_flight(good))


@pytest.mark.parametrize("compression", ["zstd", "lz4"])
def test_bomb_lying_about_its_size_is_stopped_at_the_declared_size(good: Path, tmp_path: Path,
                                                                   compression: str) -> None:
    p = bomb(good, tmp_path / "b.mcap", 256 << 20, compression, declared=1024)
    scan = scan_mcap(p)
    assert scan.decompressed_bytes < 4 * good.stat().st_size
    msgs = _codes(flightlog.read_flight(p), "corrupt_chunk")
    want = (f"chunk at byte {msgs[0].split()[3]} skipped (decompresses to more than the 1024 "
            "bytes it declares): time range unknown")
    assert msgs == [want]


def test_bomb_in_a_cut_file_is_bounded_on_the_partial_path(good: Path, tmp_path: Path) -> None:
    for declared in (1024, 256 << 20):
        p = bomb(good, tmp_path / f"cut{declared}.mcap", 256 << 20, declared=declared, cut=True)
        scan = scan_mcap(p)
        assert scan.truncated_at is not None and scan.truncated_at < p.stat().st_size
        assert scan.decompressed_bytes <= 4 * good.stat().st_size + 1024
        f = flightlog.read_flight(p)
        assert _rows(f) == _rows(flightlog.read_flight(good))  # the bomb is the last chunk


def test_whole_file_budget_is_exit_2(good: Path, tmp_path: Path) -> None:
    """Chunks each within the limit but together beyond it: one line, exit 2."""
    assert scan_mcap(good).chunk_count > 3
    limits = ReadLimits(max_memory_bytes=16 << 20, min_budget_bytes=1 << 10, max_expansion=1.0)
    with pytest.raises(LogUnusableError, match="decompresses to more than .* the reader's "
                       "limit .*--max-memory"):
        scan_mcap(good, limits=limits)
    r = subprocess.run(["taqs", "--max-memory", "16M", "inspect", str(good)],
                       check=False, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr  # 16M is enough for the good log
    r = subprocess.run(["taqs", "inspect", "--max-memory", "lots", str(good)],
                       check=False, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 4 and r.stderr.count("\n") == 1 and "not a size" in r.stderr


def test_parse_size() -> None:
    assert parse_size("512M") == 512 << 20 and parse_size("2G") == 2 << 30
    assert parse_size("1.5GiB") == 3 << 29
    for bad in ("", "1x", "-3G", "1M", "9" * 30):
        with pytest.raises(ConfigError):
            parse_size(bad)


def _patch_chunk_index(data: bytes, offset: int) -> bytes:
    """Every chunk index of the summary pointing at ``offset``."""
    b = bytearray(data)
    foot = len(b) - len(MAGIC) - 29
    (summary_start,) = struct.unpack_from("<Q", b, foot + 9)
    pos = summary_start
    n_patched = 0
    while pos < foot:
        (n,) = struct.unpack_from("<Q", b, pos + 1)
        if b[pos] == OP_CHUNK_INDEX:
            struct.pack_into("<Q", b, pos + 9 + 16, offset)
            n_patched += 1
        pos += 9 + n
    assert n_patched
    return bytes(b)


@pytest.mark.parametrize("offset", [2**64 - 1, 2**63 + 5, 10**12])
def test_chunk_index_offsets_beyond_the_file(good: Path, tmp_path: Path, offset: int) -> None:
    data = _patch_chunk_index(good.read_bytes(), offset)
    p = tmp_path / "idx.mcap"
    p.write_bytes(data)
    assert _rows(flightlog.read_flight(p)) == _rows(flightlog.read_flight(good))
    # and with a broken record length in the data, so the reader consults the index
    b = bytearray(data)
    recs = top_records(good)
    k = next(i for i, (op, _) in enumerate(recs) if op == OP_CHUNK)
    pos = len(MAGIC) + sum(9 + len(c) for _, c in recs[:k])
    assert b[pos] == OP_CHUNK
    struct.pack_into("<Q", b, pos + 1, 2**63 + 5)
    p.write_bytes(bytes(b))
    f = flightlog.read_flight(p)
    trunc = _codes(f, "truncated")
    assert trunc and f"truncated at byte {pos} of {len(b)}" in trunc[0]  # not byte 1e12


def test_bad_record_length_keeps_the_messages_before_it(good: Path, tmp_path: Path) -> None:
    recs = top_records(good)
    k = next(i for i, (op, _) in enumerate(recs) if op == OP_CHUNK)
    t0, t1, comp, records = chunk_records(recs[k][1])
    n_good = message_count(records)
    assert n_good > 200
    bad = records + bytes([0x05]) + struct.pack("<Q", 1 << 40) + b"\x00" * 40
    content = chunk_content(bad, comp, t=(t0, t1), crc=0)
    data = assemble(recs[:k] + [(OP_CHUNK, content)] + recs[k + 1:])
    p = tmp_path / "badlen.mcap"
    p.write_bytes(data)
    f = flightlog.read_flight(p)
    assert _rows(f) == _rows(flightlog.read_flight(good))  # all messages before it kept
    msgs = _codes(f, "corrupt_chunk")
    assert len(msgs) == 1
    assert f"bad record length at byte {len(records)} of {len(bad)} decompressed" in msgs[0]
    assert "kept, the rest lost" in msgs[0]


def test_empty_record_flood_is_not_an_array_per_record(good: Path, tmp_path: Path) -> None:
    """9-byte empty records (zeros, opcode 0) are skipped, not kept one array slot each."""
    p = bomb(good, tmp_path / "zeros.mcap", 54 << 20)  # 6.3 million records, within budget
    scan = scan_mcap(p)
    assert scan.decompressed_bytes >= 54 << 20  # it was read, whole
    f = flightlog.read_flight(p)
    assert _rows(f) == _rows(flightlog.read_flight(good))
    assert not _codes(f, "corrupt_chunk")


def test_fifo_is_not_read(tmp_path: Path) -> None:
    fifo = tmp_path / "pipe.mcap"
    import os
    os.mkfifo(fifo)
    with pytest.raises(LogUnusableError, match="not a regular file"):
        scan_mcap(fifo)
    r = subprocess.run(["taqs", "inspect", str(fifo)], check=False, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2 and "not a regular file" in r.stderr


ULOG = Path(__file__).resolve().parent.parent / "data" / "real" / "ulog"


def test_ulog_nested_formats_are_bounded(tmp_path: Path) -> None:
    """255^4 uint64 per message (33 GB) made pyulog expand fields for hours: now exit 2."""
    from benchmarks.hostile import ulog_nest_bomb
    from taqs.flightlog._ulog_limits import check_ulog_formats

    good = ULOG / "pyulog_sample_appended_multiple_fmuv4pro.ulg"
    check_ulog_formats(good)  # real formats pass
    p = ulog_nest_bomb(good, tmp_path / "nest.ulg")
    with pytest.raises(LogUnusableError, match="flattens to more than 65535 bytes"):
        flightlog.import_ulog(p)
    r = subprocess.run(["taqs", "import-ulog", str(p), "--out", str(tmp_path / "o.mcap")],
                       check=False, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert "ULog format 'nest2' flattens to more than 65535 bytes" in r.stderr
    assert not (tmp_path / "o.mcap").exists()


def test_ulog_format_cycle_and_depth(tmp_path: Path) -> None:
    from benchmarks.hostile import ulog_nest_bomb, ulog_with_formats
    from taqs.flightlog._ulog_limits import check_ulog_formats

    good = ULOG / "pyulog_sample_appended_multiple_fmuv4pro.ulg"
    p = ulog_nest_bomb(good, tmp_path / "deep.ulg", depth=12, n=1)  # tiny but 12 deep
    with pytest.raises(LogUnusableError, match="nests formats more than 8 deep"):
        check_ulog_formats(p)
    p = ulog_with_formats(good, tmp_path / "cycle.ulg", ["c1:c2 a;", "c2:uint8_t b;c1 c;"], "c1")
    with pytest.raises(LogUnusableError, match="'c1' contains itself"):
        check_ulog_formats(p)
