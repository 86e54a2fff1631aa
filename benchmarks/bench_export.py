"""Export speed of ``vscli export … --out run.mcap`` (frames/s, with images), against a floor.

The floor, in the same run, is the least work that puts the same image bytes into a file: read
each frame's PNG and write it to one file (no MCAP, no annotations, no transforms, no tables).
Runs: a tracking run of a synthetic 640x480 sequence (its PNGs passed through as stored), the
same with ``--no-images``, and a closed loop (frames re-rendered and JPEG-encoded). Usage:

    python benchmarks/bench_export.py [--seconds 5] [--repeat 3] [--track RUN_DIR] [--simulate RUN_DIR]

Without ``--track`` / ``--simulate`` the runs are made first in a temporary folder (not timed).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import pandas as pd

from vscli.export import export_mcap


def _make_runs(root: Path, seconds: float) -> tuple[Path, Path]:
    from vscli.config import load_config
    from vscli.scene.config import DefectsConfig, SceneConfig
    from vscli.scene.synth import synthesise_to
    from vscli.simulation import SimulationConfig, run_simulation
    from vscli.tracking.config import TrackConfig
    from vscli.tracking.run import run_tracking

    sequence = root / "seq"
    synthesise_to(SceneConfig(duration_s=seconds, defects=DefectsConfig()), sequence, "tum")
    track = root / "track"
    run_tracking(TrackConfig(sequence=sequence, strip_frames=0), track)
    simulate = root / "simulate"
    run_simulation(load_config(SimulationConfig, None, [f"duration_s={seconds}"]), simulate)
    return track, simulate


def _timed(fn: Callable[[], object]) -> tuple[float, float]:
    """(wall s, CPU s of this process, all threads) of one call."""
    wall, cpu = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - wall, time.process_time() - cpu


def _copy_frames(track: Path, out: Path) -> None:
    """The floor: copy the tracked frames' PNG bytes into one file."""
    import yaml

    seq = Path(yaml.safe_load((track / "config.resolved.yaml").read_text())["sequence"])
    rows = [ln.split() for ln in (seq / "rgb.txt").read_text().splitlines() if ln and not ln.startswith("#")]
    with open(out, "wb") as f:
        for _, name in rows:
            f.write((seq / name).read_bytes())
        f.flush()
        os.fsync(f.fileno())


def _render_frames(simulate: Path, frames: int) -> Callable[[], object]:
    """The floor of a simulate run's images: re-render and JPEG-encode ``frames`` frames, bare
    (one renderer, no MCAP)."""
    from vscli.export.runs import load_run

    run = load_run(simulate, images=True)
    assert run.images is not None
    source = run.images
    return lambda: [source(k) for k in range(min(frames, len(run)))]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="length of the runs made (s)")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--track", type=Path, default=None)
    parser.add_argument("--simulate", type=Path, default=None)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_export_") as tmp:
        root = Path(tmp)
        track, simulate = args.track, args.simulate
        if track is None or simulate is None:
            made = _make_runs(root, args.seconds)
            track = track or made[0]
            simulate = simulate or made[1]
        n_track = len(pd.read_csv(track / "tracking.csv"))
        n_sim = len(pd.read_csv(simulate / "timeseries.csv"))
        n_render = min(60, n_sim)
        cases: list[tuple[str, int, Callable[[], object]]] = [
            ("floor: copy the PNG bytes", n_track, lambda: _copy_frames(track, root / "floor.bin")),
            ("track, with images", n_track, lambda: export_mcap([track], root / "t.mcap")),
            ("track, --no-images", n_track, lambda: export_mcap([track], root / "n.mcap", images=False)),
            ("floor: render + JPEG", n_render, _render_frames(simulate, n_render)),
            ("simulate, with images", n_sim, lambda: export_mcap([simulate], root / "s.mcap")),
        ]
        for r in range(args.repeat):
            parts = []
            for name, n, fn in cases:
                wall, cpu = _timed(fn)
                parts.append(f"{name}: {n / wall:5.0f} frames/s, CPU {cpu / n * 1e3:5.2f} ms/frame")
            print(f"run {r + 1}: " + " | ".join(parts), flush=True)
        load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
        size = (root / "t.mcap").stat().st_size / 1e6
        print(f"{n_track} tracked frames, {n_sim} periods; track mcap {size:.1f} MB; load {load}")


if __name__ == "__main__":
    main()
