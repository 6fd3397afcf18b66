"""A fixed-layout fast path for the profile's JSON: one compiled scan per channel.

A recorder writes every message of a channel from one template (this project's writer, the
TAQS peer recorder, most ROS bridges): the same keys in the same order, only the numbers
change. The first payload is parsed in Python into that template -- the literal text between
the scalar values and the field path of each value -- and a numba kernel then walks every
payload of the channel, checks each literal byte for byte and parses the values in place.

Numbers are parsed exactly. A decimal mantissa of at most 2^53 with a power of ten within
10^+-22 takes Clinger's fast path (both are exact doubles: one correctly rounded multiply or
divide, in the kernel); the other floats (17-digit round-trip reprs, large exponents) are
copied out and converted in one pyarrow cast (C++ fast_float, correctly rounded). The result
is bit-identical to ``json.loads``.

Anything irregular returns ``None`` and the caller uses the generic path
(:mod:`flightlog.jsoncodec`), which decides what the value means: a layout that differs
from the first message (a changed string, a missing key, whitespace, arrays of another
length), ``null``, ``NaN``, a float where an integer belongs, an integer of more than 18
digits, a float that overflows to inf, a stamp outside 1970..2262 or a nanosecond field out
of range, a wanted string field, an integer out of its type's range.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from taqs.flightlog._cdr import DecodedChannel
from taqs.flightlog._mcap_scan import ChannelPayloads
from taqs.flightlog._msgdef import PRIMITIVES, MessageType

__all__ = ["decode_fixed_layout"]

Steps = tuple[tuple[str, int | None], ...]

# slot kinds: a number not read, a float, an integer, a bool not read, a bool
_SKIP_NUM, _FLOAT, _INT, _SKIP_BOOL, _BOOL = range(5)

#: switch for benchmarks (the generic path measured in the same run); not a user option
FAST_PATH = True

#: 10^0 .. 10^22, each an exact double
_POW10 = np.array([float(10**i) for i in range(23)])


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
        elif c in b"-0123456789":
            end = self.pos
            while end < self.n and self.doc[end] in b"+-.eE0123456789":
                end += 1
            self._slot(path, "number", end)
        else:
            raise _Irregular  # null, NaN, whitespace: the generic path

    def _slot(self, path: Steps, kind: str, end: int) -> None:
        self.lits.append(self.doc[self.lit_start:self.pos])
        self.slots.append((path, kind))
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


def _template(doc: bytes) -> tuple[list[bytes], list[tuple[Steps, str]]]:
    """Literal segments (one more than the slots) and each slot's (path, token kind)."""
    parser = _TemplateParser(doc)
    try:
        parser.value(())
    except (ValueError, IndexError):
        raise _Irregular from None
    if parser.pos != parser.n:
        raise _Irregular
    parser.lits.append(doc[parser.lit_start:])
    return parser.lits, parser.slots


@njit(cache=True, nogil=True)
def _match(data, p, end, lit, a, b):  # pragma: no cover - compiled
    """Whether ``data[p:]`` starts with the literal ``lit[a:b]`` (within ``end``)."""
    if p + (b - a) > end:
        return False
    for j in range(b - a):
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
def _digits(data, p, end, mant, nd, frac, counts_frac):  # pragma: no cover - compiled
    """Accumulate a run of digits into the mantissa (its first 18 significant digits);
    returns ``(p, mant, nd, frac)``; ``frac`` counts the kept fraction digits."""
    while p < end and 48 <= data[p] <= 57:
        if mant != 0 or data[p] != 48:
            nd += 1
        if nd <= 18:
            mant = mant * 10 + (data[p] - 48)
            if counts_frac:
                frac += 1
        p += 1
    return p, mant, nd, frac


@njit(cache=True, nogil=True)
def _number(data, p, end):  # pragma: no cover - compiled
    """A JSON number ``-?(0|[1-9][0-9]*)(.[0-9]+)?([eE][+-]?[0-9]+)?`` at ``p``.

    Returns ``(ok, p, neg, mant, nd, e10, is_float)``: the value is ``mant * 10^e10``
    (``nd`` significant digits, ``mant`` holding the first 18 of them)."""
    neg = p < end and data[p] == 45
    if neg:
        p += 1
    d0 = p
    p, mant, nd, frac = _digits(data, p, end, 0, 0, 0, False)
    if p == d0 or (p - d0 > 1 and data[d0] == 48):
        return False, p, neg, mant, nd, 0, False
    is_float = False
    if p < end and data[p] == 46:
        is_float = True
        f0 = p + 1
        p, mant, nd, frac = _digits(data, f0, end, mant, nd, 0, True)
        if p == f0:
            return False, p, neg, mant, nd, 0, True
    exp = 0
    if p < end and (data[p] == 101 or data[p] == 69):
        is_float = True
        p += 1
        eneg = False
        if p < end and (data[p] == 43 or data[p] == 45):
            eneg = data[p] == 45
            p += 1
        e0 = p
        while p < end and 48 <= data[p] <= 57:
            if exp < 100000:
                exp = exp * 10 + (data[p] - 48)
            p += 1
        if p == e0:
            return False, p, neg, mant, nd, 0, True
        if eneg:
            exp = -exp
    return True, p, neg, mant, nd, exp - frac, is_float


