"""Rendering speed of the synthetic RGB-D scene (run on demand, not by pytest).

    python benchmarks/bench_render.py [--frames 300]

One core (OpenCV and BLAS limited to one thread). Renders the default scene's 640x480 frames
(camera and object poses of ``SceneConfig()``) with the defects off, with the default mild defects,
and with every defect on (occluder included); then the closed-loop simulation's settings
(``vscli.simulation.tracked``: defects off, the wall 0.4 m behind the target, the camera approaching
from 0.55 m with a 25° roll to 0.35 m as in ``configs/paper_exp2.yaml``), also in the opt-in ROI
mode (``roi_margin_px=32``), and as the loop renders since round 3 (``Renderer.render_grey``: grey
frame, depth only on the plane fit's sub-grid of the template, with paper_exp2's defects on).
Compares in the same run with the peer: a bare ``cv2.warpPerspective``
of the same texture with the same homographies (no background, no depth, no defects). Prints
frames/s and the ratio to the bare warp. CPU time of this process is printed too (less sensitive
than wall time to other jobs sharing the cores).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from vscli.recordings.sequence import CameraIntrinsics  # noqa: E402
from vscli.scene.config import DefectsConfig, OccluderConfig, SceneConfig, TargetConfig  # noqa: E402
from vscli.scene.render import Renderer  # noqa: E402
from vscli.scene.synth import make_renderer, synthesise  # noqa: E402
from vscli.scene.target import build_target  # noqa: E402

CONFIGS = Path(__file__).resolve().parents[1] / "configs"

_CPU: dict[str, float] = {}


def _fps(run: Callable[[int], object], n: int, repeats: int = 5, name: str = "") -> float:
    for i in range(min(n, 10)):
        run(i)
    best, best_cpu = np.inf, np.inf
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        for i in range(n):
            run(i)
        best = min(best, time.perf_counter() - start)
        best_cpu = min(best_cpu, time.process_time() - start_cpu)
    _CPU[name] = n / best_cpu
    return n / best


def _approach(n: int) -> list[np.ndarray]:
    """``world_from_camera`` (4, 4) of a camera approaching the target (at the world origin, facing
    the camera along +z) from 0.55 m, offset (6, -4) cm and rotated (8, -6, 25)°, to 0.35 m frontal
    over the first 60 % of the frames, then holding up to a 0.1 mm jitter (paper experiment 2's
    approach)."""
    poses = []
    for i in range(n):
        s = min(i / max(0.6 * n, 1.0), 1.0)
        s = s * s * (3.0 - 2.0 * s)
        pose = np.eye(4)
        pose[:3, :3] = Rotation.from_euler(
            "xyz", np.array([8.0, -6.0, 25.0]) * (1 - s), degrees=True
        ).as_matrix()
        pose[:3, 3] = [0.06 * (1 - s), -0.04 * (1 - s), -(0.55 * (1 - s) + 0.35 * s)]
        pose[:3, 3] += 1e-4 * np.sin(0.3 * i + np.arange(3))  # never quite still, as in the loop
        poses.append(pose)
    return poses


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    n = args.frames

    base = SceneConfig(duration_s=n / 30.0)
    seq = synthesise(base)
    assert seq.camera_poses is not None and seq.object_poses is not None and seq.target is not None
    assert seq.homographies is not None and seq.vd_true is not None
    cams, objs = seq.camera_poses.matrices(), seq.object_poses.matrices()
    twists = seq.vd_true.twists
    tex = seq.target.image
    homs = seq.homographies
    size = (base.camera.width, base.camera.height)

    def bare(i: int) -> object:
        return cv2.warpPerspective(tex, homs[i], size, flags=cv2.INTER_LINEAR)

    all_on = DefectsConfig().model_copy(
        update={"occluder": OccluderConfig(fraction=0.15), "motion_blur_exposure_s": 0.01}
    )
    cases = {
        "defects off": base.model_copy(update={"defects": DefectsConfig.off()}),
        "default defects (mild)": base,
        "every defect on": base.model_copy(update={"defects": all_on}),
    }
    peer = _fps(bare, n, name="")
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, 1 thread used")
    print(f"{n} frames {size[0]}x{size[1]}")
    peer_cpu = _CPU[""]

    def show(name: str, fps: float) -> None:
        cpu = _CPU[name]
        print(
            f"{name:40s} {fps:8.0f} frames/s   ratio {fps / peer:.3f} of the bare warp"
            f"   (CPU time: {cpu:6.0f} frames/s, ratio {cpu / peer_cpu:.3f})"
        )

    print(
        f"{'bare cv2.warpPerspective (peer)':40s} {peer:8.0f} frames/s   ratio 1"
        f"   (CPU time: {peer_cpu:6.0f} frames/s)"
    )
    for name, cfg in cases.items():
        renderer = make_renderer(cfg)

        def render(i: int, renderer: Renderer = renderer) -> object:
            return renderer.render(cams[i], objs[i], i / 30.0, twists[i], rng=np.random.default_rng([0, i]))

        label = "Renderer, " + name
        show(label, _fps(render, n, name=label))
    label = "Sequence.frame (default scene)"
    show(label, _fps(lambda i: seq.frame(i), n, name=label))

    # the closed-loop simulation's renderer (vscli.simulation.tracked): defects off, wall 0.4 m behind
    intr, target = CameraIntrinsics.d435i(), build_target(TargetConfig())
    wall = np.eye(4)
    wall[2, 3] = 0.4
    loop_cams, obj = _approach(n), np.eye(4)
    roi_cases: list[tuple[str, dict[str, Any]]] = [
        ("closed-loop settings", {}),
        ("closed-loop settings, ROI mode (32 px)", {"roi_margin_px": 32}),
    ]
    for label, extra in roi_cases:
        try:
            loop = Renderer(
                intr, target, DefectsConfig.off(), "noise", seed=0, world_from_background=wall, **extra
            )
        except TypeError:  # a renderer without the ROI mode
            print(f"{label:40s} n/a")
            continue

        def step(i: int, loop: Renderer = loop) -> object:
            return loop.render(loop_cams[i], obj, i / 30.0, np.zeros(6))

        show(label, _fps(step, n, name=label))

    # the loop's path (vscli.simulation.tracked): grey frame + depth on the plane fit's sub-grid of
    # the template mapped by the true homography, paper_exp2's defects (noise, depth noise and
    # holes, the default illumination drift and blur); the colour ROI render of the same as peer
    from vscli.config import load_config
    from vscli.simulation import SimulationConfig
    from vscli.simulation.tracked import _plane_grid
    from vscli.tracking.features import map_pixels

    exp2 = load_config(SimulationConfig, CONFIGS / "paper_exp2.yaml")
    defects = exp2.features.defects
    template = np.asarray(target.template_px, float).reshape(-1, 2)
    twist = np.array([0.01, -0.005, 0.02, 0.05, -0.03, 0.08])
    colour = Renderer(intr, target, defects, "noise", seed=0, world_from_background=wall, roi_margin_px=32)
    grey = Renderer(intr, target, defects, "noise", seed=0, world_from_background=wall, roi_margin_px=32)
    grids = [
        _plane_grid(map_pixels(grey.homography(c, obj), template), exp2.features.tracking.lift, grey.size)
        for c in loop_cams
    ]

    def colour_step(i: int) -> object:
        return colour.render(loop_cams[i], obj, i / 30.0, twist)

    def grey_step(i: int) -> object:
        image, depth = grey.render_grey(loop_cams[i], obj, i / 30.0, twist)
        grid = grids[i]
        return image, depth.frame(*grid) if grid is not None else depth.frame()

    label = "paper_exp2 defects, colour ROI (main)"
    show(label, _fps(colour_step, n, name=label))
    label = "paper_exp2 defects, the loop's grey path"
    show(label, _fps(grey_step, n, name=label))


if __name__ == "__main__":
    main()
