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

__all__ = ["ChannelDef", "McapStream", "SchemaDef", "write_mcap"]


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


class McapStream:
    """A chunked, indexed MCAP file written batch by batch in bounded memory.

    :meth:`add` takes the next messages in write order (any number per call); records are
    packed per batch and cut into chunks of about ``chunk_size`` uncompressed bytes by the
    offset each record starts at in the whole data section, the last (partial) chunk carried
    into the next batch, so the file is byte for byte the one a single batch of every message
    writes. Memory: one batch plus one chunk, the chunk indexes and per-channel counters.
    :meth:`finish` writes the data end, the summary and the footer.
    """

    def __init__(self, fh: IO[bytes], *, profile: str, library: str,
                 schemas: Sequence[SchemaDef], channels: Sequence[ChannelDef],
                 metadata: Sequence[tuple[str, Mapping[str, str]]],
                 chunk_size: int = 1 << 20, zstd_level: int = 3) -> None:
        import zstandard

        self._out = _Out(fh)
        self._chunk_size = max(int(chunk_size), 1)
        self._comp = zstandard.ZstdCompressor(level=zstd_level)
        self._schema_recs = [_record(OP_SCHEMA, struct.pack("<H", s.id) + _s(s.name)
                                     + _s(s.encoding) + struct.pack("<I", len(s.data)) + s.data)
                             for s in schemas]
        self._channel_recs = [_record(OP_CHANNEL, struct.pack("<HH", c.id, c.schema_id)
                                      + _s(c.topic) + _s(c.message_encoding)
                                      + _map(c.metadata or {})) for c in channels]
        self._n_schemas, self._n_metadata = len(schemas), len(metadata)
        self._counts = {c.id: 0 for c in channels}  # messages per channel (the next seq)
        self._n = 0
        self._t_lo: int | None = None
        self._t_hi = 0
        self._rec_pos = 0  # offset of the next record in the whole (uncompressed) data
        # the open chunk: its records, their channels, log times and offsets within it
        self._pend = np.zeros(0, np.uint8)
        self._pend_chan = np.zeros(0, np.int64)
        self._pend_lt = np.zeros(0, np.int64)
        self._pend_off = np.zeros(0, np.int64)
        self._chunk_index: list[bytes] = []
        self._meta_index: list[bytes] = []
        out = self._out
        out.write(MAGIC)
        out.write(_record(OP_HEADER, _s(profile) + _s(library)))
        for r in self._schema_recs + self._channel_recs:
            out.write(r)
        for name, md in metadata:
            rec = _record(OP_METADATA, _s(name) + _map(md))
            at = out.write(rec)
            self._meta_index.append(_record(OP_METADATA_INDEX, struct.pack("<QQ", at, len(rec))
                                            + _s(name)))

    def _sequence(self, chan: np.ndarray) -> np.ndarray:
        """Per-channel sequence numbers of the batch, continuing the counts so far."""
        seq = np.zeros(chan.size, np.int64)
        for c in np.unique(chan).tolist():
            sel = np.flatnonzero(chan == c)
            first = self._counts.get(int(c), 0)
            seq[sel] = first + np.arange(sel.size)
            self._counts[int(c)] = first + sel.size
        return seq

    def add(self, channel_id: np.ndarray, log_time_ns: np.ndarray, publish_time_ns: np.ndarray,
            data: np.ndarray, starts: np.ndarray, lengths: np.ndarray) -> None:
        """The next messages, in write order (payload ``i`` is ``data[starts[i]:][:lengths[i]]``)."""
        n = int(channel_id.size)
        if n == 0:
            return
        chan = channel_id.astype(np.int64)
        lt = log_time_ns.astype(np.int64)
        recs, rec_off = _pack(data, starts.astype(np.int64), lengths.astype(np.int64),
                              np.arange(n, dtype=np.int64), chan, self._sequence(chan), lt,
                              publish_time_ns.astype(np.int64))
        self._n += n
        self._t_lo = int(lt.min()) if self._t_lo is None else min(self._t_lo, int(lt.min()))
        self._t_hi = max(self._t_hi, int(lt.max()))
        # the batch appended to the open chunk; chunk of each record by its global offset
        p0 = self._pend.size
        recs_all = np.concatenate([self._pend, recs]) if p0 else recs
        off = np.concatenate([self._pend_off, rec_off + p0])
        chan_all = np.concatenate([self._pend_chan, chan])
        lt_all = np.concatenate([self._pend_lt, lt])
        base = self._rec_pos - p0  # global offset of recs_all[0]
        self._rec_pos += recs.size
        chunk_of = (off + base) // self._chunk_size
        cuts = np.flatnonzero(np.diff(chunk_of)) + 1
        edges = [0, *cuts.tolist()]
        for a, b in zip(edges[:-1], edges[1:]):  # every chunk but the last is complete
            self._write_chunk(recs_all[off[a]:off[b]], chan_all[a:b], lt_all[a:b],
                              off[a:b] - off[a])
        last = edges[-1]
        self._pend = recs_all[off[last]:].copy()
        self._pend_off = off[last:] - off[last]
        self._pend_chan, self._pend_lt = chan_all[last:], lt_all[last:]

    def _write_chunk(self, raw_arr: np.ndarray, ch: np.ndarray, lt: np.ndarray,
                     local: np.ndarray) -> None:
        """One zstd chunk of records ``raw_arr`` and its message indexes (per channel: log
        time and offset in the uncompressed records)."""
        out = self._out
        raw = raw_arr.data  # a memoryview of the contiguous records
        compressed = self._comp.compress(raw)
        t_lo, t_hi = int(lt.min()), int(lt.max())
        content = (struct.pack("<QQQI", t_lo, t_hi, len(raw), zlib.crc32(raw)) + _s("zstd")
                   + struct.pack("<Q", len(compressed)))
        chunk_at = out.write(struct.pack("<BQ", OP_CHUNK, len(content) + len(compressed)))
        out.write(content)
        out.write(compressed)
        chunk_len = out.pos - chunk_at
        idx_offsets: dict[int, int] = {}
        idx_start = out.pos
        for c in np.unique(ch).tolist():
            sel = ch == c
            pairs = np.empty((int(sel.sum()), 2), "<u8")
            pairs[:, 0] = lt[sel]
            pairs[:, 1] = local[sel]
            body = pairs.tobytes()
            idx_offsets[c] = out.write(_record(OP_MESSAGE_INDEX, struct.pack("<HI", c, len(body))
                                               + body))
        idx_len = out.pos - idx_start
        offs_map = b"".join(struct.pack("<HQ", c, o) for c, o in sorted(idx_offsets.items()))
        self._chunk_index.append(_record(
            OP_CHUNK_INDEX, struct.pack("<QQQQ", t_lo, t_hi, chunk_at, chunk_len)
            + struct.pack("<I", len(offs_map)) + offs_map + struct.pack("<Q", idx_len)
            + _s("zstd") + struct.pack("<QQ", len(compressed), len(raw))))

    def finish(self) -> None:
        """The open chunk, the data end, the summary and the footer (then the file is whole)."""
        if self._pend_chan.size:
            self._write_chunk(self._pend, self._pend_chan, self._pend_lt, self._pend_off)
            self._pend_chan = np.zeros(0, np.int64)
        out = self._out
        out.write(_record(OP_DATA_END, struct.pack("<I", out.crc)))
        summary_start = out.pos
        out.crc = 0
        groups: list[tuple[int, int, int]] = []
        for op, recs_ in ((OP_SCHEMA, self._schema_recs), (OP_CHANNEL, self._channel_recs),
                          (OP_STATISTICS, [self._statistics()]),
                          (OP_METADATA_INDEX, self._meta_index),
                          (OP_CHUNK_INDEX, self._chunk_index)):
            if not recs_:
                continue
            at = out.pos
            for r in recs_:
                out.write(r)
            groups.append((op, at, out.pos - at))
        summary_offset_start = out.pos
        for op, at, length in groups:
            out.write(_record(OP_SUMMARY_OFFSET, struct.pack("<BQQ", op, at, length)))
        footer_head = struct.pack("<BQQQ", OP_FOOTER, 20, summary_start, summary_offset_start)
        crc = zlib.crc32(footer_head, out.crc)
        out.write(footer_head + struct.pack("<I", crc))
        out.write(MAGIC)

    def _statistics(self) -> bytes:
        cmc = b"".join(struct.pack("<HQ", c, k) for c, k in sorted(self._counts.items()))
        t_lo = self._t_lo if self._t_lo is not None else 0
        return _record(OP_STATISTICS, struct.pack("<QHIIII", self._n, self._n_schemas,
                                                  len(self._channel_recs), 0, self._n_metadata,
                                                  len(self._chunk_index))
                       + struct.pack("<QQ", t_lo, self._t_hi) + struct.pack("<I", len(cmc))
                       + cmc)


def write_mcap(fh: IO[bytes], *, profile: str, library: str, schemas: Sequence[SchemaDef],
               channels: Sequence[ChannelDef],
               metadata: Sequence[tuple[str, Mapping[str, str]]],
               channel_id: np.ndarray, log_time_ns: np.ndarray, publish_time_ns: np.ndarray,
               data: np.ndarray, starts: np.ndarray, lengths: np.ndarray,
               chunk_size: int = 1 << 20, zstd_level: int = 3) -> None:
    """Write a chunked, indexed MCAP file of every message at once (:class:`McapStream`).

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
    stream = McapStream(fh, profile=profile, library=library, schemas=schemas,
                        channels=channels, metadata=metadata, chunk_size=chunk_size,
                        zstd_level=zstd_level)
    stream.add(channel_id, log_time_ns, publish_time_ns, data, starts, lengths)
    stream.finish()
