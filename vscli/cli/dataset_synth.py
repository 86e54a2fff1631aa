"""``vscli dataset synth``."""

from __future__ import annotations

from pathlib import Path

from vscli.cli.common import ConfigArg, OutOption, SetOption, fail


def synth(config: ConfigArg = None, out: OutOption = Path("datasets/synth"), set_: SetOption = None) -> None:
    """Render a synthetic RGB-D sequence with ground truth (camera and object poses, homographies, v_d)."""
    raise fail("dataset synth is not available yet")
