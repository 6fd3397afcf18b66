"""A fixed-layout fast path for the profile's JSON: one compiled scan over many payloads.

A recorder writes every message of a channel from one template (this project's writer, the
TAQS peer recorder, most ROS bridges): the same keys in the same order, only the numbers
change. The first payload is parsed in Python into that template -- the literal text between
the scalar values, and the field path of each value -- and a numba kernel then walks every
payload, checks the literal text byte for byte and parses the wanted values in place.

The values no column wants (covariances, orientation, ``field_of_view``) are folded into the
literal text as the first payload wrote them: a run of constant fields is one compare. A
payload whose skipped value differs falls back, for that run, to checking it slot by slot
(any JSON scalar is accepted there: the generic path ignores those fields too).

Numbers are parsed exactly (:mod:`flightlog._jsonnum`: digits eight at a time, the
Eisel-Lemire conversion); the rare floats it leaves (subnormals, more than 19 digits,
exponents beyond 10^+-308) are copied out and converted in one pyarrow cast (C++
fast_float, correctly rounded). ``null`` in a float field reads as NaN, as on the generic
path. The result is bit-identical to ``json.loads``.

The kernel runs over any set of payloads in one buffer: one channel's payloads
(:func:`decode_fixed_layout`), or all the message records of an MCAP chunk straight from the
decompressed chunk (:class:`ChunkDecoder`, each record dispatched by its channel to that
channel's template). Anything irregular makes the channel decline (``None``) and the caller
uses the generic path (:mod:`flightlog.jsoncodec`), which decides what the value means: a
layout that differs from the first message (a changed string, a missing or repeated key,
whitespace, arrays of another length), ``NaN``, ``null`` in an integer or bool field, a float
where an integer belongs, an integer of more than 18 digits, a float that overflows to inf,
a stamp outside 1970..2262 or a nanosecond field out of range, a wanted string field, an
integer out of its type's range.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from taqs.flightlog._cdr import DecodedChannel
from taqs.flightlog._jsonnum import (
    _load8, eisel_lemire, parse_number,
)
from taqs.flightlog._mcap_scan import (
    DIRECT_DROP as DROP, DIRECT_GATHER as GATHER, DIRECT_TAKE as TAKE, ChannelPayloads,
)
from taqs.flightlog._msgdef import PRIMITIVES, MessageType

__all__ = ["ChunkDecoder", "decode_fixed_layout"]

Steps = tuple[tuple[str, int | None], ...]

# slot kinds: a scalar not read, a float, an integer, a bool; _END after a template's last slot
_SKIP, _FLOAT, _INT, _BOOL, _END = range(5)

#: switch for benchmarks and equivalence tests (the generic path measured or compared in the
#: same run); not a user option
FAST_PATH = True

_JSON_NUMBER = re.compile(rb"-?(0|[1-9][0-9]*)(\.[0-9]+)?([eE][+-]?[0-9]+)?\Z")


class _Irregular(Exception):
    """The first payload is not a template this path handles."""


class _TemplateParser:
    """Splits the first payload into literal segments and value slots (see :func:`_template`)."""

    def __init__(self, doc: bytes) -> None:
        self.doc = doc
        self.n = len(doc)
        self.pos = 0
        self.lit_start = 0
        self.lits: list[bytes] = []
        self.slots: list[tuple[Steps, str]] = []
        self.toks: list[bytes] = []

    def _at(self, text: bytes) -> bool:
        return self.doc[self.pos:self.pos + len(text)] == text

    def value(self, path: Steps) -> None:
        if self.pos >= self.n:
            raise _Irregular
        c = self.doc[self.pos]
        if c == ord("{"):
            self._object(path)
        elif c == ord("["):
            self._array(path)
        elif c == ord('"'):
            end = self.doc.index(b'"', self.pos + 1)
            if b"\\" in self.doc[self.pos:end]:
                raise _Irregular
            self.pos = end + 1  # a string stays literal text (it must not change)
        elif self._at(b"true") or self._at(b"false"):
            self._slot(path, "bool", self.pos + (4 if c == ord("t") else 5))
        elif self._at(b"null"):
            self._slot(path, "null", self.pos + 4)
        elif c in b"-0123456789":
            end = self.pos
            while end < self.n and self.doc[end] in b"+-.eE0123456789":
                end += 1
            if not _JSON_NUMBER.match(self.doc[self.pos:end]):
                raise _Irregular
            self._slot(path, "number", end)
        else:
            raise _Irregular  # NaN, whitespace: the generic path

    def _slot(self, path: Steps, kind: str, end: int) -> None:
        self.lits.append(self.doc[self.lit_start:self.pos])
        self.slots.append((path, kind))
        self.toks.append(self.doc[self.pos:end])
        self.pos = self.lit_start = end

    def _object(self, path: Steps) -> None:
        self.pos += 1
        if self._at(b"}"):
            self.pos += 1
            return
        while True:
            if not self._at(b'"'):
                raise _Irregular
            end = self.doc.index(b'"', self.pos + 1)
            key = self.doc[self.pos + 1:end]
            if b"\\" in key:
                raise _Irregular
            self.pos = end + 1
            if not self._at(b":"):
                raise _Irregular
            self.pos += 1
            self.value(path + ((key.decode(), None),))
            if self._at(b","):
                self.pos += 1
                continue
            if self._at(b"}"):
                self.pos += 1
                return
            raise _Irregular

    def _array(self, path: Steps) -> None:
        self.pos += 1
        if self._at(b"]"):
            self.pos += 1
            return
        i = 0
        while True:
            if not path or path[-1][1] is not None:
                raise _Irregular  # arrays of arrays: not a profile layout
            self.value(path[:-1] + ((path[-1][0], i),))
            i += 1
            if self._at(b","):
                self.pos += 1
                continue
            if self._at(b"]"):
                self.pos += 1
                return
            raise _Irregular


def _template(doc: bytes) -> tuple[list[bytes], list[tuple[Steps, str]], list[bytes]]:
    """Literal segments (one more than the slots), each slot's (path, token kind) and the
    first payload's token text at each slot."""
    parser = _TemplateParser(doc)
    try:
        parser.value(())
    except (ValueError, IndexError, UnicodeDecodeError):
        raise _Irregular from None
    if parser.pos != parser.n:
        raise _Irregular
    if len({path for path, _ in parser.slots}) != len(parser.slots):
        raise _Irregular  # a repeated key: the generic path decides which one counts
    parser.lits.append(doc[parser.lit_start:])
    return parser.lits, parser.slots, parser.toks


