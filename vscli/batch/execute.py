"""Run a sweep: resumable, failure-tolerant, on local processes or a Dask cluster.

Every run writes its own run folder ``DIR/<run_id>/`` through the kind's library runner. A run
whose folder already holds a ``summary.json`` made from the same resolved config is skipped, so an
interrupted sweep resumes. A failing run leaves ``DIR/<run_id>/error.txt`` and a ``failed`` row in
``DIR/summary.csv``; the other runs go on.
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Iterator, Mapping
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd
import yaml

from vscli.batch.config import SweepConfig
from vscli.batch.plan import SweepRun, import_object, plan_sweep, run_kind
from vscli.errors import BatchError
from vscli.evaluation.verdicts import BAD_OUTCOMES
from vscli.recordings.sequence import one_thread_loads
from vscli.runs import atomic_write_text, check_out, remove_stale_stages, write_csv, write_json, write_yaml

__all__ = ["BAD_OUTCOMES", "RunTask", "execute_run", "flatten", "run_sweep", "sweep_verdicts"]

Progress = Callable[[int, int], None]
SWEEP_FILE = "sweep.resolved.yaml"
SUMMARY_FILE = "summary.csv"
BATCH_KIND = "batch"


@dataclass(frozen=True)
class RunTask:
    """What a worker needs to do one run (plain, picklable data)."""

    run_id: str
    config_spec: str
    runner_spec: str
    config: dict[str, Any]
    run_dir: str
    shares_cores: bool = False  # run beside other jobs: frames loaded on the run's own thread


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split())
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


def execute_run(task: RunTask) -> dict[str, Any]:
    """Do one run in this process: ``{"run_id", "status": "ok"|"failed", "error", "summary"}``.

    Never raises for a failing run: the error and its traceback go to ``run_dir/error.txt``.
    """
    run_dir = Path(task.run_dir)
    with contextlib.suppress(FileNotFoundError):
        (run_dir / "error.txt").unlink()
    try:
        model = import_object(task.config_spec)
        runner = import_object(task.runner_spec)
        config = model.model_validate(task.config)
        with one_thread_loads() if task.shares_cores else contextlib.nullcontext():
            summary = runner(config, run_dir)
    except Exception as err:
        run_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_text(run_dir / "error.txt", traceback.format_exc())
        return {"run_id": task.run_id, "status": "failed", "error": _one_line(err), "summary": {}}
    return {"run_id": task.run_id, "status": "ok", "error": "", "summary": dict(summary or {})}


def flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mappings as dotted keys; lists as JSON text (one CSV cell each)."""
    flat: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten(value, f"{name}."))
        elif isinstance(value, (list, tuple)):
            flat[name] = json.dumps(value)
        else:
            flat[name] = value
    return flat


def sweep_verdicts(table: pd.DataFrame) -> dict[str, Any]:
    """What a sweep's table says about its runs beyond "the program finished".

    ``outcomes``: ``{outcome: count}`` over the runs with status ``ok`` that have one (simulate),
    in order of first appearance; ``consistency``: the same for the ``verdict`` of estimate runs
    (consistent, over-confident, under-confident, unknown); ``bad``: ``(run_id, outcome, cause)``
    of the finished runs that diverged or stopped; ``failed_checks``: ``(run_id, [check names])``
    of the finished runs with a ``checks.*`` value that is false. A ``failed`` run (an
    exception) is in none of them.
    """
    outcomes: dict[str, int] = {}
    consistency: dict[str, int] = {}
    bad: list[tuple[str, str, str]] = []
    failed_checks: list[tuple[str, list[str]]] = []
    found = {"outcomes": outcomes, "consistency": consistency, "bad": bad, "failed_checks": failed_checks}
    if table.empty or "status" not in table.columns:
        return found
    check_cols = [c for c in table.columns if str(c).startswith("checks.")]
    for _, row in table[table["status"] == "ok"].iterrows():
        outcome = row.get("outcome", "")
        if isinstance(outcome, str) and outcome:
            outcomes[outcome] = outcomes.get(outcome, 0) + 1
            if outcome in BAD_OUTCOMES:
                cause = row.get("outcome_cause", "")
                bad.append((str(row["run_id"]), outcome, cause if isinstance(cause, str) else ""))
        verdict = row.get("verdict", "")  # an estimate run's consistency verdict
        if isinstance(verdict, str) and verdict:
            consistency[verdict] = consistency.get(verdict, 0) + 1
        broken = [
            c.removeprefix("checks.")
            for c in check_cols
            if isinstance(row[c], (bool, np.bool_)) and not row[c]
        ]
        if broken:
            failed_checks.append((str(row["run_id"]), broken))
    return found


