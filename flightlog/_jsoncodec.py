"""The profile's JSON encoding: decoding a channel in one batch, encoding, JSON schemas.

Decoding parses all payloads of a channel in one batch with pyarrow's JSON reader (C++,
threaded), given an explicit schema of just the wanted fields, so the rest of each message
(covariances, orientation) is skipped without building Python objects. When that does not
apply (a non-standard ``NaN`` literal, a field of the wrong JSON type, a missing stamp, arrays of
structs), it falls back to one ``json.loads`` over the channel joined into a JSON array, and
then to message-by-message parsing, marking what fails as undecodable.
``null`` reads as NaN (a ``null`` in an integer or bool field reads as 0 / False and is
counted). Encoding fills a per-type text template, so floats are written with Python's
shortest round-trip repr and read back bit-exactly; NaN is written as ``null`` and +-inf as
``1e999`` / ``-1e999`` (valid JSON numbers that overflow to inf in every parser), so both
read back as they were.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import numpy as np
from numba import njit

from taqs.flightlog._cdr import DecodedChannel
from taqs.flightlog._jsonfast import decode_fixed_layout
from taqs.flightlog._mcap_scan import ChannelPayloads
from taqs.flightlog._msgdef import PRIMITIVES, MessageType

__all__ = ["decode_channel", "encode_messages", "json_schema_text", "schema_has_path"]

_STAMP: list[tuple[str, int | None]] = [("header", None), ("stamp", None)]


def _payload_list(pay: ChannelPayloads) -> list[memoryview]:
    mv = memoryview(pay.data)  # type: ignore[arg-type]
    return [mv[s:s + n] for s, n in zip(pay.starts.tolist(), pay.lengths.tolist())]


Steps = list[tuple[str, int | None]]


def _steps(path: str) -> Steps:
    out: list[tuple[str, int | None]] = []
    for part in path.split("."):
        if "[" in part:
            name, idx = part[:-1].split("[")
            out.append((name, int(idx)))
        else:
            out.append((part, None))
    return out


def _extract(msgs: list[Any], steps: list[tuple[str, int | None]]) -> list[Any]:
    vals = msgs
    for name, idx in steps:
        if idx is None:
            vals = [v[name] for v in vals]
        else:
            vals = [v[name][idx] for v in vals]
    return vals


def _get(m: Any, steps: list[tuple[str, int | None]]) -> Any:
    v = m
    for name, idx in steps:
        v = v[name]
        if idx is not None:
            v = v[idx]
    return v


@njit(cache=True, nogil=True)
def _join_lines(data: np.ndarray, starts: np.ndarray, lengths: np.ndarray):  # pragma: no cover
    total = 0
    for j in range(starts.size):
        total += lengths[j] + 1
    out = np.empty(total, np.uint8)
    p = 0
    for j in range(starts.size):
        s = starts[j]
        n = lengths[j]
        out[p:p + n] = data[s:s + n]
        p += n
        out[p] = 10
        p += 1
    return out


def _arrow_type(kind: str) -> Any:
    import pyarrow as pa
    if kind in ("float32", "float64"):
        return pa.float64()
    if kind == "bool":
        return pa.bool_()
    if kind in ("string", "wstring"):
        return pa.string()
    return pa.int64()


def _arrow_schema(leaves: list[tuple[list[tuple[str, int | None]], str]]) -> Any:
    """Nested arrow schema holding just the wanted leaves."""
    import pyarrow as pa
    tree: dict[str, Any] = {}
    for steps, kind in leaves:
        node = tree
        for k, (name, idx) in enumerate(steps):
            last = k == len(steps) - 1
            if last:
                node[name] = ("list", kind) if idx is not None else ("leaf", kind)
            else:
                if idx is not None:
                    raise ValueError("arrays of structs are decoded in Python")
                node = node.setdefault(name, {})
                if not isinstance(node, dict):
                    raise ValueError("conflicting paths")

    def build(node: dict[str, Any]) -> list[Any]:
        out = []
        for name, sub in node.items():
            if isinstance(sub, dict):
                out.append(pa.field(name, pa.struct(build(sub))))
            elif sub[0] == "list":
                out.append(pa.field(name, pa.list_(_arrow_type(sub[1]))))
            else:
                out.append(pa.field(name, _arrow_type(sub[1])))
        return out

    return pa.schema(build(tree))


def _decode_arrow(mtype: MessageType, pay: ChannelPayloads) -> DecodedChannel | None:
    """Batch decode with pyarrow's JSON reader (C++, threaded); None when it does not apply."""
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.json as pj

    n = len(pay)
    paths: list[tuple[str, Steps, str]] = [("__sec", _STAMP + [("sec", None)], "int64"),
                                           ("__nsec", _STAMP + [("nanosec", None)], "int64")]
    paths += [(c, _steps(p), mtype.leaves[p].type) for c, p in mtype.columns]
    try:
        schema = _arrow_schema([(st, k) for _, st, k in paths])
        buf = _join_lines(pay.data, pay.starts, pay.lengths)
        multiline = bool(np.any(pay.data == 10))
        table = pj.read_json(
            pa.BufferReader(pa.py_buffer(buf)),
            read_options=pj.ReadOptions(use_threads=True, block_size=max(1 << 20,
                                                                          min(buf.size, 1 << 26))),
            parse_options=pj.ParseOptions(explicit_schema=schema,
                                          unexpected_field_behavior="ignore",
                                          newlines_in_values=multiline))
    except (pa.ArrowException, ValueError):
        return None
    if table.num_rows != n:
        return None
    cols: dict[str, np.ndarray] = {}
    nulls: dict[str, int] = {}
    for col, steps, kind in paths:
        arr: Any = table.column(steps[0][0]).combine_chunks()
        for name, idx in steps[1:]:
            arr = arr.field(name)
        name, idx = steps[-1]
        if idx is not None:
            if arr.null_count:
                return None
            lens = pc.list_value_length(arr).to_numpy(zero_copy_only=False)
            if np.any(lens <= idx):
                return None
            arr = pc.list_element(arr, idx)
        n_null = arr.null_count
        if col.startswith("__"):
            if n_null:
                return None
            cols[col] = arr.to_numpy(zero_copy_only=False).astype(np.int64)
            continue
        if kind in ("float32", "float64"):
            v = arr.to_numpy(zero_copy_only=False).astype(np.float64, copy=False)
        elif kind in ("string", "wstring"):
            v = np.array([x if x is not None else "" for x in arr.to_pylist()], dtype=object)
        else:
            dt = np.dtype(bool) if kind == "bool" else np.dtype(PRIMITIVES[kind][0])
            if n_null:
                arr = pc.fill_null(arr, False if kind == "bool" else 0)
            raw = arr.to_numpy(zero_copy_only=False)
            if dt != bool:
                info = np.iinfo(dt)  # type: ignore[type-var]
                if raw.size and (raw.min() < info.min or raw.max() > info.max):
                    return None
            v = raw.astype(dt)
        if n_null:
            nulls[col] = int(n_null)
        cols[col] = v
    sec, nsec = cols.pop("__sec"), cols.pop("__nsec")
    if np.any(np.abs(sec) > _SEC_MAX) or np.any((nsec < 0) | (nsec >= 2**32)):
        return None  # the generic path says which messages
    stamp = sec * 1_000_000_000 + nsec
    return DecodedChannel(stamp, cols, [], "", nulls, np.arange(n))


