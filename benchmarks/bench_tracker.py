"""Benchmark of the homography tracker (``python benchmarks/bench_tracker.py``), on one core.

Side by side in the same process, on the same frames and the same starting estimates:
vscli's ZNCC inverse-compositional aligner (``zncc-ic``, default TrackConfig), its SSD variant,
OpenCV ``findTransformECC`` (homography, OpenCV's default criteria and pre-blur) and, where present,
``findTransformECCMultiScale`` (OpenCV 5, default ECCParameters).

1. Baker-Matthews convergence on real photographs: a 200x150 px template centred in the photo, the
   frame is the photo under a mild known homography, the start is the truth with the 4 template
   corners perturbed by N(0, sigma^2), sigma in {2, 5, 10, 15, 20} px, ``--trials`` trials per
   sigma; converged when the RMS over the 8 corner coordinates is below 1 px. Reports the
   frequency of convergence, the median corner RMS of converged trials and the CPU time per trial.
2. Tracking a 640x480 synthetic sequence (vscli's renderer, hand-held camera at 0.5 m, default
   defects: noise 2 grey levels, illumination drift, motion blur; a ~200x155 px template in the
   frame): frames per second and e_AL, every method started from the true H_0 and predicting with
   constant velocity from its own last two estimates. Also the whole ``Tracker.step`` (grey
   conversion, tracking, loss checks, 3D features from depth) for zncc-ic.

Times are CPU time of this process (``time.process_time``) with OpenCV and BLAS limited to one
thread, so that other jobs sharing the machine inflate them less than wall time would; wall time is
printed too.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core: no BLAS threads

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from datetime import UTC, datetime  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from vscli.tracking.config import TrackConfig  # noqa: E402
from vscli.tracking.features import map_pixels  # noqa: E402
from vscli.tracking.tracker import template_aligner  # noqa: E402
from vscli.tracking.zncc_ic import start_level  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO / ".." / "shared" / "data"
SIGMAS = (2.0, 5.0, 10.0, 15.0, 20.0)
H_TRUE = np.array([[1.02, 0.03, 4.3], [-0.02, 0.99, -2.7], [1e-5, -2e-5, 1.0]])

# (frame grey, H0, predicted corner motion px or None) -> H (NaN on failure)
Align = Callable[[np.ndarray, np.ndarray, float | None], np.ndarray]


def _photos() -> dict[str, np.ndarray]:
    from skimage import data

    out = {
        "astronaut": cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2GRAY),
        "coffee": cv2.cvtColor(data.coffee(), cv2.COLOR_RGB2GRAY),
        "chelsea": cv2.cvtColor(data.chelsea(), cv2.COLOR_RGB2GRAY),
    }
    graffiti = SHARED / "hpatches" / "v_graffiti" / "1.png"
    if graffiti.is_file():
        out["graffiti"] = cv2.imread(str(graffiti), cv2.IMREAD_GRAYSCALE)
    return out


def _vscli(image: np.ndarray, poly: np.ndarray, residual: str) -> Align:
    cfg = TrackConfig.model_validate({"method": f"{residual}-ic"})
    aligner = template_aligner(image, poly, cfg)

    def align(frame: np.ndarray, H0: np.ndarray, moved_px: float | None = None) -> np.ndarray:
        # as Tracker.step: start at the level the predicted motion needs, the whole pyramid on failure
        level = (
            None if moved_px is None or not cfg.adaptive_levels else start_level(moved_px, aligner.n_levels)
        )
        res = aligner.align(frame, H0, start_level=level)
        if level is not None and not res.zncc >= cfg.zncc_min:
            res = aligner.align(frame, H0)
        return res.H

    return align


def _ecc(image: np.ndarray, poly: np.ndarray, multiscale: bool) -> Align:
    lo = np.floor(poly.min(axis=0)).astype(int)
    hi = np.ceil(poly.max(axis=0)).astype(int)
    template = np.ascontiguousarray(image[lo[1] : hi[1] + 1, lo[0] : hi[0] + 1]).astype(np.float32)
    offset = np.array([[1.0, 0.0, lo[0]], [0.0, 1.0, lo[1]], [0.0, 0.0, 1.0]])
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 0.001)  # OpenCV's defaults
    params = None
    if multiscale:
        params = cv2.ECCParameters()  # OpenCV's defaults (4 levels), but a homography
        params.motionType = cv2.MOTION_HOMOGRAPHY

    def align(frame: np.ndarray, H0: np.ndarray, moved_px: float | None = None) -> np.ndarray:
        warp = (H0 @ offset).astype(np.float32)
        warp /= warp[2, 2]
        try:
            if multiscale:
                _, warp = cv2.findTransformECCMultiScale(template, frame.astype(np.float32), warp, params)
            else:
                _, warp = cv2.findTransformECC(
                    template, frame.astype(np.float32), warp, cv2.MOTION_HOMOGRAPHY, criteria, None, 5
                )
        except cv2.error:
            return np.full((3, 3), np.nan)
        H = warp.astype(np.float64) @ np.linalg.inv(offset)
        return H / H[2, 2]

    return align


def _methods(image: np.ndarray, poly: np.ndarray) -> dict[str, Align]:
    out = {
        "vscli zncc-ic": _vscli(image, poly, "zncc"),
        "vscli ssd-ic": _vscli(image, poly, "ssd"),
        "cv2.findTransformECC": _ecc(image, poly, multiscale=False),
    }
    if hasattr(cv2, "findTransformECCMultiScale"):
        out["cv2.findTransformECCMultiScale"] = _ecc(image, poly, multiscale=True)
    return out


def _corner_rms(H: np.ndarray, H_true: np.ndarray, corners: np.ndarray) -> float:
    if not np.all(np.isfinite(H)):
        return float("inf")
    return float(np.sqrt(np.mean((map_pixels(H, corners) - map_pixels(H_true, corners)) ** 2)))


def baker_matthews(trials: int, seed: int) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    for name, image in _photos().items():
        h, w = image.shape
        u0, v0 = (w - 200) / 2.0, (h - 150) / 2.0
        poly = np.array([[u0, v0], [u0 + 199, v0], [u0 + 199, v0 + 149], [u0, v0 + 149]])
        frame = cv2.warpPerspective(image, H_TRUE, (w, h), flags=cv2.INTER_LINEAR)
        corners = map_pixels(H_TRUE, poly)
        methods = _methods(image, poly)
        for sigma in SIGMAS:
            rng = np.random.default_rng([seed, int(sigma)])
            starts = [
                cv2.getPerspectiveTransform(
                    poly.astype(np.float32),
                    (corners + rng.normal(0, sigma, corners.shape)).astype(np.float32),
                ).astype(np.float64)
                for _ in range(trials)
            ]
            for method, align in methods.items():
                errors, cpu, wall = [], 0.0, 0.0
                for H0 in starts:
                    c0, w0 = time.process_time(), time.perf_counter()
                    H = align(frame, H0, None)
                    cpu += time.process_time() - c0
                    wall += time.perf_counter() - w0
                    errors.append(_corner_rms(H, H_TRUE, poly))
                err = np.array(errors)
                conv = err < 1.0
                rows.append(
                    {
                        "image": name,
                        "sigma_px": sigma,
                        "method": method,
                        "converged": float(conv.mean()),
                        "median_rms_px": float(np.median(err[conv])) if conv.any() else float("nan"),
                        "cpu_ms_per_trial": 1e3 * cpu / trials,
                        "wall_ms_per_trial": 1e3 * wall / trials,
                    }
                )
            print(
                f"  {name:9s} sigma {sigma:4.0f}: "
                + ", ".join(
                    f"{r['method'].split()[-1]} {100 * r['converged']:.0f}%" for r in rows[-len(methods) :]
                ),
                flush=True,
            )
    return rows


def sequence_benchmark(frames: int, seed: int) -> dict[str, Any]:
    from vscli.scene.config import DefectsConfig, SceneConfig
    from vscli.scene.synth import synthesise
    from vscli.tracking.features import lift_features
    from vscli.tracking.metrics import alignment_errors
    from vscli.tracking.tracker import Tracker

    seq = synthesise(SceneConfig(duration_s=frames / 30.0, defects=DefectsConfig(), seed=seed))
    assert seq.target is not None and seq.homographies is not None
    loaded = [seq.frame(k) for k in range(len(seq))]
    grays = [cv2.cvtColor(f.rgb, cv2.COLOR_RGB2GRAY) for f in loaded]
    target_gray = cv2.cvtColor(seq.target.image, cv2.COLOR_RGB2GRAY)
    poly = np.asarray(seq.target.template_px, float)
    frame_poly = map_pixels(seq.homographies[0], poly)
    size = frame_poly.max(axis=0) - frame_poly.min(axis=0)
    out: dict[str, Any] = {
        "frames": len(seq),
        "size": [seq.intrinsics.width, seq.intrinsics.height],
        "template_in_frame_px": [round(float(size[0])), round(float(size[1]))],
        "methods": {},
    }
    for method, align in _methods(target_gray, poly).items():
        H_prev2 = None
        H_prev = seq.homographies[0]
        estimates, cpu, wall = [], 0.0, 0.0
        for k, gray in enumerate(grays):
            pred = H_prev if H_prev2 is None else H_prev @ np.linalg.solve(H_prev2, H_prev)
            pred = pred / pred[2, 2]
            c0, w0 = time.process_time(), time.perf_counter()
            moved = float(np.max(np.linalg.norm(map_pixels(pred, poly) - map_pixels(H_prev, poly), axis=1)))
            H = align(gray, pred, moved)
            cpu += time.process_time() - c0
            wall += time.perf_counter() - w0
            estimates.append(H)
            if np.all(np.isfinite(H)):
                H_prev2, H_prev = (H_prev if k else None), H
            else:
                H_prev2, H_prev = None, seq.homographies[k]  # re-seed from the truth: count, don't stop
        e_al = alignment_errors(np.stack(estimates), seq.homographies, poly)
        failed = ~np.isfinite(e_al) | (e_al > 10.0)
        out["methods"][method] = {
            "fps_cpu": len(grays) / cpu,
            "fps_wall": len(grays) / wall,
            "e_al_rmse_px": float(np.sqrt(np.mean(e_al[~failed] ** 2))) if (~failed).any() else float("nan"),
            "e_al_max_px": float(np.max(e_al[~failed])) if (~failed).any() else float("nan"),
            "failed_frames": int(failed.sum()),
        }
    c0 = time.process_time()
    tracker = Tracker(seq.target, seq.intrinsics, TrackConfig())
    init_cpu = time.process_time() - c0
    c0 = time.process_time()
    tracker.step(loaded[0])  # keypoint initialisation: timed apart (start-up)
    first_cpu = time.process_time() - c0
    cpu, wall, ok = 0.0, 0.0, 0
    tracks = []
    for frame in loaded[1:]:
        c0, w0 = time.process_time(), time.perf_counter()
        tr = tracker.step(frame)
        cpu += time.process_time() - c0
        wall += time.perf_counter() - w0
        ok += tr.ok
        tracks.append(tr)
    # the 3D features' share (eq. 17 lifting, plane fit), again on the same tracked frames
    lift_cpu = 0.0
    for frame, tr in zip(loaded[1:], tracks, strict=True):
        if tr.ok:
            region = map_pixels(tr.H, poly)
            c0 = time.process_time()
            lift_features(tr.pixels, frame.depth_m, seq.intrinsics, region, tracker.config.lift)
            lift_cpu += time.process_time() - c0
    n = len(loaded) - 1
    out["tracker_step_zncc_ic_with_3d"] = {
        "fps_cpu": n / cpu,
        "fps_wall": n / wall,
        "cpu_ms_per_frame": cpu / n * 1e3,
        "lift_cpu_ms_per_frame": lift_cpu / n * 1e3,
        "init_cpu_ms": init_cpu * 1e3,
        "first_step_cpu_ms": first_cpu * 1e3,
        "tracked_fraction": ok / n,
    }
    return out


def _floor_cpu_ms() -> float:
    """CPU time (ms) of one ``cv2.warpPerspective`` of a 640x480 grey frame, mean of 300: the
    peer that other jobs on the machine inflate about as much as the figures measured with it."""
    image = np.random.default_rng(0).integers(0, 256, (480, 640), dtype=np.uint8)
    h = np.array([[1.01, 0.02, 3.0], [-0.01, 0.99, 2.0], [1e-5, 2e-5, 1.0]])
    c0 = time.process_time()
    for _ in range(300):
        cv2.warpPerspective(image, h, (640, 480))
    return (time.process_time() - c0) / 300 * 1e3


def _machine() -> dict[str, Any]:
    model = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "date_utc": datetime.now(UTC).strftime("%Y-%m-%d %H:%M"),
        "cpu": model,
        "nproc": os.cpu_count(),
        "load_average": os.getloadavg(),
        "python": platform.python_version(),
        "opencv": cv2.__version__,
        "numpy": np.__version__,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=100, help="Baker-Matthews trials per sigma and image")
    parser.add_argument("--frames", type=int, default=150, help="frames of the synthetic sequence")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--skip-bm", action="store_true", help="skip the Baker-Matthews test")
    parser.add_argument("--skip-sequence", action="store_true", help="skip the sequence test")
    parser.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    results: dict[str, Any] = {"machine": _machine()}
    print(json.dumps(results["machine"]))
    if not args.skip_bm:
        print(f"Baker-Matthews, {args.trials} trials per sigma:")
        rows = baker_matthews(args.trials, args.seed)
        results["baker_matthews"] = rows
        methods = list(dict.fromkeys(r["method"] for r in rows))
        print(f"\n{'sigma':>5}  " + "  ".join(f"{m.split()[-1]:>28}" for m in methods))
        for sigma in SIGMAS:
            cells = []
            for m in methods:
                sel = [r for r in rows if r["method"] == m and r["sigma_px"] == sigma]
                conv = np.mean([r["converged"] for r in sel])
                rms = np.nanmedian([r["median_rms_px"] for r in sel])
                ms = np.mean([r["cpu_ms_per_trial"] for r in sel])
                cells.append(f"{100 * conv:5.1f}% {rms:6.3f}px {ms:7.2f}ms")
            ratio = np.mean(
                [
                    r["cpu_ms_per_trial"]
                    for r in rows
                    if r["method"] == "cv2.findTransformECC" and r["sigma_px"] == sigma
                ]
            ) / np.mean(
                [
                    r["cpu_ms_per_trial"]
                    for r in rows
                    if r["method"] == "vscli zncc-ic" and r["sigma_px"] == sigma
                ]
            )
            print(f"{sigma:5.0f}  " + "  ".join(f"{c:>28}" for c in cells) + f"  ECC/zncc-ic {ratio:4.1f}x")
        ours = np.mean([r["cpu_ms_per_trial"] for r in rows if r["method"] == "vscli zncc-ic"])
        ecc = np.mean([r["cpu_ms_per_trial"] for r in rows if r["method"] == "cv2.findTransformECC"])
        print(f"time per trial: findTransformECC / vscli zncc-ic = {ecc / ours:.2f}x")
    if not args.skip_sequence:
        print(f"\nSequence, {args.frames} frames 640x480:")
        seq = sequence_benchmark(args.frames, args.seed)
        results["sequence"] = seq
        print(f"  template in the frame: {seq['template_in_frame_px']} px")
        for m, r in seq["methods"].items():
            print(
                f"  {m:32s} {r['fps_cpu']:8.1f} frames/s cpu ({r['fps_wall']:7.1f} wall)  "
                f"e_AL rmse {r['e_al_rmse_px']:.3f} px max {r['e_al_max_px']:.3f} px  "
                f"failed {r['failed_frames']}"
            )
        t = seq["tracker_step_zncc_ic_with_3d"]
        floor = _floor_cpu_ms()
        t["floor_cpu_ms"] = floor
        print(
            f"  Tracker.step zncc-ic + 3D features {t['fps_cpu']:8.1f} frames/s cpu "
            f"({t['fps_wall']:.1f} wall): {t['cpu_ms_per_frame']:.3f} ms CPU per frame "
            f"({t['cpu_ms_per_frame'] / floor:.2f} floors), of which lift_features "
            f"{t['lift_cpu_ms_per_frame']:.3f} ms"
        )
        print(
            f"  start-up: Tracker() {t['init_cpu_ms']:.1f} ms CPU, first step (keypoints) "
            f"{t['first_step_cpu_ms']:.1f} ms CPU; floor (one 640x480 warpPerspective) "
            f"{floor:.3f} ms CPU, load {os.getloadavg()[0]:.2f}"
        )
        ratio = seq["methods"]["vscli zncc-ic"]["fps_cpu"] / seq["methods"]["cv2.findTransformECC"]["fps_cpu"]
        print(f"  frames/s: vscli zncc-ic / findTransformECC = {ratio:.2f}x")
    results["machine"]["load_average_end"] = os.getloadavg()
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=2, default=float) + "\n")


if __name__ == "__main__":
    main()
