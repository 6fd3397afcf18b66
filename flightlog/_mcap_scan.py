"""Generic MCAP record scanning: records, chunks, compression; nothing about message encodings.

:func:`scan_mcap` walks a file once (memory-mapped, read-only) and returns its schemas,
channels, metadata records and, for the channels a caller wants, every message payload
gathered per channel into one contiguous byte array (:class:`ChannelPayloads`). The record walk
is compiled with numba, so the per-message work in Python is zero: the decoders
(:mod:`flightlog.cdr`, :mod:`flightlog.jsoncodec`) then decode whole channels at once. A small
file (:data:`SMALL_FILE_BYTES`) read while those kernels are in no cache yet (a first run) is
walked by the same steps in numpy and Python instead: compiling would cost more than it saves.

It reads chunked and unchunked files, with or without a summary section or message indexes,
chunks compressed with zstd, lz4 or not at all. It is tolerant:

- a file cut short (the battery died) yields every complete record before the cut, and the
  complete messages of a cut chunk (its compressed stream is decoded as far as it goes);
  :attr:`McapScan.truncated_at` is the byte offset where the data ends;
- a chunk whose decompression fails or whose CRC does not match is skipped and listed in
  :attr:`McapScan.corrupt_chunks` with its log-time range.

Format reference: https://mcap.dev/spec (opcodes below).
"""

from __future__ import annotations

import mmap
import os
import stat
import struct
import zlib
from collections.abc import Callable
from contextvars import ContextVar
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Protocol

import numpy as np
from numba import njit

from taqs.flightlog._limits import ReadLimits, read_limits
from taqs.errors import LogUnusableError
from taqs.progress import ProgressCallback

__all__ = [
    "MAGIC",
    "Channel",
    "ChannelPayloads",
    "CorruptChunk",
    "DirectSink",
    "McapScan",
    "Schema",
    "scan_mcap",
]

MAGIC = b"\x89MCAP0\r\n"

OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_ATTACHMENT, OP_ATTACHMENT_INDEX = 0x07, 0x08, 0x09, 0x0A
OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX, OP_SUMMARY_OFFSET, OP_DATA_END = (
    0x0B, 0x0C, 0x0D, 0x0E, 0x0F)

_MSG_HEADER = 22  # channel_id u16, sequence u32, log_time u64, publish_time u64


@dataclass(frozen=True)
class Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True)
class Channel:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]


@dataclass
class ChannelPayloads:
    """All payloads of one channel, in file order, concatenated.

    ``data[starts[i]:starts[i] + lengths[i]]`` is message ``i``; ``log_time_ns[i]`` its MCAP
    log time.
    """

    data: np.ndarray          # uint8 (total,)
    starts: np.ndarray        # int64 (n,)
    lengths: np.ndarray       # int64 (n,)
    log_time_ns: np.ndarray   # int64 (n,)

    def __len__(self) -> int:
        return int(self.starts.size)

    def payload(self, i: int) -> bytes:
        s = int(self.starts[i])
        return self.data[s:s + int(self.lengths[i])].tobytes()


@dataclass(frozen=True)
class CorruptChunk:
    """A chunk that was skipped: file offset, log-time range (ns) and why."""

    offset: int
    start_ns: int
    end_ns: int
    reason: str


@dataclass
class McapScan:
    """What :func:`scan_mcap` found in a file."""

    path: str
    size: int
    profile: str = ""
    library: str = ""
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: list[tuple[str, dict[str, str]]] = field(default_factory=list)
    message_counts: dict[int, int] = field(default_factory=dict)
    log_time_range: dict[int, tuple[int, int]] = field(default_factory=dict)
    chunk_count: int = 0
    compressions: set[str] = field(default_factory=set)
    attachment_count: int = 0
    has_summary: bool = False
    has_message_index: bool = False
    truncated_at: int | None = None
    summary_truncated_at: int | None = None  # cut after the data section: all data present
    corrupt_chunks: list[CorruptChunk] = field(default_factory=list)
    orphan_messages: int = 0  # messages on a channel id never defined
    decompressed_bytes: int = 0  # chunk records decompressed and kept so far
    limits: ReadLimits = field(default_factory=read_limits)

    @property
    def decompress_budget(self) -> int:
        """Decompressed bytes the whole file may produce (:mod:`flightlog.limits`)."""
        return self.limits.decompress_budget(self.size)
    payloads: dict[int, ChannelPayloads] = field(default_factory=dict)


# --------------------------------------------------------------------------- compiled walk

