"""The cyclic garbage collector paused over a block (the report's imports and each section).

matplotlib and pandas make ~100 000 long-lived objects on import and matplotlib allocates so many
containers while drawing that the collector ran hundreds of times per report, each pass walking
every young object and a full pass every object of both libraries: 5-9 % of the report's CPU
(docs/performance.md, round 4).
"""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Iterator

__all__ = ["collector_paused"]


@contextlib.contextmanager
def collector_paused(*, collect_young: bool) -> Iterator[None]:
    """Pause the collector over the block and restore the caller's state; with ``collect_young``
    run one generation-0 pass afterwards. Nothing is promoted while paused, so that pass finds all
    the block's garbage (a section's figures' reference cycles). A caller that turned the
    collector off keeps it off, uncollected."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()
            if collect_young:
                gc.collect(0)
