"""Generic MCAP writing, vectorised: all messages of a file packed into records at once.

The counterpart of :mod:`flightlog.mcap_scan`: it knows nothing of message encodings. Given
the schemas, channels, metadata and every message (channel, time, payload) as arrays, it writes
a complete file: header, schemas and channels, metadata, zstd chunks of about ``chunk_size``
uncompressed bytes each followed by their message indexes, data end (with the data-section
CRC), and a summary (schemas, channels, statistics, metadata and chunk indexes, summary
offsets) closed by the footer with the summary CRC. Message records are packed by a compiled
loop; Python only loops over chunks.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import IO

import numpy as np
from numba import njit

from taqs.flightlog._mcap_scan import (
    MAGIC, OP_CHANNEL, OP_CHUNK, OP_CHUNK_INDEX, OP_DATA_END, OP_FOOTER, OP_HEADER,
    OP_MESSAGE_INDEX, OP_METADATA, OP_METADATA_INDEX, OP_SCHEMA, OP_STATISTICS, OP_SUMMARY_OFFSET,
)

__all__ = ["ChannelDef", "SchemaDef", "write_mcap"]


@dataclass(frozen=True)
class SchemaDef:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True)
class ChannelDef:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: Mapping[str, str] | None = None


def _s(text: str) -> bytes:
    b = text.encode("utf-8")
    return struct.pack("<I", len(b)) + b


def _map(m: Mapping[str, str]) -> bytes:
    body = b"".join(_s(k) + _s(v) for k, v in sorted(m.items()))
    return struct.pack("<I", len(body)) + body


def _record(op: int, content: bytes) -> bytes:
    return struct.pack("<BQ", op, len(content)) + content


@njit(cache=True, nogil=True)
def _pack(data: np.ndarray, starts: np.ndarray, lengths: np.ndarray, order: np.ndarray,
          chan: np.ndarray, seq: np.ndarray, log_time: np.ndarray,
          publish_time: np.ndarray):  # pragma: no cover - compiled
    """Message records in ``order``; returns the bytes and each record's offset."""
    n = order.size
    total = 0
    for k in range(n):
        total += 31 + lengths[order[k]]
    out = np.empty(total, np.uint8)
    offsets = np.empty(n, np.int64)
    p = 0
    for k in range(n):
        i = order[k]
        L = lengths[i]
        offsets[k] = p
        out[p] = 0x05
        rl = np.uint64(22 + L)
        for b in range(8):
            out[p + 1 + b] = np.uint8((rl >> np.uint64(8 * b)) & np.uint64(0xFF))
        c = np.uint64(chan[i])
        out[p + 9] = np.uint8(c & np.uint64(0xFF))
        out[p + 10] = np.uint8((c >> np.uint64(8)) & np.uint64(0xFF))
        s = np.uint64(seq[i])
        for b in range(4):
            out[p + 11 + b] = np.uint8((s >> np.uint64(8 * b)) & np.uint64(0xFF))
        lt = np.uint64(log_time[i])
        pt = np.uint64(publish_time[i])
        for b in range(8):
            out[p + 15 + b] = np.uint8((lt >> np.uint64(8 * b)) & np.uint64(0xFF))
            out[p + 23 + b] = np.uint8((pt >> np.uint64(8 * b)) & np.uint64(0xFF))
        st = starts[i]
        out[p + 31:p + 31 + L] = data[st:st + L]
        p += 31 + L
    return out, offsets


class _Out:
    """Writes through, tracking the offset and the CRC of what was written."""

    def __init__(self, fh: IO[bytes]) -> None:
        self.fh = fh
        self.pos = 0
        self.crc = 0

    def write(self, b: bytes | memoryview) -> int:
        at = self.pos
        self.fh.write(b)
        self.pos += len(b)
        self.crc = zlib.crc32(b, self.crc)
        return at


