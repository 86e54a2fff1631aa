"""``controller.compiled``: the closed loop with the EKF's compiled step, the controller's compiled
solvers and (on the free camera) the compiled motion and check is the NumPy loop to round-off,
says so in its summary, and compiles nothing inside its loop."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vscli.config import load_config
from vscli.control.controller import load_kernels
from vscli.estimation.ekf import load_kernel
from vscli.simulation import SimulationConfig, simulate_loop, summarise
from vscli.simulation.loop import load_rise_kernel
from vscli.simulation.plant import FreeCameraPlant

pytestmark = pytest.mark.skipif(load_rise_kernel()[0] is None, reason="numba missing")

PAPER = Path(__file__).resolve().parents[2] / "vscli" / "configs" / "paper_exp2.yaml"
COMPARED = ("rmse", "rmse_true", "lambda_T", "hidden_rise", "vc_vx", "vc_wz", "vd_hat_vx", "vd_hat_wz")


def _pair(path: Path | None, *sets: str) -> tuple[dict, dict, object, object]:
    runs = []
    for choice in ("false", "true"):
        cfg = load_config(SimulationConfig, path, [*sets, f"controller.compiled={choice}"])
        result = simulate_loop(cfg)
        runs.append((summarise(cfg, result), result))
    (a, ra), (b, rb) = runs
    return a, b, ra, rb


@pytest.mark.parametrize(
    ("path", "sets"),
    [
        (None, ("robot.kind=free_camera", "duration_s=8")),
        (PAPER, ("features.source=ideal", "duration_s=8")),  # the arm, a moving object
        (PAPER, ("features.source=ideal", "duration_s=8", "controller.use_ekf=false")),
    ],
)
def test_the_compiled_loop_is_the_numpy_loop(path: Path | None, sets: tuple[str, ...]) -> None:
    a, b, ra, rb = _pair(path, *sets)
    assert (a["ekf_step"], a["controller_solvers"], a["hidden_check"]) == ("numpy", "numpy", "numpy")
    assert (b["ekf_step"], b["controller_solvers"], b["hidden_check"]) == ("compiled", "compiled", "compiled")
    assert a["status"] == b["status"] == "completed"
    for column in COMPARED:
        want, got = np.asarray(ra.table[column]), np.asarray(rb.table[column])
        np.testing.assert_allclose(got, want, rtol=1e-8, atol=1e-12, err_msg=column)
    assert b["eq10_residual_m"] < 1e-14  # the exact step still holds to round-off


def test_the_compiled_loop_calls_the_layouts_its_warm_ups_loaded() -> None:
    """A run compiles no other specialisation of the EKF's, the controller's or the free
    camera's kernels (a first run after an install would otherwise compile one in its loop)."""
    from vscli.simulation import _check_kernel

    ekf_step = load_kernel()[0]
    solvers = load_kernels()[0]
    assert ekf_step is not None and solvers is not None
    dispatchers = [ekf_step, *solvers, _check_kernel.camera_poses, _check_kernel.period_rise]
    before = [list(d.signatures) for d in dispatchers]
    cfg = load_config(
        SimulationConfig, None, ["robot.kind=free_camera", "duration_s=7", "controller.compiled=true"]
    )
    assert simulate_loop(cfg).status == "completed"  # past t_f: the feed-forward's zero twist too
    assert [list(d.signatures) for d in dispatchers] == before
    assert all(len(b) == 1 for b in before)


def test_the_free_cameras_compiled_motion_is_its_numpy_motion() -> None:
    rng = np.random.default_rng(2)
    start = np.eye(4)
    start[:3, 3] = (0.1, -0.2, 0.3)
    for twist in (rng.normal(0, 0.5, 6), np.r_[0.01, 0.0, 0.02, 1e-7, 0.0, 0.0], np.zeros(6)):
        numpy_plant = FreeCameraPlant(start, limits=None)  # type: ignore[arg-type]
        compiled = FreeCameraPlant(start, limits=None)  # type: ignore[arg-type]
        from vscli.simulation._check_kernel import camera_poses

        compiled.kernel = camera_poses
        for _ in range(3):
            a, b = numpy_plant.apply(twist, 1 / 30, 33), compiled.apply(twist, 1 / 30, 33)
            np.testing.assert_allclose(b.poses, a.poses, rtol=0, atol=1e-15)
            np.testing.assert_allclose(compiled.camera_pose(), numpy_plant.camera_pose(), rtol=0, atol=1e-15)


@pytest.mark.slow
@pytest.mark.parametrize("use_ekf", ["true", "false"])
def test_paper_exp2_with_the_tracker_gives_the_numpy_loops_summary(use_ekf: str) -> None:
    """paper_exp2 as `vscli simulate` runs it (the tracker in the loop, 16 s, every kernel on
    `auto`, so compiled) against the same run with `controller.compiled=false`: every figure of
    the summary within 1e-8 (relative; issue 14 asks 1 %), the verdicts and checks alike."""
    a, b, _, _ = _pair(PAPER, f"controller.use_ekf={use_ekf}")
    assert b["ekf_step"] == b["controller_solvers"] == "compiled" and a["ekf_step"] == "numpy"
    assert (a["status"], a["outcome"], a["checks"]) == (b["status"], b["outcome"], b["checks"])
    skip = ("wall_s", "real_time_factor", "eq10_residual_m")  # timing; eq. (10) is round-off on both
    for key, want in a.items():
        if isinstance(want, float) and key not in skip and np.isfinite(want):
            assert b[key] == pytest.approx(want, rel=1e-8, abs=1e-15), key
    assert max(a["eq10_residual_m"], b["eq10_residual_m"]) < 1e-15


def test_kernels_that_fail_to_load_leave_the_numpy_path_and_say_why(monkeypatch: pytest.MonkeyPatch) -> None:
    """A broken compile of the EKF's or the controller's kernel (here: the kernel raising) is
    caught at the set-up: the run takes the NumPy step or solvers and the summary says why."""
    from vscli.control import _control_kernel
    from vscli.estimation import _ekf_kernel

    def broken(*args: object, **kwargs: object) -> None:
        raise RuntimeError("no locator available for file")

    monkeypatch.setattr(_ekf_kernel, "exact_step", broken)
    monkeypatch.setattr(_control_kernel, "feedforward", broken)
    cfg = load_config(
        SimulationConfig, None, ["robot.kind=free_camera", "duration_s=1", "controller.compiled=true"]
    )
    summary = summarise(cfg, simulate_loop(cfg))
    assert summary["status"] == "completed" and summary["hidden_check"] == "compiled"
    assert (summary["ekf_step"], summary["controller_solvers"]) == ("numpy", "numpy")
    assert (
        summary["ekf_step_note"]
        == summary["controller_solvers_note"]
        == "RuntimeError: no locator available for file"
    )
