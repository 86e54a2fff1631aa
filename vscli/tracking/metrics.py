"""Tracking metrics (POT-210 style) against ground-truth homographies and poses.

``e_AL = sqrt(1/4 Σ ‖c_i − c_i*‖²)`` over the template corners (the polygon's vertices), precision
at t px = fraction of *all* frames with ``e_AL <= t`` (a lost frame counts as a failure), success
rate = fraction of frames tracked with ``e_AL <= success_threshold_px``; 3D feature error in mm
against the exact points of the target plane seen with the ground-truth poses.
"""

from __future__ import annotations

from collections.abc import Sequence as Seq
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vscli.evaluation.stats import stats_block
from vscli.geometry import invert_pose
from vscli.recordings.sequence import Sequence, Target
from vscli.tracking.features import map_pixels
from vscli.tracking.tracker import FrameTrack

__all__ = ["alignment_errors", "feature_errors_mm", "target_points_object", "tracking_metrics"]

FloatArray = NDArray[np.float64]

PRECISION_THRESHOLDS_PX = (2.0, 5.0, 10.0)


def alignment_errors(H_est: FloatArray, H_true: FloatArray, corners_px: FloatArray) -> FloatArray:
    """e_AL (N,) in px of estimated homographies (N, 3, 3) against true ones (N, 3, 3), over the
    template corners (M, 2) in target px: ``sqrt(1/M Σ ‖H c_i − H* c_i‖²)``; NaN where H is NaN."""
    out = np.full(len(H_est), np.nan)
    for k in range(len(H_est)):
        if np.all(np.isfinite(H_est[k])) and np.all(np.isfinite(H_true[k])):
            d = map_pixels(H_est[k], corners_px) - map_pixels(H_true[k], corners_px)
            out[k] = float(np.sqrt(np.mean(np.sum(d**2, axis=1))))
    return out


def target_points_object(target: Target, target_px: FloatArray) -> FloatArray:
    """Object-frame points (n, 3), m, of target pixels (n, 2): ``((u − W/2)ρ, (v − H/2)ρ, 0)`` with
    ``ρ = size_m[0] / W`` (docs/conventions.md)."""
    if target.size_m is None:
        raise ValueError("target.size_m is unknown")
    h, w = target.image.shape[:2]
    rho = float(target.size_m[0]) / w
    px = np.asarray(target_px, float).reshape(-1, 2)
    return np.c_[(px[:, 0] - w / 2.0) * rho, (px[:, 1] - h / 2.0) * rho, np.zeros(len(px))]


def feature_errors_mm(
    tracks: Seq[FrameTrack], sequence: Sequence, target: Target, tolerance_s: float
) -> FloatArray | None:
    """Error (N, n) in mm of each valid 3D feature against the exact point (NaN where invalid or no
    ground truth), or None when the sequence lacks camera/object poses or the target its size."""
    if sequence.camera_poses is None or sequence.object_poses is None or target.size_m is None:
        return None
    stamps = np.array([t.stamp_ns for t in tracks], dtype=np.int64)
    cam, cam_in = sequence.camera_poses.interpolate(stamps)
    obj, obj_in = sequence.object_poses.interpolate(stamps)
    near = _near(sequence.camera_poses.stamps_ns, stamps, tolerance_s) & _near(
        sequence.object_poses.stamps_ns, stamps, tolerance_s
    )
    pts_obj = target_points_object(target, target.features_px)
    out = np.full((len(tracks), len(pts_obj)), np.nan)
    for k, tr in enumerate(tracks):
        if not (cam_in[k] and obj_in[k] and near[k]) or not tr.valid.any():
            continue
        cam_from_obj = invert_pose(cam[k]) @ obj[k]
        truth = pts_obj @ cam_from_obj[:3, :3].T + cam_from_obj[:3, 3]
        err = np.linalg.norm(tr.points - truth, axis=1) * 1e3
        out[k] = np.where(tr.valid, err, np.nan)
    return out


def _near(track_ns: NDArray[np.int64], query_ns: NDArray[np.int64], tolerance_s: float) -> NDArray[np.bool_]:
    """Query stamps with a ground-truth sample within tolerance on both sides (or exactly at it)."""
    idx = np.searchsorted(track_ns, query_ns, side="left")
    tol = round(tolerance_s * 1e9)
    after = np.clip(idx, 0, len(track_ns) - 1)
    before = np.clip(idx - 1, 0, len(track_ns) - 1)
    exact = track_ns[after] == query_ns
    gap_ok = (np.abs(track_ns[after] - query_ns) <= tol) & (np.abs(query_ns - track_ns[before]) <= tol)
    return exact | gap_ok


def tracking_metrics(
    tracks: Seq[FrameTrack],
    sequence: Sequence,
    target: Target,
    *,
    success_threshold_px: float = 5.0,
    tolerance_s: float = 0.02,
) -> tuple[dict[str, Any], dict[str, FloatArray]]:
    """metrics.json content and per-frame columns (``e_al_px`` when ground truth exists)."""
    n = len(tracks)
    ok = np.array([t.ok for t in tracks], dtype=bool)
    times = np.array([t.time_ms for t in tracks], dtype=float)
    reinit = np.array([t.reinitialised for t in tracks], dtype=bool)
    first = int(np.argmax(ok)) if ok.any() else None
    losses = int(np.sum(ok[:-1] & ~ok[1:])) if n > 1 else 0
    total_s = float(times.sum()) / 1e3
    metrics: dict[str, Any] = {
        "frames": n,
        "tracked_frames": int(ok.sum()),
        "tracked_fraction": float(ok.mean()) if n else float("nan"),
        "first_tracked_frame": first,
        "losses": losses,
        "reinitialisations": int(reinit.sum()),
        "fps": n / total_s if total_s > 0 else float("nan"),
        "time_ms": stats_block(times),
        "iterations": stats_block([t.iterations for t in tracks if t.ok]),
        "zncc": stats_block([t.zncc for t in tracks if t.ok]),
        "ground_truth": False,
    }
    columns: dict[str, FloatArray] = {}
    H_true = sequence.homographies
    if H_true is not None and len(H_true) == n:
        H_est = np.stack([t.H for t in tracks]) if n else np.zeros((0, 3, 3))
        e_al = alignment_errors(H_est, np.asarray(H_true, float), np.asarray(target.template_px, float))
        columns["e_al_px"] = e_al
        filled = np.where(np.isfinite(e_al), e_al, np.inf)
        metrics["ground_truth"] = True
        metrics["e_al_px"] = stats_block(e_al)
        metrics["precision"] = {
            f"{t:g}px": float(np.mean(filled <= t)) if n else float("nan") for t in PRECISION_THRESHOLDS_PX
        }
        metrics["success_rate"] = float(np.mean(ok & (filled <= success_threshold_px))) if n else float("nan")
        metrics["success_threshold_px"] = success_threshold_px
        # tracked frames farther than 10 px from the truth: a wrong homography reported as tracked
        metrics["wrong_tracked_frames"] = int(np.sum(ok & (filled > 10.0)))
    errs = feature_errors_mm(tracks, sequence, target, tolerance_s) if sequence.has_depth else None
    if errs is not None:
        metrics["feature_error_mm"] = stats_block(errs)
    valid = [t.valid for t in tracks if t.ok and len(t.valid)]
    metrics["feature_valid_fraction"] = float(np.mean(np.concatenate(valid))) if valid else float("nan")
    return metrics, columns
