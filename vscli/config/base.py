"""The config machinery shared by every config kind."""

from __future__ import annotations

import copy
import difflib
import math
import reprlib
import types
import typing
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError, ValidationInfo, field_validator, model_validator

from vscli.errors import ConfigError

__all__ = [
    "MAX_MAGNITUDE",
    "MAX_PIXELS_VALUE",
    "MAX_YAML_BYTES",
    "MAX_YAML_VALUES",
    "ConfigModel",
    "dump_defaults",
    "load_config",
    "load_yaml",
    "parse_overrides",
    "set_dotted",
    "to_yaml",
    "wrong_kind_message",
]

M = TypeVar("M", bound="ConfigModel")

# Every number of every config is finite and at most this large in magnitude: a time in seconds
# that large still fits int64 nanoseconds (9.2e18 ns), which is how stamps are kept.
MAX_MAGNITUDE = 9.0e9
# A length in pixels (a key ending in ``_px``): larger than any image a camera makes.
MAX_PIXELS_VALUE = 1.0e5
# A YAML config file or ``--set`` value: at most this many bytes, and this many values once its
# aliases are expanded (a few hundred bytes of nested aliases otherwise expand to billions).
MAX_YAML_BYTES = 16 << 20
MAX_YAML_VALUES = 1_000_000
_INT64 = 2**63 - 1


def _check_number(value: Any, name: str, depth: int = 0) -> None:
    if isinstance(value, bool) or depth > 50:
        return
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError("expected a finite number (not NaN or infinity)")
        limit = MAX_PIXELS_VALUE if name.endswith("_px") else MAX_MAGNITUDE
        if abs(value) > limit:
            raise ValueError(f"expected a number of magnitude at most {limit:,.0f}")
    elif isinstance(value, int):
        if abs(value) > _INT64:
            raise ValueError("expected an integer that fits 64 bits")
        if name.endswith("_px") and abs(value) > MAX_PIXELS_VALUE:
            raise ValueError(f"expected a number of magnitude at most {MAX_PIXELS_VALUE:,.0f}")
    elif isinstance(value, (list, tuple)):
        for item in value:
            _check_number(item, name, depth + 1)
    elif isinstance(value, dict):
        for item in value.values():
            _check_number(item, name, depth + 1)


class ConfigModel(BaseModel):
    """Base of every config section: unknown keys are refused, values are frozen.

    Every number (also inside lists and mappings) must be finite and of magnitude at most
    :data:`MAX_MAGNITUDE` (:data:`MAX_PIXELS_VALUE` for keys ending in ``_px``); domain fields add
    their own ranges. The workload a section asks for is capped (:mod:`vscli.limits`). Give every
    field a ``description``: it becomes the comment in ``vscli config dump``.
    """

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)

    @field_validator("*", mode="after")
    @classmethod
    def _finite_and_bounded(cls, value: Any, info: ValidationInfo) -> Any:
        _check_number(value, info.field_name or "")
        return value

    @model_validator(mode="after")
    def _bounded_workload(self) -> ConfigModel:
        from vscli.limits import workload_problem

        problem = workload_problem(self)
        if problem is not None:
            raise ValueError(problem)
        return self


