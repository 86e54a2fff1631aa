"""What a user waits for: whole ``vscli`` processes of two or more source trees, interleaved.

    python benchmarks/bench_cli.py --trees /tmp/base /tmp/head [--pairs 5] [--only simulate]

Each tree is a source folder (``git archive REV | tar -x -C DIR``) put first on PYTHONPATH; every
process runs from a temporary folder outside any checkout (a checkout in the working directory
would be imported instead). The cases, each timed once per tree per pair, the trees interleaved
(A B A B ...) so that both see the same load on a shared machine:

- ``simulate``: ``vscli simulate paper_exp2 --out DIR`` (16 s, tracker in the loop), with the
  run's own ``real_time_factor`` (summary.json);
- ``startup``: the same with ``--set duration_s=0.1`` (imports, config, renderer and tracker
  set-up, three periods);
- ``track``: ``vscli track SEQ --out DIR`` on the default synthesised sequence (10 s, 300 frames,
  made once by the first tree before the pairs);
- ``estimate``: ``vscli estimate TRACKRUN --out DIR`` on that sequence's tracking run.

Prints every process (wall, CPU = user + system of the process and its children) and per tree and
case the minimum, median and maximum, with the load average before and after. The inputs are made
with the first tree; the outputs are thrown away.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _timing import children_cpu, load_average  # benchmarks/_timing.py, beside this script

CASES = ("simulate", "startup", "track", "estimate")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trees", nargs="+", type=Path, required=True, help="source trees to compare")
    parser.add_argument("--pairs", type=int, default=5, help="rounds of one process per tree")
    parser.add_argument("--only", nargs="*", choices=CASES, default=list(CASES))
    args = parser.parse_args()
    trees = [tree.resolve() for tree in args.trees]
    with tempfile.TemporaryDirectory() as work:
        inputs = _inputs(trees[0], Path(work), args.only)
        print(
            f"{os.cpu_count()} CPUs, load average {load_average()} before; "
            f"{time.strftime('%Y-%m-%d %H:%M:%S')} UTC"
        )
        results: dict[tuple[str, Path], list[tuple[float, float, float | None]]] = {}
        for case in args.only:
            for k in range(args.pairs):
                for tree in trees:
                    wall, cpu, rtf = _one(tree, case, inputs)
                    results.setdefault((case, tree), []).append((wall, cpu, rtf))
                    extra = f", real_time_factor {rtf:.2f}" if rtf is not None else ""
                    print(
                        f"{case} pair {k + 1} {tree}: {wall:.2f} s wall, {cpu:.2f} s CPU{extra}, "
                        f"load {load_average()}"
                    )
        print(f"load average {load_average()} after; {time.strftime('%Y-%m-%d %H:%M:%S')} UTC")
        for (case, tree), values in results.items():
            walls, cpus = [v[0] for v in values], [v[1] for v in values]
            rtfs = [v[2] for v in values if v[2] is not None]
            line = (
                f"{case:9s} {tree}: wall {min(walls):.2f} / {statistics.median(walls):.2f} / "
                f"{max(walls):.2f} s (min / median / max), CPU median {statistics.median(cpus):.2f} s"
            )
            if rtfs:
                rtf = statistics.median(rtfs)
                line += f", real_time_factor {min(rtfs):.2f}-{max(rtfs):.2f} (median {rtf:.2f})"
            print(line)


def _inputs(tree: Path, work: Path, cases: list[str]) -> dict[str, Path]:
    """The paper_exp2 config of ``tree``, and the default sequence and its tracking run when a case
    needs them (made with ``tree``)."""
    inputs = {"config": tree / "vscli" / "configs" / "paper_exp2.yaml", "work": work}
    if not inputs["config"].exists():
        inputs["config"] = tree / "configs" / "paper_exp2.yaml"
    if {"track", "estimate"} & set(cases):
        inputs["sequence"] = work / "sequence"
        inputs["track"] = work / "track"
        _vscli(tree, ["dataset", "synth", "--out", str(inputs["sequence"])], work)
        _vscli(tree, ["track", str(inputs["sequence"]), "--out", str(inputs["track"])], work)
    return inputs


def _one(tree: Path, case: str, inputs: dict[str, Path]) -> tuple[float, float, float | None]:
    with tempfile.TemporaryDirectory(dir=inputs["work"]) as here:
        out = Path(here) / "out"
        if case in ("simulate", "startup"):
            args = ["simulate", str(inputs["config"]), "--out", str(out)]
            args += ["--set", "duration_s=0.1"] if case == "startup" else []
        elif case == "track":
            args = ["track", str(inputs["sequence"]), "--out", str(out)]
        else:
            args = ["estimate", str(inputs["track"]), "--out", str(out)]
        wall, cpu = _vscli(tree, args, Path(here))
        rtf = None
        if case == "simulate":
            rtf = float(json.loads((out / "summary.json").read_text())["real_time_factor"])
    return wall, cpu, rtf


def _vscli(tree: Path, args: list[str], cwd: Path) -> tuple[float, float]:
    """Wall and CPU (user + system, children included) of one ``python -m vscli ARGS``."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    before = children_cpu()
    t0 = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "vscli", *args], cwd=cwd, env=env, capture_output=True, text=True
    )
    wall = time.perf_counter() - t0
    if done.returncode not in (0, 2):  # 2: a verdict that the run did not meet its task
        raise SystemExit(f"vscli {' '.join(args)} failed ({done.returncode}): {done.stderr.strip()[-500:]}")
    return wall, children_cpu() - before


if __name__ == "__main__":
    main()
