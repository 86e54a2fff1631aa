"""Sweeps: planning, parallel runs, resuming after a kill, failures, Dask, bad input."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
import yaml
from typer.testing import CliRunner

from vscli.batch import SweepConfig, load_sweep, plan_sweep, run_sweep
from vscli.cli.main import app
from vscli.errors import BatchError, ConfigError

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
# The tiny kind beside this file, importable by workers by its plain module name.
sys.path.insert(0, str(HERE))
import batch_tiny_kind  # noqa: E402, F401  (registers the "tiny" kind)


def _sweep(**kwargs: object) -> SweepConfig:
    data: dict[str, object] = {"kind": "tiny", "base": {"duration_s": 1.0}}
    data.update(kwargs)
    return SweepConfig.model_validate(data)


TWELVE = {"grid": {"oscillator.omega": [1.0, 2.0, 3.0], "oscillator.zeta": [0.1, 0.3]}, "seeds": [1, 2]}


def test_plan_expands_grid_zip_and_seeds_with_readable_ids() -> None:
    runs = plan_sweep(
        _sweep(
            grid={"oscillator.omega": [1.0, 2.0]},
            zip={"oscillator.zeta": [0.1, 0.2], "duration_s": [1, 2]},
            seeds=[0, 7],
        )
    )
    assert len(runs) == 2 * 2 * 2
    assert runs[0].run_id == "run-000__oscillator.omega=1.0__oscillator.zeta=0.1__duration_s=1__seed=0"
    last = runs[-1]
    assert last.overrides == {"oscillator.omega": 2.0, "oscillator.zeta": 0.2, "duration_s": 2, "seed": 7}
    assert last.config.oscillator.omega == 2.0 and last.config.seed == 7 and last.config.duration_s == 2
    assert len({r.run_id for r in runs}) == len(runs)
    assert [r.run_id for r in plan_sweep(_sweep(**TWELVE))] == [
        r.run_id for r in plan_sweep(_sweep(**TWELVE))
    ]


def test_base_path_is_relative_to_the_sweep_file(tmp_path: Path) -> None:
    (tmp_path / "configs").mkdir()
    (tmp_path / "configs" / "base.yaml").write_text("duration_s: 0.5\n")
    sweep_file = tmp_path / "configs" / "sweep.yaml"
    sweep_file.write_text(yaml.safe_dump({"kind": "tiny", "base": "base.yaml", "seeds": [1, 2]}))
    runs = plan_sweep(load_sweep(sweep_file))
    assert [r.config.duration_s for r in runs] == [0.5, 0.5]


def test_a_bare_base_name_is_a_shipped_config_unless_a_file_beside_the_sweep(tmp_path: Path) -> None:
    """``base: paper_exp2`` names the shipped config, as on the command line; a file of that name
    beside the sweep wins; an unknown name is one line naming the sweep file and the key."""
    sweep_file = tmp_path / "sweep.yaml"
    sweep_file.write_text(yaml.safe_dump({"kind": "simulate", "base": "paper_exp2", "seeds": [1]}))
    runs = plan_sweep(load_sweep(sweep_file))
    assert runs[0].config.robot.kind == "iiwa7" and runs[0].config.duration_s == 16.0
    (tmp_path / "paper_exp2").write_text("duration_s: 0.5\n")
    assert plan_sweep(load_sweep(sweep_file))[0].config.duration_s == 0.5
    sweep_file.write_text(yaml.safe_dump({"kind": "simulate", "base": "paper_exp3"}))
    expected = r"sweep\.yaml: base: paper_exp3: config file not found; did you mean paper_exp2\?$"
    with pytest.raises(ConfigError, match=expected):
        load_sweep(sweep_file)


@pytest.mark.parametrize(
    ("sweep", "message"),
    [
        ({"grid": {"oscillator.omegaa": [1.0]}}, "'omegaa' is not a key of oscillator"),
        ({"grid": {"controller.use_ekf": [True]}}, "'controller' is not a key of the top level"),
        ({"grid": {"duration_s.x": [1]}}, "duration_s is a value, not a section"),
        ({"grid": {}}, "grid: expected at least one key"),
        ({"grid": {"oscillator.omega": []}}, "grid.oscillator.omega: expected a non-empty list"),
        ({"zip": {"oscillator.omega": [1.0, 2.0], "seed": [1]}}, "zip: expected lists of the same length"),
        (
            {"grid": {"oscillator.omega": [-1.0]}},
            "run-000__oscillator.omega=-1.0: oscillator.omega: expected a value greater than 0, got -1.0",
        ),
        ({"kind": "nope", "seeds": [1]}, "kind: expected one of"),
    ],
)
def test_bad_sweeps_are_refused_before_anything_runs(
    tmp_path: Path, sweep: dict[str, object], message: str
) -> None:
    with pytest.raises(BatchError, match=message) as info:
        run_sweep(_sweep(**sweep), tmp_path / "out")
    assert "\n" not in str(info.value)
    assert not (tmp_path / "out").exists()


FREE = {"duration_s": 1.5, "robot": {"kind": "free_camera"}, "controller": {"t_f": 2.0}}
# controller.t_f = 1 s is valid config but the default approach then needs more speed than the
# camera limits allow: the simulate runner raises SimulationError at run time.
SIM_TWELVE = {
    "grid": {"controller.use_ekf": [True, False], "controller.t_f": [2.0, 3.0, 1.0]},
    "seeds": [1, 2],
}
TIMING = ("wall_s", "real_time_factor", "time_ms_per_period")


def _simulate(**kwargs: object) -> SweepConfig:
    data: dict[str, object] = {"kind": "simulate", "base": FREE}
    data.update(kwargs)
    return SweepConfig.model_validate(data)


def _without_timing(table: pd.DataFrame) -> pd.DataFrame:
    return table[[c for c in table.columns if not any(w in c for w in TIMING)]]


@pytest.mark.slow
def test_twelve_simulations_in_two_processes_with_failures_recorded(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    table = run_sweep(_simulate(**SIM_TWELVE), out, jobs=2)
    assert len(table) == 12
    failed = table[table["status"] == "failed"]
    assert len(failed) == 4 and set(failed["controller.t_f"]) == {1.0}
    assert failed["error"].str.startswith("SimulationError: controller.t_f:").all()
    for run_id in failed["run_id"]:
        assert "SimulationError" in (out / run_id / "error.txt").read_text()
        assert not (out / run_id / "summary.json").exists()
    ok = table[table["status"] == "ok"]
    assert (ok["summary.status"] == "completed").all()
    for _, row in ok.iterrows():
        summary = json.loads((out / row["run_id"] / "summary.json").read_text())
        assert row["rmse"] == pytest.approx(summary["rmse"])
        assert row["checks.applied_gain_below_max"] == summary["checks"]["applied_gain_below_max"]
        assert row["outcome"] == summary["outcome"]
    on_disk = pd.read_csv(out / "summary.csv")
    assert list(on_disk["run_id"]) == list(table["run_id"])
    assert {"run_id", "status", "error", "controller.use_ekf", "controller.t_f", "seed"} <= set(
        on_disk.columns
    )
    # A rerun redoes only the failed runs (they have no summary.json); they fail again.
    again = run_sweep(_simulate(**SIM_TWELVE), out, jobs=1)
    assert sorted(again.attrs["executed"]) == sorted(failed["run_id"])
    pd.testing.assert_frame_equal(_without_timing(again), _without_timing(table))


def test_rerun_skips_completed_runs_and_redoes_changed_ones(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    first = run_sweep(_sweep(grid={"oscillator.omega": [1.0, 2.0]}, seeds=[1]), out)
    assert len(first.attrs["executed"]) == 2
    stamp = (out / first["run_id"][0] / "meta.json").read_text()
    again = run_sweep(_sweep(grid={"oscillator.omega": [1.0, 2.0]}, seeds=[1]), out)
    assert again.attrs["executed"] == [] and len(again.attrs["skipped"]) == 2
    assert (out / first["run_id"][0] / "meta.json").read_text() == stamp
    changed = run_sweep(
        _sweep(base={"duration_s": 1.5}, grid={"oscillator.omega": [1.0, 2.0]}, seeds=[1]), out
    )
    assert len(changed.attrs["executed"]) == 2, "a changed base config reruns every run"


def test_simulate_sweep_records_each_runs_outcome_beside_its_status(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    base = {"duration_s": 0.3, "robot": {"kind": "free_camera"}}
    table = run_sweep(_simulate(base=base, grid={"controller.kind": ["proposed", "classic"]}, seeds=[1]), out)
    on_disk = pd.read_csv(out / "summary.csv")
    assert list(on_disk.columns[:5]) == ["run_id", "status", "error", "outcome", "outcome_cause"]
    for _, row in table.iterrows():
        summary = json.loads((out / row["run_id"] / "summary.json").read_text())
        assert row["outcome"] == summary["outcome"] and row["outcome"] in ("converged", "bounded")
        assert row["outcome_cause"] == ""


def test_cli_names_the_runs_that_finished_without_doing_the_task(tmp_path: Path) -> None:
    """A run that stops (the object leaves the view) finishes with status ok: the CLI's line must
    not read as "all good" ("0 failed" alone did), it counts the outcomes and names the run."""
    sweep_file = tmp_path / "sweep.yaml"
    base = {"duration_s": 1.0, "robot": {"kind": "free_camera"}, "object": {"motion": "conveyor"}}
    grid = {"object.velocity_mps": [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]}  # 1 m/s: out of view at 0.13 s
    sweep_file.write_text(yaml.safe_dump({"kind": "simulate", "base": base, "grid": grid}))
    result = CliRunner().invoke(app, ["batch", str(sweep_file), "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    assert "2 runs: 2 ran, 0 already done, 0 failed; outcomes: 1 bounded, 1 stopped" in result.stdout
    assert "1 with a failed check" in result.stdout
    assert "stopped: run-001__object.velocity_mps=1.0-0.0-0.0: target out of view" in result.stderr
    assert "check dV_within_bound false in 1 run(s): run-001" in result.stderr
    # where it broke, from the run's check_notes: the object moves from the start
    assert "(1 of them only while the object moves: check_notes.dV_within_bound)" in result.stderr
    table = pd.read_csv(tmp_path / "out" / "summary.csv")
    assert list(table["status"]) == ["ok", "ok"] and list(table["outcome"]) == ["bounded", "stopped"]
    # the verdicts of a resumed sweep come from the earlier runs' summaries, the same
    again = CliRunner().invoke(app, ["batch", str(sweep_file), "--out", str(tmp_path / "out")])
    assert "0 ran, 2 already done, 0 failed; outcomes: 1 bounded, 1 stopped" in again.stdout
    assert "stopped: run-001" in again.stderr


def test_sweep_verdicts_leave_failed_runs_and_kinds_without_an_outcome_out() -> None:
    from vscli.batch import sweep_verdicts

    table = pd.DataFrame(
        {
            "run_id": ["a", "b", "c", "d"],
            "status": ["ok", "failed", "ok", "ok"],
            "outcome": ["converged", "", "diverged", ""],
            "outcome_cause": ["", "", "error left the envelope", ""],
            "checks.x": [True, None, False, None],
        }
    )
    verdicts = sweep_verdicts(table)
    assert verdicts["outcomes"] == {"converged": 1, "diverged": 1}
    assert verdicts["bad"] == [("c", "diverged", "error left the envelope")]
    assert verdicts["failed_checks"] == [("c", ["x"])]
    tiny = sweep_verdicts(pd.DataFrame({"run_id": ["a"], "status": ["ok"], "outcome": [""]}))
    assert tiny == {"outcomes": {}, "consistency": {}, "bad": [], "failed_checks": []}
    estimates = pd.DataFrame(
        {
            "run_id": ["a", "b", "c"],
            "status": ["ok", "ok", "failed"],
            "verdict": ["unknown", "consistent", ""],
        }
    )
    assert sweep_verdicts(estimates)["consistency"] == {"unknown": 1, "consistent": 1}


def _completed_runs(out: Path) -> set[str]:
    # Run folders that landed (not the hidden staging folders of runs still being written).
    return {p.name for p in out.iterdir() if not p.name.startswith(".") and (p / "summary.json").is_file()}


@pytest.mark.slow
def test_killed_sweep_resumes_with_only_the_missing_runs(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    sweep_file = tmp_path / "sweep.yaml"
    base = {"duration_s": 8.0, "controller": {"t_f": 3.0}}  # the iiwa 7: ~0.5 s a run
    grid = {"controller.use_ekf": [True, False], "object.motion": ["static", "conveyor", "handheld"]}
    sweep_file.write_text(yaml.safe_dump({"kind": "simulate", "base": base, "grid": grid, "seeds": [1, 2]}))
    command = [sys.executable, "-m", "vscli", "batch", str(sweep_file), "--out", str(out), "--jobs", "2"]
    proc = subprocess.Popen(command, start_new_session=True, stdout=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and proc.poll() is None:
            if out.is_dir() and len(_completed_runs(out)) >= 3:
                break
            time.sleep(0.02)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its worker processes
        proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the sweep was still running when killed"
    time.sleep(0.5)  # let the killed workers' files settle
    done_before = _completed_runs(out)
    assert 3 <= len(done_before) < 12
    stamps = {r: (out / r / "meta.json").read_text() for r in done_before}
    result = CliRunner().invoke(app, ["batch", str(sweep_file), "--out", str(out), "--jobs", "2"])
    assert result.exit_code == 0, result.output
    missing = 12 - len(done_before)
    assert f"12 runs: {missing} ran, {len(done_before)} already done, 0 failed" in result.stdout
    table = pd.read_csv(out / "summary.csv")
    assert (table["status"] == "ok").all() and len(table) == 12
    assert all((out / r / "meta.json").read_text() == s for r, s in stamps.items()), "done runs untouched"
    assert not list(out.glob(".*.partial-*")), "staging folders of killed runs are cleaned"


@pytest.mark.slow
def test_dask_cluster_gives_the_same_summary_as_local_processes(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    sweep = _simulate(grid={"controller.use_ekf": [True, False], "controller.t_f": [2.0, 1.0]}, seeds=[1])
    run_sweep(sweep, tmp_path / "local", jobs=1)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        remote = run_sweep(sweep, tmp_path / "dask", executor="dask", scheduler=cluster.scheduler_address)
    local_csv = pd.read_csv(tmp_path / "local" / "summary.csv")
    dask_csv = pd.read_csv(tmp_path / "dask" / "summary.csv")
    pd.testing.assert_frame_equal(_without_timing(local_csv), _without_timing(dask_csv))
    assert (remote["status"] == "failed").sum() == 2
    assert (tmp_path / "dask" / remote["run_id"][0] / "timeseries.csv").is_file()


@pytest.mark.slow
def test_tiny_kind_on_dask_workers(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A registered kind runs on Dask workers that can import it (here through PYTHONPATH)."""
    pytest.importorskip("distributed")
    monkeypatch.setenv(
        "PYTHONPATH", os.pathsep.join([str(HERE), str(REPO), os.environ.get("PYTHONPATH", "")])
    )
    sweep = _sweep(grid={"oscillator.zeta": [0.1, 6.0]}, seeds=[1])
    table = run_sweep(sweep, tmp_path / "dask", executor="dask", jobs=1)  # a local cluster of 1 worker
    assert list(table["status"]) == ["ok", "failed"]


