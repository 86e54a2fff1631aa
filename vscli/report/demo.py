"""The demo: the whole pipeline on built-in synthetic data, ending in a report.

Synthesise a short RGB-D sequence (the scripted camera in front of the static target, ~5 s),
track it (homography + 3D features, eqs. (17)-(18)), estimate the relative velocity with the EKF
(eqs. (19)-(23)), run the closed loop on the simulated iiwa 7 with and without the EKF in the
command (24) while the object is moved by hand after the approach, and write the report.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from vscli.errors import VscliError
from vscli.runs import write_json

__all__ = ["DEMO_FILE", "DEMO_STEPS", "run_demo"]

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


def run_demo(
    out: Path,
    *,
    sequence_s: float = 5.0,
    closed_loop_s: float = 12.0,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Run the demo into ``out`` (one run folder per step plus ``report/``); returns its summary.

    The summary (also written to ``out/demo.json``) holds the run folders, the path of
    ``report.html`` and the wall time of each step (s).
    """
    from vscli.estimation.config import EstimateConfig
    from vscli.estimation.run import run_estimation
    from vscli.report.build import make_report
    from vscli.scene.config import SceneConfig
    from vscli.scene.synth import synthesise_to
    from vscli.simulation import run_simulation
    from vscli.tracking.config import TrackConfig
    from vscli.tracking.run import run_tracking

    out = Path(out)
    _check_out(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {step: out / step for step in DEMO_STEPS}
    summary: dict[str, Any] = {"status": "running", "runs": {k: str(v) for k, v in paths.items()}}
    write_json(out / DEMO_FILE, summary)
    timings: dict[str, float] = {}
    total = len(DEMO_STEPS)

    def step(index: int, name: str, action: Callable[[], Any]) -> None:
        if progress is not None:
            progress(index, total)
        started = time.perf_counter()
        action()
        timings[name] = round(time.perf_counter() - started, 3)

    # stored PNGs: the demo's sequence is read once right away, where compression only costs time
    scene = SceneConfig(duration_s=sequence_s, seed=0, png_compression=0)
    step(0, "sequence", lambda: synthesise_to(scene, paths["sequence"]))
    step(1, "track", lambda: run_tracking(TrackConfig(sequence=paths["sequence"]), paths["track"]))
    step(2, "estimate", lambda: run_estimation(EstimateConfig(input=paths["track"]), paths["estimate"]))
    for index, (name, use_ekf) in enumerate((("closed_loop_ekf", True), ("closed_loop_no_ekf", False)), 3):
        config = _closed_loop_config(use_ekf, closed_loop_s)
        step(index, name, functools.partial(run_simulation, config, paths[name]))
    runs = [paths[k] for k in ("track", "estimate", "closed_loop_ekf", "closed_loop_no_ekf")]
    step(5, "report", lambda: make_report(runs, paths["report"]))
    if progress is not None:
        progress(total, total)
    summary.update(
        status="ok",
        report=str(paths["report"] / "report.html"),
        wall_s=timings,
        total_wall_s=round(sum(timings.values()), 3),
    )
    write_json(out / DEMO_FILE, summary)
    return summary