def write_mcap(fh: IO[bytes], *, profile: str, library: str, schemas: Sequence[SchemaDef],
               channels: Sequence[ChannelDef],
               metadata: Sequence[tuple[str, Mapping[str, str]]],
               channel_id: np.ndarray, log_time_ns: np.ndarray, publish_time_ns: np.ndarray,
               data: np.ndarray, starts: np.ndarray, lengths: np.ndarray,
               chunk_size: int = 1 << 20, zstd_level: int = 3) -> None:
    """Write a chunked, indexed MCAP file.

    Parameters
    ----------
    fh : binary file
        Open for writing (the caller makes it atomic).
    channel_id, log_time_ns, publish_time_ns : ndarray, shape (n,)
        Per message, in the order they are to be written (sequence numbers count per channel
        in that order).
    data, starts, lengths : ndarray
        Payload bytes (uint8) and each message's slice of them.
    chunk_size : int
        Target uncompressed bytes per chunk.
    """
    import zstandard

    n = int(channel_id.size)
    chan = channel_id.astype(np.int64)
    seq = np.zeros(n, np.int64)
    for c in np.unique(chan).tolist():
        sel = np.flatnonzero(chan == c)
        seq[sel] = np.arange(sel.size)
    order = np.arange(n, dtype=np.int64)
    recs, rec_off = _pack(data, starts.astype(np.int64), lengths.astype(np.int64), order, chan,
                          seq, log_time_ns.astype(np.int64), publish_time_ns.astype(np.int64))
    rec_len = lengths.astype(np.int64) + 31
    # chunk of each message: by the offset its record starts at
    chunk_of = rec_off // max(int(chunk_size), 1)
    bounds = np.flatnonzero(np.diff(chunk_of)) + 1
    chunk_starts = np.concatenate([[0], bounds]) if n else np.zeros(0, np.int64)
    chunk_ends = np.concatenate([bounds, [n]]) if n else np.zeros(0, np.int64)

    out = _Out(fh)
    out.write(MAGIC)
    out.write(_record(OP_HEADER, _s(profile) + _s(library)))
    schema_recs = [_record(OP_SCHEMA, struct.pack("<H", s.id) + _s(s.name) + _s(s.encoding)
                           + struct.pack("<I", len(s.data)) + s.data) for s in schemas]
    channel_recs = [_record(OP_CHANNEL, struct.pack("<HH", c.id, c.schema_id) + _s(c.topic)
                            + _s(c.message_encoding) + _map(c.metadata or {}))
                    for c in channels]
    for r in schema_recs + channel_recs:
        out.write(r)
    meta_index: list[bytes] = []
    for name, md in metadata:
        rec = _record(OP_METADATA, _s(name) + _map(md))
        at = out.write(rec)
        meta_index.append(_record(OP_METADATA_INDEX, struct.pack("<QQ", at, len(rec)) + _s(name)))
    comp = zstandard.ZstdCompressor(level=zstd_level)
    chunk_index: list[bytes] = []
    lt = log_time_ns.astype(np.int64)
    for a, b in zip(chunk_starts.tolist(), chunk_ends.tolist()):
        r0 = int(rec_off[a])
        r1 = int(rec_off[b - 1] + rec_len[b - 1])
        raw = memoryview(recs[r0:r1])
        compressed = comp.compress(raw)
        t_lo, t_hi = int(lt[a:b].min()), int(lt[a:b].max())
        content = (struct.pack("<QQQI", t_lo, t_hi, len(raw), zlib.crc32(raw)) + _s("zstd")
                   + struct.pack("<Q", len(compressed)))
        chunk_at = out.write(struct.pack("<BQ", OP_CHUNK, len(content) + len(compressed)))
        out.write(content)
        out.write(compressed)
        chunk_len = out.pos - chunk_at
        # message indexes: per channel, (log_time, offset in the uncompressed records)
        idx_offsets: dict[int, int] = {}
        idx_start = out.pos
        ch = chan[a:b]
        local = rec_off[a:b] - r0
        for c in np.unique(ch).tolist():
            sel = ch == c
            pairs = np.empty((int(sel.sum()), 2), "<u8")
            pairs[:, 0] = lt[a:b][sel]
            pairs[:, 1] = local[sel]
            body = pairs.tobytes()
            idx_offsets[c] = out.write(_record(OP_MESSAGE_INDEX, struct.pack("<HI", c, len(body))
                                               + body))
        idx_len = out.pos - idx_start
        offs_map = b"".join(struct.pack("<HQ", c, o) for c, o in sorted(idx_offsets.items()))
        chunk_index.append(_record(OP_CHUNK_INDEX, struct.pack("<QQQQ", t_lo, t_hi, chunk_at,
                                                               chunk_len)
                                   + struct.pack("<I", len(offs_map)) + offs_map
                                   + struct.pack("<Q", idx_len) + _s("zstd")
                                   + struct.pack("<QQ", len(compressed), len(raw))))
    out.write(_record(OP_DATA_END, struct.pack("<I", out.crc)))
    # summary
    summary_start = out.pos
    out.crc = 0
    groups: list[tuple[int, int, int]] = []

    def group(op: int, recs_: list[bytes]) -> None:
        if not recs_:
            return
        at = out.pos
        for r in recs_:
            out.write(r)
        groups.append((op, at, out.pos - at))

    counts = {c.id: 0 for c in channels}
    for c, k in zip(*np.unique(chan, return_counts=True)):
        counts[int(c)] = int(k)
    cmc = b"".join(struct.pack("<HQ", c, k) for c, k in sorted(counts.items()))
    stats = _record(OP_STATISTICS, struct.pack("<QHIIII", n, len(schemas), len(channels), 0,
                                               len(metadata), len(chunk_index))
                    + struct.pack("<QQ", int(lt.min()) if n else 0, int(lt.max()) if n else 0)
                    + struct.pack("<I", len(cmc)) + cmc)
    group(OP_SCHEMA, schema_recs)
    group(OP_CHANNEL, channel_recs)
    group(OP_STATISTICS, [stats])
    group(OP_METADATA_INDEX, meta_index)
    group(OP_CHUNK_INDEX, chunk_index)
    summary_offset_start = out.pos
    for op, at, length in groups:
        out.write(_record(OP_SUMMARY_OFFSET, struct.pack("<BQQ", op, at, length)))
    footer_head = struct.pack("<BQQQ", OP_FOOTER, 20, summary_start, summary_offset_start)
    crc = zlib.crc32(footer_head, out.crc)
    out.write(footer_head + struct.pack("<I", crc))
    out.write(MAGIC)