@pytest.mark.slow
def test_shipped_sweep_config_runs_and_reports(tmp_path: Path) -> None:
    sweep_file = REPO / "configs" / "sweep_ekf.yaml"
    runs = plan_sweep(load_sweep(sweep_file))
    assert len(runs) == 12
    assert {r.overrides["controller.use_ekf"] for r in runs} == {True, False}
    assert len({tuple(r.overrides["object.velocity_mps"]) for r in runs}) == 3
    assert len({r.overrides["seed"] for r in runs}) >= 2
    out = tmp_path / "sweep"
    short = ["--set", "base.duration_s=1.0", "--set", "base.robot.kind=free_camera"]
    result = CliRunner().invoke(app, ["batch", str(sweep_file), "--out", str(out), "-j", "2", *short])
    assert result.exit_code == 0, result.output
    assert "12 runs: 12 ran, 0 already done, 0 failed" in result.stdout
    result = CliRunner().invoke(app, ["report", str(out), "--out", str(out / "report")])
    assert result.exit_code == 0, result.output
    grouped = pd.read_csv(out / "report" / "tables" / "sweep__sweep__grouped.csv")
    assert len(grouped) == 6 and (grouped["runs"] == 2).all()
    assert (out / "report" / "figures" / "sweep__sweep__bars.png").is_file()  # SVG only with --svg


