"""No silent wrong answers on real photographs: a homography flagged ``ok`` is right to a few px.

The cases (templates, ground truth, the plain OpenCV reference) are those of
``benchmarks/bench_real.py``, loaded from it so that the test and the benchmark judge the same
thing. A silent wrong answer is ``ok = 1`` with e_AL > 5 px; where the OpenCV reference (SIFT,
ratio test, USAC_MAGSAC, findTransformECC) is within 3 px, ``zncc-ic`` must track the frame with
e_AL at most the reference's + 0.5 px.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from vscli.recordings.sequence import Frame
from vscli.tracking.config import TrackConfig
from vscli.tracking.tracker import Tracker

# one worker builds the module fixture (pyproject: --dist loadgroup)
pytestmark = pytest.mark.xdist_group("real_verification")

WRONG_PX = 5.0
REPO = Path(__file__).resolve().parents[2]


def _bench() -> ModuleType:
    name = "bench_real"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, REPO / "benchmarks" / "bench_real.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def bench(shared_data: Path) -> ModuleType:
    return _bench()


def _case(bench: ModuleType, name: str) -> Any:
    cases = bench.graffiti_cases() if name.startswith("graffiti") else bench.pair_cases(names=(name[6:],))
    return next(c for c in cases if c.name == name)


def _assert_no_silent_wrong(rows: list[dict[str, Any]], where: str) -> None:
    for k, row in enumerate(rows):
        assert not (row["ok"] and row["e_al"] > WRONG_PX), (
            f"{where} frame {k}: ok = 1 with e_AL {row['e_al']:.1f} px (ZNCC {row['zncc']:.2f})"
        )


@pytest.mark.parametrize("method", ["zncc-ic", "ssd-ic"])
def test_the_stalled_fit_on_adam_is_not_reported_as_tracked(bench: ModuleType, method: str) -> None:
    """The issue's case: tracked from the target image, the fit stalls in a poor local optimum
    (ZNCC 0.6, e_AL 53-66 px); the verification sends the frame to keypoints matched in it, and
    the frame is tracked right, in the same frame."""
    case = _case(bench, "pairs/adam")
    rows = bench.run_tracker(case, method)
    _assert_no_silent_wrong(rows, f"adam {method}")
    assert rows[1]["ok"] and rows[1]["e_al"] < 2.0, rows[1]
    assert rows[1]["reinit"]  # the pose came from the keypoints of that very frame


def test_without_verification_the_stalled_fit_would_pass(bench: ModuleType) -> None:
    """The check above is not vacuous: with ``verify: score`` (the old behaviour: zncc_min only)
    the same frame comes back ok = 1 and wrong by tens of pixels."""
    case = _case(bench, "pairs/adam")
    rows = bench.run_tracker(case, "zncc-ic", TrackConfig.model_validate({"verify": "score"}))
    assert rows[1]["ok"] and rows[1]["e_al"] > 20.0, rows[1]


def test_a_fit_that_did_not_converge_is_doubted(bench: ModuleType) -> None:
    """An alignment stopped by its iteration cap far from the optimum (one iteration per level,
    from the target's pose to graffiti 2) is never accepted on its score alone."""
    case = _case(bench, "graffiti/1-2")
    cfg = TrackConfig.model_validate({"max_iterations": 1, "search_below_zncc": 0.0})
    tracker = Tracker(case.target, bench.camera_for(case.frames), cfg)
    first = tracker.step(Frame(0, case.frames[0], None))
    assert first.ok
    fit = tracker._track(case.frames[1])
    assert fit.doubt is not None or fit.problem is not None


@pytest.mark.slow
@pytest.mark.parametrize("method", ["zncc-ic", "ssd-ic"])
def test_no_silent_wrong_answer_on_any_real_pair(bench: ModuleType, method: str) -> None:
    cases = [c for c in bench.pair_cases() + bench.graffiti_cases() if c.kind == "pair"]
    assert len(cases) == 11
    for case in cases:
        _assert_no_silent_wrong(bench.run_tracker(case, method), f"{case.name} {method}")


@pytest.mark.slow
@pytest.mark.parametrize("method", ["zncc-ic", "ssd-ic"])
def test_no_silent_wrong_answer_frame_to_frame_through_graffiti(bench: ModuleType, method: str) -> None:
    case = _case(bench, "graffiti/seq")
    rows = bench.run_tracker(case, method)
    _assert_no_silent_wrong(rows, f"graffiti 1..6 {method}")
    assert all(r["ok"] for r in rows[:4])  # 1..4 are within keypoint and template reach


@pytest.mark.slow
def test_zncc_ic_tracks_every_pair_the_opencv_reference_gets(bench: ModuleType) -> None:
    cases = [c for c in bench.pair_cases() + bench.graffiti_cases() if c.kind == "pair"]
    checked = 0
    for case in cases:
        ref = bench.run_reference(case)[1]
        if not ref["e_al"] <= 3.0:
            continue
        checked += 1
        row = bench.run_tracker(case, "zncc-ic")[1]
        assert row["ok"], f"{case.name}: lost ({row['message']}) where OpenCV is within {ref['e_al']:.2f} px"
        assert row["e_al"] <= ref["e_al"] + 0.5, f"{case.name}: {row['e_al']:.2f} vs {ref['e_al']:.2f} px"
    assert checked >= 6


def _tum_pair(folder: Path, target_rgb: np.ndarray, frame_rgb: np.ndarray, poly: np.ndarray) -> Path:
    import cv2

    folder.mkdir(parents=True)
    h, w = frame_rgb.shape[:2]
    for k, img in enumerate((target_rgb, frame_rgb)):
        cv2.imwrite(str(folder / f"{k}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    (folder / "rgb.txt").write_text("# rgb\n0.000000 0.png\n0.033333 1.png\n")
    cam = {"fx": float(w), "fy": float(w), "cx": w / 2.0, "cy": h / 2.0, "width": w, "height": h}
    (folder / "camera.yaml").write_text(yaml.safe_dump(cam))
    target = {"image": "0.png", "template": poly.tolist(), "features": [poly.mean(axis=0).tolist()]}
    (folder / "target.yaml").write_text(yaml.safe_dump(target))
    return folder


@pytest.mark.slow
def test_low_texture_rocket_through_the_cli_every_trial_within_1px(tmp_path: Path) -> None:
    """scikit-image rocket, 5 px corner perturbation, 20 trials, ``vscli track`` on a two-frame
    depth-less TUM folder: after the keypoint initialisation the next frame runs the whole
    pyramid (no motion estimate yet), so no trial stalls at full resolution."""
    import pandas as pd

    from vscli.cli.main import app

    bench = _bench()
    runner = CliRunner()
    errors = []
    for case in bench.rocket_cases(20):
        seq = _tum_pair(tmp_path / case.name, case.frames[0], case.frames[1], case.target.template_px)
        out = tmp_path / f"{case.name}-run"
        result = runner.invoke(app, ["track", str(seq), "--out", str(out)])
        assert result.exit_code == 0, result.output
        table = pd.read_csv(out / "tracking.csv")
        assert int(table["ok"].iloc[1]) == 1, table["reason"].iloc[1]
        H = table[[f"h{i}{j}" for i in range(3) for j in range(3)]].to_numpy()[1].reshape(3, 3)
        errors.append(bench.e_al(H, case.truth[1], case.target.template_px))
    assert max(errors) < 1.0, errors