@njit(cache=True, nogil=True)
def _walk(buf: np.ndarray, start: int, end: int):  # pragma: no cover - compiled
    """Records in ``buf[start:end]``: opcodes, content offsets, content lengths, stop offset,
    and how many message records were too short to hold a message header.

    Only records the reader handles are returned (opcodes 0x01-0x0F; message records of at
    least 22 bytes): the arrays are bounded by what the bytes can hold (a message record takes
    31 bytes or more), whatever the record count a hostile file packs in (1 GiB of zeros is
    119 million empty records).
    """
    # first pass: count complete records
    pos = start
    k = 0
    while pos + 9 <= end:
        length = np.uint64(0)
        for i in range(8):
            length |= np.uint64(buf[pos + 1 + i]) << np.uint64(8 * i)
        if length > np.uint64(end - pos - 9):
            break
        op = buf[pos]
        if 1 <= op <= 15 and not (op == 5 and length < np.uint64(22)):
            k += 1
        pos += 9 + np.int64(length)  # type: ignore[assignment]
    stop = pos
    ops = np.empty(k, np.uint8)
    offs = np.empty(k, np.int64)
    lens = np.empty(k, np.int64)
    pos = start
    j = 0
    short = 0
    while pos < stop:
        length = np.uint64(0)
        for i in range(8):
            length |= np.uint64(buf[pos + 1 + i]) << np.uint64(8 * i)
        op = buf[pos]
        if 1 <= op <= 15 and not (op == 5 and length < np.uint64(22)):
            ops[j] = op
            offs[j] = pos + 9
            lens[j] = np.int64(length)
            j += 1
        elif op == 5:
            short += 1
        pos += 9 + np.int64(length)  # type: ignore[assignment]
    return ops, offs, lens, stop, short


@njit(cache=True, nogil=True)
def _messages(buf: np.ndarray, offs: np.ndarray, lens: np.ndarray):  # pragma: no cover
    """channel ids (-1 if the record is too short) and log times of message records."""
    n = offs.size
    ch = np.empty(n, np.int64)
    lt = np.empty(n, np.int64)
    for j in range(n):
        o = offs[j]
        if lens[j] < 22:
            ch[j] = -1
            lt[j] = 0
            continue
        ch[j] = np.int64(buf[o]) | (np.int64(buf[o + 1]) << 8)
        t = np.uint64(0)
        for i in range(8):
            t |= np.uint64(buf[o + 6 + i]) << np.uint64(8 * i)
        lt[j] = np.int64(t)
    return ch, lt


@njit(cache=True, nogil=True)
def _gather(buf: np.ndarray, starts: np.ndarray, lens: np.ndarray):  # pragma: no cover
    total = 0
    for j in range(starts.size):
        total += lens[j]
    out = np.empty(total, np.uint8)
    new_starts = np.empty(starts.size, np.int64)
    p = 0
    for j in range(starts.size):
        s = starts[j]
        n = lens[j]
        new_starts[j] = p
        for i in range(n):  # a loop, not a slice assignment: no shape-error code to compile
            out[p + i] = buf[s + i]
        p += n
    return out, new_starts


# The same three steps in numpy and Python, for a small file on a first run: compiling the
# kernels above costs about 1.3-1.5 s CPU once (then numba's cache loads them in milliseconds),
# plus numba's own start-up (0.5 s) for a command that compiles nothing else; the plain walk
# costs 1-2 us more per message than the compiled one, 0.03-0.1 s for a bundled sample
# (35,000-50,000 messages). Same results, bit for bit (tests/test_flightlog_scan_paths.py).

_RECORD_HEAD = struct.Struct("<BQ")  # opcode u8, content length u64


def _walk_plain(buf: np.ndarray, start: int, end: int
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, int]:
    """:func:`_walk` in Python."""
    unpack, data = _RECORD_HEAD.unpack_from, buf.data   # the array's bytes, no copy
    ops: list[int] = []
    offs: list[int] = []
    lens: list[int] = []
    pos, short = start, 0
    while pos + 9 <= end:
        op, length = unpack(data, pos)
        if length > end - pos - 9:
            break
        if 1 <= op <= 15 and not (op == 5 and length < 22):
            ops.append(op)
            offs.append(pos + 9)
            lens.append(length)
        elif op == 5:
            short += 1
        pos += 9 + length
    return (np.array(ops, np.uint8), np.array(offs, np.int64), np.array(lens, np.int64),
            pos, short)