def test_cli_runs_a_sweep_and_reports_failures(tmp_path: Path) -> None:
    sweep_file = tmp_path / "sweep.yaml"
    sweep_file.write_text(yaml.safe_dump({"kind": "tiny", "grid": {"oscillator.zeta": [0.2, 9.0]}}))
    result = CliRunner().invoke(app, ["batch", str(sweep_file), "--out", str(tmp_path / "out")])
    # a failed run (an error inside it) is not a result: exit code 1, the run named on stderr
    assert result.exit_code == 1, result.output
    assert "2 runs: 2 ran, 0 already done, 1 failed" in result.stdout
    assert "run-001__oscillator.zeta=9.0" in result.stderr
    # the next invocation retries it (still failing here) and leaves the good run alone
    again = CliRunner().invoke(app, ["batch", str(sweep_file), "--out", str(tmp_path / "out")])
    assert again.exit_code == 1 and "2 runs: 1 ran, 1 already done, 1 failed" in again.stdout


def test_a_sweep_whose_every_run_fails_on_a_missing_sequence_exits_1(tmp_path: Path) -> None:
    """A careless sweep (its sequence path wrong): every run fails with the reader's one line, and
    the command says so by its exit code, not only on stderr."""
    sweep_file = tmp_path / "sweep.yaml"
    missing = tmp_path / "no-such-sequence"
    sweep_file.write_text(
        yaml.safe_dump({"kind": "track", "base": {"sequence": str(missing)}, "grid": {"sampling": [1, 2]}})
    )
    result = CliRunner().invoke(app, ["batch", str(sweep_file), "--out", str(tmp_path / "out")])
    assert result.exit_code == 1, result.output
    assert "2 runs: 2 ran, 0 already done, 2 failed" in result.stdout
    assert result.stderr.count(f"RecordingError: {missing}: not found") == 2


