"""Start-up of ``vscli simulate``: what its process must not load (docs/performance.md, Round 6)."""

from __future__ import annotations

from pathlib import Path

from tests.fresh_imports import loaded_after

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def _simulate(out: Path, *overrides: str) -> str:
    """Statements that run ``vscli simulate paper_exp2 --out OUT --set …`` through the console
    entry point (the tracker in the loop) and fail unless it exits with 0."""
    argv = ["vscli", "simulate", str(CONFIGS / "paper_exp2.yaml"), "--out", str(out)]
    argv += [arg for o in overrides for arg in ("--set", o)]
    return (
        "from vscli.cli.main import main\n"
        f"sys.argv = {argv!r}\n"
        "try:\n"
        "    main()\n"
        "except SystemExit as done:\n"
        "    assert done.code in (0, None), done.code\n"
    )


def test_the_simulate_command_does_not_import_pandas_or_scipy_linalg(tmp_path: Path) -> None:
    """The whole command, imports and a run that writes timeseries.csv and summary.json, loads no
    pandas (0.3-0.4 s of its start-up; ``SimulationResult.table`` still gives a DataFrame to the
    callers that want one) and no scipy.linalg (0.2-0.3 s: the EKF's and the kinematics' LAPACK
    routines come from ``vscli._lapack``)."""
    out = tmp_path / "run"
    watched = ["pandas", "scipy.linalg", "scipy._lib._array_api"]
    assert loaded_after(_simulate(out, "duration_s=0.1"), watched) == []
    assert (out / "timeseries.csv").is_file() and (out / "summary.json").is_file()


def test_the_compiled_kernels_do_not_bring_scipy_linalg_back(tmp_path: Path) -> None:
    """numba, loaded for the compiled joint loop and plane fit (paper_exp2's default), checks for
    BLAS through ``scipy.linalg.cython_blas``: registered alone (``vscli._lapack``), so the 0.1-0.3 s
    of scipy.linalg stay out of the start-up."""
    out = tmp_path / "run"
    overrides = ("duration_s=0.1", "robot.compiled_joint_loop=true", "features.compiled_plane_fit=true")
    code = _simulate(out, *overrides) + (
        "import json\n"
        f"summary = json.loads(open({str(out / 'summary.json')!r}).read())\n"
        "assert (summary['joint_loop'], summary['plane_fit']) == ('compiled', 'compiled'), summary\n"
    )
    assert loaded_after(code, ["numba", "scipy.linalg", "pandas"]) == ["numba"]
