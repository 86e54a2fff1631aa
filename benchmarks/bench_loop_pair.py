"""Wall time of one closed-loop case, to compare two trees interleaved on a shared machine.

Run it alternately under each tree, pinned to one core, and compare the pairs (the machine's load
changes between pairs, not within one):

    for i in 1 2 3 4; do for tree in /path/before /path/after; do
      PYTHONPATH=$tree taskset -c 0 python benchmarks/bench_loop_pair.py iiwa; done; done

Cases (ideal features, 6 s simulated): ``iiwa`` (default task, 1 kHz joint loop), ``free``
(free camera), ``hand`` (hand-held object from 1 s). Prints the best of ``--repeat`` runs (s),
after a short warm-up run (imports, caches).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import time  # noqa: E402

from vscli.config import load_config  # noqa: E402
from vscli.simulation import SimulationConfig, simulate_loop  # noqa: E402

CASES = {
    "iiwa": [],
    "free": ["robot.kind=free_camera"],
    "hand": ["object.motion=handheld", "object.start_s=1"],
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("case", choices=sorted(CASES))
    parser.add_argument("--duration", type=float, default=6.0, help="simulated seconds")
    parser.add_argument("--repeat", type=int, default=2, help="best of N runs")
    args = parser.parse_args()
    overrides = CASES[args.case]
    simulate_loop(load_config(SimulationConfig, None, [*overrides, "duration_s=0.2"]))
    cfg = load_config(SimulationConfig, None, [*overrides, f"duration_s={args.duration}"])
    best = float("inf")
    for _ in range(args.repeat):
        start = time.perf_counter()
        simulate_loop(cfg)
        best = min(best, time.perf_counter() - start)
    print(f"{best:.3f}")


if __name__ == "__main__":
    main()
