"""``robot.compiled_joint_loop``, ``features.compiled_plane_fit`` and ``controller.compiled``: which
kernels a run takes, and that the summary says so."""

from __future__ import annotations

import numpy as np
import pytest

from vscli.config import load_config
from vscli.errors import ConfigError
from vscli.simulation import SimulationConfig, simulate_loop, summarise
from vscli.simulation.config import (
    COMPILED_CHECK_SAVES_S,
    COMPILED_CONTROL_MIN_PERIODS,
    COMPILED_CONTROL_SAVES_S,
    COMPILED_JOINT_LOOP_SAVES_S,
    COMPILED_LOAD_S,
    COMPILED_LOOP_MIN_PERIODS,
    COMPILED_PLANE_FIT_SAVES_S,
)
from vscli.simulation.scenario import compiled_kernels, uses_compiled_loop


def _cfg(*overrides: str) -> SimulationConfig:
    return load_config(SimulationConfig, None, list(overrides))


def test_auto_compiles_only_runs_long_enough_for_the_load_to_pay() -> None:
    short = _cfg("duration_s=16")  # the paper's experiment length: 480 periods at 30 fps
    assert short.robot.compiled_joint_loop == "auto" and short.n_periods < COMPILED_LOOP_MIN_PERIODS
    assert short.features.source == "ideal" and not uses_compiled_loop(short)
    long = _cfg(f"duration_s={COMPILED_LOOP_MIN_PERIODS / 30.0}")
    assert long.n_periods >= COMPILED_LOOP_MIN_PERIODS and uses_compiled_loop(long)
    assert not uses_compiled_loop(_cfg("duration_s=60", "robot.kind=free_camera"))
    assert uses_compiled_loop(_cfg("duration_s=1", "robot.compiled_joint_loop=true"))
    assert not uses_compiled_loop(_cfg("duration_s=60", "robot.compiled_joint_loop=false"))


def test_with_the_tracker_the_two_kernels_pay_together() -> None:
    """The tracker's plane fit adds its saving to the joint loop's (and to what the controller's
    kernels and the compiled check save): paper_exp2 (480 periods, the tracker on the arm) is
    past their joint break-even, not past it without the plane fit or without the joint loop."""
    shared = COMPILED_CHECK_SAVES_S + COMPILED_CONTROL_SAVES_S
    all_of_them = shared + COMPILED_JOINT_LOOP_SAVES_S + COMPILED_PLANE_FIT_SAVES_S
    tracker = ("features.source=tracker",)
    paper = _cfg(*tracker, "duration_s=16")
    assert paper.n_periods * all_of_them >= COMPILED_LOAD_S
    assert paper.n_periods * (shared + COMPILED_JOINT_LOOP_SAVES_S) < COMPILED_LOAD_S
    assert compiled_kernels(paper) == (True, True, True)
    none = (False, False, False)
    # one kernel set to false: the others' savings alone are weighed
    assert compiled_kernels(_cfg(*tracker, "duration_s=16", "features.compiled_plane_fit=false")) == none
    assert compiled_kernels(_cfg(*tracker, "duration_s=16", "robot.compiled_joint_loop=false")) == none
    # one set to true: numba is loaded anyway, so the auto ones run compiled whatever the length
    for key in ("robot.compiled_joint_loop", "features.compiled_plane_fit", "controller.compiled"):
        assert compiled_kernels(_cfg(*tracker, "duration_s=1", f"{key}=true")) == (True, True, True), key
    assert compiled_kernels(_cfg(*tracker, "duration_s=1")) == none
    # the free camera has no joint loop: the plane fit and the controller's kernels, from their
    # own break-even
    free = ("robot.kind=free_camera", *tracker)
    assert compiled_kernels(_cfg(*free, "duration_s=16")) == none
    fit = shared + COMPILED_PLANE_FIT_SAVES_S
    assert compiled_kernels(_cfg(*free, f"duration_s={COMPILED_LOAD_S / fit / 30 + 0.1}")) == (
        False,
        True,
        True,
    )
    # the pixel lift has no plane fit; ideal features neither
    assert compiled_kernels(_cfg(*tracker, "duration_s=16", "features.tracking.lift.mode=pixel")) == none
    assert compiled_kernels(_cfg("duration_s=16", "features.compiled_plane_fit=true")) == none
    # ideal features on the free camera: the controller's kernels alone, from theirs
    ideal = _cfg("robot.kind=free_camera", f"duration_s={COMPILED_CONTROL_MIN_PERIODS / 30.0}")
    assert ideal.n_periods >= COMPILED_CONTROL_MIN_PERIODS and compiled_kernels(ideal) == (False, False, True)
    assert compiled_kernels(_cfg("robot.kind=free_camera", "duration_s=16")) == none
    # the classic controller with the Euler model: nothing for the controller's kernels to run
    classic = ("controller.kind=classic", "controller.ekf.model=euler", "controller.compiled=true")
    assert compiled_kernels(_cfg("robot.kind=free_camera", *classic)) == none


