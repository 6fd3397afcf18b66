"""``write_flight``: a :class:`Flight` -> an MCAP file of the profile (ROS 2 cdr or JSON).

zstd-compressed chunks with message indexes and a summary (:mod:`flightlog.mcap_write`), one
schema and channel per topic,
the flight's metadata records, messages interleaved in stamp order with ``log_time`` =
``publish_time`` = the stamp. Written through :func:`flightlog.atomic_output`: a crash
never leaves a half-written file.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from taqs.flightlog import _cdr as cdr, _jsoncodec as jsoncodec
from taqs.flightlog._atomic import atomic_output
from taqs.flightlog._columns import PROFILE_TOPICS
from taqs.flightlog._flight import Flight
from taqs.flightlog._mcap_write import ChannelDef, McapStream, SchemaDef
from taqs.flightlog._msgdef import MessageType, registered_type, ros2msg_schema_text
from taqs.errors import ConfigError
from taqs.progress import ProgressCallback

__all__ = ["ENCODINGS", "FlightWriter", "write_flight"]

ENCODINGS = ("ros2", "json")
CHUNK_SIZE = 1 << 20
#: messages encoded at once (the writer's memory is about one window of payloads)
WINDOW_MESSAGES = 1 << 18
LIBRARY = "taqs flightlog"


def _topic_type(flight: Flight, topic: str) -> MessageType:
    name = flight.types.get(topic)
    if name is None:
        spec = PROFILE_TOPICS.get(topic)
        if spec is None:
            raise ConfigError(f"write_flight: {topic}: no message type (set flight.types[topic] "
                              "to a registered type)")
        name = spec.type
    mt = registered_type(name)
    if mt is None:
        raise ConfigError(f"write_flight: {topic}: message type {name} is not registered "
                          "(flightlog.register_message_type)")
    return mt


def _check_frame(topic: str, df: pd.DataFrame, mt: MessageType) -> None:
    want = mt.column_names
    have = [str(c) for c in df.columns]
    missing = [c for c in want if c not in have]
    extra = [c for c in have if c not in want]
    if missing or extra:
        parts = []
        if missing:
            parts.append(f"missing column(s) {', '.join(missing)}")
        if extra:
            parts.append(f"unknown column(s) {', '.join(extra)}")
        raise ConfigError(f"write_flight: {topic}: {'; '.join(parts)} for {mt.name}")
    t = np.asarray(df.index, dtype=np.float64)
    if not np.isfinite(t).all():
        raise ConfigError(f"write_flight: {topic}: non-finite t_s in the index")
    for c in want:
        dt = mt.column_dtype(c)
        v = df[c].to_numpy()
        if dt.kind in "iub" and v.dtype.kind == "f" and not np.isfinite(v).all():
            raise ConfigError(f"write_flight: {topic}: column {c} ({dt}) has NaN/inf")


@dataclass
class _TopicPlan:
    """One topic to write: its frame, type, stamps (ns, int64) and their stable sort order
    (None when already in order)."""

    topic: str
    df: pd.DataFrame
    mt: MessageType
    stamp: np.ndarray
    order: np.ndarray | None = field(init=False)

    def __post_init__(self) -> None:
        s = self.stamp
        self.order = None if s.size < 2 or bool((s[1:] >= s[:-1]).all()) \
            else np.argsort(s, kind="stable")

    def rows(self, lo: int, hi: int) -> np.ndarray | slice:
        """The rows with ``lo <= stamp < hi``, in stamp order (ties: frame order)."""
        s = self.stamp if self.order is None else self.stamp[self.order]
        i0, i1 = np.searchsorted(s, [lo, hi], side="left").tolist()
        return slice(i0, i1) if self.order is None else self.order[i0:i1]


def _stamps(flight: Flight, topic: str, df: pd.DataFrame) -> np.ndarray:
    t = np.asarray(df.index, dtype=np.float64)
    stamp = int(flight.t0_ns) + np.rint(t * 1e9).astype(np.int64)
    if stamp.size and stamp.min() < 0:
        raise ConfigError(f"write_flight: {topic}: stamps before the epoch")
    return stamp


def _channels(plans: list[_TopicPlan], encoding: str
              ) -> tuple[list[ChannelDef], list[SchemaDef]]:
    """One channel per topic (ids 1..), one schema per message type."""
    schemas: list[SchemaDef] = []
    schema_ids: dict[str, int] = {}
    channels: list[ChannelDef] = []
    for k, pl in enumerate(plans):
        mt = pl.mt
        if mt.name not in schema_ids:
            schema_ids[mt.name] = len(schemas) + 1
            text = ros2msg_schema_text(mt) if encoding == "ros2" else \
                jsoncodec.json_schema_text(mt)
            schemas.append(SchemaDef(schema_ids[mt.name], mt.name,
                                     "ros2msg" if encoding == "ros2" else "jsonschema",
                                     text.encode("utf-8")))
        channels.append(ChannelDef(k + 1, schema_ids[mt.name], pl.topic,
                                   "cdr" if encoding == "ros2" else "json"))
    return channels, schemas


def _window_edges(plans: list[_TopicPlan], n_win: int) -> list[int]:
    """``n_win + 1`` stamp edges (ns): windows of equal time span covering every stamp."""
    firsts = [int(pl.stamp.min()) for pl in plans if pl.stamp.size]
    if not firsts:
        return [0] * n_win + [1]
    lo = min(firsts)
    hi = max(int(pl.stamp.max()) for pl in plans if pl.stamp.size) + 1
    inner = [lo + (hi - lo) * w // n_win for w in range(1, n_win)]
    return [lo, *inner, hi]


def _write_window(stream: McapStream, plans: list[_TopicPlan], lo: int, hi: int,
                  encoding: str) -> None:
    """Encode the messages with ``lo <= stamp < hi`` (per topic, vectorised) and hand them to
    ``stream`` in stamp order (ties: topic order, then frame order)."""
    if not plans:
        return
    flats: list[np.ndarray] = []
    lens: list[np.ndarray] = []
    stamps: list[np.ndarray] = []
    for pl in plans:
        rows = pl.rows(lo, hi)
        stamp = pl.stamp[rows]
        cols = {c: pl.df[c].to_numpy()[rows] for c in pl.mt.column_names}
        spec = PROFILE_TOPICS.get(pl.topic)
        frame_id = pl.mt.frame_id or (spec.frame_id if spec else "")
        if stamp.size == 0:
            flat, ln = np.zeros(0, np.uint8), np.zeros(0, np.int64)
        elif encoding == "ros2":
            flat, ln = cdr.encode_flat(pl.mt, stamp, cols, frame_id)
        else:
            msgs = jsoncodec.encode_messages(pl.mt, stamp, cols, frame_id)
            flat = np.frombuffer(b"".join(msgs), np.uint8)
            ln = np.fromiter((len(m) for m in msgs), np.int64, len(msgs))
        flats.append(flat)
        lens.append(np.asarray(ln, np.int64))
        stamps.append(stamp)
    data = np.concatenate(flats)
    lengths = np.concatenate(lens)
    starts = np.zeros(lengths.size, np.int64)
    if lengths.size:
        starts[1:] = np.cumsum(lengths)[:-1]
    all_stamps = np.concatenate(stamps)
    which = np.concatenate([np.full(x.size, k, np.int64) for k, x in enumerate(stamps)])
    order = np.lexsort((which, all_stamps))
    stream.add(which[order] + 1, all_stamps[order], all_stamps[order], data, starts[order],
               lengths[order])


class FlightWriter:
    """An MCAP file of the profile written part by part: an hour at 1 kHz in bounded memory.

    ``FlightWriter(path, first, encoding)`` opens the file (atomically: it appears whole at
    the end of the ``with`` block, or not at all) with one channel per topic of ``first``
    (a :class:`Flight`: its topics, types and metadata; its frames may be empty);
    :meth:`write` appends a part -- a Flight with the same topics, each frame's stamps after
    the previous part's -- in windows of :data:`WINDOW_MESSAGES` messages. The file is the
    one :func:`write_flight` writes of the parts concatenated.
    """

    def __init__(self, path: str | os.PathLike[str], first: Flight, encoding: str = "ros2",
                 *, chunk_size: int = CHUNK_SIZE) -> None:
        if encoding not in ENCODINGS:
            raise ConfigError(f"write_flight: encoding must be 'ros2' or 'json', not "
                              f"{encoding!r}")
        if chunk_size < 1:
            raise ConfigError(f"write_flight: chunk_size must be >= 1, not {chunk_size}")
        for name, md in first.metadata.items():
            if not isinstance(md, Mapping) or not all(isinstance(k, str) and isinstance(v, str)
                                                      for k, v in md.items()):
                raise ConfigError(f"write_flight: metadata {name!r}: values must be str -> str")
        self._types = {t: _topic_type(first, t) for t in first.topics}
        self._t0_ns = int(first.t0_ns)
        self._encoding = encoding
        self._path = path
        self._chunk_size = chunk_size
        self._metadata = [(name, dict(md)) for name, md in first.metadata.items()]
        self._ctx: Any = None
        self._stream: McapStream | None = None

    def __enter__(self) -> FlightWriter:
        self._ctx = atomic_output(self._path, "wb")
        fh = self._ctx.__enter__()
        plans = [_TopicPlan(t, pd.DataFrame(), mt, np.zeros(0, np.int64))
                 for t, mt in self._types.items()]
        channels, schemas = _channels(plans, self._encoding)
        self._stream = McapStream(fh, profile="ros2" if self._encoding == "ros2" else "",
                                  library=LIBRARY, schemas=schemas, channels=channels,
                                  metadata=self._metadata, chunk_size=self._chunk_size)
        return self

    def write(self, part: Flight, progress: ProgressCallback | None = None) -> None:
        """Append ``part`` (stamps: ``part.t0_ns + t_s``; the topics of the first part)."""
        assert self._stream is not None, "FlightWriter.write outside its with block"
        if set(part.topics) != set(self._types):
            raise ConfigError("write_flight: a part's topics differ from the first part's: "
                              + ", ".join(sorted(set(part.topics) ^ set(self._types))))
        plans = []
        for topic in self._types:  # channel order
            df, mt = part.topics[topic], self._types[topic]
            _check_frame(topic, df, mt)
            plans.append(_TopicPlan(topic, df, mt, _stamps(part, topic, df)))
        total = sum(pl.stamp.size for pl in plans)
        n_win = max(1, -(-total // WINDOW_MESSAGES))
        edges = _window_edges(plans, n_win)
        for w in range(n_win):  # encode, interleave and write one stretch of time at a time
            _write_window(self._stream, plans, edges[w], edges[w + 1], self._encoding)
            if progress is not None:
                progress(w + 1, n_win + 1)

    def __exit__(self, *exc: object) -> None:
        assert self._ctx is not None
        if exc[0] is None and self._stream is not None:
            self._stream.finish()
        self._ctx.__exit__(*exc)  # type: ignore[arg-type]


def write_flight(flight: Flight, path: str | os.PathLike[str], encoding: str = "ros2",
                 progress: ProgressCallback | None = None, *,
                 chunk_size: int = CHUNK_SIZE) -> None:
    """Write ``flight`` as an MCAP file of the profile.

    Parameters
    ----------
    flight : Flight
        Topics whose type is ``flight.types[topic]`` or, for profile topics, the profile's;
        each DataFrame has exactly the registered columns, index ``t_s`` (s since
        ``flight.t0_ns``).
    path : path-like
        Output file; written atomically.
    encoding : {"ros2", "json"}
        ROS 2 cdr with ``ros2msg`` schemas, or JSON with ``jsonschema`` schemas (NaN is
        written as ``null``, +-inf as ``1e999`` / ``-1e999``).
    progress : callable, optional
        ``progress(done, total)`` in topics encoded (plus one for writing the file).
    chunk_size : int
        Uncompressed bytes per chunk (default 1 MiB).

    Raises
    ------
    ConfigError
        Unknown encoding, an unregistered type, wrong columns, non-finite stamps.

    Notes
    -----
    ``read_flight(write_flight(f))`` equals ``f`` (values bit for bit, index, dtypes, metadata,
    types) when ``f``'s earliest stamp is at ``t_s = 0`` and its ``t_s`` are whole nanoseconds
    divided by 1e9, as every flight read from a file is: stamps are written as
    ``t0_ns + rint(t_s * 1e9)`` and the reader puts ``t0_ns`` at the first stamp. float32
    fields of the ROS 2 types (``sensor_msgs/Range``) hold float32 precision in cdr.
    """
    # FlightWriter checks the encoding, chunk size and metadata before it creates anything
    with FlightWriter(path, flight, encoding, chunk_size=chunk_size) as w:
        w.write(flight, progress)
    if progress is not None:
        progress(1, 1)
