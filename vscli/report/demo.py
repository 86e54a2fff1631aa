"""The demo: the whole pipeline on built-in synthetic data, ending in a report.

Synthesise a short RGB-D sequence (the scripted camera in front of the static target, ~5 s),
track it (homography + 3D features, eqs. (17)-(18)), estimate the relative velocity with the EKF
(eqs. (19)-(23)), run the closed loop on the simulated iiwa 7 with and without the EKF in the
command (24) while the object is moved by hand after the approach, and write the report.
"""

from __future__ import annotations

import functools
import math
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from vscli.errors import VscliError
from vscli.evaluation.verdicts import BAD_OUTCOMES, DV_BOUND_REMARK, with_notes
from vscli.runs import write_json

__all__ = ["DEMO_FILE", "DEMO_STEPS", "demo_verdict", "run_demo"]

Progress = Callable[[int, int], None]
DEMO_FILE = "demo.json"
DEMO_STEPS = ("sequence", "track", "estimate", "closed_loop_ekf", "closed_loop_no_ekf", "report")


def _check_out(out: Path) -> None:
    from vscli.runs import check_out

    check_out(out, kind="demo", contents=False)  # a file or a dangling link: refused
    if out.is_dir() and any(out.iterdir()):
        known = {DEMO_FILE, *DEMO_STEPS}
        if not (out / DEMO_FILE).is_file() or any(
            p.name not in known and not p.name.startswith(".") for p in out.iterdir()
        ):
            raise VscliError(
                f"{out}: --out: expected an empty folder or an earlier demo folder (with {DEMO_FILE} "
                "and its run folders only); choose another --out"
            )


def _closed_loop_config(use_ekf: bool, duration_s: float) -> Any:
    from vscli.config import load_config
    from vscli.simulation.config import SimulationConfig

    # Approach over t_f = 4 s, then a person moves the object (the paper's experiment 2).
    return load_config(
        SimulationConfig,
        overrides=[
            f"duration_s={duration_s}",
            "controller.t_f=4",
            f"controller.use_ekf={'true' if use_ekf else 'false'}",
            "object.motion=handheld",
            "object.start_s=4.5",
            "seed=1",
        ],
    )


_INCONSISTENT = ("over-confident", "under-confident")
_LOOPS = (("closed_loop_ekf", "with the EKF"), ("closed_loop_no_ekf", "without the EKF"))


def _mm(value: Any) -> str:
    return f"{1e3 * value:.2f} mm" if isinstance(value, (int, float)) and math.isfinite(value) else "n/a"


def _pct(value: Any) -> str:
    return f"{100 * value:.0f}%" if isinstance(value, (int, float)) and math.isfinite(value) else "n/a"


