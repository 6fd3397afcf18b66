"""Compiled JSON number parsing for the fixed-layout fast path: exact, branch-light, no objects.

- Digits are read eight at a time (SWAR: one 64-bit word tested for eight ASCII digits and
  converted with three multiplies), the rest one by one.
- A decimal ``w * 10^q`` with ``w`` of at most 19 digits is converted to the nearest double
  (ties to even) with the Eisel-Lemire algorithm: ``w`` normalised, multiplied by a 128-bit
  truncated power of five, the top 54 bits rounded. With 128-bit powers no fallback is needed
  for 64-bit doubles (Mushtak and Lemire, "Fast number parsing without fallback", Software:
  Practice and Experience, 2023); this is the algorithm of fast_float, Rust's and Go's standard
  libraries. Subnormal results, more than 19 significant digits and exponents beyond the
  table are left to the caller's slow path (a full parser).

The result is bit-identical to ``float(text)`` (``tests/test_flightlog_jsonfast.py`` checks
it against Python on random and hand-picked hard cases).
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir  # type: ignore[import-untyped]
from numba import njit, types
from numba.extending import intrinsic

__all__ = ["eisel_lemire", "parse_number", "pow5_table"]

#: decimal exponents of the power-of-five table
Q_MIN, Q_MAX = -342, 308


def pow5_table() -> np.ndarray:
    """(Q_MAX - Q_MIN + 1, 2) uint64: 5^q normalised to 128 bits (high word's top bit set),
    truncated for q >= 0; for q < 0 ``2^b // 5^-q + 1`` truncated to 128 bits."""
    out = np.zeros((Q_MAX - Q_MIN + 1, 2), np.uint64)
    for q in range(Q_MIN, Q_MAX + 1):
        if q < 0:
            p5 = 5 ** -q
            z = p5.bit_length()
            c = 2 ** (z + 127 if q >= -27 else 2 * z + 128) // p5 + 1
            while c >= 1 << 128:
                c //= 2
        else:
            c = 5 ** q
            while c < 1 << 127:
                c *= 2
            while c >= 1 << 128:
                c //= 2
        out[q - Q_MIN, 0] = c >> 64
        out[q - Q_MIN, 1] = c & 0xFFFF_FFFF_FFFF_FFFF
    return out


_POW5 = pow5_table()


@intrinsic
def _mul128(typingctx, a, b):  # pragma: no cover - compiled
    """``(high, low)`` 64-bit words of the 128-bit product of two uint64."""
    sig = types.UniTuple(types.uint64, 2)(types.uint64, types.uint64)

    def codegen(context, builder, signature, args):
        i128 = ir.IntType(128)
        prod = builder.mul(builder.zext(args[0], i128), builder.zext(args[1], i128))
        lo = builder.trunc(prod, ir.IntType(64))
        hi = builder.trunc(builder.lshr(prod, ir.Constant(i128, 64)), ir.IntType(64))
        return context.make_tuple(builder, signature.return_type, [hi, lo])

    return sig, codegen


@intrinsic
def _clz(typingctx, a):  # pragma: no cover - compiled
    """Leading zero bits of a nonzero uint64."""
    sig = types.uint64(types.uint64)

    def codegen(context, builder, signature, args):
        return builder.ctlz(args[0], ir.Constant(ir.IntType(1), 1))

    return sig, codegen


@intrinsic
def _as_double(typingctx, a):  # pragma: no cover - compiled
    """The double whose IEEE-754 bits are the uint64 ``a``."""
    sig = types.float64(types.uint64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return sig, codegen


_U = np.uint64
_M52 = _U(1 << 52)
_M53 = _U(1 << 53)


@njit(cache=True, nogil=True)
def eisel_lemire(w, q):  # pragma: no cover - compiled
    """``(ok, w * 10^q)`` nearest double, ties to even; ok False for a subnormal or
    infinite result or ``q`` outside the table (the caller's slow path decides)."""
    if w == _U(0):
        return True, 0.0
    if q < Q_MIN or q > Q_MAX:
        return False, 0.0
    lz = _clz(w)
    w = w << lz
    hi, lo = _mul128(w, _POW5[q - Q_MIN, 0])
    if (hi & _U(0x1FF)) == _U(0x1FF):  # the low bits may carry: the next 64 bits of 5^q
        hi2, _ = _mul128(w, _POW5[q - Q_MIN, 1])
        lo = lo + hi2
        if hi2 > lo:
            hi = hi + _U(1)
    upper = hi >> _U(63)
    shift = upper + _U(9)
    mant = hi >> shift
    power2 = np.int64(((217706 * q) >> 16) + 63) + np.int64(upper) - np.int64(lz) + 1023
    if power2 <= 0:
        return False, 0.0  # subnormal
    if lo <= _U(1) and -4 <= q <= 23 and (mant & _U(3)) == _U(1) and (mant << shift) == hi:
        mant = mant & ~_U(1)  # exactly halfway: round to even
    mant = (mant + (mant & _U(1))) >> _U(1)
    if mant >= _M53:
        mant = _M52
        power2 += 1
    mant = mant & ~_M52
    if power2 >= 0x7FF:
        return False, 0.0  # overflows to inf
    return True, _as_double(mant | (_U(power2) << _U(52)))


_C30 = _U(0x3030303030303030)
_CF0 = _U(0xF0F0F0F0F0F0F0F0)
_C06 = _U(0x0606060606060606)
_C33 = _U(0x3333333333333333)
_MASK = _U(0x000000FF000000FF)
_MUL1 = _U(100 + (1000000 << 32))
_MUL2 = _U(1 + (10000 << 32))
_E8 = _U(100000000)
_TEN = _U(10)


@intrinsic
def _load8(typingctx, data, p):  # pragma: no cover - compiled
    """Bytes ``p .. p+7`` of a uint8 array as one unaligned little-endian uint64 load (the
    caller keeps ``p + 8 <= data.size``)."""
    sig = types.uint64(data, types.intp)

    def codegen(context, builder, signature, args):
        arr = context.make_array(signature.args[0])(context, builder, args[0])
        ptr = builder.gep(arr.data, [args[1]])
        ptr = builder.bitcast(ptr, ir.IntType(64).as_pointer())
        return builder.load(ptr, align=1)

    return sig, codegen


@intrinsic
def _ctz(typingctx, a):  # pragma: no cover - compiled
    """Trailing zero bits of a nonzero uint64."""
    sig = types.uint64(types.uint64)

    def codegen(context, builder, signature, args):
        return builder.cttz(args[0], ir.Constant(ir.IntType(1), 1))

    return sig, codegen


#: 10^0 .. 10^8 as uint64
_POW10_U = np.array([10 ** i for i in range(9)], np.uint64)


@njit(cache=True, nogil=True, inline="always")
def _eight(v):  # pragma: no cover - compiled
    """The eight digit values (0..9, ASCII '0' already subtracted; the first digit in the low
    byte) of ``v`` as an integer."""
    v = (v * _TEN) + (v >> _U(8))
    return (((v & _MASK) * _MUL1) + (((v >> _U(16)) & _MASK) * _MUL2)) >> _U(32)


@njit(cache=True, nogil=True, inline="always")
def _digits(data, p, end, mant, nd):  # pragma: no cover - compiled
    """A run of digits at ``p`` (not past ``end``) appended to ``mant`` (uint64, wraps past
    19 digits: the caller checks ``nd``); returns ``(p, mant, nd)``.

    Eight bytes at a time: a word whose bytes are all digits is converted whole; otherwise
    its ``k`` leading digits (the bytes before the first non-digit) are shifted to the top
    and converted the same way, so a number's tail costs no loop. Bytes past ``end`` may be
    loaded (inside the buffer) but never count.
    """
    while p + 8 <= data.size:
        v = _load8(data, p)
        y = ((v & _CF0) | (((v + _C06) & _CF0) >> _U(4))) ^ _C33  # zero bytes: digits
        k = np.int64(8) if y == _U(0) else np.int64(_ctz(y) >> _U(3))
        if k > end - p:
            k = end - p
        if k == 8:
            mant = mant * _E8 + _eight(v - _C30)
            nd += 8
            p += 8
            continue
        if k > 0:
            # the k digits to the top bytes, zeros (leading) below: '0' taken off first (the
            # digits do not borrow, what is above them is shifted out)
            mant = mant * _POW10_U[k] + _eight((v - _C30) << _U(8 * (8 - k)))
            nd += k
            p += k
        return p, mant, nd
    while p < end and 48 <= data[p] <= 57:  # the buffer's last bytes
        mant = mant * _TEN + _U(data[p] - 48)
        nd += 1
        p += 1
    return p, mant, nd


@njit(cache=True, nogil=True)
def parse_number(data, p, end):  # pragma: no cover - compiled
    """A JSON number ``-?(0|[1-9][0-9]*)(.[0-9]+)?([eE][+-]?[0-9]+)?`` at ``p``.

    Returns ``(ok, p, neg, w, nd, q, is_float)``: the value is ``w * 10^q`` (uint64 ``w``
    holding ``nd`` digits after the leading zeros; exact only when ``nd <= 19``).
    """
    neg = p < end and data[p] == 45
    if neg:
        p += 1
    w = _U(0)
    nd = 0
    if p >= end:
        return False, p, neg, w, nd, 0, False
    c = data[p]
    if c == 48:
        p += 1
        if p < end and 48 <= data[p] <= 57:
            return False, p, neg, w, nd, 0, False  # a leading zero
    elif 49 <= c <= 57:
        p, w, nd = _digits(data, p, end, w, nd)
    else:
        return False, p, neg, w, nd, 0, False
    q = 0
    is_float = False
    if p < end and data[p] == 46:
        is_float = True
        p += 1
        f0 = p
        if nd == 0:
            while p < end and data[p] == 48:  # zeros before the first significant digit
                p += 1
        p, w, nd = _digits(data, p, end, w, nd)
        if p == f0:
            return False, p, neg, w, nd, 0, True
        q = f0 - p
    if p < end and (data[p] == 101 or data[p] == 69):
        is_float = True
        p += 1
        eneg = False
        if p < end and (data[p] == 43 or data[p] == 45):
            eneg = data[p] == 45
            p += 1
        e0 = p
        e = 0
        while p < end and 48 <= data[p] <= 57:
            if e < 100000:
                e = e * 10 + (data[p] - 48)
            p += 1
        if p == e0:
            return False, p, neg, w, nd, 0, True
        q += -e if eneg else e
    return True, p, neg, w, nd, q, is_float
