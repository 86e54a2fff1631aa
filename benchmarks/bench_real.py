"""The tracker on real images nobody here rendered (``python benchmarks/bench_real.py``).

Every real case with ground truth in ``../shared/data``, each tracked with vscli's ``zncc-ic``,
``ssd-ic``, ``ecc`` and ``keypoints`` (default TrackConfig, the stateful :class:`Tracker` as
``vscli track`` runs it) and, in the same run, by plain OpenCV (SIFT, Lowe's ratio test 0.75,
``findHomography`` with ``USAC_MAGSAC``, then ``findTransformECC`` refinement, the reference):

- ``pairs/NAME``: ``homography-pairs`` (boat, adam, city, graf, LePoint1, WhiteBoard) as two-frame
  sequences [target = image A, image B]; template = the bounding box of the pair's hand-annotated
  points in A shrunk by 10% (the annotated plane); ground truth = the inverse of the pair's
  B -> A model. Both images are padded (right/bottom, black) to a common canvas so that one camera
  fits both (WhiteBoard is landscape A, portrait B).
- ``graffiti/1-k``: HPatches v_graffiti, [1.png, k.png], k = 2..6, ``H_1_k``.
- ``graffiti/seq``: v_graffiti 1..6 frame to frame (one sequence, ground truth per frame).
- ``cabinet/k``: TUM fr3 cabinet keyframes [0, k], template on the cabinet's top face in keyframe
  0, ground truth from the mocap poses and a plane fitted to keyframe 0's depth (textureless).
- ``rocket/i``: scikit-image ``rocket`` (low texture), 20 trials: [target, the target under the
  homography moving the template corners by N(0, 5²) px].
- ``video/bruegel``: ViSP's bruegel.mp4 (no ground truth): e_AL against a per-frame keypoint
  estimate (SIFT + MAGSAC + ECC), reported as a drift, every frame.

Per case and method: e_AL of the last frame (px), ok, ZNCC, time. Totals per method: silent wrong
answers (ok = 1 and e_AL > 5 px), losses where the reference is within 3 px, median e_AL on
successes, and cases where zncc-ic is worse than the reference by more than 0.5 px.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from datetime import UTC, datetime  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from vscli.errors import TargetError  # noqa: E402
from vscli.recordings.sequence import CameraIntrinsics, Frame, Target  # noqa: E402
from vscli.tracking.config import TrackConfig  # noqa: E402
from vscli.tracking.features import map_pixels  # noqa: E402
from vscli.tracking.tracker import Tracker  # noqa: E402
from vscli.tracking.zncc_ic import polygon_mask  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SHARED = (REPO / ".." / "shared" / "data").resolve()
METHODS = ("zncc-ic", "ssd-ic", "ecc", "keypoints")
PAIRS = ("boat", "adam", "city", "graf", "LePoint1", "WhiteBoard")
WRONG_PX = 5.0
REFERENCE_OK_PX = 3.0


@dataclass
class Case:
    """A real sequence: RGB frames (first = the target image for two-frame cases), the target, the
    true homographies (N, 3, 3) target px -> frame px (NaN where unknown)."""

    name: str
    target: Target
    frames: list[np.ndarray]
    truth: np.ndarray
    kind: str = "pair"
    extra: dict[str, Any] = field(default_factory=dict)


def _rgb(path: Path) -> np.ndarray:
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise FileNotFoundError(path)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _pad(images: list[np.ndarray]) -> list[np.ndarray]:
    h = max(i.shape[0] for i in images)
    w = max(i.shape[1] for i in images)
    return [
        cv2.copyMakeBorder(i, 0, h - i.shape[0], 0, w - i.shape[1], cv2.BORDER_CONSTANT, value=(0, 0, 0))
        for i in images
    ]


def _box(points: np.ndarray, shrink: float = 0.1) -> np.ndarray:
    lo, hi = points.min(axis=0), points.max(axis=0)
    c, half = 0.5 * (lo + hi), 0.5 * (hi - lo) * (1.0 - shrink)
    return np.array(
        [
            [c[0] - half[0], c[1] - half[1]],
            [c[0] + half[0], c[1] - half[1]],
            [c[0] + half[0], c[1] + half[1]],
            [c[0] - half[0], c[1] + half[1]],
        ]
    )


def _target(image: np.ndarray, poly: np.ndarray) -> Target:
    return Target(image=image, template_px=poly, features_px=poly.mean(axis=0, keepdims=True))


def pair_cases(root: Path = SHARED, names: tuple[str, ...] = PAIRS) -> list[Case]:
    """``homography-pairs``: [A, B], template on A's annotated points, truth inv(model)."""
    out = []
    folder = root / "homography-pairs"
    for name in names:
        files = {p.stem[len(name) :]: p for p in folder.glob(f"{name}[AB].*")}
        if set(files) != {"A", "B"}:
            continue
        a, b = _pad([_rgb(files["A"]), _rgb(files["B"])])
        model = np.loadtxt(folder / f"{name}_model.txt")  # B -> A
        H = np.linalg.inv(model)
        H /= H[2, 2]
        pts = np.loadtxt(folder / f"{name}_pts.txt")
        pts = pts[pts[:, 6] == 1] if np.any(pts[:, 6] == 1) else pts
        poly = _box(pts[:, :2])
        out.append(Case(f"pairs/{name}", _target(a, poly), [a, b], np.stack([np.eye(3), H])))
    return out