def decode_channel(mtype: MessageType, pay: ChannelPayloads) -> DecodedChannel:
    """Decode every JSON payload of a channel into ``mtype``'s columns."""
    n = len(pay)
    fast = decode_fixed_layout(mtype, pay) if n else None  # one compiled scan per channel
    if fast is None and n:
        fast = _decode_arrow(mtype, pay)
    if fast is not None:
        return fast
    raw = _payload_list(pay)
    msgs: list[Any]
    bad: list[int] = []
    reason = ""
    try:
        msgs = json.loads(b"[" + b",".join(raw) + b"]")
        if len(msgs) != n or not all(type(m) is dict for m in msgs):
            raise ValueError("not one object per message")
    except (ValueError, RecursionError):
        msgs = []
        for i, r in enumerate(raw):
            try:
                m = json.loads(bytes(r))
            except (ValueError, RecursionError) as exc:
                m = None
                reason = reason or f"invalid JSON ({exc.__class__.__name__})"
            if type(m) is not dict:
                bad.append(i)
                reason = reason or "not a JSON object"
                m = None
            msgs.append(m)
    paths: list[tuple[str, Steps]] = [("__sec", _STAMP + [("sec", None)]),
                                      ("__nsec", _STAMP + [("nanosec", None)])]
    paths += [(c, _steps(p)) for c, p in mtype.columns]
    kinds = ["int64", "int64"] + [mtype.leaves[p].type for _, p in mtype.columns]
    values: dict[str, list[Any]] = {}
    bad_set = set(bad)
    good_idx = [i for i in range(n) if i not in bad_set]
    good = [msgs[i] for i in good_idx] if bad_set else msgs
    for (col, steps), kind in zip(paths, kinds):
        try:
            vals = _extract(good, steps)
        except (KeyError, IndexError, TypeError):
            vals = []
            for j, m in enumerate(good):
                try:
                    vals.append(_get(m, steps))
                except (KeyError, IndexError, TypeError):
                    vals.append(_MISSING)
        values[col] = vals
    # per-message validity: stamps must be ints, values numbers/null of the right kind
    ok = np.ones(len(good), bool)
    arrays: dict[str, np.ndarray] = {}
    nulls: dict[str, int] = {}
    for (col, _), kind in zip(paths, kinds):
        arr, valid, n_null = _to_array(values[col], kind, stamp=col.startswith("__"))
        ok &= valid
        arrays[col] = arr
        if n_null:
            nulls[col] = n_null
    if not ok.all():
        reason = reason or "a field is missing or has the wrong JSON type"
        bad.extend(good_idx[j] for j in np.flatnonzero(~ok).tolist())
    # a stamp beyond int64 nanoseconds (after 2262, before 1678) would wrap: undecodable
    in_range = (np.abs(arrays["__sec"]) <= _SEC_MAX) & (arrays["__nsec"] >= 0) & \
        (arrays["__nsec"] < 2**32)
    if not in_range[ok].all():
        reason = reason or ("header.stamp outside the int64-nanosecond range (years 1678 to "
                            "2262) or nanosec outside [0, 2^32)")
        bad.extend(good_idx[j] for j in np.flatnonzero(ok & ~in_range).tolist())
        ok &= in_range
    kept = np.asarray(good_idx, np.int64)[ok]
    sec = arrays.pop("__sec")[ok]
    nsec = arrays.pop("__nsec")[ok]
    stamp = sec * 1_000_000_000 + nsec
    cols = {c: a[ok] for c, a in arrays.items()}
    return DecodedChannel(stamp, cols, sorted(bad), reason, nulls, kept)


