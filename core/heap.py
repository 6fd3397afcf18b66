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

__all__ = ["bound_heap", "release_free_memory"]

_M_MMAP_THRESHOLD = -3
_THRESHOLD_BYTES = 1 << 17  # glibc's default initial threshold, 128 KiB, held fixed


def _libc() -> ctypes.CDLL | None:
    try:
        lib = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:
        return None
    return lib if hasattr(lib, "mallopt") and hasattr(lib, "malloc_trim") else None


def bound_heap() -> bool:
    """Fix glibc's mmap threshold at 128 KiB; True when it was set."""
    lib = _libc()
    return bool(lib is not None and lib.mallopt(_M_MMAP_THRESHOLD, _THRESHOLD_BYTES))


def release_free_memory() -> bool:
    """``malloc_trim(0)``: return the heap's free pages to the system; True if any were."""
    lib = _libc()
    return bool(lib is not None and lib.malloc_trim(0))