def _normalised(config: Any) -> Any:
    return yaml.safe_load(yaml.safe_dump(config, sort_keys=True))


def _completed(run_dir: Path, config: dict[str, Any]) -> dict[str, Any] | None:
    """The summary of an earlier run at ``run_dir`` made from ``config``, else None."""
    summary_path = run_dir / "summary.json"
    resolved_path = run_dir / "config.resolved.yaml"
    if not (summary_path.is_file() and resolved_path.is_file()):
        return None
    try:
        earlier = yaml.safe_load(resolved_path.read_text(encoding="utf-8"))
        summary = json.loads(summary_path.read_text(encoding="utf-8"))
    except (yaml.YAMLError, json.JSONDecodeError, OSError):
        return None
    if earlier != _normalised(config):
        return None
    return summary if isinstance(summary, dict) else None


def _run_inputs(config: Any) -> list[Path]:
    # The files and folders a run reads (a sequence, a target, a tracking run folder).
    found = []
    for name in ("sequence", "target", "input"):
        value = getattr(config, name, None)
        if isinstance(value, (str, Path)) and str(value):
            found.append(Path(value))
    return found


def _row(run: SweepRun, result: Mapping[str, Any]) -> dict[str, Any]:
    row: dict[str, Any] = {"run_id": run.run_id, "status": result["status"], "error": result["error"]}
    # the run's outcome beside its status (empty for a failed run or a kind without one)
    summary = result.get("summary", {})
    row["outcome"] = summary.get("outcome", "")
    row["outcome_cause"] = summary.get("outcome_cause") or ""
    for key, value in run.overrides.items():
        row[key] = json.dumps(value) if isinstance(value, (list, dict)) else value
    for key, value in flatten(summary).items():
        if key in ("outcome", "outcome_cause"):
            continue
        name = key if key not in row else f"summary.{key}"
        row[name] = value
    return row


def _write_summary(out: Path, runs: list[SweepRun], results: Mapping[str, Mapping[str, Any]]) -> pd.DataFrame:
    rows = [_row(run, results[run.run_id]) for run in runs if run.run_id in results]
    table = pd.DataFrame(rows)
    write_csv(out / SUMMARY_FILE, table)
    return table


# How often a worker checks that the sweep that started it still runs (s).
PARENT_POLL_S = 0.2


def _exit_with_parent(parent: int) -> None:
    """Worker initializer: end this worker as soon as the sweep process ``parent`` is gone.

    A killed sweep (SIGKILL included) leaves its workers orphaned: they are re-parented, which a
    daemon thread sees within :data:`PARENT_POLL_S`; on Linux the kernel also sends SIGKILL at
    once (``PR_SET_PDEATHSIG``). A run cut short leaves only its staging folder, removed by the
    next run.
    """
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
    if os.getppid() != parent:
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="vscli-parent-watch", daemon=True).start()