class _Missing:
    pass


_FLOAT_MAX = int(np.finfo(np.float64).max)
#: header.stamp.sec bounds that keep sec * 1e9 + nanosec inside int64 ns (years 1678-2262)
_SEC_MAX = (2**63 - 1) // 1_000_000_000 - 1


_MISSING = _Missing()


def _to_array(vals: list[Any], kind: str, stamp: bool) -> tuple[np.ndarray, np.ndarray, int]:
    """Array of a column, per-message validity, number of nulls."""
    n = len(vals)
    if kind in ("float32", "float64") and not stamp:
        try:
            arr = np.array(vals, dtype=np.float64)
            if arr.shape != (n,):
                raise ValueError
            valid = np.ones(n, bool)
            n_null = sum(1 for v in vals if v is None) if np.isnan(arr).any() else 0
            return arr, valid, n_null
        except (ValueError, TypeError, OverflowError):  # OverflowError: a 400-digit integer
            pass
        arr = np.full(n, np.nan)
        valid = np.ones(n, bool)
        n_null = 0
        for i, v in enumerate(vals):
            if v is None:
                n_null += 1
            elif type(v) is float or (type(v) is int and -_FLOAT_MAX <= v <= _FLOAT_MAX):
                arr[i] = v
            elif type(v) is int:  # beyond float64: +/-inf, as pyarrow's parser gives
                arr[i] = np.inf if v > 0 else -np.inf
            else:
                valid[i] = False
        return arr, valid, n_null
    if kind in ("string", "wstring"):
        arr = np.empty(n, object)
        valid = np.ones(n, bool)
        for i, v in enumerate(vals):
            if isinstance(v, str):
                arr[i] = v
            elif v is None:
                arr[i] = ""
            else:
                valid[i] = False
        return arr, valid, sum(1 for v in vals if v is None)
    dt = np.dtype(np.int64) if stamp else (np.dtype(bool) if kind == "bool"
                                           else np.dtype(PRIMITIVES[kind][0]))
    arr = np.zeros(n, dt)
    valid = np.ones(n, bool)
    n_null = 0
    info = None if dt == bool else np.iinfo(dt)  # type: ignore[type-var]
    for i, v in enumerate(vals):
        tv = type(v)
        if v is None and not stamp:
            n_null += 1
        elif (kind == "bool" and tv is bool) or \
                (tv is int and info is not None and info.min <= v <= info.max):
            arr[i] = v
        elif tv is float and info is not None and v.is_integer() and info.min <= v <= info.max:
            arr[i] = int(v)
        else:
            valid[i] = False
    return arr, valid, n_null