GRAFFITI_POLY = np.array([[150.0, 120.0], [650.0, 120.0], [650.0, 520.0], [150.0, 520.0]])


def graffiti_cases(root: Path = SHARED) -> list[Case]:
    """v_graffiti [1, k] for k = 2..6 and the frame-to-frame sequence 1..6."""
    folder = root / "hpatches" / "v_graffiti"
    if not folder.is_dir():
        return []
    images = [_rgb(folder / f"{k}.png") for k in range(1, 7)]
    truths = [np.eye(3)] + [np.loadtxt(folder / f"H_1_{k}") for k in range(2, 7)]
    truths = [H / H[2, 2] for H in truths]
    target = _target(images[0], GRAFFITI_POLY)
    out = [
        Case(f"graffiti/1-{k}", target, [images[0], images[k - 1]], np.stack([truths[0], truths[k - 1]]))
        for k in range(2, 7)
    ]
    out.append(Case("graffiti/seq", target, images, np.stack(truths), kind="sequence"))
    return out


def rocket_cases(trials: int = 20, sigma: float = 5.0, seed: int = 0) -> list[Case]:
    """Low texture: scikit-image rocket, the template corners moved by N(0, sigma²) px."""
    from skimage import data

    image = np.ascontiguousarray(data.rocket())
    h, w = image.shape[:2]
    poly = np.array([[w * 0.3, h * 0.25], [w * 0.7, h * 0.25], [w * 0.7, h * 0.75], [w * 0.3, h * 0.75]])
    rng = np.random.default_rng(seed)
    out = []
    for i in range(trials):
        moved = poly + rng.normal(0.0, sigma, poly.shape)
        H = cv2.getPerspectiveTransform(poly.astype(np.float32), moved.astype(np.float32))
        frame = cv2.warpPerspective(image, H, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        out.append(
            Case(f"rocket/{i}", _target(image, poly), [image, frame], np.stack([np.eye(3), H]), "rocket")
        )
    return out


CABINET_K = np.array([[535.4, 0.0, 320.1], [0.0, 539.2, 247.6], [0.0, 0.0, 1.0]])
CABINET_TOP = np.array([[215.0, 40.0], [365.0, 12.0], [525.0, 150.0], [320.0, 195.0]])


def cabinet_cases(root: Path = SHARED, keyframes: tuple[int, ...] = (1, 2, 3)) -> list[Case]:
    """TUM fr3 cabinet: [keyframe 0, keyframe k]; truth from the mocap poses and the top face's
    plane fitted (least squares, then inliers within 1 cm) to keyframe 0's depth."""
    from scipy.spatial.transform import Rotation

    folder = root / "tum-fr3-cabinet"
    if not folder.is_dir():
        return []
    poses = np.loadtxt(folder / "truth_cam_poses.txt")

    def world_from_cam(k: int) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = Rotation.from_quat(poses[k, 4:8]).as_matrix()
        T[:3, 3] = poses[k, 1:4]
        return T

    image0 = _rgb(folder / "raw_imgs" / "0000_rgb_raw.jpg")
    depth = cv2.imread(str(folder / "depth_imgs" / "0000_depth_raw.png"), cv2.IMREAD_UNCHANGED) / 5000.0
    inner = _box(CABINET_TOP, 0.0)
    mask = polygon_mask(CABINET_TOP * 0.8 + CABINET_TOP.mean(axis=0) * 0.2, depth.shape) & (depth > 0)
    vs, us = np.nonzero(mask)
    z = depth[vs, us]
    pts = np.c_[(us - CABINET_K[0, 2]) * z / CABINET_K[0, 0], (vs - CABINET_K[1, 2]) * z / CABINET_K[1, 1], z]
    keep = np.ones(len(pts), bool)
    for _ in range(3):
        c = pts[keep].mean(axis=0)
        n = np.linalg.svd(pts[keep] - c, full_matrices=False)[2][2]
        keep = np.abs((pts - c) @ n) < 0.01
    d = float(n @ c)  # plane n·X = d in camera 0
    del inner
    out = []
    T0 = world_from_cam(0)
    target = _target(image0, CABINET_TOP)
    for k in keyframes:
        Tk = world_from_cam(k)
        k_from_0 = np.linalg.inv(Tk) @ T0
        R, t = k_from_0[:3, :3], k_from_0[:3, 3]
        H = CABINET_K @ (R + np.outer(t, n) / d) @ np.linalg.inv(CABINET_K)
        frame = _rgb(folder / "raw_imgs" / f"{k:04d}_rgb_raw.jpg")
        out.append(
            Case(f"cabinet/{k}", target, [image0, frame], np.stack([np.eye(3), H / H[2, 2]]), "cabinet")
        )
    return out


BRUEGEL_POLY = np.array([[215.0, 205.0], [495.0, 185.0], [500.0, 395.0], [225.0, 420.0]])


def video_case(root: Path = SHARED) -> list[Case]:
    """bruegel.mp4 (no ground truth): the truth is a per-frame keypoint + ECC estimate."""
    path = root / "videos" / "bruegel.mp4"
    if not path.is_file():
        return []
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, bgr = cap.read()
        if not ok:
            break
        frames.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    cap.release()
    target = _target(frames[0], BRUEGEL_POLY)
    ref = Reference(target)
    truth = np.stack([ref.estimate(f)[0] for f in frames])
    return [Case("video/bruegel", target, frames, truth, kind="sequence")]


class Reference:
    """Plain OpenCV: SIFT (target template / whole frame), ratio test 0.75, USAC_MAGSAC 3 px, then
    findTransformECC (homography, 100 iterations, eps 1e-6, gaussFiltSize 1) on the template crop."""

    def __init__(self, target: Target) -> None:
        gray = cv2.cvtColor(target.image, cv2.COLOR_RGB2GRAY)
        self.poly = np.asarray(target.template_px, float)
        self.mask = polygon_mask(self.poly, gray.shape).astype(np.uint8) * 255
        self.sift = cv2.SIFT_create(nfeatures=2000)  # type: ignore[attr-defined]
        self.kp, self.desc = self.sift.detectAndCompute(gray, self.mask)
        lo = np.maximum(np.floor(self.poly.min(axis=0)), 0).astype(int)
        hi = np.ceil(self.poly.max(axis=0)).astype(int)
        self.crop = gray[lo[1] : hi[1] + 1, lo[0] : hi[0] + 1].astype(np.float32)
        self.crop_mask = np.ascontiguousarray(self.mask[lo[1] : hi[1] + 1, lo[0] : hi[0] + 1])
        self.offset = np.array([[1.0, 0, lo[0]], [0, 1.0, lo[1]], [0, 0, 1.0]])

    def estimate(self, rgb: np.ndarray) -> tuple[np.ndarray, float]:
        """(H (3, 3) target px -> frame px or NaN, ECC score)."""
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        nan = np.full((3, 3), np.nan)
        kp, desc = self.sift.detectAndCompute(gray, None)
        if desc is None or self.desc is None or len(kp) < 2:
            return nan, float("nan")
        pairs = cv2.BFMatcher(cv2.NORM_L2).knnMatch(self.desc, desc, k=2)
        good = [m[0] for m in pairs if len(m) == 2 and m[0].distance < 0.75 * m[1].distance]
        if len(good) < 4:
            return nan, float("nan")
        src = np.float32([self.kp[m.queryIdx].pt for m in good])
        dst = np.float32([kp[m.trainIdx].pt for m in good])
        H, _ = cv2.findHomography(src, dst, cv2.USAC_MAGSAC, 3.0, maxIters=5000, confidence=0.999)
        if H is None:
            return nan, float("nan")
        warp = (H @ self.offset).astype(np.float32)
        warp /= warp[2, 2]
        try:
            rho, warp = cv2.findTransformECCWithMask(
                self.crop,
                gray.astype(np.float32),
                self.crop_mask,
                np.full(gray.shape, 255, np.uint8),
                warp,
                cv2.MOTION_HOMOGRAPHY,
                (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-6),
                1,
            )
        except cv2.error:
            return H / H[2, 2], float("nan")
        out = warp.astype(np.float64) @ np.linalg.inv(self.offset)
        return out / out[2, 2], float(rho)


def e_al(H: np.ndarray, H_true: np.ndarray, poly: np.ndarray) -> float:
    """Corner error sqrt(1/4 Σ ‖H c − H* c‖²), px (NaN when either is unknown)."""
    if not (np.all(np.isfinite(H)) and np.all(np.isfinite(H_true))):
        return float("nan")
    d = map_pixels(H, poly) - map_pixels(H_true, poly)
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))


