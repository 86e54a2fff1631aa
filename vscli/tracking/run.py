"""``vscli track`` as a library call: track a sequence and write its run folder."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd
from numpy.typing import NDArray

from vscli.errors import ConfigError, TargetError, TrackingError
from vscli.recordings.sequence import CameraIntrinsics, Sequence, Target
from vscli.runs import atomic_write_bytes, run_folder, write_csv, write_json
from vscli.tracking.config import TrackConfig
from vscli.tracking.features import map_pixels
from vscli.tracking.metrics import tracking_metrics
from vscli.tracking.repeats import template_repeats
from vscli.tracking.tracker import FrameTrack, Tracker

__all__ = ["draw_track", "run_tracking", "track_sequence", "tracking_table"]

ProgressCallback = Callable[[int, int], None]

_H_NAMES = [f"h{i}{j}" for i in range(3) for j in range(3)]
_READ_AHEAD = 4  # frames decoded ahead of the tracker (Sequence.frames)


def tracking_table(
    tracks: list[FrameTrack], extra: dict[str, NDArray[np.float64]] | None = None
) -> pd.DataFrame:
    """tracking.csv (CONTRACTS.md): ``stamp_ns, h00 … h22, ok, zncc, iterations, time_ms``, then per
    feature ``u{i} v{i} x{i} y{i} z{i}``, then ``reinit``, ``reason`` (why a frame is lost, empty when
    tracked), ``valid{i}`` and any ``extra`` columns."""
    n_feat = len(tracks[0].pixels) if tracks else 0
    data: dict[str, Any] = {"stamp_ns": np.array([t.stamp_ns for t in tracks], dtype=np.int64)}
    H = np.stack([t.H for t in tracks]).reshape(-1, 9) if tracks else np.zeros((0, 9))
    for k, name in enumerate(_H_NAMES):
        data[name] = H[:, k]
    data["ok"] = np.array([int(t.ok) for t in tracks], dtype=np.int64)
    data["zncc"] = np.array([t.zncc for t in tracks])
    data["iterations"] = np.array([t.iterations for t in tracks], dtype=np.int64)
    data["time_ms"] = np.array([t.time_ms for t in tracks])
    for i in range(n_feat):
        data[f"u{i}"] = np.array([t.pixels[i, 0] for t in tracks])
        data[f"v{i}"] = np.array([t.pixels[i, 1] for t in tracks])
        data[f"x{i}"] = np.array([t.points[i, 0] for t in tracks])
        data[f"y{i}"] = np.array([t.points[i, 1] for t in tracks])
        data[f"z{i}"] = np.array([t.points[i, 2] for t in tracks])
    data["reinit"] = np.array([int(t.reinitialised) for t in tracks], dtype=np.int64)
    data["reason"] = [t.message if not t.ok else "" for t in tracks]
    for i in range(n_feat):
        data[f"valid{i}"] = np.array([int(t.valid[i]) for t in tracks], dtype=np.int64)
    for name, values in (extra or {}).items():
        data[name] = values
    return pd.DataFrame(data)


def draw_track(
    rgb: NDArray[np.uint8], track: FrameTrack, target: Target, intrinsics: CameraIntrinsics | None = None
) -> NDArray[np.uint8]:
    """A copy of the raw frame (H, W, 3) RGB with the tracked template outline and features drawn;
    with a distorted ``intrinsics`` the tracker's (ideal-camera) pixels are distorted back onto it."""
    from vscli.recordings.camera import densify, distort_pixels

    out: NDArray[np.uint8] = np.ascontiguousarray(rgb.copy())
    if track.ok:
        poly = map_pixels(track.H, densify(np.asarray(target.template_px, float), 16))
        pixels = track.pixels
        if intrinsics is not None and intrinsics.distorted:
            poly, pixels = distort_pixels(intrinsics, poly), distort_pixels(intrinsics, pixels)
        cv2.polylines(
            out,
            [np.round(poly * 16).astype(np.int32).reshape(-1, 1, 2)],
            True,
            (0, 255, 0),
            2,
            cv2.LINE_AA,
            4,
        )
        for (u, v), good in zip(pixels, track.valid, strict=True):
            colour = (255, 40, 40) if good else (255, 200, 0)
            cv2.circle(out, (round(u * 16), round(v * 16)), 5 * 16, colour, 2, cv2.LINE_AA, 4)
        label = f"zncc {track.zncc:.3f}" + (" (re-init)" if track.reinitialised else "")
    else:
        label = "LOST"
    cv2.putText(out, label, (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (255, 255, 255), 3, cv2.LINE_AA)
    cv2.putText(out, label, (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (0, 0, 0), 1, cv2.LINE_AA)
    return out


def _strip(images: list[NDArray[np.uint8]], width: int) -> NDArray[np.uint8]:
    tiles = []
    for img in images:
        h, w = img.shape[:2]
        tiles.append(cv2.resize(img, (width, max(1, round(h * width / w))), interpolation=cv2.INTER_AREA))
    height = max(t.shape[0] for t in tiles)
    tiles = [
        cv2.copyMakeBorder(t, 0, height - t.shape[0], 0, 4, cv2.BORDER_CONSTANT, value=(255, 255, 255))
        for t in tiles
    ]
    per_row = 6
    rows = []
    for k in range(0, len(tiles), per_row):
        row = tiles[k : k + per_row]
        row += [np.full_like(tiles[0], 255)] * (per_row - len(row)) if len(tiles) > per_row else []
        rows.append(cv2.hconcat(row))
    return np.asarray(cv2.vconcat(rows) if len(rows) > 1 else rows[0], np.uint8)


def track_sequence(
    sequence: Sequence,
    target: Target,
    config: TrackConfig,
    *,
    progress: ProgressCallback | None = None,
    keep: set[int] | None = None,
) -> tuple[list[FrameTrack], dict[int, NDArray[np.uint8]]]:
    """Run the tracker over every frame; returns the tracks and drawn frames for indices in ``keep``."""
    tracker = Tracker(target, sequence.intrinsics, config)
    tracks: list[FrameTrack] = []
    drawn: dict[int, NDArray[np.uint8]] = {}
    n = len(sequence)
    # the next frames are decoded on the other cores while this one is tracked (decoding a
    # frame's compressed images costs about as much as tracking it)
    for k, frame in enumerate(sequence.frames(ahead=_READ_AHEAD)):
        tr = tracker.step(frame)
        tracks.append(tr)
        if keep is not None and k in keep:
            drawn[k] = draw_track(frame.rgb, tr, target, sequence.intrinsics)
        if progress is not None:
            progress(k + 1, n)
    if tracks and not any(t.ok for t in tracks):
        raise TrackingError(
            f"{sequence.source or sequence.name}: the target was never found in {n} frames: "
            f"{tracker.last_error}"
        )
    return tracks, drawn


def _no_lift_hint(sequence: Sequence, tracks: list[FrameTrack], target: Target, config: TrackConfig) -> str:
    """Why no feature got a 3D point although the sequence has depth: the depth found under the
    first tracked template (a depth in millimetres read as metres shows as hundreds of metres)."""
    from vscli.tracking.zncc_ic import polygon_mask

    k = next(i for i, t in enumerate(tracks) if t.ok)
    depth = sequence.frame(k).depth_m
    lift = config.lift
    text = "the sequence has depth but no feature got a 3D point (x, y, z empty, valid{i} = 0)"
    if depth is None:
        return text
    region = map_pixels(tracks[k].H, np.asarray(target.template_px, float))
    values = depth[polygon_mask(region, depth.shape)]
    values = values[np.isfinite(values)]
    if len(values) == 0:
        return f"{text}: frame {k} has no depth under the tracked template"
    median = float(np.median(values))
    where = f"the median depth under the tracked template of frame {k} is {median:.3g} m"
    if not lift.min_depth_m <= median <= lift.max_depth_m:
        in_mm = lift.min_depth_m <= median / 1000.0 <= lift.max_depth_m
        unit = f" (millimetres read as metres? {median / 1000:.3g} m would fit)" if in_mm else ""
        return (
            f"{text}: {where}, outside lift.min_depth_m..max_depth_m ({lift.min_depth_m:g}-"
            f"{lift.max_depth_m:g} m){unit}"
        )
    return f"{text}: {where}; see lift.* (`vscli config dump track`)"


def run_tracking(
    config: TrackConfig, out: Path, *, progress: ProgressCallback | None = None
) -> dict[str, Any]:
    """Track ``config.sequence`` and write the run folder ``out``: tracking.csv, metrics.json,
    strip.png, summary.json (plus config.resolved.yaml, meta.json). Returns the summary."""
    from vscli.recordings import load_target, open_sequence

    if config.sequence is None:
        raise ConfigError("sequence: expected the path of a sequence to track")
    recording = config.recording
    if config.camera is not None:  # replaces the recording's intrinsics, which then need not exist
        recording = recording.model_copy(update={"camera": Path(config.camera)})
    sequence = open_sequence(Path(config.sequence), recording)
    if config.target is not None:
        target = load_target(Path(config.target))
    elif sequence.target is not None:
        target = sequence.target
    else:
        raise TargetError(f"{config.sequence}: the sequence has no target.yaml; pass --target target.yaml")
    n = len(sequence)
    if n == 0:
        raise TrackingError(f"{config.sequence}: the sequence has no frames")
    keep = (
        set(np.unique(np.round(np.linspace(0, n - 1, config.strip_frames)).astype(int)).tolist())
        if config.strip_frames
        else set()
    )
    inputs = [Path(config.sequence)] + [Path(p) for p in (config.target, config.camera) if p is not None]
    with run_folder(Path(out), command="track", config=config, inputs=inputs) as run:
        tracks, drawn = track_sequence(sequence, target, config, progress=progress, keep=keep)
        metrics, columns = tracking_metrics(
            tracks,
            sequence,
            target,
            success_threshold_px=config.success_threshold_px,
            tolerance_s=config.tolerance_s,
        )
        metrics["method"] = config.method
        metrics["has_depth"] = bool(sequence.has_depth)
        metrics["unmatched_frames"] = int(sequence.unmatched_frames)
        repeat = template_repeats(
            target.image,
            np.asarray(target.template_px, float),
            zncc=config.zncc_confident,
            min_shift_px=config.success_threshold_px,
        )
        metrics["target_repeats"] = repeat.as_dict() if repeat is not None else None
        write_csv(run.file("tracking.csv"), tracking_table(tracks, columns))
        write_json(run.file("metrics.json"), metrics)
        if drawn:
            ok, png = cv2.imencode(
                ".png",
                cv2.cvtColor(
                    _strip([drawn[k] for k in sorted(drawn)], config.strip_width_px), cv2.COLOR_RGB2BGR
                ),
            )
            if ok:
                atomic_write_bytes(run.file("strip.png"), png.tobytes())
        summary: dict[str, Any] = {
            "command": "track",
            "sequence": str(config.sequence),
            "method": config.method,
            "frames": n,
            "tracked_fraction": metrics["tracked_fraction"],
            "losses": metrics["losses"],
            "reinitialisations": metrics["reinitialisations"],
            "fps": metrics["fps"],
            "features": len(target.features_px),
            "has_depth": bool(sequence.has_depth),
            "features_3d": bool(sequence.has_depth),
            # the inputs as absolute paths: `vscli estimate` / `export` of the run from another
            # folder find them (config.resolved.yaml keeps them as given)
            "paths": {
                k: str(Path(v).resolve())
                for k in ("sequence", "target", "camera")
                if (v := getattr(config, k))
            },
            "e_al_rmse_px": metrics.get("e_al_px", {}).get("rmse"),
            "feature_error_rmse_mm": metrics.get("feature_error_mm", {}).get("rmse"),
            "outputs": ["tracking.csv", "metrics.json", "strip.png"]
            if drawn
            else ["tracking.csv", "metrics.json"],
        }
        warnings = []
        if not sequence.has_depth:
            warnings.append("the sequence has no depth: x, y, z columns are empty and valid{i} = 0")
        lifted = metrics.get("feature_valid_fraction")
        if sequence.has_depth and any(t.ok for t in tracks) and lifted == 0.0:
            warnings.append(_no_lift_hint(sequence, tracks, target, config))
        if sequence.unmatched_frames:
            window = config.recording.tolerance_s
            warnings.append(
                f"{sequence.unmatched_frames} colour frames have no depth image within {window:g} s and "
                f"were left out ({n} tracked); `vscli dataset info` shows the association, "
                "--set recording.tolerance_s=… widens the window"
            )
        if repeat is not None:
            du, dv = repeat.shift_px
            warnings.append(
                f"the target's template repeats itself (shifted by [{du:.0f}, {dv:.0f}] px it matches "
                f"itself at ZNCC {repeat.zncc:.2f}): a fit off by such a shift cannot be told from the "
                "right one, frames flagged ok may be off by it; draw the template over a part that "
                "occurs once (e.g. include the board's border)"
            )
        if warnings:
            summary["warning"] = "; ".join(warnings)
        write_json(run.file("summary.json"), summary)
    return summary
