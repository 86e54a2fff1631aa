"""Estimation: the sampled-data EKF of the object's relative velocity v_d (eqs. (19)-(23)).

:class:`VelocityEKF` is the filter the closed-loop simulation calls every vision period;
:func:`run_estimation` is ``vscli estimate`` as a library call. See ``docs/estimation.md``.
"""

from __future__ import annotations

from vscli.estimation.config import EstimateConfig, ResetConfig, SettlingConfig
from vscli.estimation.ekf import EkfStep, VelocityEKF, process_jacobian, process_model
from vscli.estimation.metrics import estimation_metrics
from vscli.estimation.run import read_tracking_table, run_estimation

__all__ = [
    "EkfStep",
    "EstimateConfig",
    "ResetConfig",
    "SettlingConfig",
    "VelocityEKF",
    "estimation_metrics",
    "process_jacobian",
    "process_model",
    "read_tracking_table",
    "run_estimation",
]