@njit(cache=True, nogil=True)
def _two_prod(a, b):  # pragma: no cover - compiled
    """``(p, e)`` with ``p + e == a * b`` exactly (Dekker's product, Veltkamp splitting)."""
    p = a * b
    c = 134217729.0 * a  # 2^27 + 1
    ah = c - (c - a)
    al = a - ah
    c = 134217729.0 * b
    bh = c - (c - b)
    bl = b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


@njit(cache=True, nogil=True)
def _exact_float(mant, nd, e10):  # pragma: no cover - compiled
    """``(ok, mant * 10^e10)`` correctly rounded, or ok False (the slow path decides).

    Clinger's fast path when ``mant <= 2^53`` and ``|e10| <= 22`` (both exact doubles: one
    correctly rounded operation). A 17- or 18-digit mantissa above 2^53 with ``-22 <= e10 <=
    0`` (the round-trip reprs of most doubles): ``v = fl(mant / 10^k)`` corrected by the
    exact remainder ``mant - v 10^k`` (Dekker's exact product; ``mant = hi + lo`` split into
    two exact doubles), then *proved* nearest: the remainder must be below half the gap to
    the neighbouring double on its side, with a margin of 2^-20 of it for the rounding of
    the remainder itself; a value that close to a midpoint goes to the slow path.
    """
    if nd > 18:
        return False, 0.0
    if mant <= 9007199254740992 and -22 <= e10 <= 22:
        v = float(mant)
        if e10 < 0:
            v = v / _POW10[-e10]
        elif e10 > 0:
            v = v * _POW10[e10]
        return True, v
    if e10 == 0:
        return True, float(mant)  # one conversion, correctly rounded
    if e10 < -22 or e10 > 0:
        return False, 0.0
    P = _POW10[-e10]
    hi = float(mant)
    lo = float(mant - np.int64(hi))  # |lo| <= 2^10: exact
    v = hi / P
    for _ in range(2):  # the corrected quotient, then its proof
        p, e = _two_prod(v, P)
        r = (((hi - p) - e) + lo) / P  # hi - p exact (Sterbenz)
        m, ex = math.frexp(v)
        ulp = math.ldexp(1.0, ex - 53)
        gap = ulp if r >= 0.0 or m != 0.5 else 0.5 * ulp
        if abs(r) < 0.5 * gap * (1.0 - 2.0**-20):
            return True, v
        v = v + r
    return False, 0.0


@njit(cache=True, nogil=True)
def _scan(data, starts, lengths, lit, lit_off, kinds, out_col, n_float, n_int,
          fvals, ivals, slow, sbuf):  # pragma: no cover - compiled; tested through decode
    """Walk every payload against the template; returns the number of slow floats, or -1
    when a payload does not fit (the caller then uses the generic path).

    ``fvals`` (n, n_float) and ``ivals`` (n, n_int) receive the wanted values (bools as 0/1
    in ``ivals``); ``slow`` (cap, 4) rows ``(message, column, token start, token end)`` of
    the floats left to a full parser (their text copied into ``sbuf``, back to back: row
    ``i`` ends at ``slow[i, 3]``). ``kinds``/``out_col`` per slot. The helpers are small
    compiled functions LLVM inlines (measured: no slower than the one-function scan).
    """
    n_slots = kinds.size
    n_slow = 0
    q = 0
    for m in range(starts.size):
        p = starts[m]
        end = p + lengths[m]
        for s in range(n_slots + 1):
            a, b = lit_off[s], lit_off[s + 1]
            if not _match(data, p, end, lit, a, b):
                return -1
            p += b - a
            if s == n_slots:
                break
            k = kinds[s]
            if k == _SKIP_BOOL or k == _BOOL:
                v, p = _bool(data, p, end)
                if v < 0:
                    return -1
                if k == _BOOL:
                    ivals[m, out_col[s]] = v
                continue
            t0 = p
            ok, p, neg, mant, nd, e10, is_float = _number(data, p, end)
            if not ok:
                return -1
            if k == _SKIP_NUM:
                continue
            if k == _INT:  # an integer field: plain digits, at most 18 of them
                if is_float or nd > 18:
                    return -1
                ivals[m, out_col[s]] = -mant if neg else mant
                continue
            ok, v = _exact_float(mant, nd, e10)
            if ok:
                fvals[m, out_col[s]] = -v if neg else v
                continue
            if n_slow >= slow.shape[0] or q + (p - t0) > sbuf.size:
                return -2  # the caller retries with room for every float
            slow[n_slow, 0] = m
            slow[n_slow, 1] = out_col[s]
            sbuf[q:q + p - t0] = data[t0:p]
            q += p - t0
            slow[n_slow, 3] = q
            n_slow += 1
        if p != end:
            return -1
    return n_slow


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


