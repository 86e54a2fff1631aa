"""Configs: YAML files validated on load, with ``--set a.b.c=value`` overrides.

Each domain defines its config as a :class:`ConfigModel` (pydantic, unknown keys refused, values
frozen) in its own package; :data:`KINDS` names them for ``vscli config dump KIND``. Errors are one
line naming the file, the key and what was expected.
"""

from __future__ import annotations

from vscli.config.base import ConfigModel, dump_defaults, load_config, parse_overrides, to_yaml
from vscli.config.kinds import KINDS, config_kind

__all__ = [
    "KINDS",
    "ConfigModel",
    "config_kind",
    "dump_defaults",
    "load_config",
    "parse_overrides",
    "to_yaml",
]