def camera_for(frames: list[np.ndarray]) -> CameraIntrinsics:
    h, w = frames[0].shape[:2]
    return CameraIntrinsics(fx=float(w), fy=float(w), cx=w / 2.0, cy=h / 2.0, width=w, height=h)


def run_tracker(case: Case, method: str, config: TrackConfig | None = None) -> list[dict[str, Any]]:
    """Track every frame of ``case`` with ``method``: per frame e_AL, ok, zncc, time, message."""
    cfg = config or TrackConfig.model_validate({"method": method})
    try:
        tracker = Tracker(case.target, camera_for(case.frames), cfg)
    except TargetError as err:  # e.g. a textureless template: refused, every frame lost
        return [
            {
                "e_al": float("nan"),
                "e_al_any": float("nan"),
                "ok": False,
                "zncc": float("nan"),
                "time_ms": 0.0,
                "message": str(err),
                "reinit": False,
            }
            for _ in case.frames
        ]
    rows = []
    for k, rgb in enumerate(case.frames):
        t0 = time.process_time()
        tr = tracker.step(Frame(k, rgb, None))
        rows.append(
            {
                "e_al": e_al(tr.H, case.truth[k], case.target.template_px) if tr.ok else float("nan"),
                "e_al_any": e_al(tr.H, case.truth[k], case.target.template_px),
                "ok": bool(tr.ok),
                "zncc": float(tr.zncc),
                "time_ms": (time.process_time() - t0) * 1e3,
                "message": tr.message,
                "reinit": bool(tr.reinitialised),
            }
        )
    return rows


