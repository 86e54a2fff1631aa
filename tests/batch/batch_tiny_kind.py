"""A tiny real config kind and runner for the sweep tests: a damped oscillator, integrated exactly.

Not a mock: it writes a real run folder through ``vscli.runs.run_folder`` like every domain
runner, so the sweep machinery is tested on the same contract (config.resolved.yaml, meta.json,
summary.json) without the cost of a closed-loop simulation.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from pydantic import Field

from vscli.batch import register_kind
from vscli.config import ConfigModel
from vscli.runs import run_folder, write_csv, write_json


class Oscillator(ConfigModel):
    """Oscillator parameters."""

    omega: float = Field(2.0, gt=0, description="Natural frequency (rad/s)")
    zeta: float = Field(0.2, ge=0, description="Damping ratio; > 5 raises at run time (test hook)")


class TinyConfig(ConfigModel):
    """A damped oscillator x'' + 2 zeta omega x' + omega^2 x = 0 from a seeded random start."""

    oscillator: Oscillator = Field(default_factory=Oscillator, description="Oscillator")
    duration_s: float = Field(2.0, gt=0, description="Duration (s)")
    work_s: float = Field(0.0, ge=0, description="Extra wall time a run takes (s), to interrupt a sweep")
    seed: int = Field(0, description="Seed of the initial state")


def run_tiny(config: TinyConfig, out: Path, *, progress: Any = None) -> dict[str, Any]:
    """Sample the exact solution (matrix exponential of the state matrix) on a 100 Hz grid."""
    import time

    from scipy.linalg import expm

    if config.oscillator.zeta > 5:
        raise ValueError(f"zeta {config.oscillator.zeta}: over-damped beyond the test's range")
    w, z = config.oscillator.omega, config.oscillator.zeta
    a = np.array([[0.0, 1.0], [-(w**2), -2 * z * w]])
    x0 = np.random.default_rng(config.seed).normal(size=2)
    t = np.arange(0.0, config.duration_s, 0.01)
    states = np.stack([expm(a * ti) @ x0 for ti in t])
    summary = {
        "status": "ok",
        "final_abs_x": float(abs(states[-1, 0])),
        "peak": {"abs_x": float(np.max(np.abs(states[:, 0])))},
    }
    time.sleep(config.work_s)
    with run_folder(out, command="tiny", config=config, seed=config.seed) as run:
        write_csv(run.file("timeseries.csv"), pd.DataFrame({"t": t, "x": states[:, 0], "xd": states[:, 1]}))
        write_json(run.file("summary.json"), summary)
    return summary


register_kind("tiny", f"{__name__}:TinyConfig", f"{__name__}:run_tiny")