# --------------------------------------------------------------------------- compiled scan

@njit(cache=True, nogil=True)
def _match(data, p, end, lit, a, b):  # pragma: no cover - compiled
    """Whether ``data[p:]`` starts with the literal ``lit[a:b]`` (within ``end``), eight
    bytes per compare: whole words, then the last eight bytes (overlapping), or for a literal
    shorter than eight one masked word (``lit`` is padded with eight bytes past its last
    literal; near the end of ``data`` byte by byte)."""
    n = b - a
    if p + n > end:
        return False
    if n >= 8:
        j = 0
        while j + 8 < n:
            if _load8(data, p + j) != _load8(lit, a + j):
                return False
            j += 8
        return _load8(data, p + n - 8) == _load8(lit, b - 8)
    if p + 8 <= data.size:
        mask = (np.uint64(1) << np.uint64(8 * n)) - np.uint64(1)
        return ((_load8(data, p) ^ _load8(lit, a)) & mask) == np.uint64(0)
    for j in range(n):
        if data[p + j] != lit[a + j]:
            return False
    return True


@njit(cache=True, nogil=True)
def _bool(data, p, end):  # pragma: no cover - compiled
    """``(value, end of the token)`` of ``true``/``false`` at ``p``; value -1 if neither."""
    if p + 4 <= end and data[p] == 116 and data[p + 1] == 114 and data[p + 2] == 117 \
            and data[p + 3] == 101:
        return 1, p + 4
    if p + 5 <= end and data[p] == 102 and data[p + 1] == 97 and data[p + 2] == 108 \
            and data[p + 3] == 115 and data[p + 4] == 101:
        return 0, p + 5
    return -1, p


