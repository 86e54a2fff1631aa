"""Wall and CPU time of ``make_report`` on run folders (default: the demo's four runs).

    python benchmarks/bench_report.py DEMO_DIR [--svg] [--repeat N]

Imports are timed apart from the report itself (a fresh process pays both). Run it with another
tree on PYTHONPATH for a before/after ratio in the same session.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import tempfile
import time
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("demo", type=Path, help="a `vscli demo` folder, or run folders with --runs")
    parser.add_argument(
        "--runs", nargs="*", default=["track", "estimate", "closed_loop_ekf", "closed_loop_no_ekf"]
    )
    parser.add_argument("--svg", action="store_true")
    parser.add_argument("--repeat", type=int, default=1)
    args = parser.parse_args()
    t0, c0 = time.perf_counter(), time.process_time()
    import inspect

    from vscli.report import make_report

    print(f"imports: {time.perf_counter() - t0:.2f} s wall, {time.process_time() - c0:.2f} s CPU")
    runs = [args.demo / r for r in args.runs]
    kwargs = {"svg": True} if args.svg and "svg" in inspect.signature(make_report).parameters else {}
    for _ in range(args.repeat):
        out = Path(tempfile.mkdtemp()) / "report"
        t0, c0, k0 = time.perf_counter(), time.process_time(), _children_cpu()
        make_report(runs, out, **kwargs)
        wall, cpu, workers = time.perf_counter() - t0, time.process_time() - c0, _children_cpu() - k0
        figures = len(list((out / "figures").glob("*.png")))
        print(
            f"report: {wall:.2f} s wall, {cpu:.2f} s CPU here + {workers:.2f} s in the workers, "
            f"{figures} PNG figures, svg={bool(kwargs)}, load {os.getloadavg()[0]:.2f}"
        )
        shutil.rmtree(out.parent)


def _children_cpu() -> float:
    """User + system CPU of the finished worker processes (reaped when the pool shuts down)."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


if __name__ == "__main__":
    main()