def _messages_plain(buf: np.ndarray, offs: np.ndarray, lens: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_messages` in numpy."""
    ch = np.full(offs.size, -1, np.int64)
    lt = np.zeros(offs.size, np.int64)
    ok = lens >= 22
    o = offs[ok]
    ch[ok] = buf[o].astype(np.int64) | (buf[o + 1].astype(np.int64) << 8)
    # the log time: 8 little-endian bytes at offset 6, wrapped to int64 as the kernel does
    lt[ok] = buf[o[:, None] + np.arange(6, 14)].view("<i8")[:, 0]
    return ch, lt


def _gather_plain(buf: np.ndarray, starts: np.ndarray, lens: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_gather` in numpy, one slice per message."""
    new_starts = np.zeros(starts.size, np.int64)
    if starts.size > 1:
        np.cumsum(lens[:-1], out=new_starts[1:])
    out = np.empty(int(lens.sum()), np.uint8)
    for s, p, n in zip(starts.tolist(), new_starts.tolist(), lens.tolist()):
        out[p:p + n] = buf[s:s + n]
    return out, new_starts


class _Walker(NamedTuple):
    """The record walk, message headers and payload gathering of one scan."""

    walk: Callable[..., Any]
    messages: Callable[..., Any]
    gather: Callable[..., Any]


_COMPILED = _Walker(_walk, _messages, _gather)
_PLAIN = _Walker(_walk_plain, _messages_plain, _gather_plain)
#: the walker of the scan running in this thread / context (set by :func:`_scan`)
_walker: ContextVar[_Walker] = ContextVar("taqs_mcap_walker", default=_COMPILED)

#: a file at most this big is walked by :data:`_PLAIN` unless the kernels are compiled already
#: (in this process or numba's on-disk cache): 16 MiB at the samples' 10,000 messages per MB is
#: 170,000 messages, 0.2-0.4 s more than compiled, against 1.3-1.5 s of compiling (the bundled
#: samples are 3-5 MB)
SMALL_FILE_BYTES = 16 << 20


def _scan_kernels() -> list[Any]:
    """The three kernels with the signatures :func:`_scan` calls them with (``jit.Kernel``)."""
    from numba import types as nt

    from taqs.jit import Kernel

    buf = nt.Array(nt.uint8, 1, "C", readonly=True)
    i1 = nt.Array(nt.int64, 1, "C")
    return [Kernel("flightlog.walk", _walk, (buf, nt.int64, nt.int64)),
            Kernel("flightlog.messages", _messages, (buf, i1, i1)),
            Kernel("flightlog.gather", _gather, (buf, i1, i1))]


def _walker_for(size: int) -> _Walker:
    """The compiled walk for a big file, or when its kernels need no compiling (compiled in
    this process, or in numba's on-disk cache); the plain one otherwise."""
    if size > SMALL_FILE_BYTES:
        return _COMPILED
    from taqs.jit import cached

    return _COMPILED if cached(_scan_kernels()) else _PLAIN


# --------------------------------------------------------------------------- record parsing

class _Cursor:
    __slots__ = ("b", "end", "p")

    def __init__(self, b: memoryview | bytes, p: int = 0, end: int | None = None) -> None:
        self.b = b
        self.p = p
        self.end = len(b) if end is None else end

    def _need(self, n: int) -> None:
        if self.p + n > self.end:
            raise ValueError("record content too short")

    def u16(self) -> int:
        self._need(2)
        v = struct.unpack_from("<H", self.b, self.p)[0]
        self.p += 2
        return v

    def u32(self) -> int:
        self._need(4)
        v = struct.unpack_from("<I", self.b, self.p)[0]
        self.p += 4
        return v

    def u64(self) -> int:
        self._need(8)
        v = struct.unpack_from("<Q", self.b, self.p)[0]
        self.p += 8
        return v

    def raw(self, n: int) -> bytes:
        self._need(n)
        v = bytes(self.b[self.p:self.p + n])
        self.p += n
        return v

    def string(self) -> str:
        return self.raw(self.u32()).decode("utf-8", errors="replace")

    def bytes32(self) -> bytes:
        return self.raw(self.u32())

    def strmap(self) -> dict[str, str]:
        n = self.u32()
        end = self.p + n
        self._need(n)
        out: dict[str, str] = {}
        while self.p < end:
            k = self.string()
            out[k] = self.string()
        return out


#: payload bytes of one channel handed to ``scan_mcap``'s ``flush`` at a time
FLUSH_BYTES = 1 << 26

#: :meth:`DirectSink.claim` answers: gather the channel's payloads as usual, hand its records
#: to the sink, or drop them (the sink gave up on the channel)
DIRECT_GATHER, DIRECT_TAKE, DIRECT_DROP = 0, 1, -1


class DirectSink(Protocol):
    """``scan_mcap``'s ``direct`` hook: decodes wanted channels straight from the buffer the
    records are in (the decompressed chunk, or the file), so their payloads are never
    gathered."""

    def claim(self, scan: McapScan, cid: int, buf: np.ndarray, start: int,
              length: int) -> int:
        """DIRECT_GATHER / DIRECT_TAKE / DIRECT_DROP for channel ``cid`` (the payload of
        this batch's first message at ``buf[start:start + length]``)."""
        ...

    def decode(self, buf: np.ndarray, starts: np.ndarray, lengths: np.ndarray,
               groups: list[tuple[int, np.ndarray]]) -> None:
        """Decode the payloads ``buf[starts[j]:starts[j] + lengths[j]]`` of the records
        ``j`` in ``groups`` (channel, record indices in file order)."""
        ...


class _Collector:
    """Accumulates per-channel payload pieces chunk by chunk."""

    def __init__(self, scan: McapScan, want: Callable[[Channel, Schema | None], bool] | None,
                 flush: Callable[[McapScan, int, ChannelPayloads], None] | None = None,
                 direct: DirectSink | None = None):
        self.scan = scan
        self.want_fn = want
        self.wanted: dict[int, bool] = {}
        self.pieces: dict[int, list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]] = {}
        self.flush_fn = flush
        self.held: dict[int, int] = {}  # payload bytes held per channel (with flush)
        self.direct = direct

    def want(self, cid: int) -> bool:
        w = self.wanted.get(cid)
        if w is None:
            ch = self.scan.channels.get(cid)
            if ch is None:
                return False  # not yet defined: decided once it is
            w = True if self.want_fn is None else bool(
                self.want_fn(ch, self.scan.schemas.get(ch.schema_id)))
            self.wanted[cid] = w
        return w

    def add(self, buf: np.ndarray, offs: np.ndarray, lens: np.ndarray) -> None:
        """Message records at content offsets ``offs`` of ``buf``."""
        if offs.size == 0:
            return
        ch, lt = _walker.get().messages(buf, offs, lens)
        bad = ch < 0
        if bad.any():
            self.scan.orphan_messages += int(bad.sum())
        # group by channel with one stable sort (a mask per channel was O(channels x
        # messages): 65,000 channels took minutes)
        order = np.argsort(ch, kind="stable")
        order = order[~bad[order]]
        ids, first, counts = np.unique(ch[order], return_index=True, return_counts=True)
        taken: list[tuple[int, np.ndarray]] = []  # records the direct sink decodes
        for cid, a, cnt in zip(ids.tolist(), first.tolist(), counts.tolist()):
            sel = order[a:a + cnt]  # this channel's records, in file order
            tl = lt[sel]
            if cid not in self.scan.channels:
                self.scan.orphan_messages += cnt
                continue
            sc = self.scan
            sc.message_counts[cid] = sc.message_counts.get(cid, 0) + cnt
            lo, hi = int(tl.min()), int(tl.max())
            old = sc.log_time_range.get(cid)
            sc.log_time_range[cid] = (lo, hi) if old is None else (min(old[0], lo), max(old[1], hi))
            if not self.want(cid):
                continue
            if self.direct is not None:
                o = int(offs[sel[0]])
                how = self.direct.claim(sc, cid, buf, o + _MSG_HEADER, int(lens[sel[0]]) - _MSG_HEADER)
                if how == DIRECT_TAKE:
                    taken.append((cid, sel))
                    continue
                if how == DIRECT_DROP:
                    continue
            starts = offs[sel] + _MSG_HEADER
            plens = lens[sel] - _MSG_HEADER
            data, new_starts = _walker.get().gather(buf, starts, plens)
            self.pieces.setdefault(cid, []).append((data, new_starts, plens, tl))
            if self.flush_fn is not None:
                self.held[cid] = self.held.get(cid, 0) + data.size
                if self.held[cid] >= FLUSH_BYTES:
                    self._flush(cid)
        if taken:
            assert self.direct is not None
            self.direct.decode(buf, offs + _MSG_HEADER, lens - _MSG_HEADER, taken)

    def _flush(self, cid: int) -> None:
        assert self.flush_fn is not None
        self.held[cid] = 0
        pieces = self.pieces.pop(cid, [])
        if pieces:
            self.flush_fn(self.scan, cid, self._merge(pieces))

    @staticmethod
    def _merge(pieces: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]
               ) -> ChannelPayloads:
        if len(pieces) == 1:
            d, s, n, t = pieces[0]
        else:
            sizes = np.cumsum([0] + [p[0].size for p in pieces[:-1]])
            d = np.concatenate([p[0] for p in pieces])
            s = np.concatenate([p[1] + off for p, off in zip(pieces, sizes)])
            n = np.concatenate([p[2] for p in pieces])
            t = np.concatenate([p[3] for p in pieces])
        return ChannelPayloads(d, s, n, t)

    def finish(self) -> None:
        if self.flush_fn is not None:
            for cid in list(self.pieces):
                self._flush(cid)
            return
        for cid, pieces in self.pieces.items():
            self.scan.payloads[cid] = self._merge(pieces)
            pieces.clear()


