"""Read run folders for a report: what each holds, its tables, config, summary and metrics."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import pandas as pd
import yaml

from vscli.errors import ReportError

__all__ = ["RESULT_FILES", "Run", "RunKindName", "config_differences", "flatten", "get_path", "load_run"]

RunKindName = Literal["simulate", "estimate", "tracking", "sweep"]

# The file that marks each kind of run folder, in detection order.
RESULT_FILES: dict[RunKindName, str] = {
    "tracking": "tracking.csv",
    "estimate": "estimate.csv",
    "simulate": "timeseries.csv",
    "sweep": "summary.csv",
}
_DETECTION_ORDER: tuple[RunKindName, ...] = ("simulate", "estimate", "tracking", "sweep")


@dataclass
class Run:
    """One run folder as the report sees it.

    ``table`` is the run's main table (``timeseries.csv``, ``estimate.csv``, ``tracking.csv`` or
    a sweep's ``summary.csv``); ``config`` the resolved config (``config.resolved.yaml``, or a
    sweep's ``sweep.resolved.yaml``); ``summary`` and ``metrics`` the JSON files when present.
    """

    path: Path
    kind: RunKindName
    table: pd.DataFrame
    config: dict[str, Any] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)
    label: str = ""

    @property
    def name(self) -> str:
        """The folder name."""
        return self.path.name


def _read_json(path: Path) -> dict[str, Any]:
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, OSError) as err:
        raise ReportError(f"{path}: expected a JSON object, the file does not parse ({err})") from err
    return data if isinstance(data, dict) else {}


def _read_yaml(path: Path) -> dict[str, Any]:
    if not path.is_file():
        return {}
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as err:
        raise ReportError(f"{path}: expected YAML, the file does not parse") from err
    return data if isinstance(data, dict) else {}


def load_run(path: Path) -> Run:
    """Detect what the run folder at ``path`` holds and read it.

    Raises :class:`ReportError` (one line) when the folder does not exist or holds no results.
    """
    path = Path(path)
    if not path.is_dir():
        raise ReportError(f"run folder {path} not found")
    kind = next((k for k in _DETECTION_ORDER if (path / RESULT_FILES[k]).is_file()), None)
    if kind is None:
        expected = ", ".join(RESULT_FILES.values())
        raise ReportError(f"run folder {path} has no results: expected one of {expected}")
    table_path = path / RESULT_FILES[kind]
    try:
        table = pd.read_csv(table_path)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as err:
        raise ReportError(f"{table_path}: expected a CSV table with a header, it does not parse") from err
    config = _read_yaml(path / ("sweep.resolved.yaml" if kind == "sweep" else "config.resolved.yaml"))
    return Run(
        path=path,
        kind=kind,
        table=table,
        config=config,
        meta=_read_json(path / "meta.json"),
        summary=_read_json(path / "summary.json"),
        metrics=_read_json(path / "metrics.json"),
        label=path.name,
    )


def flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mappings as dotted keys (lists kept as values)."""
    flat: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten(value, f"{name}."))
        else:
            flat[name] = value
    return flat


def get_path(data: Mapping[str, Any], dotted: str, default: Any = None) -> Any:
    """``data["a"]["b"]`` for ``"a.b"``; ``default`` when any part is missing."""
    node: Any = data
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return default
        node = node[part]
    return node


def config_differences(runs: Sequence[Run]) -> dict[str, list[Any]]:
    """Config keys whose values differ between ``runs`` (dotted key -> one value per run)."""
    flats = [flatten(r.config) for r in runs]
    keys = sorted(set().union(*flats)) if flats else []
    out: dict[str, list[Any]] = {}
    for key in keys:
        values = [f.get(key) for f in flats]
        if any(v != values[0] for v in values[1:]):
            out[key] = values
    return out
