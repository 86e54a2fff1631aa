"""The README's main command, end to end: ``vscli demo --out DIR``."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from vscli.cli.main import app

sys.path.insert(0, str(Path(__file__).resolve().parent / "report"))
from report_browser import assert_visible, open_report

# one worker builds the module fixture (pyproject: --dist loadgroup)
pytestmark = pytest.mark.xdist_group("demo")


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("demo") / "demo"
    result = CliRunner().invoke(app, ["demo", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert f"open {out / 'report' / 'report.html'}" in result.stdout
    return out


@pytest.mark.slow
def test_demo_runs_the_whole_pipeline(demo: Path) -> None:
    summary = json.loads((demo / "demo.json").read_text())
    assert summary["status"] == "ok"
    for step in ("sequence", "track", "estimate", "closed_loop_ekf", "closed_loop_no_ekf", "report"):
        for name in ("config.resolved.yaml", "meta.json", "summary.json"):
            assert (demo / step / name).is_file(), f"{step}/{name}"
    tracking = pd.read_csv(demo / "track" / "tracking.csv")
    assert tracking["ok"].mean() > 0.9, "the tracker follows the synthetic target"
    estimate = pd.read_csv(demo / "estimate" / "estimate.csv")
    assert {"vd_hat_vx", "vd_true_vx", "nis"} <= set(estimate.columns)
    # The paper's experiment 2: with the EKF in the command, the error bound is lower.
    with_ekf = json.loads((demo / "closed_loop_ekf" / "summary.json").read_text())
    without = json.loads((demo / "closed_loop_no_ekf" / "summary.json").read_text())
    assert with_ekf["rmse_max_after_approach"] < without["rmse_max_after_approach"]
    page = (demo / "report" / "report.html").read_text()
    for title in ("Tracking: track", "Velocity estimate: estimate", "Comparison of 2 closed-loop runs"):
        assert title in page


@pytest.mark.slow
@pytest.mark.browser
def test_demo_report_opens_in_headless_chromium(demo: Path, tmp_path: Path) -> None:
    view = open_report(demo / "report" / "report.html", tmp_path)
    assert_visible(view, min_images=12)


def test_demo_refuses_a_foreign_folder(tmp_path: Path) -> None:
    (tmp_path / "mine.txt").write_text("keep me")
    result = CliRunner().invoke(app, ["demo", "--out", str(tmp_path)])
    assert result.exit_code == 1
    assert "expected an empty folder or an earlier demo folder" in result.stderr
    assert (tmp_path / "mine.txt").read_text() == "keep me"
