"""Small real run folders for the export tests, made once per session by vscli's own commands."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest

pytest.importorskip("foxglove", reason="foxglove-sdk is not installed (pip install -e .)")


@dataclass(frozen=True)
class Runs:
    """A 0.4 s synthetic TUM sequence (12 frames) with its tracking and estimate runs."""

    sequence: Path
    track: Path
    estimate: Path


@pytest.fixture(scope="session")
def runs(tmp_path_factory: pytest.TempPathFactory) -> Runs:
    from vscli.config import load_config
    from vscli.estimation.config import EstimateConfig
    from vscli.estimation.run import run_estimation
    from vscli.scene.config import DefectsConfig, SceneConfig
    from vscli.scene.synth import synthesise_to
    from vscli.tracking.config import TrackConfig
    from vscli.tracking.run import run_tracking

    root = tmp_path_factory.mktemp("export")
    sequence = root / "seq"
    synthesise_to(SceneConfig(duration_s=0.4, defects=DefectsConfig()), sequence, "tum")
    track = root / "track"
    run_tracking(TrackConfig(sequence=sequence, strip_frames=0), track)
    estimate = root / "estimate"
    run_estimation(load_config(EstimateConfig, None, data={"input": str(track)}), estimate)
    return Runs(sequence, track, estimate)


@pytest.fixture(scope="session")
def simulate_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 1 s closed loop of the built-in task (iiwa 7, ideal features, EKF on): 30 periods."""
    from vscli.config import load_config
    from vscli.simulation import SimulationConfig, run_simulation

    out = tmp_path_factory.mktemp("export") / "simulate"
    run_simulation(load_config(SimulationConfig, None, ["duration_s=1"]), out)
    return out
