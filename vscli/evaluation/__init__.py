"""Evaluation: metrics computed from the tables the other commands write."""

from vscli.evaluation.stats import stats_block

__all__ = ["stats_block"]
