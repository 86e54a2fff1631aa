"""Small helpers shared by the benchmarks that time whole processes."""

from __future__ import annotations

import os
import resource


def children_cpu() -> float:
    """User + system CPU (s) of the finished child processes (reaped when a pool shuts down)."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def load_average() -> str:
    """The 1, 5 and 15 minute load averages, as printed beside every timing."""
    return " ".join(f"{v:.2f}" for v in os.getloadavg())
