"""ROS 2 CDR (XCDR1, as rosbag2 writes it) decoding and encoding, vectorised per channel.

Decoding (:func:`decode_channel`) works on all payloads of a channel at once. The layout of a
message (where each field sits) depends only on the lengths of its strings and sequences
(``header.frame_id`` in the profile's types). The generic decoder walks the first payload of a
group to find that layout; every payload of the same size whose encapsulation header and
length prefixes equal the first one's has the same layout, so the group is decoded with one
numpy structured dtype over the ``(n, size)`` byte matrix. Payloads that differ form further
groups; beyond :data:`MAX_LAYOUTS` layouts, or when a payload does not decode, the generic
per-message decoder takes over (a payload that fails there is "undecodable").

Alignment: a primitive of size ``s`` is aligned to ``s`` bytes counted from the end of the
4-byte encapsulation header (CDR_LE ``00 01``, CDR_BE ``00 00``).
"""

from __future__ import annotations

import struct
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from taqs.flightlog._mcap_scan import ChannelPayloads
from taqs.flightlog._msgdef import PRIMITIVES, LeafSpec, MessageType, MsgType

__all__ = [
    "MAX_LAYOUTS",
    "DecodedChannel",
    "Layout",
    "encode_flat",
    "decode_channel",
    "encode_messages",
    "message_layout",
]

MAX_LAYOUTS = 16
_ORIGIN = 4  # alignment origin: after the encapsulation header


@dataclass
class Layout:
    """Where each leaf of one payload sits: path -> (offset, primitive type)."""

    leaves: dict[str, tuple[int, str]]
    prefixes: list[int]  # offsets of string / sequence length prefixes
    strings: dict[str, str]
    size: int
    big_endian: bool


@dataclass
class DecodedChannel:
    """Decoded messages of a channel: stamps, columns, and what failed."""

    stamp_ns: np.ndarray                          # int64 (n,)
    columns: dict[str, np.ndarray]                # column -> (n,)
    undecodable: list[int] = field(default_factory=list)  # message indices that failed
    undecodable_reason: str = ""
    null_counts: dict[str, int] = field(default_factory=dict)
    kept: np.ndarray | None = None                # indices of decoded messages (into payloads)


def _align(pos: int, n: int) -> int:
    r = (pos - _ORIGIN) % n
    return pos if r == 0 else pos + n - r


def message_layout(types: Mapping[str, MsgType], main: str, payload: bytes | memoryview) -> Layout:
    """Walk one payload with the schema; raises ValueError if it does not fit."""
    if len(payload) < 4:
        raise ValueError("payload shorter than the CDR encapsulation header")
    kind = payload[1]
    if payload[0] != 0 or kind not in (0, 1):
        raise ValueError(f"unsupported CDR encapsulation {bytes(payload[:2]).hex()}")
    big = kind == 0
    end = len(payload)
    leaves: dict[str, tuple[int, str]] = {}
    prefixes: list[int] = []
    strings: dict[str, str] = {}
    u32 = struct.Struct(">I" if big else "<I")

    def read_len(pos: int) -> tuple[int, int]:
        pos = _align(pos, 4)
        if pos + 4 > end:
            raise ValueError("payload too short")
        prefixes.append(pos)
        return u32.unpack_from(payload, pos)[0], pos + 4

    def prim(t: str, path: str, pos: int) -> int:
        if t in ("string", "wstring"):
            n, pos = read_len(pos)
            width = 1 if t == "string" else 4
            if pos + n * width > end:
                raise ValueError("string runs past the payload")
            raw = bytes(payload[pos:pos + n * width])
            strings[path] = raw.rstrip(b"\0").decode("utf-8", errors="replace") if width == 1 \
                else raw.decode("utf-32-be" if big else "utf-32-le", errors="replace").rstrip("\0")
            return pos + n * width
        size = PRIMITIVES[t][1]
        pos = _align(pos, size)
        if pos + size > end:
            raise ValueError("payload too short")
        leaves[path] = (pos, t)
        return pos + size

    def walk(tname: str, pos: int, prefix: str) -> int:
        for f in types[tname].fields:
            path = prefix + f.name
            if f.array is None:
                pos = prim(f.type, path, pos) if f.is_primitive else walk(f.type, pos, path + ".")
                continue
            if f.array >= 0:
                n = f.array
            else:
                n, pos = read_len(pos)
                if n > end:
                    raise ValueError("sequence length larger than the payload")
            for i in range(n):
                p = f"{path}[{i}]"
                pos = prim(f.type, p, pos) if f.is_primitive else walk(f.type, pos, p + ".")
        return pos

    size = walk(main, 4, "")
    return Layout(leaves, prefixes, strings, size, big)


def _generic_values(types: Mapping[str, MsgType], main: str, payload: bytes,
                    paths: list[str]) -> list[float | int | bool | str]:
    lay = message_layout(types, main, payload)
    out: list[float | int | bool | str] = []
    for path in paths:
        if path in lay.strings:
            out.append(lay.strings[path])
            continue
        off, t = lay.leaves[path]
        fmt = (">" if lay.big_endian else "<") + _STRUCT[t]
        out.append(struct.unpack_from(fmt, payload, off)[0])
    return out


