"""glibc's mmap threshold by input size (taqs.heap): small logs from the heap, long ones bounded."""

from __future__ import annotations

from taqs.heap import bound_heap, heap_threshold_for


def test_small_inputs_get_the_larger_threshold_long_or_unknown_keep_the_bound() -> None:
    assert heap_threshold_for(25_000_000) == 4 << 20        # a 10-minute 100 Hz flight
    assert heap_threshold_for(400_000_000) == 1 << 17       # an hour at 1 kHz
    assert heap_threshold_for(None) == 1 << 17              # a folder, or unknown
    assert heap_threshold_for(256 << 20) == 1 << 17         # the boundary is exclusive


def test_bound_heap_sets_the_threshold_on_glibc() -> None:
    import platform

    import pytest

    if platform.libc_ver()[0] != "glibc":
        pytest.skip("mallopt is glibc's; bound_heap is a no-op elsewhere")
    assert bound_heap(4 << 20) is True and bound_heap() is True  # mallopt accepted both