@njit(cache=True, nogil=True)
def _null(data, p, end):  # pragma: no cover - compiled
    """Whether ``null`` is at ``p``."""
    return p + 4 <= end and data[p] == 110 and data[p + 1] == 117 and data[p + 2] == 108 \
        and data[p + 3] == 108


# inlined copies (numba IR) for the hot loop of _scan_group; the number parser is not inlined
# (measured: no faster read, twice the compile time)
_match_inline = njit(cache=True, nogil=True, inline="always")(_match.py_func)
_bool_inline = njit(cache=True, nogil=True, inline="always")(_bool.py_func)
_null_inline = njit(cache=True, nogil=True, inline="always")(_null.py_func)


@njit(cache=True, nogil=True)
def _slot_by_slot(data, p, end, lit, lit_off, a, b):  # pragma: no cover - compiled
    """A run that did not match as one literal: ``L_a v_a L_a+1 .. L_b`` checked piece by
    piece, each ``v`` any JSON scalar (fields no column reads); the new ``p`` or -1."""
    for s in range(a, b + 1):
        x, y = lit_off[s], lit_off[s + 1]
        if not _match(data, p, end, lit, x, y):
            return -1
        p += y - x
        if s == b:
            break
        if _null(data, p, end):
            p += 4
            continue
        v, p2 = _bool(data, p, end)
        if v >= 0:
            p = p2
            continue
        ok, p, _, _, _, _, _ = parse_number(data, p, end)
        if not ok:
            return -1
    return p


@njit(cache=True, nogil=True)
def _scan(data, starts, lengths, g_t, g_r, g_f, g_i, t_run, run_lit, run_off, run_a, run_b,
          lit, lit_off, kinds, out_col, fout, iout, fail, slow,
          sbuf):  # pragma: no cover - compiled; tested through decode
    """Walk every payload ``data[starts[r]:starts[r] + lengths[r]]`` against its template;
    returns the number of slow floats, or -2 when ``slow``/``sbuf`` are too small (the caller
    retries with room for every float).

    Group ``g`` is the ``n`` records ``g_r[g] .. g_r[g+1]-1``, of template ``t = g_t[g]``; its
    values are column-major blocks: float ``j`` of its record ``k`` at ``fout[g_f[g] + j * n
    + k]``, integers (bools as 0/1) likewise in ``iout`` from ``g_i[g]``. Template ``t`` is runs ``t_run[t] ..
    t_run[t+1]-1``; run ``u`` is the literal ``run_lit[run_off[u]:run_off[u+1]]`` (the
    template's literals ``run_a[u] .. run_b[u]`` with the first payload's skipped values
    between them), then the wanted slot ``run_b[u]`` (kind ``kinds``, at ``out_col`` in its
    record's values) unless it is the template's end. A payload that does not fit sets
    ``fail[t]`` and the template's later payloads are skipped. ``slow`` rows ``(template,
    index into fout, end of its text in sbuf)``: floats left to a full parser, their text back
    to back in ``sbuf``.
    """
    n_slow = 0
    q = 0
    for g in range(g_t.size):
        t = g_t[g]
        n_slow, q = _scan_group(data, starts, lengths, g_r[g], g_r[g + 1], t, g_f[g], g_i[g],
                                t_run[t], t_run[t + 1], run_lit, run_off,
                                run_a, run_b, lit, lit_off, kinds, out_col, fout, iout, fail,
                                slow, sbuf, n_slow, q)
        if n_slow < 0:
            return n_slow
    return n_slow


