"""Message-encoding plug-ins of the reader: ``cdr`` (ROS 2) and ``json``.

The MCAP scanner (:mod:`flightlog.mcap_scan`) knows nothing of encodings; the reader asks
:data:`DECODERS` for the plug-in of a channel's ``message_encoding``. A plug-in has

- ``prepare(topic, schema, mtype, path) -> state``: check the file's schema against the
  registered type, raising :class:`taqs.errors.MissingFieldError` for a needed field the schema
  lacks (and :class:`taqs.errors.ProfileError` for a schema that cannot be parsed), and
- ``decode(state, payloads) -> DecodedChannel``: decode all payloads of the channel at once.

Another encoding is added with :func:`register_decoder`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any, Protocol

from taqs.flightlog import _cdr as cdr
from taqs.flightlog._cdr import DecodedChannel
from taqs.flightlog._mcap_scan import ChannelPayloads, Schema
from taqs.flightlog._msgdef import (
    LeafSpec, MessageType, MsgType, normalize_type_name, parse_ros2msg, resolve_path,
)
from taqs.errors import MissingFieldError, ProfileError

__all__ = ["DECODERS", "CdrDecoder", "Decoder", "JsonDecoder", "register_decoder"]


class Decoder(Protocol):
    schema_encodings: tuple[str, ...]

    def prepare(self, topic: str, schema: Schema | None, mtype: MessageType,
                path: str | None) -> Any: ...

    def decode(self, state: Any, payloads: ChannelPayloads) -> DecodedChannel: ...


def _missing(path: str | None, topic: str, schema_name: str, field: str) -> MissingFieldError:
    return MissingFieldError(f"schema {schema_name} has no field {field}", path=path,
                             topic=topic, field=field)


@dataclass
class _CdrState:
    types: dict[str, MsgType]
    main: str
    mtype: MessageType
    leaves: dict[str, LeafSpec]


class CdrDecoder:
    """ROS 2 CDR payloads described by a ``ros2msg`` schema."""

    schema_encodings = ("ros2msg",)

    def prepare(self, topic: str, schema: Schema | None, mtype: MessageType,
                path: str | None) -> _CdrState:
        if schema is None or schema.encoding not in self.schema_encodings:
            enc = schema.encoding if schema is not None else "none"
            raise ProfileError(f"cdr channel with schema encoding {enc!r}, not ros2msg",
                               path=path, topic=topic)
        main = normalize_type_name(schema.name)
        try:
            types = parse_ros2msg(main, schema.data.decode("utf-8", errors="replace"))
        except ValueError as exc:
            raise ProfileError(f"schema {schema.name}: {exc}", path=path, topic=topic) from None
        leaves: dict[str, LeafSpec] = {}
        for leaf_path in ["header.stamp.sec", "header.stamp.nanosec"] + [p for _, p in
                                                                          mtype.columns]:
            leaf = resolve_path(types, main, leaf_path)
            if leaf is None:
                raise _missing(path, topic, schema.name, _first_missing(types, main, leaf_path))
            want = mtype.leaves.get(leaf_path)
            if want is not None and _kind(want.type) != _kind(leaf.type):
                raise ProfileError(f"schema {schema.name}: field {leaf_path} is {leaf.type}, "
                                   f"expected {want.type}", path=path, topic=topic,
                                   field=leaf_path)
            leaves[leaf_path] = leaf
        return _CdrState(types, main, mtype, leaves)

    def decode(self, state: _CdrState, payloads: ChannelPayloads) -> DecodedChannel:
        return cdr.decode_channel(state.types, state.main, state.mtype, state.leaves, payloads)


def _kind(t: str) -> str:
    if t in ("float32", "float64"):
        return "float"
    if t in ("string", "wstring"):
        return "string"
    if t == "bool":
        return "bool"
    return "int"


def _first_missing(types: dict[str, MsgType], main: str, path: str) -> str:
    """The shortest prefix of ``path`` that does not resolve (what the error names)."""
    parts = path.split(".")
    cur = types.get(main)
    for k, part in enumerate(parts):
        name = part.split("[")[0]
        f = next((f for f in cur.fields if f.name == name), None) if cur else None
        if f is None:
            return ".".join(parts[:k] + [name])
        cur = types.get(f.type)
    return path


@dataclass
class _JsonState:
    mtype: MessageType


class JsonDecoder:
    """JSON payloads (``jsonschema`` schema, or none)."""

    schema_encodings = ("jsonschema", "")

    def prepare(self, topic: str, schema: Schema | None, mtype: MessageType,
                path: str | None) -> _JsonState:
        # the JSON stack (its compiled number parser) loads with the first JSON channel: a
        # cdr log's read never imports it (about 0.1 s)
        from taqs.flightlog import _jsoncodec as jsoncodec

        if schema is not None and schema.data:
            try:
                doc = json.loads(schema.data)
            except ValueError:
                doc = None
            for _, leaf_path in mtype.columns:
                if jsoncodec.schema_has_path(doc, leaf_path) is False:
                    field = leaf_path.split("[")[0]
                    parts = field.split(".")
                    # name the shortest missing prefix
                    for k in range(1, len(parts) + 1):
                        if jsoncodec.schema_has_path(doc, ".".join(parts[:k])) is False:
                            field = ".".join(parts[:k])
                            break
                    raise _missing(path, topic, schema.name, field)
        return _JsonState(mtype)

    def decode(self, state: _JsonState, payloads: ChannelPayloads) -> DecodedChannel:
        from taqs.flightlog import _jsoncodec as jsoncodec

        return jsoncodec.decode_channel(state.mtype, payloads)


DECODERS: dict[str, Decoder] = {"cdr": CdrDecoder(), "json": JsonDecoder()}  # type: ignore[dict-item]


def register_decoder(message_encoding: str, decoder: Decoder) -> None:
    """Add a decoder plug-in for channels whose ``message_encoding`` is ``message_encoding``."""
    DECODERS[message_encoding] = decoder
