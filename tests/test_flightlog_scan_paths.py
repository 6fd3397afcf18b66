"""The MCAP scanner's two walks (compiled kernels, and numpy/Python for a small file on a first
run) find the same records, bit for bit, on good, cut, corrupt and conformance files."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from taqs.flightlog import _mcap_scan as scan_mod
from taqs.flightlog._mcap_scan import McapScan, scan_mcap

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "data" / "samples" / "hover_robust.mcap"
CONFORMANCE = sorted((ROOT / "data" / "real" / "mcap_conformance").glob("*/*.mcap"))


def _as_plain(scan: McapScan) -> dict:
    """Every field of a scan; payload arrays as (dtype, bytes) so equality is bit-exact."""
    out = {f.name: getattr(scan, f.name) for f in dataclasses.fields(scan) if f.name != "payloads"}
    out["payloads"] = {cid: [(a.dtype.str, a.tobytes()) for a in
                             (p.data, p.starts, p.lengths, p.log_time_ns)]
                       for cid, p in scan.payloads.items()}
    return out


def _both(path: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[dict, dict]:
    got = []
    for walker in (scan_mod._COMPILED, scan_mod._PLAIN):
        monkeypatch.setattr(scan_mod, "_walker_for", lambda size, w=walker: w)
        got.append(_as_plain(scan_mcap(path)))
    return got[0], got[1]


def _variants(tmp: Path) -> list[Path]:
    """The sample, cut at several places (inside the header, a chunk, the summary), with a
    flipped byte inside a chunk (CRC or decompression error), and a bad record length."""
    data = SAMPLE.read_bytes()
    out = [SAMPLE]
    for i, cut in enumerate([20, 5000, len(data) // 2, len(data) - 100, len(data) - 3]):
        p = tmp / f"cut{i}.mcap"
        p.write_bytes(data[:cut])
        out.append(p)
    for i, at in enumerate([len(data) // 3, 200]):
        b = bytearray(data)
        b[at] ^= 0xFF
        p = tmp / f"flip{i}.mcap"
        p.write_bytes(bytes(b))
        out.append(p)
    b = bytearray(data)
    b[len(data) // 4:len(data) // 4 + 8] = b"\xff" * 8   # a record length past the file, maybe
    p = tmp / "len.mcap"
    p.write_bytes(bytes(b))
    out.append(p)
    return out


def test_both_walks_agree_on_good_cut_and_corrupt_files(tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    for p in _variants(tmp_path):
        compiled, plain = _both(p, monkeypatch)
        assert compiled == plain, p.name


def test_both_walks_agree_on_the_conformance_suite(monkeypatch: pytest.MonkeyPatch) -> None:
    assert len(CONFORMANCE) > 400
    for p in CONFORMANCE:
        compiled, plain = _both(p, monkeypatch)
        assert compiled == plain, p.name


def test_plain_steps_match_the_kernels_on_edge_records() -> None:
    """Short message records, a log time past 2**63 (wrapped to int64 as the kernel does),
    unknown opcodes and a record length past the end."""
    rng = np.random.default_rng(5)
    recs = b""
    for op, n in [(5, 30), (5, 10), (0x55, 4), (3, 0), (5, 22), (1, 7)]:
        recs += bytes([op]) + n.to_bytes(8, "little") + rng.integers(0, 256, n, np.uint8).tobytes()
    recs += bytes([5]) + (1 << 40).to_bytes(8, "little") + b"\x00" * 30   # cut: past the end
    buf = np.frombuffer(recs, np.uint8)
    a, b = scan_mod._walk(buf, 0, buf.size), scan_mod._walk_plain(buf, 0, buf.size)
    for x, y in zip(a[:3], b[:3]):
        assert x.dtype == y.dtype and np.array_equal(x, y)
    assert a[3:] == b[3:] and b[4] == 1          # one message record too short for a header
    ops, offs, lens = b[:3]
    m = ops == 5
    buf2 = bytearray(recs)
    buf2[offs[m][0] + 6:offs[m][0] + 14] = (2**64 - 5).to_bytes(8, "little")
    buf2 = np.frombuffer(bytes(buf2), np.uint8)
    for x, y in zip(scan_mod._messages(buf2, offs[m], lens[m]),
                    scan_mod._messages_plain(buf2, offs[m], lens[m])):
        assert np.array_equal(x, y)
    assert scan_mod._messages_plain(buf2, offs[m], lens[m])[1][0] == -5
    starts, plens = offs[m] + 22, lens[m] - 22
    for x, y in zip(scan_mod._gather(buf, starts, plens), scan_mod._gather_plain(buf, starts, plens)):
        assert x.dtype == y.dtype and np.array_equal(x, y)


def test_small_file_on_an_empty_cache_compiles_no_scanner(tmp_path: Path) -> None:
    """A first read of a bundled sample compiles none of the scanner's kernels (the plain walk);
    with them in numba's cache (a big file compiled them) it uses them."""
    code = (
        "import sys\n"
        "from taqs.flightlog import _mcap_scan as s, read_flight\n"
        "read_flight(sys.argv[1])\n"
        "print(len(s._walk.signatures), len(s._walk.stats.cache_hits))\n"
        "if sys.argv[2] == 'then big':\n"
        "    s.SMALL_FILE_BYTES = 0\n"
        "    read_flight(sys.argv[1])\n"
        "    print(len(s._walk.signatures), len(s._walk.stats.cache_hits))\n")
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "cache")
    out = [subprocess.run([sys.executable, "-c", code, str(SAMPLE), mode], env=env,
                          capture_output=True, text=True, check=True, timeout=300).stdout.split()
           for mode in ("then big", "small")]
    assert out[0][:2] == ["0", "0"]     # a small file: nothing compiled, nothing loaded
    assert out[0][2:] == ["1", "0"]     # a big one compiles the walk (and caches it)
    assert out[1] == ["1", "1"]         # then, in a new process, a small file loads it