class _TooLarge(Exception):
    """A chunk's stream produced more than it may (its declared size, or the budget)."""


def _decompress(compression: str, data: bytes | memoryview, cap: int, partial: bool) -> bytes:
    """Decompress a chunk's records as a stream, never producing more than ``cap`` bytes.

    A complete chunk is decoded into a buffer of exactly ``cap`` (its declared, already
    bounded, size) bytes; one byte more raises :class:`_TooLarge`. A cut stream (``partial``)
    yields what decodes, at most ``cap`` bytes.
    """
    if compression == "":
        if len(data) > cap:
            raise _TooLarge(len(data))
        return bytes(data)
    if compression == "zstd":
        import zstandard
        if not partial and cap <= 1 << 26 and zstandard.frame_content_size(data) == cap:
            # one call into a buffer of the declared (already bounded, at most 64 MiB, as
            # the stream's pieces below) size, which the frame header states too; anything
            # unusual (more or less data, trailing bytes, a corrupt frame) is left to the
            # stream below, which decides as it always did
            try:
                out = zstandard.ZstdDecompressor().decompress(data, allow_extra_data=False)
                if len(out) == cap:
                    return out
            except zstandard.ZstdError:
                pass
        pieces: list[bytes] = []
        got = 0
        # a whole chunk in pieces of up to cap + 1 bytes: one piece, no copy; a cut one in
        # 1 MiB pieces (what decoded before the cut is kept)
        size = (1 << 20) if partial else min(cap + 1, 1 << 26)
        try:
            for piece in zstandard.ZstdDecompressor().read_to_iter(data, write_size=size):
                got += len(piece)
                if got > cap:
                    raise _TooLarge(got)
                pieces.append(piece)
        except zstandard.ZstdError:
            if not partial:
                raise
        return pieces[0] if len(pieces) == 1 else b"".join(pieces)
    if compression == "lz4":
        import lz4.frame
        dec = lz4.frame.LZ4FrameDecompressor()
        try:
            res = dec.decompress(bytes(data), max_length=cap + 1)
        except RuntimeError:
            if not partial:
                raise
            return b""
        if len(res) > cap:
            raise _TooLarge(len(res))
        if not partial and not dec.eof:
            raise ValueError("lz4 frame incomplete")
        return res
    raise ValueError(f"unsupported chunk compression {compression!r}")