def test_runs_that_diverge_are_verdicts_and_leave_the_exit_code_at_0(tmp_path: Path) -> None:
    """Diverged or stopped runs finished: their outcome is the result (named on stderr), exit 0."""
    sweep_file = tmp_path / "sweep.yaml"
    sweep_file.write_text(
        yaml.safe_dump(
            {
                "kind": "simulate",
                # an object that runs away faster than the capped camera (tests/simulation/test_outcome.py)
                "base": {
                    "robot": {"kind": "free_camera", "v_max": 0.03},
                    "object": {"motion": "conveyor", "velocity_mps": [0, 0, -0.1], "start_s": 1.2},
                    "duration_s": 3,
                    "task": {"start": {"position_m": [0, 0, 0.4]}, "goal": {"position_m": [0, 0, 0.38]}},
                },
                "grid": {"controller.kind": ["classic"]},
            }
        )
    )
    result = CliRunner().invoke(app, ["batch", str(sweep_file), "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    assert "1 runs: 1 ran, 0 already done, 0 failed; outcomes: 1 diverged" in result.stdout
    assert "diverged: run-000__controller.kind=classic: error left the envelope" in result.stderr


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ({"kind": "tiny", "grid": {"oscillator.nope": [1]}}, "'nope' is not a key of oscillator"),
        ({"kind": "tiny", "grid": {}}, "grid: expected at least one key"),
        ({"kind": "tiny", "grid": {"seed": [1]}, "colour": 3}, "colour: unknown key"),
        (
            {"kind": "simulate", "grid": {"controller.use_ekff": [True]}},
            "'use_ekff' is not a key of controller",
        ),
        ({"kind": "simulate", "grid": {"controller.use_ekf": []}}, "expected a non-empty list"),
    ],
)
def test_cli_bad_sweep_is_one_line_and_exit_1(
    tmp_path: Path, content: dict[str, object], message: str
) -> None:
    sweep_file = tmp_path / "sweep.yaml"
    sweep_file.write_text(yaml.safe_dump(content))
    result = CliRunner().invoke(app, ["batch", str(sweep_file), "--out", str(tmp_path / "out")])
    assert result.exit_code == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and str(sweep_file) in lines[0]


def test_out_must_be_empty_or_an_earlier_batch(tmp_path: Path) -> None:
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "notes.txt").write_text("mine")
    with pytest.raises(BatchError, match="expected an empty folder or an earlier batch folder"):
        run_sweep(_sweep(seeds=[1]), tmp_path / "out")
