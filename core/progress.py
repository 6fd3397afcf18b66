"""Progress reporting without printing from the library.

Library functions that take long accept ``progress: ProgressCallback | None``: a callable
``progress(done, total)`` called with counts in the function's own unit (messages, samples,
segments). The CLI passes :func:`terminal_progress`, which draws a tqdm bar on a terminal and
is silent when stderr is not one (CI, pipes, batch workers).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager

__all__ = ["ProgressCallback", "terminal_progress", "null_progress"]

ProgressCallback = Callable[[int, int], None]


def null_progress(done: int, total: int) -> None:  # noqa: ARG001 - a no-op callback
    """Accept progress reports and do nothing."""


@contextmanager
def terminal_progress(desc: str, unit: str = "it") -> Iterator[ProgressCallback]:
    """A progress callback drawing a bar on stderr, only when stderr is a terminal."""
    if not sys.stderr.isatty():
        yield null_progress
        return
    from tqdm import tqdm

    bar = tqdm(desc=desc, unit=unit, leave=False, dynamic_ncols=True, file=sys.stderr)
    try:
        def update(done: int, total: int) -> None:
            if bar.total != total:
                bar.total = total
            bar.n = done
            bar.refresh()

        yield update
    finally:
        bar.close()