_STRUCT = {"bool": "?", "byte": "B", "char": "B", "uint8": "B", "int8": "b", "uint16": "H",
           "int16": "h", "uint32": "I", "int32": "i", "uint64": "Q", "int64": "q",
           "float32": "f", "float64": "d"}

_SEC, _NSEC = "header.stamp.sec", "header.stamp.nanosec"


def decode_channel(types: Mapping[str, MsgType], main: str, mtype: MessageType,
                   leaves: Mapping[str, LeafSpec], pay: ChannelPayloads) -> DecodedChannel:
    """Decode every payload of a channel into ``mtype``'s columns.

    Parameters
    ----------
    types, main
        The file's parsed schema and its main type name.
    mtype : MessageType
        The registered type: which columns, from which field paths.
    leaves : mapping
        Field path -> resolved leaf in the file's schema (checked by the caller).
    pay : ChannelPayloads
        The channel's payloads.
    """
    n = len(pay)
    paths = [p for _, p in mtype.columns]
    cols = mtype.column_names
    dtypes = [mtype.column_dtype(c) for c in cols]
    stamp = np.zeros(n, np.int64)
    out = [np.zeros(n, dt) if dt != object else np.empty(n, object) for dt in dtypes]
    ok = np.zeros(n, bool)
    string_paths = [p for p in paths if leaves[p].type in ("string", "wstring")]
    reason = ""

    lengths = pay.lengths
    remaining = np.arange(n)
    layouts = 0
    undecodable: list[int] = []
    # vectorised groups of equal size and equal length prefixes
    while remaining.size and layouts < MAX_LAYOUTS and not string_paths:
        first = int(remaining[0])
        L = int(lengths[first])
        try:
            lay = message_layout(types, main, pay.payload(first))
        except ValueError as exc:
            reason = reason or str(exc)
            undecodable.append(first)
            remaining = remaining[1:]
            continue
        layouts += 1
        same = remaining[lengths[remaining] == L]
        if same.size == n and n * L == pay.data.size:
            mat = pay.data.reshape(n, L)
        else:
            idx = pay.starts[same][:, None] + np.arange(L)[None, :]
            mat = pay.data[idx]
        keycols = np.array([0, 1] + [q for p0 in lay.prefixes for q in range(p0, p0 + 4)])
        match = np.all(mat[:, keycols] == mat[0, keycols], axis=1)
        rows = same[match]
        sub = mat if match.all() else mat[match]
        sub = np.ascontiguousarray(sub)
        bo = ">" if lay.big_endian else "<"
        names, formats, offsets = [], [], []
        for k, path in enumerate([_SEC, _NSEC] + paths):
            off, t = lay.leaves[path]
            names.append(f"f{k}")
            formats.append(bo + PRIMITIVES[t][0] if t != "bool" else "u1")
            offsets.append(off)
        dt = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": L})
        rec = sub.view(dt).reshape(-1)
        stamp[rows] = rec["f0"].astype(np.int64) * 1_000_000_000 + rec["f1"].astype(np.int64)
        for k, arr in enumerate(out):
            v = rec[f"f{k + 2}"]
            arr[rows] = (v != 0) if arr.dtype == bool else v.astype(arr.dtype)
        ok[rows] = True
        if rows.size == remaining.size:  # the common case: one layout for the whole channel
            remaining = remaining[:0]
        else:
            left = np.ones(remaining.size, bool)
            left[np.searchsorted(remaining, rows)] = False
            remaining = remaining[left]
    # generic per-message decoding for the rest
    for i in remaining.tolist():
        try:
            vals = _generic_values(types, main, pay.payload(i), [_SEC, _NSEC] + paths)
        except (ValueError, KeyError, struct.error) as exc:
            undecodable.append(i)
            reason = reason or str(exc)
            continue
        stamp[i] = int(vals[0]) * 1_000_000_000 + int(vals[1])
        for k, arr in enumerate(out):
            arr[i] = vals[k + 2]
        ok[i] = True
    kept = np.flatnonzero(ok)
    if kept.size != n:
        stamp = stamp[kept]
        out = [a[kept] for a in out]
    return DecodedChannel(stamp, dict(zip(cols, out)), sorted(undecodable), reason, {}, kept)


# --------------------------------------------------------------------------- encoding

def _template_values(mtype: MessageType) -> dict[str, float]:
    vals: dict[str, float] = {}
    # definition defaults (e.g. Quaternion w = 1), then the registration's defaults

    def walk(tname: str, prefix: str) -> None:
        for f in mtype.types[tname].fields:
            path = prefix + f.name
            if f.is_primitive:
                if f.array is None:
                    if f.default is not None and f.type not in ("string", "wstring"):
                        try:
                            vals[path] = float(f.default)
                        except ValueError:
                            pass
                continue
            if f.array is None:
                walk(f.type, path + ".")
            elif f.array > 0:
                for i in range(f.array):
                    walk(f.type, f"{path}[{i}].")
    walk(mtype.name, "")
    vals.update(dict(mtype.defaults))
    return vals


