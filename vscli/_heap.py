"""The cyclic garbage collector while a command imports and sets up, and during its hot loops.

A vscli command holds ~170,000 long-lived objects once NumPy, OpenCV, pandas, pinocchio,
pydantic and their modules are imported. CPython's collector walks all of them in every full
collection, and at its default thresholds it starts such collections while the imports and the
set-up allocate: `vscli simulate paper_exp2` spent 0.2 s of its process in the collector, most of
it in two full collections during start-up (docs/performance.md, round 6). Import-time objects
(modules, functions, classes) live until the process ends, so walking them finds nothing.

:func:`start_up` (the console entry point calls it first) makes the young generation's threshold
large, so the imports trigger few collections; :func:`settled_heap` then moves every object alive
when a command's work starts to the permanent generation (``gc.freeze``) and restores the
thresholds, so the work's collections walk only what the work allocates. Cycles are still
collected, only later; the results are not touched.
"""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["settled_heap", "start_up"]

_START_UP_THRESHOLD = 100_000  # allocations between young collections while importing (default 700)
_saved: tuple[int, int, int] | None = None


def start_up() -> None:
    """Few collections while the process imports and sets up (until :func:`settled_heap`)."""
    global _saved
    if _saved is None:
        _saved = gc.get_threshold()
        gc.set_threshold(_START_UP_THRESHOLD, _saved[1], _saved[2])


@contextmanager
def settled_heap() -> Iterator[None]:
    """Keep the objects alive now out of the collector's walks while the block runs, with the
    collector's usual thresholds (those before :func:`start_up`)."""
    global _saved
    if _saved is not None:
        gc.set_threshold(*_saved)
        _saved = None
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()
