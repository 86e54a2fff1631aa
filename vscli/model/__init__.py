"""Sampled-data model of 3D point features under a zero-order-hold camera twist (eqs. (1)-(12), (23))."""

from __future__ import annotations

from vscli.model.sampled_data import (
    P_matrix,
    apply_interaction,
    check_points,
    check_twist,
    dp3_domega,
    exp_neg_skew,
    interaction_matrix,
    interaction_pinv_apply,
    p3,
    skew,
    skew_bar,
    step,
    step_euler,
    step_jacobian_twist,
)

__all__ = [
    "P_matrix",
    "apply_interaction",
    "check_points",
    "check_twist",
    "dp3_domega",
    "exp_neg_skew",
    "interaction_matrix",
    "interaction_pinv_apply",
    "p3",
    "skew",
    "skew_bar",
    "step",
    "step_euler",
    "step_jacobian_twist",
]
