"""Controller of the paper, eqs. (24)-(31): feed-forward, closed loop, landing function, gain law."""

from __future__ import annotations

from vscli.control.controller import ClassicController, ControlStep, ProposedController, lyapunov_change
from vscli.control.feedforward import feedforward, feedforward_residual
from vscli.control.gain import (
    ErrorTerms,
    GainParams,
    GainStep,
    VelocityLimits,
    cost_pi,
    dv_bound,
    error_terms,
    feasible_interval,
    saturate,
    select_gain,
)
from vscli.control.landing import landing, quintic_step

__all__ = [
    "ClassicController",
    "ControlStep",
    "ErrorTerms",
    "GainParams",
    "GainStep",
    "ProposedController",
    "VelocityLimits",
    "cost_pi",
    "dv_bound",
    "error_terms",
    "feasible_interval",
    "feedforward",
    "feedforward_residual",
    "landing",
    "lyapunov_change",
    "quintic_step",
    "saturate",
    "select_gain",
]
