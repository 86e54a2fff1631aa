"""Evaluation: metrics computed from the tables the other commands write."""

from vscli.evaluation.ekf_ratio import EkfRatio, ekf_ratio_per_seed
from vscli.evaluation.stats import stats_block

__all__ = ["EkfRatio", "ekf_ratio_per_seed", "stats_block"]
