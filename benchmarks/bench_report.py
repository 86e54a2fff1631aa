"""Wall and CPU time of ``make_report`` on run folders (default: the demo's four runs).

    python benchmarks/bench_report.py DEMO_DIR [--svg] [--repeat N]
    python benchmarks/bench_report.py DEMO_DIR --trees /tmp/base /tmp/head [--rounds N]

The first form times the import and ``make_report`` in this process (the workers' CPU is read
from ``RUSAGE_CHILDREN``); run it with another tree on PYTHONPATH for a before/after ratio.

The second form times what a user waits for: the whole ``python -m vscli report RUNS --out DIR``
process (interpreter start, imports, drawing, writing, exit), once per tree per round, the trees
interleaved (A B A B ...) so that both see the same load on a shared machine; each process runs
from a temporary folder with that tree first on PYTHONPATH. It prints every run, then per tree
the minimum, median and spread (max - min) of the wall time and of the CPU time (user + system,
workers included), and the load average before and after.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _timing import children_cpu, load_average  # benchmarks/_timing.py, beside this script

RUNS = ["track", "estimate", "closed_loop_ekf", "closed_loop_no_ekf"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("demo", type=Path, help="a `vscli demo` folder, or run folders with --runs")
    parser.add_argument("--runs", nargs="*", default=RUNS)
    parser.add_argument("--svg", action="store_true")
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--trees", nargs="+", type=Path, help="source trees to compare, whole CLI process")
    parser.add_argument("--rounds", type=int, default=3, help="with --trees: rounds of A B ...")
    args = parser.parse_args()
    runs = [(args.demo / r).resolve() for r in args.runs]
    if args.trees:
        compare_trees(args.trees, runs, rounds=args.rounds, svg=args.svg)
    else:
        in_process(runs, repeat=args.repeat, svg=args.svg)


def in_process(runs: list[Path], *, repeat: int, svg: bool) -> None:
    t0, c0 = time.perf_counter(), time.process_time()
    import inspect

    from vscli.report import make_report

    print(f"imports: {time.perf_counter() - t0:.2f} s wall, {time.process_time() - c0:.2f} s CPU")
    kwargs = {"svg": True} if svg and "svg" in inspect.signature(make_report).parameters else {}
    for _ in range(repeat):
        out = Path(tempfile.mkdtemp()) / "report"
        t0, c0, k0 = time.perf_counter(), time.process_time(), children_cpu()
        make_report(runs, out, **kwargs)
        wall, cpu, workers = time.perf_counter() - t0, time.process_time() - c0, children_cpu() - k0
        figures = len(list((out / "figures").glob("*.png")))
        print(
            f"report: {wall:.2f} s wall, {cpu:.2f} s CPU here + {workers:.2f} s in the workers, "
            f"{figures} PNG figures, svg={bool(kwargs)}, load {os.getloadavg()[0]:.2f}"
        )
        shutil.rmtree(out.parent)


def compare_trees(trees: list[Path], runs: list[Path], *, rounds: int, svg: bool) -> None:
    results: dict[Path, list[tuple[float, float]]] = {tree: [] for tree in trees}
    print(f"{os.cpu_count()} CPUs, load average {load_average()} before")
    for k in range(rounds):
        for tree in trees:
            wall, cpu, figures = _one_process(tree.resolve(), runs, svg=svg)
            results[tree].append((wall, cpu))
            print(
                f"round {k + 1} {tree}: {wall:.2f} s wall, {cpu:.2f} s CPU, {figures} PNG, "
                f"load {load_average()}"
            )
    print(f"load average {load_average()} after")
    for tree, values in results.items():
        walls, cpus = [v[0] for v in values], [v[1] for v in values]
        print(
            f"{tree}: wall min {min(walls):.2f} median {statistics.median(walls):.2f} "
            f"spread {max(walls) - min(walls):.2f} s; CPU min {min(cpus):.2f} "
            f"median {statistics.median(cpus):.2f} spread {max(cpus) - min(cpus):.2f} s"
        )


def _one_process(tree: Path, runs: list[Path], *, svg: bool) -> tuple[float, float, int]:
    """Wall and CPU (user + system, children included) of one ``python -m vscli report``."""
    with tempfile.TemporaryDirectory() as work:
        out = Path(work) / "report"
        command = [sys.executable, "-m", "vscli", "report", *map(str, runs), "--out", str(out)]
        command += ["--svg"] if svg else []
        env = {**os.environ, "PYTHONPATH": str(tree)}
        before = children_cpu()
        t0 = time.perf_counter()
        subprocess.run(command, cwd=work, env=env, check=True, capture_output=True)
        wall = time.perf_counter() - t0
        cpu = children_cpu() - before
        figures = len(list((out / "figures").glob("*.png")))
    return wall, cpu, figures


if __name__ == "__main__":
    main()
