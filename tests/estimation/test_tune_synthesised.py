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

pytestmark = pytest.mark.slow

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
        for variant, extra in (("paper", {}), ("tuned", {"tune": {"enabled": True}, "smooth": True})):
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


@pytest.mark.xfail(
    strict=True,
    reason="piecewise-constant teach-pendant motion: the random walk (19) misfits velocity steps. "
    "NEES inside 59% (not 60%): 0.5 s or more after a step 41% of it lies below the interval and "
    "none above (Γ is tuned to the steps' average rate), within 0.5 s of a step 22% above; the "
    "smoother, with the same random walk, spreads each step over both sides: 0.15 / 0.17 against "
    "the tuned 0.22 / 0.24 (0.69, not 0.5). With ideal features (white noise, NIS inside 93%) the "
    "same: NEES 48%, smoother 0.55 of the filter, so the tracker is not the cause; "
    "docs/estimation.md, known limits",
)
def test_piecewise_nees_and_the_smoother_halves_the_error_again(runs: dict[str, Any]) -> None:
    tuned = runs["piecewise"]["tuned"]
    assert tuned["consistency"]["nees"]["inside"] >= 0.6
    for part in ("relative_linear", "relative_angular"):
        assert tuned["smooth"]["rmse"]["unshifted"][part] <= 0.5 * tuned["rmse"]["unshifted"][part], part
