"""Shipped configs by name from any folder, `config list` / `config dump NAME`, friendly errors."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from vscli.cli.main import app
from vscli.config import load_config
from vscli.config.shipped import SHIPPED_DIR, resolve_config_path, shipped_configs
from vscli.errors import ConfigError
from vscli.simulation import SimulationConfig

REPO = Path(__file__).resolve().parents[2]
runner = CliRunner()


def test_shipped_configs_live_in_the_package_and_are_package_data() -> None:
    assert SHIPPED_DIR == REPO / "vscli" / "configs"
    assert {"paper_exp1", "paper_exp2", "sweep_ekf"} <= set(shipped_configs())
    data = tomllib.loads((REPO / "pyproject.toml").read_text())
    assert "configs/*.yaml" in data["tool"]["setuptools"]["package-data"]["vscli"]


def test_repository_configs_folder_is_the_package_folder() -> None:
    # `configs/paper_exp2.yaml` from the repository root keeps working: a link, not a copy
    link = REPO / "configs"
    assert link.is_symlink() and link.resolve() == SHIPPED_DIR.resolve()


def test_every_yaml_in_the_folder_is_picked_up(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import vscli.config.shipped as shipped

    (tmp_path / "new_one.yaml").write_text("# A new experiment. More words.\nduration_s: 1.0\n")
    monkeypatch.setattr(shipped, "SHIPPED_DIR", tmp_path)
    configs = shipped.shipped_configs()
    assert list(configs) == ["new_one"]
    assert configs["new_one"].purpose == "A new experiment."
    assert configs["new_one"].kind == "simulate"


def test_a_name_loads_from_any_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    by_name = load_config(SimulationConfig, Path("paper_exp2"))
    by_path = load_config(SimulationConfig, SHIPPED_DIR / "paper_exp2.yaml")
    assert by_name == by_path
    assert resolve_config_path(Path("paper_exp2.yaml")) == SHIPPED_DIR / "paper_exp2.yaml"


def test_a_local_file_wins_over_a_shipped_name(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    Path("paper_exp2.yaml").write_text("duration_s: 1.5\n")
    assert load_config(SimulationConfig, Path("paper_exp2.yaml")).duration_s == 1.5


def test_a_misspelt_name_gets_a_suggestion(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError, match=r"paper_exp: config file not found; did you mean paper_exp2\?"):
        load_config(SimulationConfig, Path("paper_exp"))


def test_config_list_names_every_shipped_config_with_its_purpose() -> None:
    result = runner.invoke(app, ["config", "list"])
    assert result.exit_code == 0, result.output
    for config in shipped_configs().values():
        line = next(line for line in result.output.splitlines() if line.startswith(config.name + " "))
        assert config.purpose and config.purpose in line
        assert config.kind in line


def test_config_dump_of_a_name_is_the_file_itself(tmp_path: Path) -> None:
    out = tmp_path / "mine.yaml"
    result = runner.invoke(app, ["config", "dump", "paper_exp2", "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert out.read_text() == (SHIPPED_DIR / "paper_exp2.yaml").read_text()
    assert load_config(SimulationConfig, out) == load_config(SimulationConfig, Path("paper_exp2"))


def test_config_dump_help_lists_every_kind() -> None:
    result = runner.invoke(app, ["config", "dump", "--help"], env={"COLUMNS": "200"})
    for kind in ("scene", "track", "estimate", "simulate", "sweep", "recording"):
        assert kind in result.output


def test_config_dump_of_an_unknown_name_suggests() -> None:
    result = runner.invoke(app, ["config", "dump", "simulat"])
    assert result.exit_code == 1
    assert "did you mean simulate?" in result.output


def test_a_sweep_given_to_simulate_says_it_is_a_sweep(tmp_path: Path) -> None:
    result = runner.invoke(app, ["simulate", "sweep_ekf", "--out", str(tmp_path / "o")])
    assert result.exit_code == 1
    assert "this is a sweep config" in result.output and "vscli batch" in result.output
    assert "unknown key" not in result.output


def test_a_simulate_config_given_to_batch_says_so(tmp_path: Path) -> None:
    result = runner.invoke(app, ["batch", "paper_exp2", "--out", str(tmp_path / "o")])
    assert result.exit_code == 1
    assert "this is a simulate config" in result.output and "vscli simulate" in result.output


@pytest.mark.parametrize(
    ("override", "expected"),
    [
        ("controler.t_f=3", "controler: unknown key; did you mean controller?"),
        ("controller.tf=3", "controller.tf: unknown key; did you mean t_f?"),
        ("seed=abc", "seed: expected a whole number, got 'abc'"),
        ("controller.t_f=-1", "controller.t_f: expected a value greater than 0"),
        ("controller.use_ekf=maybe", "controller.use_ekf: expected true or false"),
    ],
)
def test_validation_errors_in_plain_words(override: str, expected: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_config(SimulationConfig, None, [override])
    assert expected in str(info.value)
    assert "input should" not in str(info.value).lower()


def test_shipped_sweep_by_name_resolves_its_base_next_to_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from vscli.batch import load_sweep

    monkeypatch.chdir(tmp_path)
    sweep = load_sweep(Path("sweep_ekf"))
    assert sweep.kind == "simulate" and sweep.grid
    assert yaml.safe_load((SHIPPED_DIR / "sweep_ekf.yaml").read_text())["grid"] == sweep.grid
