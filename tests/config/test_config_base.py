"""The config machinery: validation errors, --set overrides, commented dumps."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import pytest
import yaml
from pydantic import Field

from vscli.config import KINDS, ConfigModel, config_kind, dump_defaults, load_config, parse_overrides
from vscli.errors import ConfigError


class Inner(ConfigModel):
    """An inner section."""

    t_f: float = Field(6.0, gt=0, description="Approach duration in s")
    use_ekf: bool = Field(True, description="Feed the EKF estimate forward")
    kind: Literal["proposed", "classic"] = Field("proposed", description="Controller")


class Outer(ConfigModel):
    """A test config."""

    controller: Inner = Field(default_factory=Inner, description="Controller section")
    seed: int = Field(0, ge=0, description="RNG seed")
    gains: list[float] = Field(default_factory=lambda: [1.0, 2.0], description="Some gains")


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "run.yaml"
    path.write_text(text)
    return path


def test_defaults_without_file() -> None:
    cfg = load_config(Outer)
    assert cfg.controller.t_f == 6.0 and cfg.seed == 0


def test_file_values_and_overrides_apply_in_order(tmp_path: Path) -> None:
    path = write(tmp_path, "controller:\n  t_f: 3\nseed: 4\n")
    cfg = load_config(Outer, path, ["controller.use_ekf=false", "seed=7", "gains=[0.5]"])
    assert cfg.controller.t_f == 3.0
    assert cfg.controller.use_ekf is False
    assert cfg.seed == 7
    assert cfg.gains == [0.5]


@pytest.mark.parametrize(
    ("text", "overrides", "expected"),
    [
        ("controller:\n  tf: 3\n", [], "controller.tf: unknown key"),
        ("controller:\n  t_f: soon\n", [], "controller.t_f: expected"),
        ("controller:\n  t_f: -1\n", [], "controller.t_f: expected a value greater than 0"),
        (
            "controller:\n  kind: fancy\n",
            [],
            "controller.kind: expected 'proposed' or 'classic'",
        ),
        ("- 1\n- 2\n", [], "(top level): expected a mapping"),
        ("controller: [\n", [], "not valid YAML"),
    ],
)
def test_errors_are_one_line_naming_file_key_and_expectation(
    tmp_path: Path, text: str, overrides: list[str], expected: str
) -> None:
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_config(Outer, path, overrides)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(str(path))
    assert expected in message


def test_missing_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="config file not found"):
        load_config(Outer, tmp_path / "nope.yaml")


@pytest.mark.parametrize("bad", ["novalue", "=3", "a..b=1", "seed"])
def test_malformed_overrides_are_refused(bad: str) -> None:
    with pytest.raises(ConfigError, match="expected KEY=VALUE"):
        parse_overrides([bad])


def test_override_into_a_value_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="seed is a value, not a section"):
        load_config(Outer, write(tmp_path, "seed: 1\n"), ["seed.x=1"])
    with pytest.raises(ConfigError, match=r"^--set seed.x: seed: expected a whole number"):
        load_config(Outer, overrides=["seed.x=1"])


def test_bad_override_value_names_the_override(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"^--set controller.t_f: controller.t_f: expected"):
        load_config(Outer, write(tmp_path, "seed: 1\n"), ["controller.t_f=-2"])


def test_configs_are_frozen() -> None:
    cfg = load_config(Outer)
    with pytest.raises(Exception, match="frozen"):
        cfg.seed = 3  # type: ignore[misc]


def test_dump_of_test_model_round_trips(tmp_path: Path) -> None:
    text = dump_defaults(Outer, "test")
    assert "# Approach duration in s (float)" in text
    path = write(tmp_path, text)
    assert load_config(Outer, path) == Outer()


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_every_kind_dumps_commented_defaults_that_load_back(tmp_path: Path, kind: str) -> None:
    model = config_kind(kind)
    text = dump_defaults(model, kind)
    body = [line for line in text.splitlines() if line.strip() and not line.lstrip().startswith("#")]
    comments = [line for line in text.splitlines() if line.lstrip().startswith("#")]
    assert len(comments) >= len(body), "every key carries a comment"
    assert isinstance(yaml.safe_load(text), dict)
    path = write(tmp_path, text)
    assert load_config(model, path) == model()


def test_unknown_kind_lists_the_known_ones() -> None:
    with pytest.raises(ConfigError, match="expected one of scene, track"):
        config_kind("nope")
