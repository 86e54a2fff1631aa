"""Error classes of vscli: one base, one subclass per domain.

The CLI maps every :class:`VscliError` to a one-line message on stderr and exit code 1.
Messages name the file, the field and what was expected, e.g.
``config.yaml: controller.t_f: expected a number > 0, got -1``.
"""

from __future__ import annotations

__all__ = [
    "BatchError",
    "ConfigError",
    "EstimationError",
    "RecordingError",
    "ReportError",
    "RobotError",
    "SimulationError",
    "TargetError",
    "TrackingError",
    "VscliError",
]


class VscliError(Exception):
    """Base of every error caused by the user's input (exit code 1)."""


class ConfigError(VscliError):
    """A configuration file or a ``--set`` override is invalid."""


class RecordingError(VscliError):
    """A sequence (TUM folder, bag, MCAP file) cannot be read or written."""


class TargetError(VscliError):
    """A target description (``target.yaml``, its image, template or features) is invalid."""


class TrackingError(VscliError):
    """The tracker cannot start (e.g. initialisation found too few inliers)."""


class EstimationError(VscliError):
    """The estimator's input or covariances are invalid."""


class RobotError(VscliError):
    """A robot model (URDF, hand-eye transform, limits) is invalid."""


class SimulationError(VscliError):
    """A simulation task is infeasible or ill-posed."""


class ReportError(VscliError):
    """A report cannot be made from the given run folders."""


class BatchError(VscliError):
    """A sweep definition is invalid."""