# --------------------------------------------------------------------------- encoding

_PH = "\u0000{}\u0000"


def _template(mtype: MessageType, frame_id: str) -> tuple[str, list[str]]:
    """A %-template of one message and the paths of its placeholders in order."""
    order: list[str] = []
    dflt = _defaults(mtype)

    def leaf(t: str, path: str) -> Any:
        if path in ("header.stamp.sec", "header.stamp.nanosec") or path in mapped:
            order.append(path)
            return _PH.format(len(order) - 1)
        if t in ("string", "wstring"):
            return frame_id if path == "header.frame_id" else ""
        v = dflt.get(path, 0)
        if t == "bool":
            return bool(v)
        if t in ("float32", "float64"):
            return float(v)
        return int(v)

    def walk(tname: str, prefix: str) -> dict[str, Any]:
        d: dict[str, Any] = {}
        for f in mtype.types[tname].fields:
            path = prefix + f.name
            if f.array is None:
                d[f.name] = leaf(f.type, path) if f.is_primitive else walk(f.type, path + ".")
            elif f.array < 0:
                d[f.name] = []
            else:
                d[f.name] = [leaf(f.type, f"{path}[{i}]") if f.is_primitive
                             else walk(f.type, f"{path}[{i}].") for i in range(f.array)]
        return d

    mapped = {p for _, p in mtype.columns}
    text = json.dumps(walk(mtype.name, ""), separators=(",", ":"), ensure_ascii=False,
                      allow_nan=False)
    text = text.replace("%", "%%")
    for k in range(len(order)):
        text = text.replace(json.dumps(_PH.format(k), ensure_ascii=False), "%s", 1)
    return text, order


def _defaults(mtype: MessageType) -> dict[str, float]:
    from taqs.flightlog._cdr import _template_values
    return _template_values(mtype)