@pytest.mark.parametrize(
    "key", ["robot.compiled_joint_loop", "features.compiled_plane_fit", "controller.compiled"]
)
def test_a_bad_choice_is_refused(key: str) -> None:
    with pytest.raises(
        ConfigError, match=rf"{key.replace('.', chr(92) + '.')}: .*expected true, false or auto"
    ):
        _cfg(f"{key}=sometimes")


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


@pytest.mark.parametrize(("choice", "ran"), [("false", "numpy"), ("true", "compiled")])
def test_the_summary_names_the_plane_fit_that_ran_and_both_fits_agree(choice: str, ran: str) -> None:
    """With the tracker in the loop, ``plane_fit`` says which fit ran; ideal features have none.
    The two fits give the same plane to round-off, so the same run to far within the tracker's
    noise (here 1e-9 m in every feature)."""
    if ran == "compiled":
        pytest.importorskip("numba")
    base = ("features.source=tracker", "duration_s=0.5", "robot.compiled_joint_loop=false")
    cfg = _cfg(*base, f"features.compiled_plane_fit={choice}")
    result = simulate_loop(cfg)
    summary = summarise(cfg, result)
    assert summary["plane_fit"] == ran and summary["plane_fit_note"] is None
    assert summary["joint_loop"] == "pinocchio"
    other = _cfg(*base, f"features.compiled_plane_fit={'true' if choice == 'false' else 'false'}")
    twin = simulate_loop(other).timeseries
    columns = [c for c in result.timeseries.columns if c[0] == "s" and c[1].isdigit()]  # s1_x ...
    assert len(columns) == 3 * cfg.target.n_features and len(twin) == len(result.timeseries) == cfg.n_periods
    a, b = result.timeseries[columns], twin[columns]
    assert np.all(np.isfinite(a)) and float(np.max(np.abs(a - b))) < 1e-9
    assert summarise(_cfg("duration_s=0.2"), simulate_loop(_cfg("duration_s=0.2")))["plane_fit"] is None


def test_a_plane_kernel_that_fails_to_load_leaves_the_numpy_fit(monkeypatch: pytest.MonkeyPatch) -> None:
    """A broken compile (here: the kernel raising) is caught at the set-up: the run takes the NumPy
    fit and the summary says why."""
    kernel = pytest.importorskip("vscli.tracking._plane_kernel")

    def broken(*args: object, **kwargs: object) -> None:
        raise RuntimeError("no locator available for file")

    monkeypatch.setattr(kernel, "fit_plane_columns", broken)
    cfg = _cfg("features.source=tracker", "duration_s=0.2", "features.compiled_plane_fit=true")
    summary = summarise(cfg, simulate_loop(cfg))
    assert summary["status"] == "completed"
    assert summary["plane_fit"] == "numpy"
    assert summary["plane_fit_note"] == "RuntimeError: no locator available for file"


def test_with_a_distorted_lens_the_summary_says_the_numpy_fit_ran() -> None:
    """A distorted lens: the tracker undistorts whole frames and lifts them itself, with the NumPy
    fit, so the compiled fit does not apply and the summary must not claim it ran."""
    lens = "camera.distortion=[-0.05, 0.0, 0.0, 0.0, 0.0]"
    cfg = _cfg("features.source=tracker", "duration_s=0.2", lens, "features.compiled_plane_fit=true")
    assert compiled_kernels(cfg)[:2] == (False, False)
    summary = summarise(cfg, simulate_loop(cfg))
    assert summary["status"] == "completed"
    assert summary["plane_fit"] == "numpy"
    assert "distorted lens" in summary["plane_fit_note"]
    # auto weighs no plane-fit saving for such a run
    long = _cfg("features.source=tracker", "duration_s=16", lens)
    assert compiled_kernels(long) == (False, False, False)
