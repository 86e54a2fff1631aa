"""``vscli export … --out run.mcap``: run folders as one MCAP file for Foxglove.

Written with Foxglove's own SDK (``foxglove-sdk``: its well-known protobuf schemas ``foxglove.*``
and its MCAP writer; docs/export.md says why). Every run goes under its own topic prefix
``/<name>/…`` and its own frames ``<name>/world``, ``<name>/camera``, … (one TF tree per run).
Log times and message time stamps are the run's own stamps (integer nanoseconds). The file is
written beside its final place and renamed into place when complete, with the Foxglove layout
``<out stem>.layout.json`` beside it.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import uuid
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import foxglove
import numpy as np
from foxglove import channels as ch
from foxglove import messages as m
from foxglove.mcap import MCAPWriteOptions
from numpy.typing import NDArray

from vscli._threads import Prefetch
from vscli.export.runs import ExportError, RunStreams, expand_batches, load_run, safe_name
from vscli.geometry import tq_from_pose
from vscli.runs import atomic_write_text

__all__ = ["SCHEMAS", "ExportResult", "check_output", "export_mcap"]

FloatArray = NDArray[np.float64]
ProgressCallback = Callable[[int, int], None]

#: Topic suffix -> schema name of the message on it (JSON tables: "<table>", schema = table name).
SCHEMAS = {
    "camera/image": "foxglove.CompressedImage",
    "camera/calibration": "foxglove.CameraCalibration",
    "camera/annotations": "foxglove.ImageAnnotations",
    "tf": "foxglove.FrameTransforms",
    "scene": "foxglove.SceneUpdate",
}

_RED = (1.0, 0.2, 0.2, 1.0)
_YELLOW = (1.0, 0.8, 0.0, 1.0)
_GREEN = (0.1, 0.9, 0.2, 1.0)
_BLUE = (0.2, 0.5, 1.0, 1.0)
_WHITE = (1.0, 1.0, 1.0, 1.0)
_BLACK = (0.0, 0.0, 0.0, 0.7)
_FEATURE_SIZE_M = 0.008


@dataclass
class ExportResult:
    """What was written: the MCAP path, its layout, topics -> (schema, message count), frame counts."""

    path: Path
    layout: Path
    topics: dict[str, tuple[str, int]] = field(default_factory=dict)
    frames: int = 0
    runs: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def check_output(out: Path, inputs: Sequence[Path]) -> None:
    """Refuse an output that is an input, lies inside one, or is an existing folder."""
    target = Path(out).resolve()
    for run in inputs:
        src = Path(run).resolve()
        if target == src or src in target.parents:
            raise ExportError(
                f"{out}: --out: equal to or inside the input run folder {run}; expected a path outside it"
            )
    if target.is_dir():
        raise ExportError(f"{out}: --out: expected a file path, found a folder")


def _unique_names(paths: Sequence[Path]) -> list[str]:
    names: list[str] = []
    for p in paths:
        base = safe_name(Path(p).resolve().name)
        name, k = base, 2
        while name in names:
            name = f"{base}_{k}"
            k += 1
        names.append(name)
    return names


def _ts(stamp_ns: int) -> Any:
    return m.Timestamp(sec=stamp_ns // 1_000_000_000, nsec=stamp_ns % 1_000_000_000)


@functools.cache
def _color(rgba: tuple[float, float, float, float]) -> Any:
    return m.Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _json_schema(table: str, columns: Sequence[str]) -> dict[str, Any]:
    return {
        "title": table,
        "type": "object",
        "properties": {name: {"type": "number"} for name in columns},
    }


class _RunWriter:
    """The channels of one run and how to write its frame k."""

    def __init__(
        self, run: RunStreams, ctx: Any, counts: dict[str, list[Any]], pool: ThreadPoolExecutor | None = None
    ) -> None:
        self.run = run
        self.counts = counts
        self.images = run.images
        if run.images is not None and run.images_threadsafe and pool is not None:
            self.images = Prefetch(run.images, len(run), pool)
        p = f"/{run.name}"

        def channel(suffix: str, make: Callable[[str], Any], schema: str) -> Any:
            topic = f"{p}/{suffix}"
            counts[topic] = [schema, 0]
            return topic, make(topic)

        self.image: tuple[str, Any] | None = None
        self.calibration: tuple[str, Any] | None = None
        self.annotations: tuple[str, Any] | None = None
        self.tf: tuple[str, Any] | None = None
        self.scene: tuple[str, Any] | None = None
        if run.images is not None:
            self.image = channel(
                "camera/image", lambda t: ch.CompressedImageChannel(t, context=ctx), SCHEMAS["camera/image"]
            )
        if run.intrinsics is not None:
            self.calibration = channel(
                "camera/calibration",
                lambda t: ch.CameraCalibrationChannel(t, context=ctx),
                SCHEMAS["camera/calibration"],
            )
        if run.features_px is not None or run.outline_px is not None:
            self.annotations = channel(
                "camera/annotations",
                lambda t: ch.ImageAnnotationsChannel(t, context=ctx),
                SCHEMAS["camera/annotations"],
            )
        if run.poses:
            self.tf = channel("tf", lambda t: ch.FrameTransformsChannel(t, context=ctx), SCHEMAS["tf"])
        if run.features_3d is not None:
            self.scene = channel("scene", lambda t: ch.SceneUpdateChannel(t, context=ctx), SCHEMAS["scene"])
        # translations and quaternions of every pose stream, in one vectorised call each
        self.tq: list[tuple[str, str, FloatArray, FloatArray, NDArray[np.bool_]]] = []
        for pose in run.poses:
            finite = np.all(np.isfinite(pose.poses), axis=(1, 2))
            t = np.full((len(pose.poses), 3), np.nan)
            q = np.full((len(pose.poses), 4), np.nan)
            if finite.any():
                t[finite], q[finite] = tq_from_pose(pose.poses[finite])
            self.tq.append((self.frame(pose.parent), self.frame(pose.child), t, q, finite))
        self.tables: list[tuple[str, Any, list[str], list[Any], NDArray[np.int64]]] = []
        for table in run.tables:
            names = list(table.columns)
            schema = _json_schema(table.name, names)
            topic, chan = channel(
                table.name,
                lambda t, sc=schema: foxglove.Channel(t, schema=sc, context=ctx),  # type: ignore[misc]
                table.name,
            )
            # per column: its values as Python numbers (ints stay ints) and where they are finite
            values = [
                (
                    c,
                    table.columns[c].tolist(),
                    np.isfinite(table.columns[c]).tolist() if table.columns[c].dtype.kind == "f" else None,
                )
                for c in names
            ]
            self.tables.append((topic, chan, names, values, table.stamps_ns))
        self.summary: tuple[str, Any] | None = None
        if run.summary:
            self.summary = channel(
                "summary",
                lambda t: foxglove.Channel(t, schema={"title": "summary", "type": "object"}, context=ctx),
                "summary",
            )

    def frame(self, name: str) -> str:
        """The run's frame id of the bare frame ``name``."""
        return f"{self.run.name}/{name}"

    def _log(self, entry: tuple[str, Any], msg: Any, stamp: int) -> None:
        topic, chan = entry
        chan.log(msg, log_time=stamp)
        self.counts[topic][1] += 1

    def events(self, index: int) -> list[tuple[int, int, int, int]]:
        """(stamp, run index, kind, k): kind 0 = frame k, 1 = row k of table j (packed), 2 = summary."""
        out = []
        if self.image or self.calibration or self.annotations or self.tf or self.scene:
            out += [(int(s), index, 0, k) for k, s in enumerate(self.run.stamps_ns)]
        for j, (_, _, _, _, stamps) in enumerate(self.tables):
            out += [(int(s), index, 1, (j << 32) | k) for k, s in enumerate(stamps)]
        if self.summary is not None:
            first = min((int(e[0]) for e in out), default=0)
            out.append((first, index, 2, 0))
        return out

    def write(self, kind: int, k: int) -> None:
        if kind == 0:
            self._frame(k)
        elif kind == 1:
            j, row = k >> 32, k & 0xFFFFFFFF
            topic, chan, _, values, stamps = self.tables[j]
            msg = {c: vals[row] for c, vals, finite in values if finite is None or finite[row]}
            chan.log(msg, log_time=int(stamps[row]))
            self.counts[topic][1] += 1
        elif self.summary is not None:
            stamp = int(self.run.stamps_ns[0]) if len(self.run) else 0
            self._log(self.summary, _plain(self.run.summary), stamp)

    def _frame(self, k: int) -> None:
        run = self.run
        stamp = int(run.stamps_ns[k])
        ts = _ts(stamp)
        camera = self.frame("camera")
        if self.image is not None and self.images is not None:
            image = self.images(k)
            if image is not None:
                data, fmt = image
                self._log(
                    self.image, m.CompressedImage(timestamp=ts, frame_id=camera, data=data, format=fmt), stamp
                )
        if self.calibration is not None and run.intrinsics is not None:
            self._log(self.calibration, _calibration(run, ts, camera), stamp)
        if self.annotations is not None:
            self._log(self.annotations, _annotations(run, k, ts), stamp)
        if self.tf is not None:
            transforms = [
                _transform(t[k], q[k], ts, parent, child)
                for parent, child, t, q, finite in self.tq
                if finite[k]
            ]
            self._log(self.tf, m.FrameTransforms(transforms=transforms), stamp)
        if self.scene is not None:
            self._log(self.scene, _scene(run, k, ts, self.frame), stamp)