def _records(scan: McapScan, col: _Collector, buf: np.ndarray, mv: memoryview,
             ops: np.ndarray, offs: np.ndarray, lens: np.ndarray, *, top: bool,
             on_chunk: Callable[[int, int, int], None] | None = None) -> bool:
    """Handle a run of records; returns True when the footer / data end was reached."""
    is_msg = ops == OP_MESSAGE
    # definitions first within the run, so messages after them find their channel
    other = np.flatnonzero(~is_msg)
    for j in other.tolist():
        op = int(ops[j])
        o = int(offs[j])
        n = int(lens[j])
        cur = _Cursor(mv, o, o + n)
        try:
            if op == OP_SCHEMA:
                sid = cur.u16()
                name = cur.string()
                enc = cur.string()
                data = cur.bytes32()
                if sid != 0:
                    scan.schemas.setdefault(sid, Schema(sid, name, enc, data))
            elif op == OP_CHANNEL:
                cid = cur.u16()
                sid = cur.u16()
                topic = cur.string()
                enc = cur.string()
                md = cur.strmap()
                scan.channels.setdefault(cid, Channel(cid, sid, topic, enc, md))
            elif not top:
                continue
            elif op == OP_HEADER:
                scan.profile = cur.string()
                scan.library = cur.string()
            elif op == OP_METADATA:
                name = cur.string()
                scan.metadata.append((name, cur.strmap()))
            elif op == OP_ATTACHMENT:
                scan.attachment_count += 1
            elif op == OP_MESSAGE_INDEX:
                scan.has_message_index = True
            elif op == OP_CHUNK and on_chunk is not None:
                on_chunk(j, o, n)
            elif op in (OP_DATA_END, OP_FOOTER):
                # messages of this run before it were already handled below
                return True
        except ValueError:
            if op in (OP_SCHEMA, OP_CHANNEL, OP_METADATA, OP_HEADER):
                continue  # a malformed definition: its messages become orphans
            raise
    return False


