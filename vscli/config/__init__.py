"""Configs: YAML files validated on load, with ``--set a.b.c=value`` overrides.

Each domain defines its config as a :class:`ConfigModel` (pydantic, unknown keys refused, values
frozen) in its own package; :data:`KINDS` names them for ``vscli config dump KIND``. Errors are one
line naming the file, the key and what was expected.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from vscli.config.base import ConfigModel, dump_defaults, load_config, parse_overrides, to_yaml
    from vscli.config.kinds import KINDS, config_kind

# The names load on first use (PEP 562): importing pydantic takes ~0.3 s, which `vscli report`,
# `vscli --help` and the CLI's own start-up do not need (docs/performance.md).
_HOMES = {
    "ConfigModel": "vscli.config.base",
    "dump_defaults": "vscli.config.base",
    "load_config": "vscli.config.base",
    "parse_overrides": "vscli.config.base",
    "to_yaml": "vscli.config.base",
    "KINDS": "vscli.config.kinds",
    "config_kind": "vscli.config.kinds",
}


def __getattr__(name: str) -> Any:
    if name in _HOMES:
        return getattr(importlib.import_module(_HOMES[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "KINDS",
    "ConfigModel",
    "config_kind",
    "dump_defaults",
    "load_config",
    "parse_overrides",
    "to_yaml",
]