@njit(cache=True, nogil=True)
def _scan_group(data, starts, lengths, r0, r1, t, f0, i0, u0, u1, run_lit, run_off,
                run_a, run_b, lit, lit_off, kinds, out_col, fout, iout, fail, slow, sbuf,
                n_slow, q):  # pragma: no cover - compiled; see _scan
    """One group of :func:`_scan`; returns ``(n_slow, q)`` (n_slow -2: no room)."""
    n = r1 - r0
    for r in range(r0, r1):
        if fail[t]:
            break
        fb = f0 + (r - r0)  # column-major: value j of the group's record k at f0 + j * n + k
        ib = i0 + (r - r0)
        p = starts[r]
        end = p + lengths[r]
        bad = False
        for u in range(u0, u1):
            x, y = run_off[u], run_off[u + 1]
            if _match_inline(data, p, end, run_lit, x, y):
                p += y - x
            else:
                p = _slot_by_slot(data, p, end, lit, lit_off, run_a[u], run_b[u])
                if p < 0:
                    bad = True
                    break
            s = run_b[u]
            k = kinds[s]
            if k == _END:
                break
            if k == _BOOL:
                v, p = _bool_inline(data, p, end)
                if v < 0:
                    bad = True
                    break
                iout[ib + out_col[s] * n] = v
                continue
            if k == _FLOAT and _null_inline(data, p, end):
                fout[fb + out_col[s] * n] = np.nan
                p += 4
                continue
            t0 = p
            ok, p, neg, w, nd, e10, is_float = parse_number(data, p, end)
            if not ok:
                bad = True
                break
            if k == _INT:  # an integer field: plain digits, at most 18 of them
                if is_float or nd > 18:
                    bad = True
                    break
                iv = np.int64(w)
                iout[ib + out_col[s] * n] = -iv if neg else iv
                continue
            if nd <= 19:
                ok, v = eisel_lemire(w, e10)
                if ok:
                    fout[fb + out_col[s] * n] = -v if neg else v
                    continue
            if n_slow >= slow.shape[0] or q + (p - t0) > sbuf.size:
                return -2, q
            slow[n_slow, 0] = t
            slow[n_slow, 1] = fb + out_col[s] * n
            for j in range(p - t0):
                sbuf[q + j] = data[t0 + j]
            q += p - t0
            slow[n_slow, 2] = q
            n_slow += 1
        if bad or p != end:
            fail[t] = 1
    return n_slow, q


def _parse_floats(buf: np.ndarray, ends: np.ndarray) -> np.ndarray | None:
    """The JSON numbers ``buf[ends[i-1]:ends[i]]`` as float64, correctly rounded (pyarrow's
    string-to-double cast: the fast_float algorithm, in C++)."""
    import pyarrow as pa
    import pyarrow.compute as pc

    if int(ends[-1]) >= 2**31:
        return None
    off = np.zeros(ends.size + 1, np.int32)
    off[1:] = ends
    arr = pa.StringArray.from_buffers(int(ends.size), pa.py_buffer(off),
                                      pa.py_buffer(buf[: int(ends[-1])]))
    try:
        return np.asarray(pc.cast(arr, pa.float64()).to_numpy(zero_copy_only=False))
    except pa.ArrowException:
        return None


# --------------------------------------------------------------------------- layouts

def _paths(mtype: MessageType) -> list[tuple[str, Steps, str]]:
    from taqs.flightlog._jsoncodec import _steps

    out: list[tuple[str, Steps, str]] = [
        ("__sec", (("header", None), ("stamp", None), ("sec", None)), "int64"),
        ("__nsec", (("header", None), ("stamp", None), ("nanosec", None)), "int64")]
    out += [(c, tuple(_steps(p)), mtype.leaves[p].type) for c, p in mtype.columns]
    return out


_INT_KINDS = frozenset(k for k in PRIMITIVES
                       if k not in ("string", "wstring", "bool", "float32", "float64"))


def _slot_plan(mtype: MessageType, slots: list[tuple[Steps, str]]):
    """What the scan does with each template slot: ``(kinds, out_col, col_place, n_float,
    n_int)`` (``col_place`` (column, kind, index in fvals/ivals) per wanted column), or None
    when a wanted field is missing, read twice, or of a kind only the generic path reads."""
    where = {path: i for i, (path, _) in enumerate(slots)}
    kinds = np.full(len(slots), _SKIP, np.int64)
    out_col = np.full(len(slots), -1, np.int64)
    n_float = n_int = 0
    col_place: list[tuple[str, str, int]] = []
    for col, steps, kind in _paths(mtype):
        i = where.get(steps, -1)
        if i < 0 or out_col[i] >= 0:
            return None  # missing (or read twice): the generic path reports it
        tok = slots[i][1]
        if kind in ("float32", "float64") and tok in ("number", "null"):
            kinds[i], out_col[i] = _FLOAT, n_float
            col_place.append((col, kind, n_float))
            n_float += 1
        elif kind == "bool" and tok == "bool":
            kinds[i], out_col[i] = _BOOL, n_int
            col_place.append((col, kind, n_int))
            n_int += 1
        elif kind in _INT_KINDS and tok == "number":
            kinds[i], out_col[i] = _INT, n_int
            col_place.append((col, kind, n_int))
            n_int += 1
        else:
            return None  # strings, or a token of the wrong kind: the generic path
    return kinds, out_col, col_place, n_float, n_int


