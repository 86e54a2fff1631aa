"""Worker threads for file work that releases the interpreter's lock (OpenCV's image decoders and
encoders, file reads): the cores a process may use, and a source read ahead in order (its reads
on the caller's thread where the reader is bound to it, its decoding on the workers)."""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from concurrent.futures import Future, ThreadPoolExecutor


def usable_cores() -> int:
    """The cores this process may run on (its affinity mask, else the machine's count)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


class Prefetch:
    """Items ``source(k)`` of ``0 <= k < n`` asked for in increasing ``k``, fetched ahead by a thread
    pool: asking for ``k`` starts every item up to ``k + ahead`` not yet started and waits for ``k``
    (an item skipped over is dropped; one never started is fetched on the caller's thread). An
    error of ``source(k)`` is raised when ``k`` is asked for.

    With ``read``, an item is ``source(k, read(k))``: ``read(k)`` runs on the caller's thread as the
    item is started (a reader bound to its thread, as an open SQLite file is), ``source`` on the
    pool; an error of ``read(k)`` is kept and raised when ``k`` is asked for, too."""

    def __init__(
        self,
        source: Callable[..., Any],
        n: int,
        pool: ThreadPoolExecutor,
        ahead: int = 8,
        read: Callable[[int], Any] | None = None,
    ) -> None:
        self.source, self.n, self.pool, self.ahead, self.read = source, n, pool, ahead, read
        self.futures: dict[int, Future[Any]] = {}
        self.next = 0

    def __call__(self, k: int) -> Any:
        while self.next < min(self.n, k + self.ahead + 1):
            self.futures[self.next] = self._start(self.next)
            self.next += 1
        future = self.futures.pop(k, None)
        if future is not None:
            return future.result()
        return self.source(k) if self.read is None else self.source(k, self.read(k))

    def _start(self, k: int) -> Future[Any]:
        if self.read is None:
            return self.pool.submit(self.source, k)
        try:
            raw = self.read(k)
        except Exception as err:  # raised when k is asked for, after the items before it
            from concurrent.futures import Future

            failed: Future[Any] = Future()
            failed.set_exception(err)
            return failed
        return self.pool.submit(self.source, k, raw)

    def cancel(self) -> None:
        """Cancel the items started and not yet asked for (those running finish)."""
        for future in self.futures.values():
            future.cancel()
        self.futures.clear()