def _local(tasks: list[RunTask], jobs: int) -> Iterator[dict[str, Any]]:
    if jobs == 1:
        for task in tasks:
            yield execute_run(task)
        return
    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(
        max_workers=jobs, mp_context=context, initializer=_exit_with_parent, initargs=(os.getpid(),)
    )
    try:
        futures: dict[Future[dict[str, Any]], RunTask] = {pool.submit(execute_run, t): t for t in tasks}
        for future in as_completed(futures):
            task = futures[future]
            try:
                yield future.result()
            except Exception as err:  # the worker process died (killed, out of memory)
                yield {"run_id": task.run_id, "status": "failed", "error": _one_line(err), "summary": {}}
    except BaseException:
        # Interrupted (Ctrl-C, SIGTERM turned into an exception, the consumer gave up): stop the
        # workers now rather than letting them finish every pending run.
        workers = list(getattr(pool, "_processes", {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for worker in workers:
            with contextlib.suppress(Exception):
                worker.terminate()
        for worker in workers:
            with contextlib.suppress(Exception):
                worker.join(5)
        raise
    pool.shutdown(wait=True)


def _dask(tasks: list[RunTask], scheduler: str | None, jobs: int) -> Iterator[dict[str, Any]]:
    try:
        import distributed
    except ImportError as err:
        raise BatchError(
            "--executor dask: needs the 'distributed' package (pip install 'dask[distributed]')"
        ) from err
    with contextlib.ExitStack() as stack:
        if scheduler is None:
            cluster = stack.enter_context(
                distributed.LocalCluster(
                    n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None
                )
            )
            address: Any = cluster
        else:
            address = scheduler
        try:
            client = stack.enter_context(distributed.Client(address, timeout="20s"))
        except (OSError, TimeoutError) as err:
            raise BatchError(f"--scheduler {scheduler}: cannot reach a Dask scheduler there ({err})") from err
        futures = client.map(execute_run, tasks, key=[f"vscli-run-{t.run_id}" for t in tasks], pure=False)
        by_key = {f.key: t for f, t in zip(futures, tasks, strict=True)}
        for future in distributed.as_completed(futures):
            task = by_key[future.key]
            try:
                yield future.result()
            except Exception as err:  # the worker died or the task could not be sent
                yield {"run_id": task.run_id, "status": "failed", "error": _one_line(err), "summary": {}}


def run_sweep(
    sweep: SweepConfig,
    out: Path,
    *,
    jobs: int = 1,
    executor: Literal["local", "dask"] = "local",
    scheduler: str | None = None,
    progress: Progress | None = None,
    origin: str = "sweep",
) -> pd.DataFrame:
    """Run every run of ``sweep`` into ``out`` and return the table written to ``out/summary.csv``.

    ``jobs`` parallel processes (``executor="local"``), or the workers of the Dask scheduler at
    ``scheduler`` (``executor="dask"``; a local Dask cluster of ``jobs`` workers when None; the
    workers must see ``out`` at the same path). Runs already completed with the same resolved
    config are skipped. The table's ``attrs`` hold ``executed`` and ``skipped`` (run ids).
    Raises :class:`BatchError` before anything runs when the sweep is invalid.
    """
    if jobs < 1:
        raise BatchError(f"--jobs {jobs}: expected a number of processes >= 1")
    if executor not in ("local", "dask"):
        raise BatchError(f"--executor {executor}: expected local or dask")
    runs = plan_sweep(sweep, origin)
    kind = run_kind(sweep.kind, origin)
    guarded = [Path(origin)] if Path(origin).exists() else []
    if isinstance(sweep.base, str):
        guarded.append(Path(sweep.base))
    for run in runs:
        guarded.extend(_run_inputs(run.config))
    out = check_out(Path(out), kind=BATCH_KIND, inputs=guarded, error=BatchError).resolve()
    out.mkdir(parents=True, exist_ok=True)
    remove_stale_stages(out)  # staging folders of runs killed mid-way
    write_yaml(out / SWEEP_FILE, sweep.model_dump(mode="json"))
    if not (out / "meta.json").exists():
        write_json(out / "meta.json", {"command": "batch", "kind": BATCH_KIND, "origin": origin})

    results: dict[str, dict[str, Any]] = {}
    tasks: list[RunTask] = []
    shares = jobs > 1 or executor == "dask"  # each job beside others: one thread per job
    for run in runs:
        config = run.config.model_dump(mode="json")
        run_dir = out / run.run_id
        earlier = _completed(run_dir, config)
        if earlier is not None:
            results[run.run_id] = {"run_id": run.run_id, "status": "ok", "error": "", "summary": earlier}
            continue
        tasks.append(RunTask(run.run_id, kind.config, kind.runner, config, str(run_dir), shares))
    skipped = list(results)
    total = len(runs)
    if progress is not None:
        progress(len(results), total)
    if tasks:
        _write_summary(out, runs, results)
        stream: Iterable[dict[str, Any]] = (
            _local(tasks, jobs) if executor == "local" else _dask(tasks, scheduler, jobs)
        )
        for result in stream:
            results[result["run_id"]] = result
            _write_summary(out, runs, results)
            if progress is not None:
                progress(len(results), total)
    table = _write_summary(out, runs, results)
    table.attrs["executed"] = [t.run_id for t in tasks]
    table.attrs["skipped"] = skipped
    return table