@dataclass
class _Layout:
    """One channel's compiled template: literals and slot kinds (with a trailing ``_END``
    slot, so that literal ``i`` precedes slot ``i``), and its runs (literal text up to each
    wanted slot, skipped values folded in)."""

    lits: list[bytes]
    kinds: np.ndarray
    out_col: np.ndarray
    col_place: list[tuple[str, str, int]]
    n_float: int
    n_int: int
    runs: list[tuple[bytes, int, int]]  # (text, first literal, literal before the value)


def _layout(mtype: MessageType, first: bytes) -> _Layout | None:
    """The layout of a channel from its first payload, or None (the generic path)."""
    try:
        lits, slots, toks = _template(first)
    except _Irregular:
        return None
    plan = _slot_plan(mtype, slots)
    if plan is None:
        return None
    kinds, out_col, col_place, n_float, n_int = plan
    kinds = np.append(kinds, _END)
    out_col = np.append(out_col, -1)
    runs: list[tuple[bytes, int, int]] = []
    a, text = 0, lits[0]
    for s in range(len(slots)):
        if kinds[s] == _SKIP:
            text += toks[s] + lits[s + 1]
        else:
            runs.append((text, a, s))
            a, text = s + 1, lits[s + 1]
    runs.append((text, a, len(slots)))
    return _Layout(lits, kinds, out_col, col_place, n_float, n_int, runs)


class _Tables:
    """Layouts concatenated into the arrays the scan takes (literal and slot indices global)."""

    def __init__(self, layouts: list[_Layout]) -> None:
        lits = [x for lay in layouts for x in lay.lits]
        self.lit = np.frombuffer(b"".join(lits) + bytes(8), np.uint8)  # padded: see _match
        self.lit_off = np.zeros(len(lits) + 1, np.int64)
        self.lit_off[1:] = np.cumsum([len(x) for x in lits])
        self.kinds = np.concatenate([lay.kinds for lay in layouts])
        self.t_nf = np.array([lay.n_float for lay in layouts], np.int64)
        self.t_ni = np.array([lay.n_int for lay in layouts], np.int64)
        self.out_col = np.concatenate([lay.out_col for lay in layouts])
        texts: list[bytes] = []
        run_a: list[int] = []
        run_b: list[int] = []
        self.t_run = np.zeros(len(layouts) + 1, np.int64)
        base = 0
        for t, lay in enumerate(layouts):
            for text, a, b in lay.runs:
                texts.append(text)
                run_a.append(base + a)
                run_b.append(base + b)
            base += len(lay.lits)
            self.t_run[t + 1] = len(texts)
        self.run_lit = np.frombuffer(b"".join(texts) + bytes(8), np.uint8)
        self.run_off = np.zeros(len(texts) + 1, np.int64)
        self.run_off[1:] = np.cumsum([len(x) for x in texts])
        self.run_a = np.asarray(run_a, np.int64)
        self.run_b = np.asarray(run_b, np.int64)


