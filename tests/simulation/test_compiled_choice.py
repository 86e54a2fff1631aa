"""``robot.compiled_joint_loop``: which joint loop a run takes, and that the summary says so."""

from __future__ import annotations

import pytest

from vscli.config import load_config
from vscli.errors import ConfigError
from vscli.simulation import SimulationConfig, simulate_loop, summarise
from vscli.simulation.config import COMPILED_LOOP_MIN_PERIODS
from vscli.simulation.scenario import uses_compiled_loop


def _cfg(*overrides: str) -> SimulationConfig:
    return load_config(SimulationConfig, None, list(overrides))


def test_auto_compiles_only_runs_long_enough_for_the_load_to_pay() -> None:
    short = _cfg("duration_s=16")  # the paper's experiment length: 480 periods at 30 fps
    assert short.robot.compiled_joint_loop == "auto" and short.n_periods < COMPILED_LOOP_MIN_PERIODS
    assert not uses_compiled_loop(short)
    long = _cfg(f"duration_s={COMPILED_LOOP_MIN_PERIODS / 30.0}")
    assert long.n_periods >= COMPILED_LOOP_MIN_PERIODS and uses_compiled_loop(long)
    assert not uses_compiled_loop(_cfg("duration_s=60", "robot.kind=free_camera"))
    assert uses_compiled_loop(_cfg("duration_s=1", "robot.compiled_joint_loop=true"))
    assert not uses_compiled_loop(_cfg("duration_s=60", "robot.compiled_joint_loop=false"))


def test_a_bad_choice_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"robot\.compiled_joint_loop: "):
        _cfg("robot.compiled_joint_loop=sometimes")


@pytest.mark.parametrize(
    ("choice", "ran"), [("false", "pinocchio"), ("auto", "pinocchio"), ("true", "compiled")]
)
def test_the_summary_names_the_joint_loop_that_ran(choice: str, ran: str) -> None:
    if ran == "compiled":
        pytest.importorskip("numba")
    cfg = _cfg("duration_s=0.2", f"robot.compiled_joint_loop={choice}")
    summary = summarise(cfg, simulate_loop(cfg))
    assert summary["joint_loop"] == ran
    assert summary["joint_loop_note"] is None


def test_the_free_camera_has_no_joint_loop() -> None:
    cfg = _cfg("duration_s=0.2", "robot.kind=free_camera")
    assert summarise(cfg, simulate_loop(cfg))["joint_loop"] is None
