"""Speed of the closed loop: real-time factor of 30 s runs, on one core.

Run: ``python benchmarks/bench_simulation.py [--duration 30] [--repeat 3] [--only ideal]``.
Cases: ideal features on the free camera and on the iiwa 7 (1 kHz joint loop), and the tracker
in the loop (rendered RGB-D frames, ZNCC tracker) on both. The peer, measured in the same run, is
the floor: a bare loop of the same length that only moves the camera (the free camera's exp(v T)
or the iiwa's 1 kHz joint loop with the same twist), so ``ratio = run wall time / floor wall
time`` says how much the vision, estimation and control stages cost on top of moving the robot.
A second peer, the image floor, is one ``cv2.warpPerspective`` of a 640x480 grey frame (median of
300, measured before and after the cases): ``warps`` = wall time per vision period in such warps,
a figure that other jobs sharing the cores distort much less than seconds do; ``CPU RTF`` and
``CPU warps`` are the same from this process's CPU time (less sensitive still). The load average
is printed with them, and for the arm cases the CPU time of loading the compiled joint loop
(once per process, outside the loop's time). ``--repeat N`` keeps the best of N runs (shared
machines). Targets: >= 10x real time with the tracker, >= 50x with ideal features on the iiwa 7,
>= 150x on the free camera.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from vscli.config import load_config  # noqa: E402
from vscli.geometry import se3_exp  # noqa: E402
from vscli.robot.kinematics import CameraLimits  # noqa: E402
from vscli.simulation import SimulationConfig, build_scenario, simulate_loop, summarise  # noqa: E402
from vscli.simulation.plant import ArmPlant  # noqa: E402

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def _one_core() -> str:
    cv2.setNumThreads(1)
    if hasattr(os, "sched_setaffinity"):
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        return f"pinned to CPU {cpu}"
    return "not pinned"


def _floor(cfg: SimulationConfig) -> float:
    """Wall time (s) of a bare loop that only moves the camera for the same number of periods."""
    T, m, n = cfg.period_s, cfg.substeps, cfg.n_periods
    twist = np.array([0.01, -0.005, 0.02, 0.02, -0.01, 0.03])
    if cfg.robot.kind == "free_camera":
        start = time.perf_counter()
        pose = np.eye(4)
        for _ in range(n):
            pose = pose @ se3_exp(twist, T)
    else:
        scenario = build_scenario(cfg)
        assert scenario.robot is not None
        # built before the clock starts: ArmPlant loads the compiled joint loop (set-up, as in the run)
        plant = ArmPlant(
            scenario.robot, cfg.robot.q0, lag_s=cfg.robot.velocity_lag_s, caps=CameraLimits(1, 1)
        )
        start = time.perf_counter()
        for _ in range(n):
            plant.apply(twist, T, m)
    return time.perf_counter() - start


def _kernel_load() -> str:
    """Whether the compiled joint loop runs, and the CPU time of loading it in this process
    (numba's import and its cached machine code; a first compile after an install is longer)."""
    cpu = time.process_time()
    robot = build_scenario(load_config(SimulationConfig, None, ["robot.compiled_joint_loop=true"])).robot
    assert robot is not None
    built = time.process_time()
    used = robot.prepare()
    if not used:
        return "compiled joint loop: not used (numba missing or a joint not 1-DoF: pinocchio's loop runs)"
    load = time.process_time() - built
    return f"compiled joint loop: loaded in {load:.2f} s CPU (scenario built in {built - cpu:.2f} s)"


def _warp_ms() -> tuple[float, float]:
    """Median wall time and mean CPU time (ms) of one ``cv2.warpPerspective`` of a 640x480 grey
    frame (the floor), over 300 warps."""
    image = np.random.default_rng(0).integers(0, 256, (480, 640), dtype=np.uint8)
    h = np.array([[1.01, 0.02, 3.0], [-0.01, 0.99, 2.0], [1e-5, 2e-5, 1.0]])
    times = []
    cpu = time.process_time()
    for _ in range(300):
        start = time.perf_counter()
        cv2.warpPerspective(image, h, (640, 480))
        times.append(time.perf_counter() - start)
    return float(np.median(times)) * 1e3, (time.process_time() - cpu) / 300 * 1e3


def _case(name: str, path: Path | None, overrides: list[str], repeat: int) -> dict[str, object]:
    """Best of ``repeat`` runs (the least disturbed by other jobs) for the case and its floor."""
    cfg = load_config(SimulationConfig, path, overrides)
    floor = min(_floor(cfg) for _ in range(repeat))
    runs = []
    for _ in range(repeat):
        cpu = time.process_time()
        run = simulate_loop(cfg)
        runs.append((run, time.process_time() - cpu))
    result, cpu_s = min(runs, key=lambda r: r[0].wall_s)
    summary = summarise(cfg, result)
    return {
        "case": name,
        "status": summary["status"],
        "simulated_s": result.simulated_s,
        "wall_s": result.wall_s,
        "rtf": result.simulated_s / result.wall_s,
        "floor_rtf": result.simulated_s / floor,
        "ratio": result.wall_s / floor,
        "ms": summary["time_ms_per_period"],
        "ms_per_period": result.wall_s / cfg.n_periods * 1e3,
        "cpu_rtf": result.simulated_s / cpu_s,
        "cpu_ms_per_period": cpu_s / cfg.n_periods * 1e3,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=30.0, help="simulated seconds per case")
    parser.add_argument("--repeat", type=int, default=1, help="best of N runs per case (shared machines)")
    parser.add_argument("--only", default="", help="run only the cases whose name contains this text")
    args = parser.parse_args()
    pinned = _one_core()
    info = Path("/proc/cpuinfo").read_text().splitlines() if Path("/proc/cpuinfo").exists() else []
    cpu = next((ln.split(":", 1)[1].strip() for ln in info if ln.startswith("model name")), "?")
    print(f"machine: {platform.node()} nproc={os.cpu_count()} cpu={cpu} ({pinned})")
    print(f"date: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; other jobs may share the cores")
    # the loop's throughput with the compiled kernels (the joint loop, the tracker's plane fit), as
    # runs long enough for their load to pay use them (`auto`: paper_exp2 with the tracker from 467
    # periods, so its 16 s too; ideal features on the arm from 700; docs/simulation.md)
    d = [
        f"duration_s={args.duration}",
        "robot.compiled_joint_loop=true",
        "features.compiled_plane_fit=true",
        "controller.compiled=true",
    ]
    cases = [
        ("ideal, free camera", None, ["robot.kind=free_camera", *d]),
        ("ideal, iiwa7 1 kHz", None, d),
        ("ideal, paper_exp2 (iiwa7, handheld)", CONFIGS / "paper_exp2.yaml", ["features.source=ideal", *d]),
        ("tracker, free camera", None, ["robot.kind=free_camera", "features.source=tracker", *d]),
        ("tracker, paper_exp2 (iiwa7, handheld)", CONFIGS / "paper_exp2.yaml", d),
    ]
    if any(args.only in name and "free camera" not in name for name, _, _ in cases):
        print(_kernel_load())
    warp, warp_cpu = _warp_ms()
    print(
        f"load average {os.getloadavg()[0]:.2f}; image floor: one 640x480 warpPerspective "
        f"{warp:.3f} ms wall, {warp_cpu:.3f} ms CPU"
    )
    print(
        f"{'case':40s} {'RTF':>7s} {'floor RTF':>10s} {'run/floor':>9s} {'warps':>7s} {'CPU RTF':>8s} "
        f"{'CPU warps':>9s}  ms per period by stage"
    )
    for name, path, overrides in cases:
        if args.only not in name:
            continue
        row = _case(name, path, overrides, max(1, args.repeat))
        stages = " ".join(f"{k}={v:.2f}" for k, v in row["ms"].items())  # type: ignore[attr-defined]
        warps = float(row["ms_per_period"]) / warp  # type: ignore[arg-type]
        cpu_warps = float(row["cpu_ms_per_period"]) / warp_cpu  # type: ignore[arg-type]
        figures = (
            f"{row['rtf']:7.1f} {row['floor_rtf']:10.1f} {row['ratio']:9.1f} {warps:7.1f} "
            f"{row['cpu_rtf']:8.1f} {cpu_warps:9.1f}"
        )
        print(f"{name:40s} {figures}  {stages}")
    after, after_cpu = _warp_ms()
    print(
        f"load average {os.getloadavg()[0]:.2f}; image floor after the cases {after:.3f} ms wall, "
        f"{after_cpu:.3f} ms CPU"
    )


if __name__ == "__main__":
    main()
