"""The closed loop's compiled kernels made ready ahead of a run (``vscli.simulation.kernels``), and
the notice of ``vscli simulate`` while numba compiles them."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

import vscli.cli.simulate as simulate_cli
from vscli.cli.main import app
from vscli.config import load_config
from vscli.simulation import SimulationConfig
from vscli.simulation.kernels import _HALVES, KERNELS, prepare_in_background, prepare_kernels

pytest.importorskip("numba")


def test_prepare_kernels_loads_both_and_says_nothing_is_wrong() -> None:
    assert prepare_kernels() == dict.fromkeys(KERNELS)
    assert set(KERNELS) == {name for half in _HALVES for name in half}  # the background does all


def test_the_background_preparation_runs_in_its_own_processes_and_ends() -> None:
    preparing = prepare_in_background()
    assert preparing is not None and len(preparing.processes) == len(_HALVES)
    assert preparing.wait(timeout=120) == 0


def test_a_notice_only_for_runs_with_compiled_kernels() -> None:
    ideal = load_config(SimulationConfig, None, ["duration_s=1"])
    assert simulate_cli._slow_kernels_notice(ideal) is None
    compiled = load_config(SimulationConfig, None, ["duration_s=1", "robot.compiled_joint_loop=true"])
    timer = simulate_cli._slow_kernels_notice(compiled)
    assert timer is not None and timer.daemon
    timer.cancel()


def test_simulate_says_so_when_its_set_up_is_slow(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """With the notice due at once (a set-up slower than the threshold, as numba's first compile),
    a run with compiled kernels prints it on stderr; one without prints nothing."""
    monkeypatch.setattr(simulate_cli, "_NOTICE_AFTER_S", 0.0)

    def run(name: str, *overrides: str) -> str:
        sets = [arg for o in ("duration_s=0.3", *overrides) for arg in ("--set", o)]
        result = CliRunner().invoke(app, ["simulate", "--out", str(tmp_path / name), *sets])
        assert result.exit_code == 0, result.output
        assert "compiling" not in result.stdout
        return result.stderr

    assert "compiling the closed loop's kernels with numba: once after an install" in run(
        "compiled", "robot.compiled_joint_loop=true"
    )
    assert "compiling" not in run("pinocchio", "robot.compiled_joint_loop=false")