def demo_verdict(summaries: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """What the demo's runs say about themselves, from the summaries their steps returned
    (``track``, ``estimate``, ``closed_loop_ekf``, ``closed_loop_no_ekf``; a missing one is skipped).

    ``ok`` is false when a closed-loop run diverged or stopped (the task was not done: ``bad``
    names them with the cause); ``outcomes`` maps each closed-loop step to its outcome;
    ``consistency`` is the estimate's consistency verdict (None without that step); ``lines``
    are the sentences the CLI prints: the tracked fraction, the EKF's consistency verdict, each
    closed loop's outcome and max RMSE after the approach, and whether the EKF lowered it (the
    paper's experiment 2 claim), said either way.
    """
    lines: list[str] = []
    track, estimate = summaries.get("track"), summaries.get("estimate")
    parts = []
    if track:
        parts.append(
            f"tracked {100 * track['tracked_fraction']:.1f}% of {track['frames']} frames "
            f"({track['losses']} losses)"
        )
    if estimate:
        parts.append(
            f"velocity estimate {estimate['verdict']} (NIS inside 95% {_pct(estimate.get('nis_inside_95'))}, "
            f"NEES inside 95% {_pct(estimate.get('nees_inside_95'))})"
            + (
                " with the paper's covariances: `vscli estimate --tune` chooses them from the recording"
                if estimate.get("verdict") in _INCONSISTENT and not estimate.get("tuned")
                else ""
            )
        )
    if parts:
        lines.append("; ".join(parts))
    outcomes: dict[str, str] = {}
    bad: list[str] = []
    remarks: set[str] = set()  # said once after the loops' lines
    for step, label in _LOOPS:
        run = summaries.get(step)
        if not run:
            continue
        outcome, cause = str(run.get("outcome") or run.get("status") or "unknown"), run.get("outcome_cause")
        outcomes[step] = outcome
        false = [k for k, v in (run.get("checks") or {}).items() if not v]
        text = f"closed loop {label}: {outcome}" + (f" ({cause})" if cause else "")
        text += f", max RMSE after the approach {_mm(run.get('rmse_max_after_approach'))}"
        if false:
            notes = run.get("check_notes") or {}
            remarks.update(DV_BOUND_REMARK for k in false if DV_BOUND_REMARK in str(notes.get(k, "")))
            text += f"; checks false: {', '.join(with_notes(false, notes, remark=False))}"
        lines.append(text)
        if outcome in BAD_OUTCOMES:
            bad.append(f"{step} {outcome}" + (f" ({cause})" if cause else ""))
    with_ekf = (summaries.get("closed_loop_ekf") or {}).get("rmse_max_after_approach")
    without = (summaries.get("closed_loop_no_ekf") or {}).get("rmse_max_after_approach")
    finite = all(isinstance(v, (int, float)) and math.isfinite(v) for v in (with_ekf, without))
    if finite and not bad and with_ekf is not None and without is not None:
        change = f"max RMSE after the approach {_mm(without)} without, {_mm(with_ekf)} with"
        if with_ekf < without:
            lines.append(f"  the EKF lowers it {without / with_ekf:.1f}x ({change}; the paper: about 2.5x)")
        else:
            lines.append(f"  the EKF does NOT lower it ({change})")
    lines.extend(f"  {remark}" for remark in sorted(remarks))
    consistency = str(estimate["verdict"]) if estimate and "verdict" in estimate else None
    return {"ok": not bad, "bad": bad, "outcomes": outcomes, "consistency": consistency, "lines": lines}


def run_demo(
    out: Path,
    *,
    sequence_s: float = 5.0,
    closed_loop_s: float = 12.0,
    progress: Progress | None = None,
    prepare_kernels: bool = False,
) -> dict[str, Any]:
    """Run the demo into ``out`` (one run folder per step plus ``report/``); returns its summary.

    ``prepare_kernels``: meanwhile, compile the closed loop's kernels in another process
    (:func:`vscli.simulation.kernels.prepare_in_background`; ``vscli demo``, the README's set-up
    command, asks for it), so that the first ``vscli simulate`` after an install finds them in
    numba's cache; the demo waits for it before returning (at most ``_PREPARE_WAIT_S``).

    The summary (also written to ``out/demo.json``) holds the run folders, the path of
    ``report.html``, the wall time of each step (s) and ``verdict`` (:func:`demo_verdict`: what the
    runs say about themselves; ``status`` ``ok`` only says that every step ran).
    """
    out = Path(out)
    _check_out(out)
    preparing = None
    if prepare_kernels:
        from vscli.simulation.kernels import prepare_in_background

        preparing = prepare_in_background()
    try:
        summary = _run_demo(out, sequence_s, closed_loop_s, progress)
    except BaseException:  # a failed or interrupted demo (Ctrl-C) does not wait for the compile
        if preparing is not None:
            preparing.kill()
            preparing.wait()
        raise
    if preparing is not None:
        try:
            preparing.wait(timeout=_PREPARE_WAIT_S)
        except subprocess.TimeoutExpired:  # a stuck compile: the first run compiles instead
            preparing.kill()
            preparing.wait()
    return summary


_PREPARE_WAIT_S = 120.0  # numba's first compile of the kernels takes ~12 s per half on the 2-core VM


def _run_demo(
    out: Path, sequence_s: float, closed_loop_s: float, progress: Progress | None
) -> dict[str, Any]:
    from vscli.estimation.config import EstimateConfig
    from vscli.estimation.run import run_estimation
    from vscli.report.build import make_report
    from vscli.scene.config import SceneConfig
    from vscli.scene.synth import synthesise_to
    from vscli.simulation import run_simulation
    from vscli.tracking.config import TrackConfig
    from vscli.tracking.run import run_tracking

    out.mkdir(parents=True, exist_ok=True)
    paths = {step: out / step for step in DEMO_STEPS}
    summary: dict[str, Any] = {"status": "running", "runs": {k: str(v) for k, v in paths.items()}}
    write_json(out / DEMO_FILE, summary)
    timings: dict[str, float] = {}
    total = len(DEMO_STEPS)

    results: dict[str, dict[str, Any]] = {}

    def step(index: int, name: str, action: Callable[[], Any]) -> None:
        if progress is not None:
            progress(index, total)
        started = time.perf_counter()
        try:
            result = action()
        except BaseException as err:  # demo.json must not go on saying "running" (Ctrl-C included)
            summary.update(status="failed", failed_step=name, error=f"{type(err).__name__}: {err}")
            write_json(out / DEMO_FILE, summary)
            raise
        timings[name] = round(time.perf_counter() - started, 3)
        if isinstance(result, dict):
            results[name] = result

    # stored depth PNGs: the demo's sequence is read once right away, where zlib only costs time;
    # colour as JPEG (the default): half the demo's disk space (110 instead of 230 MB), and faster
    scene = SceneConfig(duration_s=sequence_s, seed=0, png_compression=0)
    step(0, "sequence", lambda: synthesise_to(scene, paths["sequence"]))
    step(1, "track", lambda: run_tracking(TrackConfig(sequence=paths["sequence"]), paths["track"]))
    step(2, "estimate", lambda: run_estimation(EstimateConfig(input=paths["track"]), paths["estimate"]))
    for index, (name, use_ekf) in enumerate((("closed_loop_ekf", True), ("closed_loop_no_ekf", False)), 3):
        config = _closed_loop_config(use_ekf, closed_loop_s)
        step(index, name, functools.partial(run_simulation, config, paths[name]))
    verdict = demo_verdict(results)
    runs = [paths[k] for k in ("track", "estimate", "closed_loop_ekf", "closed_loop_no_ekf")]
    step(5, "report", lambda: make_report(runs, paths["report"]))
    if progress is not None:
        progress(total, total)
    summary.update(
        status="ok",
        verdict=verdict,
        report=str(paths["report"] / "report.html"),
        wall_s=timings,
        total_wall_s=round(sum(timings.values()), 3),
    )
    write_json(out / DEMO_FILE, summary)
    return summary