def _plain(obj: Any) -> Any:
    """JSON-safe copy: NaN and infinities become None."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    return obj


def _calibration(run: RunStreams, ts: Any, frame: str) -> Any:
    K = run.intrinsics
    assert K is not None
    return m.CameraCalibration(
        timestamp=ts,
        frame_id=frame,
        width=int(K.width),
        height=int(K.height),
        distortion_model="plumb_bob",
        D=[float(d) for d in K.distortion],
        K=[K.fx, 0.0, K.cx, 0.0, K.fy, K.cy, 0.0, 0.0, 1.0],
        R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        P=[K.fx, 0.0, K.cx, 0.0, 0.0, K.fy, K.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    )


def _points2(px: FloatArray) -> list[Any]:
    # vscli puts (0, 0) at the centre of the top-left pixel, Foxglove at its top-left corner
    keep = np.all(np.isfinite(px), axis=1)
    return [m.Point2(x=u + 0.5, y=v + 0.5) for u, v in px[keep].tolist()]


def _annotations(run: RunStreams, k: int, ts: Any) -> Any:
    kind = m.PointsAnnotationType
    points = []

    def draw(shape: Any, pts: list[Any], colour: tuple[float, float, float, float], thickness: float) -> None:
        points.append(
            m.PointsAnnotation(
                timestamp=ts, type=shape, points=pts, outline_color=_color(colour), thickness=thickness
            )
        )

    ok = True if run.ok is None else bool(run.ok[k])
    if run.outline_px is not None and ok:
        outline = _points2(run.outline_px[k])
        if len(outline) >= 3:
            draw(kind.LineLoop, outline, _GREEN, 2.0)
    for px, colour, size in (
        (run.reference_px, _GREEN, 7.0),
        (run.truth_px, _BLUE, 5.0),
    ):
        if px is not None and (pts := _points2(px[k])):
            draw(kind.Points, pts, colour, size)
    if run.features_px is not None:
        valid = (
            run.features_valid[k]
            if run.features_valid is not None
            else np.ones(len(run.features_px[k]), bool)
        )
        for sel, colour in ((valid, _RED), (~valid, _YELLOW)):
            if pts := _points2(run.features_px[k][sel]):
                draw(kind.Points, pts, colour, 6.0)
    texts = []
    if run.labels is not None:
        texts.append(
            m.TextAnnotation(
                timestamp=ts,
                position=m.Point2(x=8.0, y=24.0),
                text=run.labels[k],
                font_size=18.0 if ok else 28.0,
                text_color=_color(_WHITE if ok else _RED),
                background_color=_color(_BLACK),
            )
        )
    return m.ImageAnnotations(points=points, texts=texts)


def _transform(t: FloatArray, q: FloatArray, ts: Any, parent: str, child: str) -> Any:
    return m.FrameTransform(
        timestamp=ts,
        parent_frame_id=parent,
        child_frame_id=child,
        translation=m.Vector3(x=float(t[0]), y=float(t[1]), z=float(t[2])),
        rotation=m.Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
    )


def _spheres(points: FloatArray, colour: tuple[float, float, float, float]) -> list[Any]:
    size = m.Vector3(x=_FEATURE_SIZE_M, y=_FEATURE_SIZE_M, z=_FEATURE_SIZE_M)
    keep = np.all(np.isfinite(points), axis=1)
    colour_msg = _color(colour)
    return [
        m.SpherePrimitive(
            pose=m.Pose(position=m.Vector3(x=x, y=y, z=z), orientation=m.Quaternion(w=1.0)),
            size=size,
            color=colour_msg,
        )
        for x, y, z in points[keep].tolist()
    ]


def _scene(run: RunStreams, k: int, ts: Any, frame: Callable[[str], str]) -> Any:
    entities = []
    for ident, pts, colour in (
        ("features", run.features_3d, _RED),
        ("reference", run.reference_3d, _GREEN),
        ("truth", run.truth_3d if run.kind == "simulate" else None, _BLUE),
    ):
        if pts is not None:
            entities.append(
                m.SceneEntity(
                    timestamp=ts,
                    frame_id=frame("camera"),
                    id=ident,
                    frame_locked=True,
                    spheres=_spheres(pts[k], colour),
                )
            )
    if run.corners_object is not None:
        corners = [m.Point3(x=float(x), y=float(y), z=float(z)) for x, y, z in run.corners_object]
        for name in run.target_frames:
            pose = run.pose("world" if name == "object" else "camera", name)
            if pose is None or not np.all(np.isfinite(pose[k])):
                continue
            line = m.LinePrimitive(
                type=m.LinePrimitiveLineType.LineLoop,
                pose=m.Pose(position=m.Vector3(), orientation=m.Quaternion(w=1.0)),
                thickness=2.0,
                scale_invariant=True,
                points=corners,
                color=_color(_GREEN if name == "object" else _RED),
            )
            entities.append(
                m.SceneEntity(
                    timestamp=ts, frame_id=frame(name), id=f"template_{name}", frame_locked=True, lines=[line]
                )
            )
    return m.SceneUpdate(entities=entities)


def export_mcap(
    runs: Sequence[Path],
    out: Path,
    *,
    images: bool = True,
    progress: ProgressCallback | None = None,
) -> ExportResult:
    """Write run folders ``runs`` into the MCAP file ``out`` and its Foxglove layout beside it
    (a batch folder stands for its runs).

    ``images=False`` leaves the frames out (annotations, poses and tables stay). Raises
    :class:`ExportError` (one line) for an output inside an input or an unreadable run.
    """
    if not runs:
        raise ExportError("RUN_DIR: expected at least one run folder")
    out = Path(out)
    check_output(out, runs)
    runs = expand_batches(runs)
    names = _unique_names(runs)
    streams = [load_run(Path(r), name=n, images=images) for r, n in zip(runs, names, strict=True)]
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.partial-{uuid.uuid4().hex[:8]}"
    ctx = foxglove.Context()
    counts: dict[str, list[Any]] = {}
    # PNG/JPEG frames do not compress further: chunk compression would only cost time
    writer = foxglove.open_mcap(tmp, context=ctx, writer_options=MCAPWriteOptions(compression=None))
    pool = ThreadPoolExecutor(max_workers=max(1, min(4, os.cpu_count() or 1)))
    try:
        writers = [_RunWriter(run, ctx, counts, pool) for run in streams]
        events = sorted(e for i, w in enumerate(writers) for e in w.events(i))
        total = len(events)
        for done, (_, i, kind, k) in enumerate(events, start=1):
            writers[i].write(kind, k)
            if progress is not None and (done % 64 == 0 or done == total):
                progress(done, total)
        pool.shutdown(wait=True)
        writer.close()
        layout = out.with_name(out.stem + ".layout.json")
        from vscli.export.layout import layout_json

        atomic_write_text(layout, layout_json(streams))
        os.replace(tmp, out)
    except BaseException:
        pool.shutdown(wait=True, cancel_futures=True)
        with contextlib.suppress(Exception):
            writer.close()
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    result = ExportResult(path=out, layout=layout, runs=names)
    result.topics = {t: (str(s), int(c)) for t, (s, c) in counts.items()}
    result.frames = sum(len(r) for r in streams if r.images is not None or r.poses)
    result.notes = [f"{r.name}: images: {r.image_note}" for r in streams if r.image_note]
    return result