def run_reference(case: Case) -> list[dict[str, Any]]:
    ref = Reference(case.target)
    rows = []
    for k, rgb in enumerate(case.frames):
        t0 = time.process_time()
        H, rho = ref.estimate(rgb)
        err = e_al(H, case.truth[k], case.target.template_px)
        rows.append(
            {
                "e_al": err,
                "ok": bool(np.all(np.isfinite(H))),
                "zncc": rho,
                "time_ms": (time.process_time() - t0) * 1e3,
            }
        )
    return rows


def all_cases(quick: bool = False) -> list[Case]:
    cases = pair_cases() + graffiti_cases() + cabinet_cases()
    cases += rocket_cases(5 if quick else 20)
    if not quick:
        cases += video_case()
    return cases


def _print_case(name: str, per: dict[str, Any], cols: tuple[str, ...]) -> None:
    n = max(len(v) for v in per.values())
    for k in range(n):
        label = name if n == 1 else f"{name}#{k + 2}"
        print(
            f"{label:<18}" + "".join(f"{_fmt(per[m][k]) if m in per else '':<32}" for m in cols), flush=True
        )


def evaluate(cases: list[Case], methods: tuple[str, ...], verbose: bool = False) -> dict[str, Any]:
    """Per case (frames after the first), per method and the reference: e_AL, ok, ZNCC, time."""
    results: dict[str, Any] = {}
    for case in cases:
        per: dict[str, Any] = {}
        ref = run_reference(case) if case.name != "video/bruegel" else None
        for method in methods:
            per[method] = run_tracker(case, method)[1:]
        if ref is not None:
            per["opencv"] = ref[1:]
        results[case.name] = per
        if verbose:
            _print_case(case.name, per, (*methods, "opencv"))
    return results


