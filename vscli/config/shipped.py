"""Configs shipped with the package, usable by name from any folder (``vscli simulate paper_exp2``).

They live in ``vscli/configs/`` (package data, so they are installed with vscli); the repository's
``configs/`` is a symbolic link to that folder, so ``configs/paper_exp2.yaml`` keeps working from the
repository root. Every ``*.yaml`` file of the folder is a shipped config: its name is the file name
without the suffix, its purpose the first comment line of the file.
"""

from __future__ import annotations

import difflib
import functools
from pathlib import Path
from typing import Any

import yaml

from vscli.errors import ConfigError

__all__ = [
    "SHIPPED_DIR",
    "ShippedConfig",
    "guess_kind",
    "resolve_config_path",
    "shipped_config",
    "shipped_configs",
]

SHIPPED_DIR = Path(__file__).resolve().parents[1] / "configs"

# The order in which a config's top-level keys are matched against the kinds' fields.
_KIND_ORDER = ("sweep", "simulate", "estimate", "track", "scene", "recording")


class ShippedConfig:
    """One shipped config: ``name``, ``path``, ``purpose`` (first comment line) and ``kind``."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.name = path.stem

    # Read when asked for: resolving a name (`vscli simulate paper_exp2`) needs only the path, and
    # guessing every shipped config's kind imports every domain's config module (docs/performance.md).
    @functools.cached_property
    def _text(self) -> str:
        return self.path.read_text(encoding="utf-8")

    @functools.cached_property
    def purpose(self) -> str:
        """The first sentence of the file's leading comment block."""
        return _purpose(self._text)

    @functools.cached_property
    def kind(self) -> str | None:
        """The config kind (see :func:`guess_kind`), None when the file does not parse as a mapping."""
        try:
            data = yaml.safe_load(self._text)
        except yaml.YAMLError:
            data = None
        return guess_kind(data) if isinstance(data, dict) else None

    def __repr__(self) -> str:
        return f"ShippedConfig({self.name!r}, kind={self.kind!r})"


def _purpose(text: str) -> str:
    """The first sentence of the file's leading comment block."""
    words: list[str] = []
    for line in text.splitlines():
        stripped = line.strip()
        if not stripped.startswith("#"):
            break
        content = stripped.lstrip("#").strip()
        if not content:
            if words:
                break
            continue
        words.append(content)
    paragraph = " ".join(words)
    end = paragraph.find(". ")
    return paragraph[: end + 1] if end >= 0 else paragraph


def shipped_configs() -> dict[str, ShippedConfig]:
    """Every shipped config by name (``*.yaml`` and ``*.yml`` of :data:`SHIPPED_DIR`), sorted."""
    if not SHIPPED_DIR.is_dir():
        return {}
    paths = sorted(p for p in SHIPPED_DIR.iterdir() if p.suffix in (".yaml", ".yml") and p.is_file())
    return {p.stem: ShippedConfig(p) for p in paths}


def shipped_config(name: str) -> ShippedConfig:
    """The shipped config called ``name`` (with or without ``.yaml``); :class:`ConfigError` if none."""
    configs = shipped_configs()
    stem = name.removesuffix(".yaml").removesuffix(".yml")
    if stem in configs:
        return configs[stem]
    raise ConfigError(f"{name}: no shipped config of that name{_did_you_mean(stem, list(configs))}")


def _did_you_mean(word: str, choices: list[str]) -> str:
    close = difflib.get_close_matches(word, choices, n=1, cutoff=0.6)
    if close:
        return f"; did you mean {close[0]}?"
    if choices:
        return f"; shipped configs: {', '.join(choices)} (vscli config list)"
    return ""


def resolve_config_path(path: Path) -> Path:
    """``path`` itself when it is a file, else the shipped config of that name.

    A bare name (no folder part) is looked up among the shipped configs, so ``paper_exp2`` and
    ``paper_exp2.yaml`` both name ``vscli/configs/paper_exp2.yaml`` from any folder. Raises
    :class:`ConfigError` naming the path (and the closest shipped name) when neither exists.
    """
    path = Path(path)
    if path.is_file():
        return path
    if path.is_dir():
        raise ConfigError(f"{path}: is a folder, expected a config file (YAML) or a shipped config name")
    configs = shipped_configs()
    if len(path.parts) == 1:
        stem = path.name.removesuffix(".yaml").removesuffix(".yml")
        if stem in configs:
            return configs[stem].path
        return_hint = _did_you_mean(stem, list(configs))
    else:
        return_hint = ""
        close = difflib.get_close_matches(path.stem, list(configs), n=1, cutoff=0.8)
        if close:
            return_hint = f"; did you mean the shipped config {close[0]}?"
    raise ConfigError(f"{path}: config file not found{return_hint}")


def guess_kind(data: dict[str, Any]) -> str | None:
    """The config kind whose top-level keys include all of ``data``'s (sweeps first), or None."""
    from vscli.config.kinds import KINDS, config_kind

    keys = {str(k) for k in data}
    if keys & {"grid", "zip"} or ("base" in keys and keys <= {"kind", "base", "grid", "zip", "seeds"}):
        return "sweep"
    for kind in _KIND_ORDER:
        if kind not in KINDS:
            continue
        fields = set(config_kind(kind).model_fields)
        if keys and keys <= fields:
            return kind
    return None
