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


def _floor(track: Path, out: Path) -> float:
    """Seconds to copy the tracked frames' PNG bytes into one file."""
    import yaml

    seq = Path(yaml.safe_load((track / "config.resolved.yaml").read_text())["sequence"])
    rows = [ln.split() for ln in (seq / "rgb.txt").read_text().splitlines() if ln and not ln.startswith("#")]
    start = time.perf_counter()
    with open(out, "wb") as f:
        for _, name in rows:
            f.write((seq / name).read_bytes())
        f.flush()
        os.fsync(f.fileno())
    return time.perf_counter() - start


def _render_floor(simulate: Path, frames: int) -> float:
    """Seconds per frame to render and JPEG-encode a simulate run's frames, bare (one renderer,
    no MCAP): what the simulate export's images cost at least."""
    from vscli.export.runs import load_run

    run = load_run(simulate, images=True)
    assert run.images is not None
    n = min(frames, len(run))
    start = time.perf_counter()
    for k in range(n):
        run.images(k)
    return (time.perf_counter() - start) / n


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
        size = 0
        for r in range(args.repeat):
            floor = _floor(track, root / "floor.bin")
            t0 = time.perf_counter()
            export_mcap([track], root / "track.mcap")
            t1 = time.perf_counter()
            export_mcap([track], root / "track-noimg.mcap", images=False)
            t2 = time.perf_counter()
            export_mcap([simulate], root / "sim.mcap")
            t3 = time.perf_counter()
            size = (root / "track.mcap").stat().st_size
            render = _render_floor(simulate, 60)
            print(
                f"run {r + 1}: floor (copy PNG bytes) {n_track / floor:7.0f} frames/s | "
                f"track with images {n_track / (t1 - t0):6.0f} frames/s "
                f"(ratio to floor {floor / (t1 - t0):.2f}) | "
                f"track, no images {n_track / (t2 - t1):6.0f} frames/s | "
                f"simulate, re-rendered {n_sim / (t3 - t2):6.0f} frames/s "
                f"(floor: render + JPEG alone {1 / render:5.0f} frames/s, "
                f"ratio {render * n_sim / (t3 - t2):.2f})",
                flush=True,
            )
        load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
        print(f"{n_track} tracked frames, {n_sim} periods; track.mcap {size / 1e6:.1f} MB; load {load}")


if __name__ == "__main__":
    main()