def scan_mcap(path: str | os.PathLike[str],
              want: Callable[[Channel, Schema | None], bool] | None = None,
              progress: ProgressCallback | None = None,
              limits: ReadLimits | None = None,
              flush: Callable[[McapScan, int, ChannelPayloads], None] | None = None,
              direct: DirectSink | None = None) -> McapScan:
    """Walk an MCAP file and gather the payloads of the wanted channels.

    Parameters
    ----------
    path : path-like
        The MCAP file; opened read-only.
    want : callable, optional
        ``want(channel, schema) -> bool``: whose payloads to keep (all when None). Every
        channel is still counted.
    progress : callable, optional
        ``progress(bytes_done, bytes_total)``.
    flush : callable, optional
        ``flush(scan, channel_id, payloads)``: handed each wanted channel's payloads in
        file order, in batches of about :data:`FLUSH_BYTES` (and the rest at the end),
        instead of keeping them in ``scan.payloads``: a reader that decodes each batch holds
        one batch of payloads at a time, not the whole file's.
    direct : DirectSink, optional
        Decodes the wanted channels it claims straight from the chunk buffers (see
        :class:`DirectSink`); their payloads are neither gathered nor flushed.
    limits : ReadLimits, optional
        Bounds on decompression (default :func:`flightlog._limits.read_limits`). A chunk
        declaring or producing more is a corrupt chunk; a file whose chunks together exceed
        the budget is refused.

    Returns
    -------
    McapScan

    Raises
    ------
    LogUnusableError
        If the file is empty, does not start with the MCAP magic, cannot be opened, is not a
        regular file, or decompresses beyond ``limits``.
    """
    p = os.fspath(path)
    try:
        st = os.stat(p)
        if not stat.S_ISREG(st.st_mode):  # a FIFO or device would block or never end
            raise LogUnusableError("not a regular file", path=p)
        size = st.st_size
        fh = open(p, "rb")
    except OSError as exc:
        raise LogUnusableError(f"cannot open: {exc.strerror or exc}", path=p) from None
    with fh:
        if size == 0:
            raise LogUnusableError("empty file", path=p)
        head = fh.read(len(MAGIC))
        if head.startswith(b"ULog"):
            raise LogUnusableError("a PX4 ULog, not an MCAP file: convert it with "
                                   "'taqs import-ulog'", path=p)
        if size < len(MAGIC):
            raise LogUnusableError("not an MCAP file (shorter than the magic bytes)", path=p)
        if head != MAGIC:
            raise LogUnusableError("not an MCAP file (no MCAP magic at the start)", path=p)
        mm = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
        token = _walker.set(_walker_for(size))
        try:
            return _scan(p, size, mm, want, progress, limits or read_limits(), flush, direct)
        finally:
            _walker.reset(token)
            try:
                mm.close()
            except BufferError:  # pragma: no cover - a view escaped; the GC closes it
                pass


def _summary_chunks(mm: mmap.mmap, buf: np.ndarray, size: int) -> list[tuple[int, int, int, int]]:
    """Chunk indexes of the summary section: (offset, length, start_ns, end_ns), or []."""
    foot = size - len(MAGIC) - 29
    if foot < len(MAGIC) or mm[size - len(MAGIC):size] != MAGIC or mm[foot] != OP_FOOTER:
        return []
    length, summary_start = struct.unpack_from("<QQ", mm, foot + 1)
    if length != 20 or not (len(MAGIC) < summary_start < foot):
        return []
    ops, offs, lens, _stop, _ = _walker.get().walk(buf, summary_start, foot)
    out = []
    for j in np.flatnonzero(ops == OP_CHUNK_INDEX).tolist():
        o = int(offs[j])
        if lens[j] >= 32:
            t0, t1, off, n = struct.unpack_from("<QQQQ", mm, o)
            # offsets and lengths come from the file: only those inside the data section
            if len(MAGIC) <= off and off + 9 <= summary_start and n <= summary_start - off:
                out.append((int(off), int(n), int(t0), int(t1)))
    return sorted(out)