def encode_one(mtype: MessageType, values: Mapping[str, object],
               strings: Mapping[str, str]) -> bytes:
    """Encode one message (CDR_LE); leaves missing from ``values`` are 0, sequences empty."""
    parts = bytearray(b"\x00\x01\x00\x00")

    def pad(n: int) -> None:
        r = (len(parts) - _ORIGIN) % n
        if r:
            parts.extend(b"\0" * (n - r))

    def prim(t: str, path: str) -> None:
        if t in ("string", "wstring"):
            s = str(strings.get(path, "")).encode("utf-8") + b"\0"
            pad(4)
            parts.extend(struct.pack("<I", len(s)))
            parts.extend(s)
            return
        size = PRIMITIVES[t][1]
        pad(size)
        v = values.get(path, 0)
        if t == "bool":
            parts.extend(struct.pack("<?", bool(v)))
        elif t in ("float32", "float64"):
            parts.extend(struct.pack("<" + _STRUCT[t], float(v)))  # type: ignore[arg-type]
        else:
            parts.extend(struct.pack("<" + _STRUCT[t], int(v)))  # type: ignore[call-overload]

    def walk(tname: str, prefix: str) -> None:
        for f in mtype.types[tname].fields:
            path = prefix + f.name
            if f.array is None:
                prim(f.type, path) if f.is_primitive else walk(f.type, path + ".")
                continue
            n = f.array
            if n < 0:
                pad(4)
                parts.extend(struct.pack("<I", 0))
                continue
            for i in range(n):
                p = f"{path}[{i}]"
                prim(f.type, p) if f.is_primitive else walk(f.type, p + ".")
    walk(mtype.name, "")
    return bytes(parts)


def encode_messages(mtype: MessageType, stamp_ns: np.ndarray,
                    columns: Mapping[str, np.ndarray], frame_id: str) -> list[bytes]:
    """CDR payloads of ``len(stamp_ns)`` messages of ``mtype`` (see :func:`encode_flat`)."""
    flat, lengths = encode_flat(mtype, stamp_ns, columns, frame_id)
    ends = np.cumsum(lengths).tolist()
    raw = flat.tobytes()
    return [raw[e - n:e] for e, n in zip(ends, lengths.tolist())]


def encode_flat(mtype: MessageType, stamp_ns: np.ndarray,
                columns: Mapping[str, np.ndarray], frame_id: str) -> tuple[np.ndarray, np.ndarray]:
    """CDR payloads of ``len(stamp_ns)`` messages of ``mtype``, concatenated, and their lengths.

    Parameters
    ----------
    stamp_ns : ndarray of int64, shape (n,)
        Absolute header stamps (ns).
    columns : mapping
        Column name -> array (n,), the registered columns.
    frame_id : str
        ``header.frame_id``.
    """
    n = int(stamp_ns.size)
    base = _template_values(mtype)
    strings = {"header.frame_id": frame_id}
    string_cols = [c for c, p in mtype.columns if mtype.leaves[p].type in ("string", "wstring")]
    sec = np.floor_divide(stamp_ns, 1_000_000_000)
    nsec = stamp_ns - sec * 1_000_000_000
    if string_cols:
        out: list[bytes] = []
        for i in range(n):
            vals = dict(base)
            st = dict(strings)
            vals[_SEC], vals[_NSEC] = int(sec[i]), int(nsec[i])
            for c, p in mtype.columns:
                if c in string_cols:
                    st[p] = str(columns[c][i])
                else:
                    vals[p] = columns[c][i].item()
            out.append(encode_one(mtype, vals, st))
        return (np.frombuffer(b"".join(out), np.uint8),
                np.fromiter((len(m) for m in out), np.int64, len(out)))
    template = encode_one(mtype, base, strings)
    lay = message_layout(mtype.types, mtype.name, template)
    L = len(template)
    names, formats, offsets = [], [], []
    for k, path in enumerate([_SEC, _NSEC] + [p for _, p in mtype.columns]):
        off, t = lay.leaves[path]
        names.append(f"f{k}")
        formats.append("<" + PRIMITIVES[t][0] if t != "bool" else "u1")
        offsets.append(off)
    dt = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": L})
    mat = np.empty((n, L), np.uint8)
    mat[:] = np.frombuffer(template, np.uint8)
    rec = mat.view(dt).reshape(-1)
    rec["f0"] = sec.astype(np.int32)
    rec["f1"] = nsec.astype(np.uint32)
    for k, (c, p) in enumerate(mtype.columns):
        v = np.asarray(columns[c])
        rec[f"f{k + 2}"] = v.astype(bool).astype(np.uint8) if mtype.leaves[p].type == "bool" else v
    return mat.reshape(-1), np.full(n, L, np.int64)