def totals(results: dict[str, Any], methods: tuple[str, ...]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for method in (*methods, "opencv"):
        silent, lost_ref_ok, worse, succ, frames = 0, 0, 0, [], 0
        for per in results.values():
            if method not in per:
                continue
            ref = per.get("opencv")
            for k, row in enumerate(per[method]):
                frames += 1
                truth_known = np.isfinite(row["e_al"]) or not row["ok"]
                ref_ok = ref is not None and ref[k]["e_al"] <= REFERENCE_OK_PX
                if row["ok"] and truth_known and row["e_al"] > WRONG_PX:
                    silent += 1
                if row["ok"] and row["e_al"] <= WRONG_PX:
                    succ.append(row["e_al"])
                if not row["ok"] and ref_ok:
                    lost_ref_ok += 1
                if ref_ok and row["ok"] and row["e_al"] > ref[k]["e_al"] + 0.5:
                    worse += 1
        out[method] = {
            "frames": frames,
            "silent_wrong": silent,
            "lost_where_reference_ok": lost_ref_ok,
            "worse_than_reference_by_0.5px": worse,
            "successes": len(succ),
            "median_e_al_success_px": float(np.median(succ)) if succ else None,
        }
    return out


def _fmt(row: dict[str, Any]) -> str:
    ok = "ok " if row["ok"] else "LOST"
    err = f"{row['e_al']:.2f}" if np.isfinite(row["e_al"]) else "-"
    return f"{ok} {err:>7} z{row['zncc']:.2f} {row['time_ms']:5.0f}ms"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="5 rocket trials, no video")
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--only", default="", help="run only cases whose name contains this")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    methods = tuple(m for m in args.methods.split(",") if m)
    started = datetime.now(UTC)
    t0 = time.perf_counter()
    cases = [c for c in all_cases(args.quick) if args.only in c.name]
    cols = (*methods, "opencv")
    print(f"{'case':<18}" + "".join(f"{m:<32}" for m in cols), flush=True)
    results = evaluate(cases, methods, verbose=True)
    if args.json:  # the per-case results first, whatever happens next
        args.json.write_text(json.dumps({"results": results}, indent=1))
    tot = totals(results, methods)
    print(json.dumps(tot, indent=1))
    meta = {
        "started": started.isoformat(timespec="seconds"),
        "wall_s": time.perf_counter() - t0,
        "load": os.getloadavg(),
        "python": platform.python_version(),
        "opencv": cv2.__version__,
    }
    print(json.dumps(meta))
    if args.json:
        args.json.write_text(json.dumps({"meta": meta, "totals": tot, "results": results}, indent=1))


if __name__ == "__main__":
    main()
