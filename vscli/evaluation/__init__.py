"""Evaluation: metrics computed from the tables the other commands write.

The names are imported on first use, so that the verdicts' and quantiles' modules alone (which
``vscli simulate`` and ``vscli estimate`` use) do not import pandas (docs/performance.md, Round 6).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from vscli._lazy import lazy_attributes

if TYPE_CHECKING:  # the real names for type checkers; at run time they load on first use
    from vscli.evaluation.ekf_ratio import EkfRatio, ekf_ratio_per_seed
    from vscli.evaluation.stats import stats_block

__all__ = ["EkfRatio", "ekf_ratio_per_seed", "stats_block"]

_HOME = {"EkfRatio": "ekf_ratio", "ekf_ratio_per_seed": "ekf_ratio", "stats_block": "stats"}

__getattr__, __dir__ = lazy_attributes(__name__, _HOME, __all__)
