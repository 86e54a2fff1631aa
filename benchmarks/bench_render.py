"""Rendering speed of the synthetic RGB-D scene (run on demand, not by pytest).

    python benchmarks/bench_render.py [--frames 300]

One core (OpenCV and BLAS limited to one thread). Renders the default scene's 640x480 frames
(camera and object poses of ``SceneConfig()``) with the defects off, with the default mild defects,
and with every defect on (occluder included), and compares in the same run with the peer: a bare
``cv2.warpPerspective`` of the same texture with the same homographies (no background, no depth,
no defects). Prints frames/s and the ratio to the bare warp.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from vscli.scene.config import DefectsConfig, OccluderConfig, SceneConfig  # noqa: E402
from vscli.scene.synth import make_renderer, synthesise  # noqa: E402


def _fps(run: Callable[[int], object], n: int, repeats: int = 5) -> float:
    for i in range(min(n, 10)):
        run(i)
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        for i in range(n):
            run(i)
        best = min(best, time.perf_counter() - start)
    return n / best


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
    peer = _fps(bare, n)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, 1 thread used")
    print(f"{n} frames {size[0]}x{size[1]}")
    print(f"{'bare cv2.warpPerspective (peer)':34s} {peer:8.0f} frames/s   ratio 1.00")
    for name, cfg in cases.items():
        renderer = make_renderer(cfg)

        def render(i: int, renderer=renderer) -> object:
            return renderer.render(cams[i], objs[i], i / 30.0, twists[i], rng=np.random.default_rng([0, i]))

        fps = _fps(render, n)
        print(f"{'Renderer, ' + name:34s} {fps:8.0f} frames/s   ratio {fps / peer:.2f} of the bare warp")
    lazy = _fps(lambda i: seq.frame(i), n)
    name = "Sequence.frame (default scene)"
    print(f"{name:34s} {lazy:8.0f} frames/s   ratio {lazy / peer:.2f} of the bare warp")


if __name__ == "__main__":
    main()