def _strs(arr: np.ndarray, kind: str) -> list[str]:
    if kind in ("float32", "float64"):
        vals = np.asarray(arr, dtype=np.float64)
        out = [repr(v) for v in vals.tolist()]
        if not np.isfinite(vals).all():
            for i in np.flatnonzero(~np.isfinite(vals)).tolist():
                v = vals[i]
                # JSON has no NaN: null. inf as an overflowing number, which parsers read as inf
                out[i] = "null" if np.isnan(v) else ("1e999" if v > 0 else "-1e999")
        return out
    if kind == "bool":
        return ["true" if v else "false" for v in np.asarray(arr).tolist()]
    if kind in ("string", "wstring"):
        return [json.dumps(str(v), ensure_ascii=False) for v in arr]
    return [str(int(v)) for v in np.asarray(arr).tolist()]


def encode_messages(mtype: MessageType, stamp_ns: np.ndarray,
                    columns: Mapping[str, np.ndarray], frame_id: str) -> list[bytes]:
    """JSON payloads of the messages (compact, UTF-8); see the module docstring."""
    text, order = _template(mtype, frame_id)
    sec = np.floor_divide(stamp_ns, 1_000_000_000)
    nsec = stamp_ns - sec * 1_000_000_000
    by_path = {p: c for c, p in mtype.columns}
    lists: list[list[str]] = []
    for path in order:
        if path == "header.stamp.sec":
            lists.append([str(v) for v in sec.tolist()])
        elif path == "header.stamp.nanosec":
            lists.append([str(v) for v in nsec.tolist()])
        else:
            lists.append(_strs(np.asarray(columns[by_path[path]]), mtype.leaves[path].type))
    return [(text % row).encode("utf-8") for row in zip(*lists)]


# --------------------------------------------------------------------------- schemas

_NUM = {"type": ["number", "null"]}


def json_schema_text(mtype: MessageType) -> str:
    """A JSON Schema (draft 2020-12) of ``mtype``, in the style of the profile's recorders."""
    defs: dict[str, Any] = {}

    def prim(t: str) -> dict[str, Any]:
        if t in ("float32", "float64"):
            return dict(_NUM)
        if t == "bool":
            return {"type": "boolean"}
        if t in ("string", "wstring"):
            return {"type": "string"}
        return {"type": "integer"}

    def obj(tname: str) -> dict[str, Any]:
        props: dict[str, Any] = {}
        for f in mtype.types[tname].fields:
            if f.is_primitive:
                item = prim(f.type)
            else:
                key = f.type.replace("/", ".")
                if key not in defs:
                    defs[key] = {}
                    defs[key] = obj(f.type)
                item = {"$ref": f"#/$defs/{key}"}
            if f.array is None:
                props[f.name] = item
            elif f.array < 0:
                props[f.name] = {"type": "array", "items": item}
            else:
                props[f.name] = {"type": "array", "items": item, "minItems": f.array,
                                 "maxItems": f.array}
        return {"type": "object", "properties": props, "required": list(props)}

    main = obj(mtype.name)
    schema = {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": mtype.name,
              **main, "$defs": defs}
    return json.dumps(schema, separators=(",", ":"))


def schema_has_path(schema: Any, path: str) -> bool | None:
    """Whether a JSON schema has ``path``; None when the schema does not say (no properties)."""
    if not isinstance(schema, dict):
        return None
    root = schema
    node: Any = schema

    def deref(nd: Any) -> Any:
        for _ in range(16):
            if isinstance(nd, dict) and "$ref" in nd and isinstance(nd["$ref"], str):
                ref = nd["$ref"]
                if not ref.startswith("#/"):
                    return None
                cur: Any = root
                for part in ref[2:].split("/"):
                    if not isinstance(cur, dict) or part not in cur:
                        return None
                    cur = cur[part]
                nd = cur
            else:
                return nd
        return None

    if not isinstance(node.get("properties"), dict):
        return None
    for name, idx in _steps(path):
        node = deref(node)
        if not isinstance(node, dict):
            return None
        props = node.get("properties")
        if not isinstance(props, dict):
            return None
        if name not in props:
            return False
        node = deref(props[name])
        if idx is not None:
            if not isinstance(node, dict) or "items" not in node:
                return None
            node = deref(node["items"])
    return True
