"""``write_flight``: a :class:`Flight` -> an MCAP file of the profile (ROS 2 cdr or JSON).

zstd-compressed chunks with message indexes and a summary, one schema and channel per topic,
the flight's metadata records, messages interleaved in stamp order with ``log_time`` =
``publish_time`` = the stamp. Written through :func:`flightlog.atomic.atomic_output`: a crash
never leaves a half-written file.
"""

from __future__ import annotations

import os
from collections.abc import Mapping

import numpy as np
import pandas as pd

from flightlog import cdr, jsoncodec
from flightlog.atomic import atomic_output
from flightlog.columns import PROFILE_TOPICS
from flightlog.flight import Flight
from flightlog.msgdef import MessageType, registered_type, ros2msg_schema_text
from taqs.errors import ConfigError
from taqs.progress import ProgressCallback

__all__ = ["ENCODINGS", "write_flight"]

ENCODINGS = ("ros2", "json")
CHUNK_SIZE = 1 << 20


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
        ``progress(messages_done, messages_total)``.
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
    if encoding not in ENCODINGS:
        raise ConfigError(f"write_flight: encoding must be 'ros2' or 'json', not {encoding!r}")
    if chunk_size < 1:
        raise ConfigError(f"write_flight: chunk_size must be >= 1, not {chunk_size}")
    from mcap.writer import CompressionType, Writer

    for name, md in flight.metadata.items():
        if not isinstance(md, Mapping) or not all(isinstance(k, str) and isinstance(v, str)
                                                  for k, v in md.items()):
            raise ConfigError(f"write_flight: metadata {name!r}: values must be str -> str")
    plans = []
    for topic, df in flight.topics.items():
        mt = _topic_type(flight, topic)
        _check_frame(topic, df, mt)
        plans.append((topic, df, mt))
    # encode per topic (vectorised), then interleave by stamp
    payloads: list[list[bytes]] = []
    stamps: list[np.ndarray] = []
    for topic, df, mt in plans:
        t = np.asarray(df.index, dtype=np.float64)
        stamp = int(flight.t0_ns) + np.rint(t * 1e9).astype(np.int64)
        if stamp.size and stamp.min() < 0:
            raise ConfigError(f"write_flight: {topic}: stamps before the epoch")
        cols = {c: df[c].to_numpy() for c in mt.column_names}
        spec = PROFILE_TOPICS.get(topic)
        frame_id = mt.frame_id or (spec.frame_id if spec else "")
        enc = cdr.encode_messages if encoding == "ros2" else jsoncodec.encode_messages
        payloads.append(enc(mt, stamp, cols, frame_id))
        stamps.append(stamp)
    total = sum(len(p) for p in payloads)
    if total:
        all_stamps = np.concatenate(stamps)
        which = np.concatenate([np.full(len(p), k, np.int64) for k, p in enumerate(payloads)])
        pos = np.concatenate([np.arange(len(p), dtype=np.int64) for p in payloads])
        order = np.lexsort((which, all_stamps))
    with atomic_output(path, "wb") as fh:
        w = Writer(fh, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        w.start(profile="ros2" if encoding == "ros2" else "", library="taqs flightlog")
        chans: list[int] = []
        schema_ids: dict[str, int] = {}
        for topic, _, mt in plans:
            if mt.name not in schema_ids:
                if encoding == "ros2":
                    sid = w.register_schema(mt.name, "ros2msg",
                                            ros2msg_schema_text(mt).encode("utf-8"))
                else:
                    sid = w.register_schema(mt.name, "jsonschema",
                                            jsoncodec.json_schema_text(mt).encode("utf-8"))
                schema_ids[mt.name] = sid
            chans.append(w.register_channel(topic, "cdr" if encoding == "ros2" else "json",
                                            schema_ids[mt.name]))
        for name, md in flight.metadata.items():
            w.add_metadata(name, dict(md))
        if total:
            seq = np.zeros(len(plans), np.int64)
            step = max(1, total // 100)
            for k, i in enumerate(order.tolist()):
                c = int(which[i])
                ts = int(all_stamps[i])
                w.add_message(chans[c], log_time=ts, data=payloads[c][int(pos[i])],
                              publish_time=ts, sequence=int(seq[c]))
                seq[c] += 1
                if progress is not None and k % step == 0:
                    progress(k, total)
        w.finish()
    if progress is not None:
        progress(total, total)
