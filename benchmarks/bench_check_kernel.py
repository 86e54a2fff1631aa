"""Speed of one call of the closed loop's compiled check between samples (one vision period).

    python benchmarks/bench_check_kernel.py [--calls 20000] [--rounds 3]

``vscli.simulation._check_kernel.period_rise`` on a period of paper_exp2's shape: 34 low-level
times, a moving object blended between its knots, four target points, a feed-forward twist (the
case that moves the reference at every low-level time). The peer in the same run is the NumPy path
it replaces (``vscli.simulation.loop._period_rise``) on the same inputs. Prints the wall and CPU
time per call of each, per round.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from vscli.geometry import se3_exp
from vscli.simulation.loop import _blend_plan, _period_rise, load_rise_kernel
from vscli.simulation.plant import exp_twist_batch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=20000)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    kernel, note = load_rise_kernel()
    if kernel is None:
        raise SystemExit(f"the compiled check does not run here: {note}")
    rng = np.random.default_rng(0)
    m = 34
    sub_t = np.linspace(0.0, 1.0 / 30.0, m)
    cam = se3_exp(rng.normal(0, 0.3, 6), 1.0) @ exp_twist_batch(rng.normal(0, 0.5, 6), sub_t)
    knots, seg, blend_w = _blend_plan(m)
    knot_poses = exp_twist_batch(rng.normal(0, 0.3, 6), sub_t[knots])
    pts = rng.normal(0, 0.05, (4, 3))
    s_ref = rng.normal(0, 0.1, (4, 3))
    v_f = np.array([0.02, -0.01, 0.03, 0.2, -0.1, 0.3])
    flat_w, out = np.ascontiguousarray(blend_w.reshape(-1)), np.empty((4, 4))

    def compiled() -> None:
        kernel(cam, knot_poses, seg, flat_w, pts, pts, s_ref, v_f, sub_t, out)

    def numpy_path() -> None:
        _period_rise(cam, knot_poses, seg, blend_w, pts, pts, s_ref, v_f, sub_t)

    for r in range(args.rounds):
        for name, call, calls in (
            ("compiled", compiled, args.calls),
            ("numpy", numpy_path, args.calls // 10),
        ):
            wall, cpu = time.perf_counter(), time.process_time()
            for _ in range(calls):
                call()
            wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
            per_wall, per_cpu = wall / calls * 1e6, cpu / calls * 1e6
            print(f"round {r + 1} {name:8s} {per_wall:7.2f} us wall, {per_cpu:7.2f} us CPU per call")


if __name__ == "__main__":
    main()
