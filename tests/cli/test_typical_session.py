"""The README's typical session, with shipped config names, from an empty folder outside the
repository (shortened runs): every command exits 0 and writes its results."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

SESSION = [
    ["dataset", "synth", "--out", "datasets/handheld", "--set", "duration_s=1"],
    ["dataset", "info", "datasets/handheld"],
    ["track", "datasets/handheld", "--out", "reports/track"],
    ["estimate", "reports/track", "--out", "reports/estimate"],
    ["simulate", "paper_exp2", "--out", "reports/exp2", "--set", "duration_s=1"],
    [
        "simulate",
        "paper_exp2",
        "--out",
        "reports/exp2-noekf",
        "--set",
        "controller.use_ekf=false",
        "--set",
        "duration_s=1",
    ],
    ["report", "reports/exp2", "reports/exp2-noekf", "--out", "reports/exp2-report"],
    [
        "batch",
        "sweep_ekf",
        "--out",
        "reports/sweep",
        "--jobs",
        "2",
        "--set",
        "seeds=[1]",
        "--set",
        "base.duration_s=0.5",
    ],
    ["report", "reports/sweep", "--out", "reports/sweep-report"],
    ["config", "list"],
    ["config", "dump", "paper_exp2", "-o", "mine.yaml"],
    [
        "simulate",
        "mine.yaml",
        "--out",
        "reports/mine",
        "--set",
        "duration_s=0.2",
        "--set",
        "features.source=ideal",
    ],
]


@pytest.mark.slow
def test_typical_session_from_an_empty_folder(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    assert not (tmp_path / "configs").exists()
    for args in SESSION:
        done = subprocess.run(
            [sys.executable, "-m", "vscli", *args], cwd=tmp_path, env=env, capture_output=True, text=True
        )
        assert done.returncode == 0, f"vscli {' '.join(args)}: {done.stderr}"
    for path in (
        "reports/exp2/summary.json",
        "reports/exp2-report/report.html",
        "reports/sweep/summary.csv",
        "reports/sweep-report/report.html",
        "reports/mine/timeseries.csv",
    ):
        assert (tmp_path / path).is_file(), path
