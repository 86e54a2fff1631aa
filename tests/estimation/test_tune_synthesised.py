"""``--tune`` and ``--smooth`` on sequences rendered by the synthesiser and tracked (slow).

Two motions, 10 s at 30 fps, 320x240, the ZNCC tracker: the object moved by hand in front of a
still camera (``handheld``), and the camera moved like a teach pendant (piecewise-constant
translation, replayed from a pose file, looking at the target) in front of a fixed object.
Scores: unshifted relative RMSE (error-norm RMS / truth-norm RMS after 2 s), NIS mean per degree
of freedom, NEES inside its 95% interval, the smoothed estimate's lag.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from vscli.estimation.config import EstimateConfig
from vscli.estimation.run import run_estimation

# one worker builds the module fixture (pyproject: --dist loadgroup)
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("tune_synthesised")]

STUDENT_T = "student_t"
SMALL_CAMERA = {"fx": 307.5, "fy": 307.5, "cx": 160.0, "cy": 120.0, "width": 320, "height": 240}
T = 1 / 30


def _teach_pendant(path: Path) -> Path:
    """A TUM pose file (100 Hz) translating at a constant velocity per 2 s segment."""
    velocities = [
        (0.04, 0, 0),
        (0, -0.03, 0.02),
        (-0.03, 0.02, -0.03),
        (0.02, 0.03, 0.0),
        (-0.03, -0.02, 0.01),
    ]
    p = np.zeros(3)
    lines = []
    for i in range(1200):
        t = i / 100
        v = np.array(velocities[min(int(t // 2.0), len(velocities) - 1)])
        lines.append(f"{t:.3f} {p[0]:.6f} {p[1]:.6f} {p[2]:.6f} 0 0 0 1")
        p = p + v / 100
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, dict[str, Any]]]:
    root = tmp_path_factory.mktemp("tune")
    scenes = {
        "handheld": {"camera_motion": {"kind": "static"}, "object_motion": {"kind": "handheld"}},
        "piecewise": {
            "camera_motion": {
                "kind": "replay",
                "trajectory": str(_teach_pendant(root / "pendant.txt")),
                "scale": 1.0,
                "rotation_scale": 0.0,
            }
        },
    }
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for name, motion in scenes.items():
        scene = {"duration_s": 10.0, "camera": SMALL_CAMERA, **motion}
        out[name] = {}
        variants: tuple[tuple[str, dict[str, Any]], ...] = (
            ("paper", {}),
            ("tuned", {"tune": {"enabled": True}, "smooth": True}),
            ("robust", {"tune": {"enabled": True}, "smooth": True, "smoother": {"process_noise": STUDENT_T}}),
        )
        for variant, extra in variants:
            folder = root / f"{name}_{variant}"
            run_estimation(EstimateConfig(scene=scene, features="tracked", **extra), folder)
            out[name][variant] = json.loads((folder / "metrics.json").read_text())
    return out


@pytest.mark.parametrize("motion", ["handheld", "piecewise"])
def test_tuned_filter_halves_the_paper_error_and_is_consistent(runs: dict[str, Any], motion: str) -> None:
    """Measured (unshifted relative RMSE, linear / angular): hand-held 0.78 / 0.79 -> 0.21 / 0.21,
    teach pendant 0.61 / 0.65 -> 0.22 / 0.24; NIS per dof 0.88 and 0.91."""
    paper, tuned = runs[motion]["paper"], runs[motion]["tuned"]
    for part in ("relative_linear", "relative_angular"):
        assert tuned["rmse"]["unshifted"][part] <= 0.5 * paper["rmse"]["unshifted"][part], part
    assert 0.5 <= tuned["consistency"]["nis"]["mean_per_dof"] <= 2.0
    # the smoother has no lag worth a frame and beats the causal filter
    for part in ("linear", "angular"):
        assert abs(tuned["smooth"]["lag_ms"][part]) <= 1e3 * T, part
        assert (
            tuned["smooth"]["rmse"]["unshifted"][f"relative_{part}"]
            < tuned["rmse"]["unshifted"][f"relative_{part}"]
        )


def test_handheld_nees_and_the_smoother_halves_the_error_again(runs: dict[str, Any]) -> None:
    """Measured: NEES inside 77%; smoothed 0.07 / 0.07 against the tuned 0.21 / 0.21."""
    tuned = runs["handheld"]["tuned"]
    assert tuned["consistency"]["nees"]["inside"] >= 0.6
    for part in ("relative_linear", "relative_angular"):
        assert tuned["smooth"]["rmse"]["unshifted"][part] <= 0.5 * tuned["rmse"]["unshifted"][part], part


@pytest.mark.parametrize("motion", ["handheld", "piecewise"])
def test_the_student_t_smoother_halves_the_tuned_error(runs: dict[str, Any], motion: str) -> None:
    """``smoother.process_noise: student_t`` (ν estimated): the velocity steps of the teach pendant
    become single large increments, the hand-held motion keeps the Gaussian smoother's accuracy.
    Measured (unshifted relative RMSE, linear / angular, against the tuned causal filter): teach
    pendant 0.048 / 0.049 against 0.22 / 0.25 (0.22 / 0.20; the Gaussian smoother 0.69), ν 3.9;
    hand-held 0.068 / 0.068 against 0.21 / 0.21 (0.33 / 0.32), ν 14.8."""
    tuned, robust = runs[motion]["tuned"], runs[motion]["robust"]
    assert robust["smooth"]["model"]["process_noise"] == "student_t"
    assert robust["smooth"]["model"]["converged"]
    for part in ("linear", "angular"):
        assert abs(robust["smooth"]["lag_ms"][part]) <= 1e3 * T, part
        rel = f"relative_{part}"
        assert robust["smooth"]["rmse"]["unshifted"][rel] <= 0.5 * tuned["rmse"]["unshifted"][rel], part
    # the causal filter is the same filter: the smoother's model does not change it
    assert robust["rmse"] == tuned["rmse"]


@pytest.mark.xfail(
    strict=True,
    reason="piecewise-constant teach-pendant motion: the causal filter's random walk (19) misfits "
    "velocity steps. NEES inside 59% (not 60%): 0.5 s or more after a step 41% of it lies below "
    "the interval and none above (Γ is tuned to the steps' average rate), within 0.5 s of a step "
    "22% above. With ideal features (white noise, NIS inside 93%) the same: NEES 48%, so the "
    "tracker is not the cause; the offline Student-t smoother fixes the smoothed estimate (above), "
    "a causal filter would need a jump model (IMM); docs/estimation.md, known limits",
)
def test_piecewise_nees(runs: dict[str, Any]) -> None:
    assert runs["piecewise"]["tuned"]["consistency"]["nees"]["inside"] >= 0.6


def test_the_gaussian_smoother_on_steps_stays_above_half(runs: dict[str, Any]) -> None:
    """The known limit the Student-t smoother answers, pinned: the RTS smoother under the random
    walk spreads each step over both sides (measured 0.15 / 0.17 against 0.22 / 0.24, 0.69)."""
    tuned = runs["piecewise"]["tuned"]
    ratio = [
        tuned["smooth"]["rmse"]["unshifted"][f"relative_{p}"] / tuned["rmse"]["unshifted"][f"relative_{p}"]
        for p in ("linear", "angular")
    ]
    assert all(0.5 < r < 1.0 for r in ratio), ratio
