"""The config machinery shared by every config kind."""

from __future__ import annotations

import copy
import types
import typing
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError

from vscli.errors import ConfigError

__all__ = ["ConfigModel", "dump_defaults", "load_config", "parse_overrides", "set_dotted", "to_yaml"]

M = TypeVar("M", bound="ConfigModel")


class ConfigModel(BaseModel):
    """Base of every config section: unknown keys are refused, values are frozen.

    Give every field a ``description``: it becomes the comment in ``vscli config dump``.
    """

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


def set_dotted(data: dict[str, Any], dotted: str, value: Any, origin: str = "--set") -> None:
    """Set ``data[a][b][c] = value`` for ``dotted = "a.b.c"``, creating sections as needed."""
    keys = dotted.split(".")
    node = data
    for i, key in enumerate(keys[:-1]):
        child = node.get(key)
        if child is None:
            child = {}
            node[key] = child
        if not isinstance(child, dict):
            where = ".".join(keys[: i + 1])
            raise ConfigError(f"{origin}: {dotted}: {where} is a value, not a section")
        node = child
    node[keys[-1]] = value


def parse_overrides(overrides: Iterable[str]) -> list[tuple[str, Any]]:
    """Parse ``key.path=value`` strings; values are read as YAML (``true``, ``0.5``, ``[1, 2]``)."""
    parsed: list[tuple[str, Any]] = []
    for item in overrides:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key or any(not part for part in key.split(".")):
            raise ConfigError(f"--set {item}: expected KEY=VALUE with a dotted key, e.g. controller.t_f=6")
        try:
            value = yaml.safe_load(raw) if raw.strip() else ""
        except yaml.YAMLError as err:
            raise ConfigError(f"--set {item}: the value is not valid YAML") from err
        parsed.append((key, value))
    return parsed


def _format_validation_error(origin: str, err: ValidationError) -> str:
    errors = err.errors(include_url=False)
    first = errors[0]
    key = ".".join(str(part) for part in first["loc"]) or "(top level)"
    kind = first["type"]
    if kind == "extra_forbidden":
        what = "unknown key"
    else:
        msg = str(first["msg"]).removeprefix("Value error, ")
        msg = msg[:1].lower() + msg[1:]  # only the first letter: keep the case of the names quoted
        what = f"expected {msg.removeprefix('expected ')}"
        if "input" in first and kind != "missing":
            shown = repr(first["input"])
            what += f", got {shown if len(shown) < 60 else shown[:57] + '...'}"
    more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
    return f"{origin}: {key}: {what}{more}"


def load_config(
    model: type[M],
    path: Path | None = None,
    overrides: Iterable[str] = (),
    *,
    data: Mapping[str, Any] | None = None,
) -> M:
    """Load and validate a config of kind ``model``.

    Starts from the built-in defaults, then the YAML file at ``path`` (if any) or ``data``, then
    each ``--set`` override in order. Raises :class:`ConfigError` with one line on any problem.
    """
    origin = str(path) if path is not None else "built-in defaults"
    raw: dict[str, Any] = {}
    if path is not None:
        path = Path(path)
        if not path.is_file():
            raise ConfigError(f"{path}: config file not found")
        try:
            loaded = yaml.safe_load(path.read_text(encoding="utf-8"))
        except yaml.YAMLError as err:
            mark = getattr(err, "problem_mark", None)
            line = f" (line {mark.line + 1})" if mark is not None else ""
            raise ConfigError(f"{path}: not valid YAML{line}") from err
        if loaded is None:
            loaded = {}
        if not isinstance(loaded, dict):
            raise ConfigError(f"{path}: (top level): expected a mapping of keys, got {type(loaded).__name__}")
        raw = loaded
    elif data is not None:
        raw = copy.deepcopy(dict(data))
    overridden: list[str] = []
    for key, value in parse_overrides(overrides):
        set_dotted(raw, key, value, f"--set {key}")
        overridden.append(key)
    try:
        return model.model_validate(raw)
    except ValidationError as err:
        loc = ".".join(str(part) for part in err.errors(include_url=False)[0]["loc"])
        for key in reversed(overridden):
            if loc == key or loc.startswith(key + ".") or key.startswith(loc + "."):
                origin = f"--set {key}"
                break
        raise ConfigError(_format_validation_error(origin, err)) from err


def to_yaml(config: BaseModel) -> str:
    """The resolved config as YAML (what ``config.resolved.yaml`` holds)."""
    return yaml.safe_dump(config.model_dump(mode="json"), sort_keys=False)


def _is_model(annotation: Any) -> bool:
    return isinstance(annotation, type) and issubclass(annotation, BaseModel)


def _type_name(annotation: Any) -> str:
    origin = typing.get_origin(annotation)
    if origin is typing.Literal:
        return " | ".join(str(a) for a in typing.get_args(annotation))
    if origin in (typing.Union, types.UnionType):
        return " | ".join(_type_name(a) for a in typing.get_args(annotation))
    if annotation is type(None):
        return "null"
    if origin is not None:
        args = ", ".join(_type_name(a) for a in typing.get_args(annotation))
        return f"{getattr(origin, '__name__', str(origin))}[{args}]"
    return getattr(annotation, "__name__", str(annotation))


def _dump_model(model: BaseModel, indent: int) -> list[str]:
    lines: list[str] = []
    pad = "  " * indent
    for name, info in type(model).model_fields.items():
        value = getattr(model, name)
        description = info.description or ""
        comment = (
            f"{description} ({_type_name(info.annotation)})"
            if description
            else f"({_type_name(info.annotation)})"
        )
        lines.append(f"{pad}# {comment}")
        if isinstance(value, BaseModel):
            lines.append(f"{pad}{name}:")
            lines.extend(_dump_model(value, indent + 1))
        else:
            dumped = yaml.safe_dump(
                {name: _plain(value)}, default_flow_style=True, sort_keys=False, width=1_000
            ).strip()
            # safe_dump wraps a flow mapping in braces: unwrap to a block key
            if dumped.startswith("{") and dumped.endswith("}"):
                dumped = dumped[1:-1]
            lines.append(f"{pad}{dumped}")
    return lines


def _plain(value: Any) -> Any:
    if isinstance(value, BaseModel):
        return value.model_dump(mode="json")
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    if isinstance(value, list):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, Path):
        return str(value)
    return value


def dump_defaults(model: type[ConfigModel], title: str) -> str:
    """Fully commented YAML of a config kind's defaults; it loads back to the same config."""
    header = [f"# vscli {title} config: every key with its default.", f"# {model.__doc__ or ''}".rstrip()]
    return "\n".join(header + _dump_model(model(), 0)) + "\n"
