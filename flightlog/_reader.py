"""``read_flight``: an MCAP file of the profile -> :class:`Flight`, with data-quality findings."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from taqs.flightlog._cdr import DecodedChannel
from taqs.flightlog._columns import PROFILE_TOPICS
from taqs.flightlog._decoders import DECODERS, JsonDecoder
from taqs.flightlog._findings import quality_findings
from taqs.flightlog._flight import Finding, Flight
from taqs.flightlog._mcap_scan import (
    DIRECT_GATHER, MAGIC, OP_HEADER, Channel, ChannelPayloads, McapScan, Schema, scan_mcap,
)
from taqs.flightlog._msgdef import MessageType, normalize_type_name
from taqs.flightlog._physical import mask_columns
from taqs.flightlog._toolkit_types import default_message_types
from taqs.errors import DataQualityError, LogUnusableError
from taqs.progress import ProgressCallback

__all__ = ["LogRead", "read_flight", "read_log"]

_ENCODING_NAMES = {"cdr": "ros2", "json": "json"}

#: channels outside the profile decoded when no topics are named (the rest are counted)
MAX_EXTRA_CHANNELS = 256


@dataclass
class LogRead:
    """A flight and the scan it came from (channels, counts: what ``taqs inspect`` shows)."""

    flight: Flight
    scan: McapScan


def read_flight(path: str | os.PathLike[str], topics: Iterable[str] | None = None,
                strict: bool = False, progress: ProgressCallback | None = None, *,
                types: Mapping[str, MessageType] | None = None) -> Flight:
    """Read a flight log of the TAQS profile (MCAP, ROS 2 cdr or JSON).

    Parameters
    ----------
    path : path-like
        The MCAP file (opened read-only).
    topics : iterable of str, optional
        Topics to read (default: every topic of a known type). Others are only counted.
    strict : bool
        Raise :class:`taqs.errors.DataQualityError` (exit 5) if any finding has severity
        ``error`` (truncation, corrupt chunk, undecodable messages, stamps going backwards).
    progress : callable, optional
        ``progress(bytes_done, bytes_total)``.
    types : mapping of schema name to MessageType, optional
        The message types to decode (default
        :func:`flightlog.default_message_types`: the profile's and the toolkit's own
        ``/ekf/*`` types, a fixed set whatever the caller imported or registered; pass a
        type registered with :func:`flightlog.register_message_type` here to decode it).
        Channels of other types are only counted.

    Returns
    -------
    Flight
        One DataFrame per topic read, indexed by ``t_s`` (see ``docs/architecture.md``).

    Raises
    ------
    LogUnusableError
        Empty file, not MCAP, or messages of the wanted topics exist but none decodes (exit 2).
    MissingFieldError
        A schema lacks a field the columns need (exit 3), naming topic and field.
    DataQualityError
        ``strict=True`` and an error finding.

    Example
    -------
    >>> flight = read_flight("data/samples/hover_robust.mcap", topics=["/imu", "/control"])
    >>> sorted(flight.topics), flight.types["/imu"]
    (['/control', '/imu'], 'sensor_msgs/msg/Imu')
    """
    return read_log(path, topics, strict, progress, types=types).flight


@dataclass
class _Decoded:
    """What decoding the wanted channels gave: per topic ``(channel, stamps, columns)``."""

    parts: dict[str, list[tuple[int, np.ndarray, dict[str, np.ndarray]]]]
    types: dict[str, str]
    encodings: set[str]
    findings: list[Finding]
    wanted_messages: int


def read_log(path: str | os.PathLike[str], topics: Iterable[str] | None = None,
             strict: bool = False, progress: ProgressCallback | None = None, *,
             types: Mapping[str, MessageType] | None = None) -> LogRead:
    """:func:`read_flight`, also returning the :class:`McapScan` (all channels and counts)."""
    p = os.fspath(path)
    selected = None if topics is None else set(topics)
    catalog = dict(types) if types is not None else default_message_types()

    extra: set[int] = set()  # channels decoded that are not the profile's (bounded)

    def room_for(ch: Channel) -> bool:
        """Every profile channel; other channels (when no topics are named) up to
        MAX_EXTRA_CHANNELS: 65,000 one-message channels would cost a DataFrame each."""
        if selected is not None or ch.topic in PROFILE_TOPICS or ch.id in extra:
            return True
        if len(extra) >= MAX_EXTRA_CHANNELS:
            return False
        extra.add(ch.id)
        return True

    def want(ch: Channel, schema: Schema | None) -> bool:
        if selected is not None and ch.topic not in selected:
            return False
        return _type_of(ch, schema, catalog) is not None and room_for(ch)

    early = _EarlyDecoder(catalog, p)
    direct = _json_direct(catalog)
    scan = scan_mcap(p, want=want, progress=progress, flush=early, direct=direct)
    _take_direct(direct, early, p)
    dec = _decode_channels(scan, selected, catalog, p, room_for, early)
    firsts = [int(s.min()) for parts in dec.parts.values() for _, s, _ in parts if s.size]
    _check_usable(scan, p, bool(dec.wanted_messages), bool(firsts))
    t0 = min(firsts) if firsts else 0  # t0: first stamp among the topics read
    physical: list[Finding] = []
    frames = _frames(dec, t0, catalog, physical)
    all_findings = _scan_findings(scan, frames, t0)
    all_findings.extend(_relative(f, t0) for f in dec.findings)
    all_findings.extend(_profile_findings(scan, selected))
    all_findings.extend(physical)  # values set to NaN: 1e300 is not data
    all_findings.extend(quality_findings(frames))
    encoding = None
    if len(dec.encodings) == 1:
        encoding = _ENCODING_NAMES.get(next(iter(dec.encodings)))
    metadata: dict[str, dict[str, str]] = {}
    for name, md in scan.metadata:
        metadata.setdefault(name, {}).update(md)
    flight = Flight(topics=frames, t0_ns=int(t0), metadata=metadata, findings=all_findings,
                    types=dec.types, encoding=encoding, source=p)
    if strict:
        _raise_if_errors(all_findings, p)
    return LogRead(flight, scan)


@dataclass
class _Part:
    """One batch of a channel's messages decoded: the decoder's result, the batch's size and
    the log times of its undecodable messages."""

    res: DecodedChannel
    n: int
    lt_bad: np.ndarray


class _EarlyDecoder:
    """``scan_mcap``'s ``flush``: decodes each batch of a channel's payloads as the scan hands
    it over (the payloads are then released), so a read holds one batch of payloads (64 MiB)
    besides the columns, not the file's. Channels it cannot decode (no type, no decoder, not
    the profile's type) are left to :func:`_decode_channels`, which reports them."""

    def __init__(self, catalog: Mapping[str, MessageType], p: str) -> None:
        self.catalog = catalog
        self.p = p
        self.states: dict[int, Any] = {}
        self.parts: dict[int, list[_Part]] = {}

    def __call__(self, scan: McapScan, cid: int, pay: ChannelPayloads) -> None:
        ch = scan.channels[cid]
        schema = scan.schemas.get(ch.schema_id)
        mtype = _type_of(ch, schema, self.catalog)
        spec = PROFILE_TOPICS.get(ch.topic)
        codec = DECODERS.get(ch.message_encoding)
        if mtype is None or codec is None or (spec is not None and mtype.name != spec.type):
            return
        if cid not in self.states:
            self.states[cid] = codec.prepare(ch.topic, schema, mtype, self.p)
        res = codec.decode(self.states[cid], pay)
        lt_bad = pay.log_time_ns[np.asarray(res.undecodable, np.int64)]
        self.parts.setdefault(cid, []).append(_Part(res, len(pay), lt_bad))

    def take(self, cid: int) -> tuple[DecodedChannel, int, np.ndarray] | None:
        """The channel's batches as one result ``(decoded, messages, undecodable log
        times)``; None if nothing of it was decoded."""
        parts = self.parts.pop(cid, None)
        if not parts:
            return None
        if len(parts) == 1:
            return parts[0].res, parts[0].n, parts[0].lt_bad
        first = parts[0].res
        cols = {c: np.concatenate([q.res.columns[c] for q in parts]) for c in first.columns}
        bad: list[int] = []
        base = 0
        for q in parts:
            bad.extend(int(i) + base for i in q.res.undecodable)
            base += q.n
        reason = next((q.res.undecodable_reason for q in parts if q.res.undecodable), "")
        res = DecodedChannel(np.concatenate([q.res.stamp_ns for q in parts]), cols, bad,
                             reason, {})
        return res, base, np.concatenate([q.lt_bad for q in parts])


class _JsonDirect:
    """The JSON fast path straight from the chunks (``jsonfast.ChunkDecoder``), created at the
    first ``json`` channel's first message: a cdr log's read never imports the JSON stack (its
    compiled number parser, about 0.1 s). It claims the wanted ``json`` channels of a profile
    (or catalog) type the built-in JSON decoder reads; every other channel is gathered, as the
    chunk decoder itself answers for them. Off (everything gathered) when
    ``jsonfast.FAST_PATH`` is False or another decoder is registered for ``json``."""

    def __init__(self, catalog: Mapping[str, MessageType]) -> None:
        self.catalog = catalog
        self.real: Any = None
        self.off = False

    def _type_of(self, scan: McapScan, cid: int) -> MessageType | None:
        ch = scan.channels[cid]
        if ch.message_encoding != "json":
            return None
        mtype = _type_of(ch, scan.schemas.get(ch.schema_id), self.catalog)
        spec = PROFILE_TOPICS.get(ch.topic)
        if mtype is None or (spec is not None and mtype.name != spec.type):
            return None  # _decode_channels reports it
        return mtype

    def claim(self, scan: McapScan, cid: int, buf: np.ndarray, start: int, length: int) -> int:
        if self.real is None:
            if self.off or scan.channels[cid].message_encoding != "json":
                return DIRECT_GATHER
            from taqs.flightlog import _jsonfast as jsonfast

            if not jsonfast.FAST_PATH or type(DECODERS.get("json")) is not JsonDecoder:
                self.off = True
                return DIRECT_GATHER
            self.real = jsonfast.ChunkDecoder(self._type_of)
        return int(self.real.claim(scan, cid, buf, start, length))

    def decode(self, buf: np.ndarray, starts: np.ndarray, lengths: np.ndarray,
               groups: list[tuple[int, np.ndarray]]) -> None:
        assert self.real is not None  # only channels it claimed come back to it
        self.real.decode(buf, starts, lengths, groups)

    def results(self) -> dict[int, tuple[DecodedChannel, int]]:
        return {} if self.real is None else self.real.results()

    @property
    def demoted(self) -> set[int]:
        return set() if self.real is None else self.real.demoted


def _json_direct(catalog: Mapping[str, MessageType]) -> _JsonDirect:
    """The read's JSON chunk path (:class:`_JsonDirect`)."""
    return _JsonDirect(catalog)


def _take_direct(direct: _JsonDirect, early: _EarlyDecoder, p: str) -> None:
    """The channels the chunk decoder read, as the early decoder's parts; the channels it
    gave up on (a payload off their layout) read again the generic way, in a second scan of
    just those channels: the same batches, so the same answers, as without the fast path."""
    for cid, (res, n) in direct.results().items():
        early.parts[cid] = [_Part(res, n, np.zeros(0, np.int64))]
    if direct.demoted:
        ids = set(direct.demoted)
        scan_mcap(p, want=lambda ch, schema: ch.id in ids, flush=early)


def _decode_channels(scan: McapScan, selected: set[str] | None,
                     catalog: Mapping[str, MessageType], p: str,
                     room_for: Callable[[Channel], bool],
                     early: _EarlyDecoder | None = None) -> _Decoded:
    """Decode every wanted channel (payloads released as they are decoded); channels beyond
    ``room_for``'s bound are counted, not decoded."""
    out = _Decoded({}, {}, set(), [], 0)
    ignored: list[str] = []
    not_decoded = 0
    for cid, ch in sorted(scan.channels.items()):
        if selected is not None and ch.topic not in selected:
            continue
        schema = scan.schemas.get(ch.schema_id)
        mtype = _type_of(ch, schema, catalog)
        spec = PROFILE_TOPICS.get(ch.topic)
        if mtype is not None and not room_for(ch):
            not_decoded += 1
            continue
        if mtype is None:
            sname = schema.name if schema else "(no schema)"
            if spec is not None:
                out.findings.append(Finding("error", "wrong_type", ch.topic,
                                            f"schema {sname} is not the profile's {spec.type}: "
                                            "topic skipped"))
            else:
                ignored.append(f"{ch.topic} ({sname})")
            continue
        if spec is not None and mtype.name != spec.type:
            out.findings.append(Finding("error", "wrong_type", ch.topic,
                                        f"schema {mtype.name} is not the profile's "
                                        f"{spec.type}: topic skipped"))
            continue
        codec = DECODERS.get(ch.message_encoding)
        if codec is None:
            out.findings.append(Finding("info", "unsupported_encoding", ch.topic,
                                        f"message encoding {ch.message_encoding!r} has no "
                                        "decoder: ignored"))
            continue
        state = codec.prepare(ch.topic, schema, mtype, p)  # raises MissingFieldError
        out.types[ch.topic] = mtype.name
        out.encodings.add(ch.message_encoding)
        got = early.take(cid) if early is not None else None
        if got is None:
            pay = scan.payloads.pop(cid, None)  # released once decoded: lower peak memory
            if pay is None or len(pay) == 0:
                out.parts.setdefault(ch.topic, [])
                continue
            res = codec.decode(state, pay)
            got = (res, len(pay), pay.log_time_ns[np.asarray(res.undecodable, np.int64)])
            del pay
        res, n_pay, lt_bad = got
        if n_pay == 0:
            out.parts.setdefault(ch.topic, [])
            continue
        out.wanted_messages += n_pay
        if res.undecodable:
            out.findings.append(Finding("error", "undecodable", ch.topic,
                                        f"{len(res.undecodable)} of {n_pay} messages do not "
                                        f"decode ({res.undecodable_reason}): dropped",
                                        _LogTime(int(lt_bad.min())),  # type: ignore[arg-type]
                                        _LogTime(int(lt_bad.max()))))  # type: ignore[arg-type]
        out.parts.setdefault(ch.topic, []).append((cid, res.stamp_ns, res.columns))
    if not_decoded:
        out.findings.append(Finding("info", "channels_not_decoded", None,
                                    f"{not_decoded} channel(s) of registered types beyond the "
                                    f"first {MAX_EXTRA_CHANNELS} outside the profile: counted, "
                                    "not decoded (name them with topics= / --topics)"))
    if ignored:
        out.findings.append(Finding("info", "ignored_topic", None,
                                    "channels of unregistered types ignored: "
                                    + ", ".join(ignored[:20])
                                    + (f" and {len(ignored) - 20} more" if len(ignored) > 20
                                       else "")))
    return out


def _check_usable(scan: McapScan, p: str, wanted: bool, any_stamp: bool) -> None:
    """LogUnusableError when nothing of the log can be read, naming why."""
    if wanted and not any_stamp:
        raise LogUnusableError("no message of the profile's topics decodes", path=p)
    n_messages: int = sum(scan.message_counts.values())
    if any_stamp or n_messages:
        return
    if scan.truncated_at is not None:
        first_op = _opcode_after_magic(p) if scan.truncated_at == len(MAGIC) else None
        if first_op is not None and first_op != OP_HEADER:
            raise LogUnusableError(f"no MCAP header record after the magic (byte "
                                   f"{len(MAGIC)} holds opcode 0x{first_op:02x}): corrupt, "
                                   "or not an MCAP file", path=p)
        raise LogUnusableError(f"truncated at byte {scan.truncated_at} of {scan.size}, "
                               "before any message", path=p)
    if scan.corrupt_chunks:
        raise LogUnusableError(f"all {len(scan.corrupt_chunks)} chunk(s) corrupt "
                               f"({scan.corrupt_chunks[0].reason}): nothing decodable",
                               path=p)


def _frames(dec: _Decoded, t0: int, catalog: Mapping[str, MessageType],
            physical: list[Finding]) -> dict[str, pd.DataFrame]:
    """One DataFrame per topic (channels of one topic concatenated), index t_s from t0;
    non-physical values become NaN, with their findings appended to ``physical``."""
    frames: dict[str, pd.DataFrame] = {}
    for topic, parts in dec.parts.items():
        mtype = catalog[dec.types[topic]]
        if len(parts) > 1:
            dec.findings.append(Finding("info", "multiple_channels", topic,
                                        f"recorded on {len(parts)} channels: concatenated"))
        if parts:
            stamp = np.concatenate([s for _, s, _ in parts]) if len(parts) > 1 else parts[0][1]
            cols = {c: (np.concatenate([cc[c] for _, _, cc in parts]) if len(parts) > 1
                        else parts[0][2][c]) for c in mtype.column_names}
        else:
            stamp = np.zeros(0, np.int64)
            cols = {c: np.zeros(0, mtype.column_dtype(c)) for c in mtype.column_names}
        t_s = (stamp - t0) / 1e9
        bad = mask_columns(topic, t_s, cols)  # before the checks: 1e300 is not data
        if bad is not None:
            physical.append(bad)
        index = pd.Index(t_s, name="t_s", dtype=np.float64)
        frames[topic] = pd.DataFrame(cols, index=index, copy=False)
    return frames


def _scan_findings(scan: McapScan, frames: Mapping[str, pd.DataFrame], t0: int
                   ) -> list[Finding]:
    """Scan-level findings (truncation, corrupt chunks, orphans), times relative to t0."""
    out: list[Finding] = []
    t_end = max((float(df.index.max()) for df in frames.values() if len(df)), default=None)
    if scan.truncated_at is not None:
        tail = f"data ends at t = {t_end:.3f} s" if t_end is not None else "no data before it"
        out.append(Finding("error", "truncated", None,
                           f"truncated at byte {scan.truncated_at} of {scan.size}, {tail}",
                           t_end, None))
    if scan.summary_truncated_at is not None:
        out.append(Finding("warning", "truncated_summary", None,
                           f"truncated at byte {scan.summary_truncated_at} of "
                           f"{scan.size}, after the data section: all data present"))
    for cc in scan.corrupt_chunks:
        if cc.end_ns:
            a, b = (cc.start_ns - t0) / 1e9, (cc.end_ns - t0) / 1e9
            lost = f"log time t = {a:.3f} to {b:.3f} s lost"
        else:
            a = b = None  # type: ignore[assignment]
            lost = "time range unknown"
        out.append(Finding("error", "corrupt_chunk", None,
                           f"chunk at byte {cc.offset} skipped ({cc.reason}): {lost}", a, b))
    if scan.orphan_messages:
        out.append(Finding("warning", "orphan_messages", None,
                           f"{scan.orphan_messages} message record(s) on an undefined "
                           "channel or too short: ignored"))
    return out


def _relative(f: Finding, t0: int) -> Finding:
    """A decoding finding with its log times (ns) turned into t_s."""
    if not isinstance(f.t_start_s, _LogTime):
        return f
    return Finding(f.severity, f.code, f.topic, f.message + " (log time "
                   f"{(int(f.t_start_s) - t0) / 1e9:.3f} to "
                   f"{(int(f.t_end_s) - t0) / 1e9:.3f} s)",  # type: ignore[arg-type]
                   (int(f.t_start_s) - t0) / 1e9, (int(f.t_end_s) - t0) / 1e9)  # type: ignore[arg-type]


def _profile_findings(scan: McapScan, selected: set[str] | None) -> list[Finding]:
    """No profile topic at all, or a required one missing."""
    present = {ch.topic for ch in scan.channels.values()}
    if not any(t in PROFILE_TOPICS for t in present):
        return [Finding("warning", "no_profile_topics", None,
                        "no channel of the TAQS profile in the file")]
    return [Finding("warning", "missing_topic", topic,
                    f"required topic ({spec.type}) is not in the log")
            for topic, spec in PROFILE_TOPICS.items()
            if spec.required and topic not in present and (selected is None or topic in selected)]


def _raise_if_errors(findings: list[Finding], p: str) -> None:
    errors = [f for f in findings if f.severity == "error"]
    if errors:
        more = f" (and {len(errors) - 1} more error findings)" if len(errors) > 1 else ""
        raise DataQualityError(f"strict: {errors[0].code}: "
                               f"{(errors[0].topic + ': ') if errors[0].topic else ''}"
                               f"{errors[0].message}{more}", path=p)


class _LogTime(int):
    """A log time (ns) in a finding awaiting conversion to t_s."""


def _type_of(ch: Channel, schema: Schema | None,
             catalog: Mapping[str, MessageType]) -> MessageType | None:
    if schema is None:
        return None
    return catalog.get(normalize_type_name(schema.name))


def _opcode_after_magic(path: str | os.PathLike[str]) -> int | None:
    """The opcode of the first record (a Header, 0x01, in a valid MCAP), or None if absent."""
    with open(path, "rb") as fh:
        fh.seek(len(MAGIC))
        b = fh.read(1)
    return b[0] if b else None
