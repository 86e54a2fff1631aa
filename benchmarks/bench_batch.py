"""Wall time of the demo and of the shipped sweep (configs/sweep_ekf.yaml, 12 runs).

Runs the sweep with 1 process, 2 processes and a local Dask cluster of 2 workers, in the same
run, and prints the speed-ups. Usage: ``python benchmarks/bench_batch.py [--skip-demo]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

from vscli.batch import load_sweep, run_sweep
from vscli.report import make_report
from vscli.report.demo import run_demo

SWEEP = Path(__file__).resolve().parents[1] / "configs" / "sweep_ekf.yaml"


def _cpu() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor()


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--skip-demo", action="store_true")
    args = parser.parse_args()
    print(f"machine: {os.cpu_count()} cores, {_cpu()}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        if not args.skip_demo:
            start = time.perf_counter()
            summary = run_demo(root / "demo")
            total = time.perf_counter() - start
            steps = ", ".join(f"{k} {v:.1f} s" for k, v in summary["wall_s"].items())
            print(f"demo: {total:.1f} s ({steps})")
        sweep = load_sweep(SWEEP)
        times = {}
        for name, kwargs in (
            ("local, 1 process", {"jobs": 1}),
            ("local, 2 processes", {"jobs": 2}),
            ("dask LocalCluster, 2 workers", {"jobs": 2, "executor": "dask"}),
        ):
            start = time.perf_counter()
            folder = root / name.replace(" ", "_").replace(",", "")
            table = run_sweep(sweep, folder, **kwargs)  # type: ignore[arg-type]
            times[name] = time.perf_counter() - start
            n_ok = int((table["status"] == "ok").sum())
            print(f"sweep {name}: {times[name]:.1f} s for {len(table)} runs ({n_ok} ok)")
        start = time.perf_counter()
        make_report([root / "local_2_processes"], root / "report")
        print(f"sweep report: {time.perf_counter() - start:.1f} s")
        base = times["local, 1 process"]
        for name, value in times.items():
            print(f"speed-up vs 1 process: {name}: {base / value:.2f}x")


if __name__ == "__main__":
    main()
