"""Hostile MCAP files made from good ones (for the tests and ``benchmarks/bench_hostile``).

Every builder takes a good log and returns bytes: its top-level records up to the data end,
with a crafted chunk spliced in, then a data end, a footer without summary and the magic. The
zero streams are compressed piece by piece, so building a 1 GiB bomb never holds 1 GiB.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

MAGIC = b"\x89MCAP0\r\n"
OP_CHUNK, OP_DATA_END, OP_FOOTER, OP_MESSAGE = 0x06, 0x0F, 0x02, 0x05


def record(op: int, content: bytes) -> bytes:
    return bytes([op]) + struct.pack("<Q", len(content)) + content


def top_records(path: Path) -> list[tuple[int, bytes]]:
    """(opcode, content) of a file's top-level records before its data end."""
    b = Path(path).read_bytes()
    pos, out = len(MAGIC), []
    while pos + 9 <= len(b):
        op = b[pos]
        (n,) = struct.unpack_from("<Q", b, pos + 1)
        if op in (OP_DATA_END, OP_FOOTER):
            break
        out.append((op, b[pos + 9:pos + 9 + n]))
        pos += 9 + n
    return out


def chunk_content(records: bytes, compression: str, *, declared: int | None = None,
                  crc: int | None = None, t: tuple[int, int] = (0, 0),
                  compressed: bytes | None = None) -> bytes:
    """A chunk record's content holding ``records`` (or an already ``compressed`` stream)."""
    if compressed is None:
        compressed = compress(records, compression)
        usize = len(records)
        crc = zlib.crc32(records) if crc is None else crc
    else:
        usize = declared if declared is not None else 0
        crc = 0 if crc is None else crc
    if declared is not None:
        usize = declared
    enc = compression.encode()
    return (struct.pack("<QQQI", t[0], t[1], usize, crc) + struct.pack("<I", len(enc)) + enc
            + struct.pack("<Q", len(compressed)) + compressed)


def compress(data: bytes, compression: str) -> bytes:
    if compression == "zstd":
        import zstandard
        return zstandard.ZstdCompressor().compress(data)
    if compression == "lz4":
        import lz4.frame
        return lz4.frame.compress(data)
    return data


def compressed_zeros(n: int, compression: str) -> bytes:
    """``n`` zero bytes (a multiple of 1 MiB), compressed as one frame, built in pieces."""
    block = bytes(1 << 20)
    if compression == "zstd":
        import zstandard
        c = zstandard.ZstdCompressor(level=1).compressobj()
        out = [c.compress(block) for _ in range(n >> 20)]
        out.append(c.flush())
        return b"".join(out)
    import lz4.frame
    lc = lz4.frame.LZ4FrameCompressor()
    parts = [lc.begin()] + [lc.compress(block) for _ in range(n >> 20)] + [lc.flush()]
    return b"".join(parts)


def assemble(records: list[tuple[int, bytes]], *, footer: bool = True) -> bytes:
    body = MAGIC + b"".join(record(op, c) for op, c in records)
    if not footer:
        return body
    return (body + record(OP_DATA_END, struct.pack("<I", 0))
            + record(OP_FOOTER, struct.pack("<QQI", 0, 0, 0)) + MAGIC)


def with_chunk(good: Path, content: bytes, *, first: bool = True) -> list[tuple[int, bytes]]:
    """The good file's records with a crafted chunk inserted before its first (or after its
    last) chunk."""
    recs = top_records(good)
    k = next(i for i, (op, _) in enumerate(recs) if op == OP_CHUNK)
    if not first:
        k = max(i for i, (op, _) in enumerate(recs) if op == OP_CHUNK) + 1
    return recs[:k] + [(OP_CHUNK, content)] + recs[k:]


def bomb(good: Path, dst: Path, n_bytes: int, compression: str = "zstd", *,
         declared: int | None = None, cut: bool = False) -> Path:
    """A chunk of ``n_bytes`` zeros (declaring ``declared``, default the truth) spliced into
    ``good``; ``cut`` ends the file halfway through the bomb's compressed stream."""
    z = compressed_zeros(n_bytes, compression)
    content = chunk_content(b"", compression, declared=n_bytes if declared is None else declared,
                            compressed=z)
    recs = with_chunk(good, content, first=not cut)
    data = assemble(recs, footer=not cut)
    if cut:
        data = data[:len(data) - len(z) // 2]
    dst.write_bytes(data)
    return dst


def chunk_records(content: bytes) -> tuple[int, int, str, bytes]:
    """(start_ns, end_ns, compression, decompressed records) of a chunk record's content."""
    t0, t1, usize, _crc, n = struct.unpack_from("<QQQII", content, 0)
    comp = content[32:32 + n].decode()
    (rlen,) = struct.unpack_from("<Q", content, 32 + n)
    data = content[40 + n:40 + n + rlen]
    if comp == "zstd":
        import zstandard
        data = zstandard.ZstdDecompressor().decompress(data, max_output_size=usize)
    elif comp == "lz4":
        import lz4.frame
        data = lz4.frame.decompress(data)
    return t0, t1, comp, data


def message_count(records: bytes) -> int:
    pos, k = 0, 0
    while pos + 9 <= len(records):
        (n,) = struct.unpack_from("<Q", records, pos + 1)
        k += records[pos] == OP_MESSAGE
        pos += 9 + n
    return k


def ulog_with_formats(good: Path, dst: Path, formats: list[str], subscribe: str) -> Path:
    """``good`` (a ULog) with the format messages ``formats`` ("name:type[n] field;...") and a
    subscription to ``subscribe`` spliced in before its first add-logged message, the data cut
    to 2 KB after it (the definitions are all the importer needs to hang)."""
    b = Path(good).read_bytes()
    pos = 16
    while True:
        size, kind = struct.unpack_from("<HB", b, pos)
        if kind == ord("A"):
            break
        pos += 3 + size
    extra = []
    for text in formats:
        body = text.encode()
        extra.append(struct.pack("<HB", len(body), ord("F")) + body)
    sub = struct.pack("<BH", 0, 65000) + subscribe.encode()
    extra.append(struct.pack("<HB", len(sub), ord("A")) + sub)
    dst.write_bytes(b[:pos] + b"".join(extra) + b[pos:pos + 2048])
    return dst


def ulog_nest_bomb(good: Path, dst: Path, depth: int = 4, n: int = 255) -> Path:
    """Formats ``nest1 = uint64_t[n]``, ``nestk = nest(k-1)[n]``: n^depth values a message."""
    fmts = [f"nest{k}:{'uint64_t' if k == 1 else f'nest{k - 1}'}[{n}] f;"
            for k in range(1, depth + 1)]
    return ulog_with_formats(good, dst, fmts, f"nest{depth}")