class _StrictLoader(yaml.SafeLoader):
    """PyYAML's safe loader that refuses duplicate keys (it would keep the last one silently)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: dict[Any, int] = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node, deep=True)
            try:
                hash(key)
            except TypeError:
                continue  # PyYAML reports unhashable keys itself
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None,
                    None,
                    f"duplicate key {key!r} (first at line {seen[key] + 1})",
                    key_node.start_mark,
                )
            seen[key] = key_node.start_mark.line
        return super().construct_mapping(node, deep=deep)


def _expanded_size(node: yaml.Node, limit: int) -> int:
    """Values in ``node`` once every alias is expanded, counted without expanding (memoised)."""
    sizes: dict[int, int] = {}

    def size(current: yaml.Node, depth: int) -> int:
        known = sizes.get(id(current))
        if known is not None:
            return known
        if depth > 500:
            raise ConfigError("nested deeper than 500 levels")
        total = 1
        if isinstance(current, yaml.SequenceNode):
            for child in current.value:
                total += size(child, depth + 1)
        elif isinstance(current, yaml.MappingNode):
            for key, child in current.value:
                total += size(key, depth + 1) + size(child, depth + 1)
        total = min(total, limit + 1)
        sizes[id(current)] = total
        return total

    return size(node, 0)


def load_yaml(text: str, origin: str) -> Any:
    """Parse YAML safely: no code-execution tags, no duplicate keys, bounded alias expansion.

    Raises :class:`ConfigError` naming ``origin`` (and the line) for text that is too large, not
    valid YAML, holds a duplicate key or expands (through aliases) to more than
    :data:`MAX_YAML_VALUES` values.
    """
    if len(text) > MAX_YAML_BYTES:
        raise ConfigError(
            f"{origin}: expected a YAML file of at most {MAX_YAML_BYTES >> 20} MiB, got "
            f"{len(text) / (1 << 20):.1f} MiB"
        )
    loader = _StrictLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        try:
            values = _expanded_size(node, MAX_YAML_VALUES)
        except ConfigError as err:
            raise ConfigError(f"{origin}: {err}") from None
        if values > MAX_YAML_VALUES:
            raise ConfigError(
                f"{origin}: expands to more than {MAX_YAML_VALUES:,} values through its aliases "
                "(&name / *name); expected a config of plain values"
            )
        return loader.construct_document(node)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        line = f" (line {mark.line + 1})" if mark is not None else ""
        problem = getattr(err, "problem", None) or ""
        why = f": {problem}" if str(problem).startswith("duplicate key") else ""
        raise ConfigError(f"{origin}: not valid YAML{line}{why}") from err
    except RecursionError as err:
        raise ConfigError(f"{origin}: nested too deeply") from err
    finally:
        loader.dispose()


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
            raise ConfigError(f"--set {item}: expected KEY=VALUE with a dotted key, e.g. section.key=value")
        try:
            value = load_yaml(raw, f"--set {key}") if raw.strip() else ""
        except ConfigError as err:
            raise ConfigError(f"--set {reprlib.repr(item)}: the value is not valid YAML") from err
        parsed.append((key, value))
    return parsed


def _short_repr(value: Any) -> str:
    # Bounded: an aliased config may be huge once expanded, and only 60 characters are shown.
    short = reprlib.Repr()
    short.maxlevel, short.maxstring, short.maxother = 3, 60, 60
    return short.repr(value)


# ---------------------------------------------------------------- error messages (friendliness)
# Kept apart from the YAML loading above: these only turn a pydantic error into one plain line.

# Plain words for pydantic's error types; ``{…}`` are filled from the error's context.
_PLAIN: dict[str, str] = {
    "float_parsing": "expected a number",
    "float_type": "expected a number",
    "int_parsing": "expected a whole number",
    "int_type": "expected a whole number",
    "int_from_float": "expected a whole number",
    "bool_parsing": "expected true or false",
    "bool_type": "expected true or false",
    "string_type": "expected text",
    "list_type": "expected a list, e.g. [1, 2, 3]",
    "tuple_type": "expected a list, e.g. [1, 2, 3]",
    "dict_type": "expected a section (a mapping of keys)",
    "model_type": "expected a section (a mapping of keys)",
    "model_attributes_type": "expected a section (a mapping of keys)",
    "greater_than": "expected a value greater than {gt}",
    "greater_than_equal": "expected a value of at least {ge}",
    "less_than": "expected a value less than {lt}",
    "less_than_equal": "expected a value of at most {le}",
    "finite_number": "expected a finite number",
    "too_short": "expected at least {min_length} item(s)",
    "too_long": "expected at most {max_length} item(s)",
    "literal_error": "expected {expected}",
    "enum": "expected {expected}",
    "missing": "missing: this key is required",
}

# The command that runs each config kind, for "this is a sweep: use vscli batch".
_KIND_COMMAND: dict[str, str] = {
    "sweep": "vscli batch",
    "simulate": "vscli simulate",
    "estimate": "vscli estimate",
    "track": "vscli track --config",
    "scene": "vscli dataset synth",
    "recording": "vscli dataset info --config",
}


def _field_model(model: type[BaseModel], loc: Sequence[str | int]) -> type[BaseModel] | None:
    """The model class of the section at ``loc`` inside ``model`` (None past a non-section)."""
    current: type[BaseModel] = model
    for part in loc:
        info = current.model_fields.get(str(part))
        if info is None:
            return None
        candidates = [info.annotation, *typing.get_args(info.annotation)]
        section = next((c for c in candidates if _is_model(c)), None)
        if section is None:
            return None
        current = section
    return current


def _unknown_key_hint(model: type[BaseModel], loc: Sequence[str | int]) -> str:
    """ "; did you mean controller?" for a misspelt key at ``loc`` (empty when nothing is close)."""
    section = _field_model(model, loc[:-1])
    if section is None or not loc:
        return ""
    close = difflib.get_close_matches(str(loc[-1]), list(section.model_fields), n=1, cutoff=0.6)
    return f"; did you mean {close[0]}?" if close else ""


def _plain_message(error: Mapping[str, Any]) -> str:
    """What was expected, in plain words (pydantic's own text when the type is not listed)."""
    template = _PLAIN.get(str(error["type"]))
    ctx = {k: (f"{v:g}" if isinstance(v, float) else v) for k, v in dict(error.get("ctx") or {}).items()}
    if template is not None:
        try:
            return template.format(**ctx)
        except (KeyError, IndexError):
            pass
    msg = str(error["msg"]).removeprefix("Value error, ")
    msg = msg[:1].lower() + msg[1:]  # only the first letter: keep the case of the names quoted
    return f"expected {msg.removeprefix('expected ')}"


def wrong_kind_message(model: type[BaseModel], raw: Mapping[str, Any]) -> str | None:
    """When ``raw`` is a config of another kind than ``model`` (e.g. a sweep given to simulate),
    a line naming its kind and the command that runs it; None otherwise."""
    from vscli.config.kinds import KINDS
    from vscli.config.shipped import guess_kind

    mine = next((k for k, v in KINDS.items() if v == f"{model.__module__}:{model.__name__}"), None)
    if mine is None or not isinstance(raw, Mapping):
        return None
    if set(map(str, raw)) <= set(model.model_fields):
        return None
    theirs = guess_kind(dict(raw))
    if theirs is None or theirs == mine:
        return None
    command = _KIND_COMMAND.get(theirs, "")
    use = f": run it with `{command}`" if command else ""
    return f"this is a {theirs} config, not a {mine} config{use}"


def format_validation_error(origin: str, err: ValidationError, model: type[BaseModel] | None = None) -> str:
    """One line ``origin: key: what was expected, got …`` for the first error of ``err`` (and how
    many more), with a typo suggestion for an unknown key of ``model``."""
    errors = err.errors(include_url=False)
    first = errors[0]
    key = ".".join(str(part) for part in first["loc"]) or "(top level)"
    kind = first["type"]
    if kind == "extra_forbidden":
        unknown = [".".join(str(p) for p in e["loc"]) for e in errors if e["type"] == "extra_forbidden"]
        hint = _unknown_key_hint(model, first["loc"]) if model is not None else ""
        if len(unknown) > 1 and len(unknown) == len(errors):
            return f"{origin}: {key}: unknown key{hint} (also unknown: {', '.join(unknown[1:4])}" + (
                ", …)" if len(unknown) > 4 else ")"
            )
        what = f"unknown key{hint}"
    else:
        what = _plain_message(first)
        if "input" in first and kind != "missing" and not isinstance(first["input"], dict):
            shown = _short_repr(first["input"])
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
    raw: dict[str, Any] = {}
    if path is not None:
        from vscli.config.shipped import resolve_config_path

        path = resolve_config_path(Path(path))  # a file, or a shipped config by name
    origin = str(path) if path is not None else "built-in defaults"
    if path is not None:
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as err:
            raise ConfigError(f"{path}: cannot read the config file as UTF-8 text ({err})") from err
        loaded = load_yaml(text, str(path))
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
        wrong = wrong_kind_message(model, raw)
        if wrong is not None:
            raise ConfigError(f"{origin}: {wrong}") from err
        loc = ".".join(str(part) for part in err.errors(include_url=False)[0]["loc"])
        for key in reversed(overridden):
            if loc == key or loc.startswith(key + ".") or key.startswith(loc + "."):
                origin = f"--set {key}"
                break
        else:
            if overridden and not loc:  # a whole-config check (e.g. a workload cap)
                origin = f"{origin} with --set {', '.join(overridden)}"
        raise ConfigError(format_validation_error(origin, err, model)) from err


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
