"""What each stage of the closed loop costs, by replaying its recorded outputs in its place.

Run: ``python benchmarks/bench_stages.py [--duration 16] [--runs 5] [--set KEY=VALUE ...]``
(default: the free camera with ideal features; ``--set controller.compiled=true`` for the
compiled kernels).

The loop runs once to record what the EKF's step, the controller's step, the camera's motion and
the check between samples return; then each stage is replaced by a replay of its recorded
outputs (the same values, period by period, so the loop takes the same path) and the loop is
timed again, one core, best of ``--runs``. A stage's cost is the full loop's time minus the loop's
time with that stage replayed; "the rest" is the loop with all four replayed (measure, log and the
loop's glue). µs per vision period. With the compiled kernels the loop calls the check's kernel,
which is not replayed (only the NumPy check is): its row is then noise. A measurement, not a
test: the replays are only here.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable, Iterator  # noqa: E402
from contextlib import ExitStack, contextmanager  # noqa: E402
from typing import Any  # noqa: E402

import cv2  # noqa: E402

from vscli.config import load_config  # noqa: E402
from vscli.control import controller as controller_module  # noqa: E402
from vscli.control.controller import ProposedController  # noqa: E402
from vscli.estimation import ekf as ekf_module  # noqa: E402
from vscli.estimation.ekf import VelocityEKF  # noqa: E402
from vscli.simulation import SimulationConfig, simulate_loop  # noqa: E402
from vscli.simulation import loop as loop_module  # noqa: E402
from vscli.simulation.plant import FreeCameraPlant  # noqa: E402

STAGES: dict[str, tuple[Any, str]] = {
    "the EKF's step": (VelocityEKF, "step"),
    "the controller's step": (ProposedController, "step"),
    "the camera's motion": (FreeCameraPlant, "apply"),
    "the check between samples": (loop_module, "_period_rise"),
}


@contextmanager
def _patched(owner: Any, name: str, fn: Callable[..., Any]) -> Iterator[None]:
    original = getattr(owner, name)
    setattr(owner, name, fn)
    try:
        yield
    finally:
        setattr(owner, name, original)


def _record(cfg: SimulationConfig, owner: Any, name: str) -> list[Any]:
    original = getattr(owner, name)
    outputs: list[Any] = []

    def recording(*args: Any, **kwargs: Any) -> Any:  # a method's self is the first of args
        out = original(*args, **kwargs)
        outputs.append(out)
        return out

    with _patched(owner, name, recording):
        simulate_loop(cfg)
    return outputs


def _replay(outputs: list[Any]) -> Callable[..., Any]:
    it = iter(outputs)
    return lambda *args, **kwargs: next(it)


def _loop_us(cfg: SimulationConfig, replayed: list[str], recorded: dict[str, list[Any]], runs: int) -> float:
    best = float("inf")
    for _ in range(runs):
        with ExitStack() as stack:
            for stage in replayed:
                owner, name = STAGES[stage]
                stack.enter_context(_patched(owner, name, _replay(recorded[stage])))
            best = min(best, simulate_loop(cfg).wall_s)
    return best / cfg.n_periods * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=16.0, help="simulated seconds")
    parser.add_argument("--runs", type=int, default=5, help="best of N loops per figure")
    parser.add_argument("--set", dest="sets", action="append", default=[], help="a config override")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    cfg = load_config(
        SimulationConfig, None, ["robot.kind=free_camera", f"duration_s={args.duration}", *args.sets]
    )
    simulate_loop(cfg)  # warm-up: the kernels' load, the caches
    # the loaders check their kernels against the NumPy path (a replayed EKF step would fail that
    # check): loaded once here, their results reused by every loop below
    for module, name in ((ekf_module, "load_kernel"), (controller_module, "load_kernels")):
        loaded = getattr(module, name)()
        setattr(module, name, lambda loaded=loaded: loaded)
    recorded = {stage: _record(cfg, *STAGES[stage]) for stage in STAGES}
    print(
        f"date: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; load average {os.getloadavg()[0]:.2f}"
    )
    print(f"config: robot.kind=free_camera duration_s={args.duration} {' '.join(args.sets)}")
    full = _loop_us(cfg, [], recorded, args.runs)
    print(f"{'the whole loop':30s} {full:7.0f} µs per period")
    for stage in STAGES:
        print(f"{stage:30s} {full - _loop_us(cfg, [stage], recorded, args.runs):7.0f}")
    print(f"{'the rest':30s} {_loop_us(cfg, list(STAGES), recorded, args.runs):7.0f}")


if __name__ == "__main__":
    main()
