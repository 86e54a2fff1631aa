"""``run_simulation``: one closed-loop run written as a run folder."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from vscli.runs import run_folder, write_csv, write_json
from vscli.simulation.config import SimulationConfig
from vscli.simulation.loop import simulate_loop
from vscli.simulation.summary import summarise

__all__ = ["run_simulation"]


def run_simulation(
    config: SimulationConfig, out: Path, *, progress: Callable[[int, int], None] | None = None
) -> dict[str, Any]:
    """Run the closed loop of ``config`` and write ``out`` (``timeseries.csv``, ``summary.json``,
    ``config.resolved.yaml``, ``meta.json``); return the summary.

    Raises a :class:`~vscli.errors.VscliError` (nothing written) when the task cannot start; a
    task that becomes infeasible mid-run stops cleanly with ``status: stopped`` and the reason.
    """
    with run_folder(out, command="simulate", config=config, seed=config.seed) as run:
        result = simulate_loop(config, progress=progress)
        summary = summarise(config, result)
        write_csv(run.file("timeseries.csv"), result.timeseries)
        write_json(run.file("summary.json"), summary)
    return summary