def _scan(p: str, size: int, mm: mmap.mmap, want, progress, limits: ReadLimits,
          flush=None, direct=None) -> McapScan:
    scan = McapScan(path=p, size=size, limits=limits)
    col = _Collector(scan, want, flush, direct)
    buf = np.frombuffer(mm, dtype=np.uint8)
    mv = memoryview(mm)
    index: list[tuple[int, int, int, int]] | None = None
    try:
        page = mmap.PAGESIZE
        dontneed = getattr(mmap, "MADV_DONTNEED", None)

        def on_chunk(j: int, o: int, n: int) -> None:
            res = _inflate(mv, o, n, False, _chunk_budget(scan))
            _ingest(scan, col, res, partial=False)
            if dontneed is not None:  # the chunk's file pages are no longer needed in memory
                a = (o // page) * page
                try:
                    mm.madvise(dontneed, a, ((o + n) // page) * page - a)
                except (OSError, ValueError):  # pragma: no cover - advisory only
                    pass
            if progress is not None:
                progress(o + n, size)

        pos = len(MAGIC)
        while True:
            ops, offs, lens, stop, short = _walker.get().walk(buf, pos, size)
            scan.orphan_messages += short
            done = False
            end_idx = ops.size
            stops = np.flatnonzero((ops == OP_DATA_END) | (ops == OP_FOOTER))
            if stops.size:
                end_idx = int(stops[0]) + 1
                done = True
                scan.has_summary = bool(int(stops[0]) + 1 < ops.size and
                                        np.any(ops[int(stops[0]) + 1:] != OP_FOOTER))
                # a complete file ends with the footer record and the magic again
                complete = bool(np.any(ops == OP_FOOTER)) and stop == size - len(MAGIC) \
                    and mm[stop:size] == MAGIC
                if not complete:
                    scan.summary_truncated_at = int(stop)
            seg = slice(0, end_idx)
            _records(scan, col, buf, mv, ops[seg], offs[seg], lens[seg], top=True,
                     on_chunk=on_chunk)
            msg = ops[seg] == OP_MESSAGE
            if msg.any():
                col.add(buf, offs[seg][msg], lens[seg][msg])
            if done:
                break
            # the walk stopped early: a cut file, or a corrupt record length. A file whose
            # footer and summary are intact resumes at the next indexed chunk.
            if index is None:
                index = _summary_chunks(mm, buf, size)
            nxt = [c for c in index if c[0] > stop]
            if not nxt:
                scan.truncated_at = int(stop)
                _partial_tail(scan, col, mv, int(stop), size)
                break
            lost = [c for c in index if c[0] <= stop < c[0] + c[1]] or \
                [c for c in index if c[0] < nxt[0][0] and c[0] >= pos]
            if lost:
                scan.corrupt_chunks.append(CorruptChunk(lost[0][0], lost[0][2], lost[-1][3],
                                                        "corrupt record length"))
            else:
                scan.corrupt_chunks.append(CorruptChunk(int(stop), 0, 0,
                                                        "corrupt record length"))
            pos = nxt[0][0]
        col.finish()
    finally:
        del buf
        mv.release()
    if progress is not None:
        progress(size, size)
    return scan


def _partial_tail(scan: McapScan, col: _Collector, mv: memoryview, pos: int, size: int) -> None:
    """The record cut by the end of the file: recover the complete messages of a chunk."""
    if pos + 9 > size or mv[pos] != OP_CHUNK:
        return
    _chunk(scan, col, mv, pos + 9, size - pos - 9, partial=True)


@dataclass
class _Inflated:
    """A chunk decompressed and walked, or why it failed."""

    offset: int
    header_ok: bool = False
    t_start: int = 0
    t_end: int = 0
    compression: str = ""
    records: bytes = b""
    ops: np.ndarray | None = None
    offs: np.ndarray | None = None
    lens: np.ndarray | None = None
    error: str | None = None
    kept_prefix: bool = False  # error after a run of good records, which are kept
    short_messages: int = 0  # message records too short for a message header


def _inflate(mv: memoryview, o: int, n: int, partial: bool,
             budget: tuple[int, int, str]) -> _Inflated:
    """Parse, decompress, check and walk one chunk (no shared state: could run in a thread).

    ``budget`` is (the file's whole decompression budget, what is left of it, the file's path).
    A chunk declaring more than the whole budget is refused (a corrupt chunk) before anything
    is allocated; one declaring more than what is left ends the read (exit 2); one producing
    more than it declares is stopped one byte past the declared size.
    """
    res = _Inflated(o - 9)
    cur = _Cursor(mv, o, o + n)
    try:
        res.t_start = cur.u64()
        res.t_end = cur.u64()
        usize = cur.u64()
        crc = cur.u32()
        res.compression = cur.string()
        rlen = cur.u64()
    except ValueError:
        res.error = "chunk header too short"
        return res
    res.header_ok = True
    total, left, path = budget
    if usize > total:
        res.error = (f"declares {usize} bytes decompressed, above the reader's limit of "
                     f"{total} bytes: a decompression bomb? (see --max-memory)")
        return res
    if usize > left:
        raise LogUnusableError(f"decompresses to more than {total} bytes, the reader's limit "
                               "(see --max-memory): a decompression bomb, or raise "
                               "--max-memory", path=path)
    avail = o + n - cur.p
    cut = rlen > avail
    if cut and not partial:
        res.error = "records longer than the chunk"
        return res
    comp = mv[cur.p:cur.p + min(rlen, avail)]
    try:
        records = _decompress(res.compression, comp, usize, partial=cut)
    except _TooLarge:
        res.error = f"decompresses to more than the {usize} bytes it declares"
        return res
    except Exception as exc:  # noqa: BLE001 - zstd / lz4 raise their own error types
        res.error = f"decompression failed ({type(exc).__name__})"
        return res
    if not cut:
        if len(records) != usize:
            res.error = f"decompressed to {len(records)} bytes, not {usize}"
            return res
        if crc != 0 and zlib.crc32(records) != crc:
            res.error = "CRC mismatch"
            return res
    rbuf = np.frombuffer(records, dtype=np.uint8)
    ops, offs, lens, stop, short = _walker.get().walk(rbuf, 0, rbuf.size)
    res.short_messages = short
    if stop != rbuf.size and not cut:
        # a bad record length: the records before it are whole (and the CRC, if any, held)
        res.error = (f"bad record length at byte {stop} of {rbuf.size} decompressed: "
                     f"{ops.size} records before it kept, the rest lost")
        res.kept_prefix = True
    res.records, res.ops, res.offs, res.lens = records, ops, offs, lens
    return res


def _ingest(scan: McapScan, col: _Collector, res: _Inflated, partial: bool) -> None:
    """Record a chunk's definitions and messages (main thread)."""
    if not res.header_ok:
        if not partial:
            scan.corrupt_chunks.append(CorruptChunk(res.offset, 0, 0, res.error or ""))
        return
    scan.chunk_count += 1
    scan.compressions.add(res.compression)
    if res.error is not None and not res.kept_prefix:
        scan.corrupt_chunks.append(CorruptChunk(res.offset, res.t_start, res.t_end, res.error))
        return
    assert res.ops is not None and res.offs is not None and res.lens is not None
    scan.decompressed_bytes += len(res.records)
    scan.orphan_messages += res.short_messages
    rbuf = np.frombuffer(res.records, dtype=np.uint8)
    _records(scan, col, rbuf, memoryview(res.records), res.ops, res.offs, res.lens, top=False)
    msg = res.ops == OP_MESSAGE
    col.add(rbuf, res.offs[msg], res.lens[msg])
    if res.error is not None:  # kept the records before a bad one: the rest of the chunk lost
        t_from = res.t_start
        if msg.any():
            _, lt = _walker.get().messages(rbuf, res.offs[msg], res.lens[msg])
            t_from = int(lt.max())
        scan.corrupt_chunks.append(CorruptChunk(res.offset, t_from, res.t_end, res.error))


def _chunk(scan: McapScan, col: _Collector, mv: memoryview, o: int, n: int, *,
           partial: bool) -> None:
    _ingest(scan, col, _inflate(mv, o, n, partial, _chunk_budget(scan)), partial)


def _chunk_budget(scan: McapScan) -> tuple[int, int, str]:
    """(whole budget, what is left, path) for the next chunk (see :func:`_inflate`)."""
    total = scan.decompress_budget
    return total, total - scan.decompressed_bytes, scan.path
