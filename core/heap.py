"""The C heap of a long run: large freed buffers go back to the operating system.

glibc's ``malloc`` raises its mmap threshold after a large buffer is freed (up to 32 MB), so
later buffers of that size come from the heap, and freed heap memory stays with the process
(fragmentation): reading an hour-long log left 220 MB of freed memory resident. A fixed
threshold (:func:`bound_heap`, once at start) keeps every large buffer in its own mapping,
returned on free; :func:`release_free_memory` hands back what the heap holds free. Both
are no-ops where the C library is not glibc.
"""

from __future__ import annotations

import ctypes
import ctypes.util

__all__ = ["bound_heap", "heap_threshold_for", "release_free_memory"]

_M_MMAP_THRESHOLD = -3
_THRESHOLD_BYTES = 1 << 17  # glibc's default initial threshold, 128 KiB, held fixed


def _libc() -> ctypes.CDLL | None:
    try:
        lib = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:
        return None
    return lib if hasattr(lib, "mallopt") and hasattr(lib, "malloc_trim") else None


#: inputs smaller than this in all get the :data:`_SMALL_THRESHOLD_BYTES` threshold
_SMALL_INPUTS_BYTES = 256 << 20
#: the arrays of a 10-minute 100 Hz flight (0.5-4 MB) then come from the heap, not each from
#: its own mapping: identify-params spent 1.5 s of system time (2.0 s -> 0.5 s) mapping,
#: faulting in and unmapping them, at the same peak RSS. Long logs keep the 128 KiB bound (an
#: hour at 1 kHz is 400 MB of MCAP: its peak RSS was measured with it, docs/estimation.md).
_SMALL_THRESHOLD_BYTES = 4 << 20


def heap_threshold_for(input_bytes: int | None) -> int:
    """The mmap threshold for work on ``input_bytes`` of logs (None: unknown, e.g. a folder):
    4 MiB below 256 MiB of input, else the 128 KiB that bounds long runs."""
    if input_bytes is not None and input_bytes < _SMALL_INPUTS_BYTES:
        return _SMALL_THRESHOLD_BYTES
    return _THRESHOLD_BYTES


def bound_heap(threshold_bytes: int = _THRESHOLD_BYTES) -> bool:
    """Fix glibc's mmap threshold (default 128 KiB); True when it was set."""
    lib = _libc()
    return bool(lib is not None and lib.mallopt(_M_MMAP_THRESHOLD, int(threshold_bytes)))


def release_free_memory() -> bool:
    """``malloc_trim(0)``: return the heap's free pages to the system; True if any were."""
    lib = _libc()
    return bool(lib is not None and lib.malloc_trim(0))
