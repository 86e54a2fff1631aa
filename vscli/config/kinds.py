"""Registry of config kinds for ``vscli config dump KIND``.

Each entry is ``"module:Class"`` so that dumping one kind imports only its domain.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from vscli.errors import ConfigError

if TYPE_CHECKING:
    from vscli.config.base import ConfigModel

__all__ = ["KINDS", "config_kind"]

KINDS: dict[str, str] = {
    "scene": "vscli.scene.config:SceneConfig",
    "track": "vscli.tracking.config:TrackConfig",
    "estimate": "vscli.estimation.config:EstimateConfig",
    "simulate": "vscli.simulation.config:SimulationConfig",
    "sweep": "vscli.batch.config:SweepConfig",
    "recording": "vscli.recordings.config:RecordingConfig",
}


def config_kind(kind: str) -> type[ConfigModel]:
    """The config model class of ``kind`` (one of :data:`KINDS`)."""
    if kind not in KINDS:
        raise ConfigError(f"config kind {kind!r}: expected one of {', '.join(KINDS)}")
    from vscli.config.base import ConfigModel

    module_name, _, class_name = KINDS[kind].partition(":")
    cls = getattr(importlib.import_module(module_name), class_name)
    assert issubclass(cls, ConfigModel)
    return cls
