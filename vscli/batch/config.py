"""The sweep config (kind ``sweep``): a base config, overrides as a grid or zipped lists, seeds."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import Field

from vscli.config.base import ConfigModel, load_config
from vscli.errors import ConfigError

__all__ = ["SweepConfig", "load_sweep"]


class SweepConfig(ConfigModel):
    """A sweep: every combination of the grid, times the zipped lists, times the seeds."""

    kind: str = Field("simulate", description="Config kind of every run: simulate, track or estimate")
    base: str | dict[str, Any] | None = Field(
        None,
        description=(
            "Base config of every run: a YAML path (relative to the sweep file) or an inline "
            "mapping; the kind's built-in defaults when null"
        ),
    )
    grid: dict[str, list[Any]] = Field(
        default_factory=dict,
        description="Cartesian product: dotted key -> values, e.g. controller.use_ekf: [true, false]",
    )
    zip: dict[str, list[Any]] = Field(
        default_factory=dict,
        description="Zipped lists: dotted config key -> list of values, all lists the same length",
    )
    seeds: list[int] = Field(
        default_factory=list,
        description="Each run is repeated once per seed (sets the config key `seed`); none: the base seed",
    )


def load_sweep(path: Path, overrides: list[str] | tuple[str, ...] = ()) -> SweepConfig:
    """Load a sweep YAML; a relative ``base`` path is resolved against the sweep file's folder, and
    a bare name that is no file there names a shipped config (``base: paper_exp2``)."""
    from vscli.config.shipped import resolve_config_path

    path = resolve_config_path(Path(path))  # a file, or a shipped sweep by name
    sweep = load_config(SweepConfig, path, overrides)
    if isinstance(sweep.base, str) and not Path(sweep.base).is_absolute():
        resolved = (path.resolve().parent / sweep.base).resolve()
        if not resolved.is_file() and len(Path(sweep.base).parts) == 1:
            # a bare name that is not a file beside the sweep: a shipped config, as on the command line
            try:
                resolved = resolve_config_path(Path(sweep.base))
            except ConfigError as err:
                raise ConfigError(f"{path}: base: {err}") from None
        sweep = sweep.model_copy(update={"base": str(resolved)})
    return sweep
