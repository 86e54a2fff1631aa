"""``vscli demo``: the whole pipeline on built-in synthetic data."""

from __future__ import annotations

from pathlib import Path

from vscli.cli.common import OutOption, fail


def demo(out: OutOption = Path("reports/demo")) -> None:
    """Synthesise a sequence, track it, estimate the velocity, close the loop, write the report."""
    raise fail("demo is not available yet")
