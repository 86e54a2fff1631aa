"""Config loading stays bounded and exact on hostile YAML and numbers (issue 13)."""

from __future__ import annotations

import time

import pytest

from vscli.batch import SweepConfig, plan_sweep
from vscli.config import load_config
from vscli.config.base import load_yaml
from vscli.errors import BatchError, ConfigError
from vscli.simulation import SimulationConfig

from .cases import ALIAS_BOMB


def test_sweep_run_ids_keep_the_minus_sign() -> None:
    from vscli.batch.plan import run_id

    assert run_id(0, 3, {"seed": -1}) == "run-000__seed=-1"
    assert run_id(1, 3, {"task.offset": [-0.5, 2]}) == "run-001__task.offset=-0.5-2"
    assert run_id(2, 3, {"a": [0.02, 0.0, 0.0]}) == "run-002__a=0.02-0.0-0.0"  # as docs/batch.md shows


def test_alias_bomb_is_refused_quickly() -> None:
    started = time.process_time()
    with pytest.raises(ConfigError, match="aliases"):
        load_yaml(ALIAS_BOMB, "bomb.yaml")
    assert time.process_time() - started < 1.0
    assert load_yaml("a: &x [1, 2]\nb: *x\n", "ok.yaml") == {"a": [1, 2], "b": [1, 2]}


def test_duplicate_keys_are_refused_with_both_lines() -> None:
    with pytest.raises(ConfigError, match=r"line 3\): duplicate key 'b' \(first at line 2\)"):
        load_yaml("a: 1\nb: 2\nb: 3\n", "dup.yaml")
    with pytest.raises(ConfigError, match="duplicate key 'x'"):
        load_yaml("s:\n  x: 1\n  x: 2\n", "dup.yaml")
    assert load_yaml("base: &b {x: 1}\nc:\n  <<: *b\n  x: 2\n", "merge.yaml")["c"] == {"x": 2}


@pytest.mark.parametrize(
    ("override", "needle"),
    [
        ("camera.cx=.nan", "finite"),
        ("controller.t_f=.nan", "t_f"),
        ("object.velocity_mps=[0, .inf, 0]", "finite"),
        ("duration_s=1e12", "magnitude"),
        ("robot.control_rate_hz=1e9", "VSCLI_MAX_STEPS"),
        ("duration_s=1e5", "VSCLI_MAX_FRAMES"),
    ],
)
def test_numbers_are_finite_bounded_and_workload_capped(override: str, needle: str) -> None:
    with pytest.raises(ConfigError, match=needle):
        load_config(SimulationConfig, overrides=[override])


def test_caps_are_raised_explicitly(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("VSCLI_MAX_FRAMES", "4000000")
    monkeypatch.setenv("VSCLI_MAX_STEPS", "200000000")
    assert load_config(SimulationConfig, overrides=["duration_s=1e5"]).duration_s == 1e5
    monkeypatch.setenv("VSCLI_MAX_FRAMES", "lots")
    with pytest.raises(ConfigError, match="VSCLI_MAX_FRAMES=lots: expected a whole number"):
        load_config(SimulationConfig, overrides=["duration_s=1e5"])


def test_sweep_size_is_checked_before_the_grid_is_built() -> None:
    from .cases import BIG_GRID

    sweep = SweepConfig.model_validate(load_yaml(BIG_GRID, "sweep.yaml"))
    started = time.process_time()
    with pytest.raises(BatchError, match=r"at most 10,000 runs per sweep, got grid 10 x .* = 1,000,000,000"):
        plan_sweep(sweep)
    assert time.process_time() - started < 1.0