def _paths(mtype: MessageType) -> list[tuple[str, Steps, str]]:
    from taqs.flightlog._jsoncodec import _steps

    out: list[tuple[str, Steps, str]] = [
        ("__sec", (("header", None), ("stamp", None), ("sec", None)), "int64"),
        ("__nsec", (("header", None), ("stamp", None), ("nanosec", None)), "int64")]
    out += [(c, tuple(_steps(p)), mtype.leaves[p].type) for c, p in mtype.columns]
    return out


def _slot_plan(mtype: MessageType, slots: list[tuple[Steps, str]]):
    """What the scan does with each template slot: ``(kinds, out_col, col_place, n_float,
    n_int)`` (``col_place`` (column, kind, index in fvals/ivals) per wanted column), or None
    when a wanted field is missing, read twice, or of a kind only the generic path reads."""
    where = {path: i for i, (path, _) in enumerate(slots)}
    kinds = np.full(len(slots), _SKIP_NUM, np.int64)
    for i, (_, tok) in enumerate(slots):
        if tok == "bool":
            kinds[i] = _SKIP_BOOL
    out_col = np.full(len(slots), -1, np.int64)
    n_float = n_int = 0
    col_place: list[tuple[str, str, int]] = []
    for col, steps, kind in _paths(mtype):
        i = where.get(steps, -1)
        if i < 0 or out_col[i] >= 0:
            return None  # missing (or read twice): the generic path reports it
        tok = slots[i][1]
        if kind in ("float32", "float64") and tok == "number":
            kinds[i], out_col[i] = _FLOAT, n_float
            col_place.append((col, kind, n_float))
            n_float += 1
        elif kind == "bool" and tok == "bool":
            kinds[i], out_col[i] = _BOOL, n_int
            col_place.append((col, kind, n_int))
            n_int += 1
        elif (kind in PRIMITIVES and kind not in ("string", "wstring", "bool", "float32",
                                                  "float64") and tok == "number"):
            kinds[i], out_col[i] = _INT, n_int
            col_place.append((col, kind, n_int))
            n_int += 1
        else:
            return None  # strings, or a token of the wrong kind: the generic path
    return kinds, out_col, col_place, n_float, n_int


def _run_scan(pay: ChannelPayloads, lits: list[bytes], kinds: np.ndarray,
              out_col: np.ndarray, n_float: int, n_int: int):
    """``(fvals, ivals)`` of every payload, the slow floats converted; None if irregular."""
    n = len(pay)
    lit_bytes = b"".join(lits)
    lit = np.frombuffer(lit_bytes, np.uint8) if lit_bytes else np.zeros(0, np.uint8)
    lit_off = np.zeros(len(lits) + 1, np.int64)
    lit_off[1:] = np.cumsum([len(x) for x in lits])
    fvals = np.empty((n, n_float))
    ivals = np.zeros((n, n_int), np.int64)
    data = np.asarray(pay.data)
    starts = np.ascontiguousarray(pay.starts, np.int64)
    lengths = np.ascontiguousarray(pay.lengths, np.int64)
    slow = np.empty((max(64, n * n_float), 4), np.int64)
    sbuf = np.empty(max(1024, int(lengths.sum()) // 2), np.uint8)
    n_slow = _scan(data, starts, lengths, lit, lit_off, kinds, out_col, n_float, n_int,
                   fvals, ivals, slow, sbuf)
    if n_slow == -2:
        sbuf = np.empty(int(lengths.sum()), np.uint8)
        n_slow = _scan(data, starts, lengths, lit, lit_off, kinds, out_col, n_float, n_int,
                       fvals, ivals, slow, sbuf)
    if n_slow < 0:
        return None
    if n_slow:
        v = _parse_floats(sbuf, slow[:n_slow, 3])
        if v is None or not np.isfinite(v).all():
            return None  # 1e999 and the like: the generic path decides
        fvals[slow[:n_slow, 0], slow[:n_slow, 1]] = v
    return fvals, ivals


def _assemble(col_place: list[tuple[str, str, int]], fvals: np.ndarray, ivals: np.ndarray,
              n: int) -> DecodedChannel | None:
    """The decoded channel from the scan's arrays; None when an integer is out of its
    type's range or a stamp outside 1970 .. 2262 (int64 nanoseconds) or its nanoseconds
    outside their second."""
    cols: dict[str, np.ndarray] = {}
    sec = nsec = np.zeros(0, np.int64)
    for col, kind, j in col_place:
        if col == "__sec":
            sec = ivals[:, j]
        elif col == "__nsec":
            nsec = ivals[:, j]
        elif kind in ("float32", "float64"):
            cols[col] = fvals[:, j].copy()
        elif kind == "bool":
            cols[col] = ivals[:, j].astype(bool)
        else:
            dt: Any = np.dtype(PRIMITIVES[kind][0])
            info = np.iinfo(dt)
            v = ivals[:, j]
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
    try:
        lits, slots = _template(bytes(pay.data[s0:s0 + l0]))
    except _Irregular:
        return None
    plan = _slot_plan(mtype, slots)
    if plan is None:
        return None
    kinds, out_col, col_place, n_float, n_int = plan
    vals = _run_scan(pay, lits, kinds, out_col, n_float, n_int)
    if vals is None:
        return None
    return _assemble(col_place, vals[0], vals[1], n)