def _scan_records(tab: _Tables, data: np.ndarray, starts: np.ndarray, lengths: np.ndarray,
                  g_t: np.ndarray, g_n: np.ndarray, fail: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(fout, iout, g_f, g_i)``: the values of the records (groups of ``g_n`` records of
    template ``g_t``, see :func:`_scan`) and where each group's start in them, the slow floats
    converted; ``fail`` marks the templates that did not fit (their values are garbage)."""
    g_r = np.zeros(g_n.size + 1, np.int64)
    np.cumsum(g_n, out=g_r[1:])
    g_f = np.zeros(g_n.size + 1, np.int64)
    np.cumsum(g_n * tab.t_nf[g_t], out=g_f[1:])
    g_i = np.zeros(g_n.size + 1, np.int64)
    np.cumsum(g_n * tab.t_ni[g_t], out=g_i[1:])
    n_f = int(g_f[-1])
    fout = np.empty(n_f)
    iout = np.empty(int(g_i[-1]), np.int64)
    slow = np.empty((max(64, n_f // 16), 3), np.int64)
    sbuf = np.empty(max(4096, data.size // 16), np.uint8)
    args = (tab.t_run, tab.run_lit, tab.run_off, tab.run_a, tab.run_b,
            tab.lit, tab.lit_off, tab.kinds, tab.out_col, fout, iout, fail)
    n_slow = _scan(data, starts, lengths, g_t, g_r, g_f, g_i, *args, slow, sbuf)
    if n_slow == -2:  # more slow floats than room: once more with room for all of them
        fail[:] = 0
        slow = np.empty((max(64, n_f), 3), np.int64)
        sbuf = np.empty(max(4096, int(lengths.sum())), np.uint8)
        n_slow = _scan(data, starts, lengths, g_t, g_r, g_f, g_i, *args, slow, sbuf)
    if n_slow > 0:
        rows = slow[:n_slow]
        v = _parse_floats(sbuf, rows[:, 2])
        if v is None:
            fail[np.unique(rows[:, 0])] = 1
        else:
            fout[rows[:, 1]] = v
            inf = ~np.isfinite(v)  # 1e999 and the like: the generic path decides
            if inf.any():
                fail[np.unique(rows[inf, 0])] = 1
    return fout, iout, g_f, g_i


def _assemble(col_place: list[tuple[str, str, int]], fvals: list[np.ndarray],
              ivals: list[np.ndarray], n: int) -> DecodedChannel | None:
    """The decoded channel from the scan's value blocks ((n_float, rows) and (n_int, rows),
    in message order); None when an integer is out of its type's range or a stamp outside
    1970 .. 2262 (int64 nanoseconds) or its nanoseconds outside their second."""

    def column(blocks: list[np.ndarray], j: int) -> np.ndarray:
        return blocks[0][j] if len(blocks) == 1 else np.concatenate([b[j] for b in blocks])

    cols: dict[str, np.ndarray] = {}
    sec = nsec = np.zeros(0, np.int64)
    for col, kind, j in col_place:
        if col == "__sec":
            sec = column(ivals, j)
        elif col == "__nsec":
            nsec = column(ivals, j)
        elif kind in ("float32", "float64"):
            cols[col] = column(fvals, j)
        elif kind == "bool":
            cols[col] = column(ivals, j).astype(bool)
        else:
            dt: Any = np.dtype(PRIMITIVES[kind][0])
            info = np.iinfo(dt)
            v = column(ivals, j)
            if v.size and (v.min() < info.min or v.max() > info.max):
                return None
            cols[col] = v.astype(dt)
    if (sec.min() < 0 or sec.max() > 9_223_372_035 or nsec.min() < 0
            or nsec.max() >= 1_000_000_000):
        return None
    stamp = sec * 1_000_000_000 + nsec
    if stamp.min() < 0 or (sec.max() == 9_223_372_035 and stamp.max() < 0):
        return None
    return DecodedChannel(stamp, cols, [], "", {}, np.arange(n))


def decode_fixed_layout(mtype: MessageType, pay: ChannelPayloads) -> DecodedChannel | None:
    """Decode a channel whose payloads share the first one's layout; None if they do not
    (or a value is one the generic path must judge, see the module docstring)."""
    n = len(pay)
    if n == 0 or not FAST_PATH:
        return None
    s0, l0 = int(pay.starts[0]), int(pay.lengths[0])
    lay = _layout(mtype, bytes(pay.data[s0:s0 + l0]))
    if lay is None:
        return None
    fail = np.zeros(1, np.uint8)
    fout, iout, _, _ = _scan_records(_Tables([lay]), np.asarray(pay.data),
                                     np.ascontiguousarray(pay.starts, np.int64),
                                     np.ascontiguousarray(pay.lengths, np.int64),
                                     np.zeros(1, np.int64), np.array([n], np.int64), fail)
    if fail[0]:
        return None
    return _assemble(lay.col_place, [fout.reshape(lay.n_float, n)],
                     [iout.reshape(lay.n_int, n)], n)


# --------------------------------------------------------------------------- chunk decoder

class ChunkDecoder:
    """Decodes JSON channels straight from the decompressed chunks, one scan per chunk.

    ``scan_mcap``'s ``direct`` hook. A channel is claimed at its first message when
    ``type_of(scan, channel_id)`` gives its message type and that first payload gives a
    layout; its later records are decoded chunk by chunk into value blocks (no payload is
    copied). A channel one of whose payloads does not fit is *demoted*: its blocks are
    dropped and :attr:`demoted` lists it, for the caller to read it again the generic way.
    """

    def __init__(self, type_of: Callable[[Any, int], MessageType | None]) -> None:
        self.type_of = type_of
        self.state: dict[int, int] = {}  # channel -> template index, or GATHER / DROP - 1
        self.layouts: list[_Layout] = []
        self.channel_of: list[int] = []  # template index -> channel
        self.blocks: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
        self.tables: _Tables | None = None
        self.demoted: set[int] = set()

    def claim(self, scan: Any, cid: int, buf: np.ndarray, start: int, length: int) -> int:
        """GATHER, TAKE or DROP for a channel's records (decided at its first message)."""
        t = self.state.get(cid)
        if t is None:
            mtype = self.type_of(scan, cid)
            lay = None if mtype is None else _layout(mtype, bytes(buf[start:start + length]))
            if lay is None:
                self.state[cid] = t = GATHER - 1
            else:
                self.state[cid] = t = len(self.layouts)
                self.layouts.append(lay)
                self.channel_of.append(cid)
                self.blocks[cid] = []
                self.tables = None
        if t >= 0:
            return TAKE
        return GATHER if t == GATHER - 1 else DROP

    def _demote(self, cid: int) -> None:
        self.state[cid] = DROP - 1
        self.blocks.pop(cid, None)
        self.demoted.add(cid)

    def decode(self, buf: np.ndarray, starts: np.ndarray, lengths: np.ndarray,
               groups: list[tuple[int, np.ndarray]]) -> None:
        """Decode the records ``groups`` (channel, record indices into ``starts``/``lengths``
        in file order) of one buffer, each channel's values one block."""
        if self.tables is None:
            self.tables = _Tables(self.layouts)
        g_t = np.array([self.state[cid] for cid, _ in groups], np.int64)
        g_n = np.array([sel.size for _, sel in groups], np.int64)
        sel = np.concatenate([s for _, s in groups]) if len(groups) > 1 else groups[0][1]
        fail = np.zeros(len(self.layouts), np.uint8)
        fout, iout, g_f, g_i = _scan_records(self.tables, buf, starts[sel], lengths[sel], g_t,
                                             g_n, fail)
        for g, (cid, _) in enumerate(groups):
            lay = self.layouts[g_t[g]]
            if fail[g_t[g]]:
                self._demote(cid)
                continue
            n = int(g_n[g])
            self.blocks[cid].append((fout[g_f[g]:g_f[g + 1]].reshape(lay.n_float, n),
                                     iout[g_i[g]:g_i[g + 1]].reshape(lay.n_int, n)))

    def results(self) -> dict[int, tuple[DecodedChannel, int]]:
        """``{channel: (decoded, messages)}`` of the channels decoded here; a channel whose
        values the generic path must judge (an integer or stamp out of range) is demoted."""
        out: dict[int, tuple[DecodedChannel, int]] = {}
        for cid in list(self.blocks):
            blocks = self.blocks.pop(cid)
            lay = self.layouts[self.state[cid]]
            n = sum(b[0].shape[1] for b in blocks)
            res = _assemble(lay.col_place, [b[0] for b in blocks], [b[1] for b in blocks], n)
            if res is None:
                self._demote(cid)
            else:
                out[cid] = (res, n)
        return out
