"""Open any supported recording as a Sequence, write a Sequence in any format, describe one.

Formats are detected from the path: a TUM folder (``rgb.txt``), a ROS 1 ``.bag``, a ROS 2 bag
folder (``metadata.yaml``, sqlite3 or mcap storage), a plain ``.mcap`` file, or a folder holding
exactly one of the bag kinds plus ``target.yaml`` (what :func:`write_sequence` makes for them).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, Literal

import numpy as np

from vscli.errors import RecordingError
from vscli.recordings.config import RecordingConfig
from vscli.recordings.sequence import PoseTrack, Sequence
from vscli.recordings.target import load_target
from vscli.recordings.tum import read_tum, write_tum

__all__ = [
    "FORMATS",
    "check_write_format",
    "detect_format",
    "open_sequence",
    "sequence_info",
    "write_sequence",
]

Format = Literal["tum", "mcap", "rosbag2", "rosbag1"]
FORMATS: tuple[str, ...] = ("tum", "mcap", "rosbag2", "rosbag1")

# what write_sequence names the recording inside the output folder
BAG_NAMES = {"mcap": "sequence.mcap", "rosbag2": "sequence", "rosbag1": "sequence.bag"}


def _bag_children(folder: Path) -> list[Path]:
    found = []
    for child in sorted(folder.iterdir()):
        if child.name.startswith("."):
            continue
        is_bag_file = child.is_file() and child.suffix in (".bag", ".mcap")
        if is_bag_file or (child.is_dir() and (child / "metadata.yaml").is_file()):
            found.append(child)
    return found


def detect_format(path: Path) -> tuple[str, Path]:
    """The kind of recording at ``path`` (``tum``, ``rosbag1``, ``rosbag2``, ``mcap``, ``video``) and the
    file or folder to read; raises RecordingError naming what was expected."""
    path = Path(path)
    if not path.exists():
        raise RecordingError(
            f"{path}: not found (expected a TUM folder, a .bag, a ROS 2 bag folder or an .mcap file)"
        )
    if path.is_file():
        if path.suffix == ".bag":
            return "rosbag1", path
        if path.suffix == ".mcap":
            return "mcap", path
        if path.name == "metadata.yaml":
            return "rosbag2", path.parent
        if path.suffix == ".db3":
            return "rosbag2", path.parent
        from vscli.recordings.video import VIDEO_SUFFIXES

        if path.suffix.lower() in VIDEO_SUFFIXES:
            return "video", path
        if path.suffix.lower() in (".yaml", ".yml"):  # a config given where the sequence belongs
            raise RecordingError(
                f"{path}: a YAML file, not a recording (expected a TUM folder, a .bag, a ROS 2 bag "
                "folder, an .mcap file or a video); a track config goes to --config (-c)"
            )
        raise RecordingError(
            f"{path}: unknown recording file (expected .bag, .mcap, a ROS 2 metadata.yaml or a video:"
            f" {', '.join(VIDEO_SUFFIXES)})"
        )
    from vscli.recordings.tum import association_file

    if (path / "rgb.txt").is_file() or association_file(path) is not None:
        return "tum", path
    if (path / "metadata.yaml").is_file():
        return "rosbag2", path
    children = _bag_children(path)
    if len(children) == 1:
        kind, inner = detect_format(children[0])
        return kind, inner
    if len(children) > 1:
        names = ", ".join(c.name for c in children)
        raise RecordingError(
            f"{path}: expected exactly one recording in the folder, found {len(children)}: {names}"
        )
    expected = "expected rgb.txt, metadata.yaml, or one .bag/.mcap/ROS 2 bag inside"
    from vscli.runs import run_kind_of

    run_kind = run_kind_of(path)
    if run_kind is not None:  # an output of vscli given where its input belongs
        hint = "; `vscli estimate` reads it as its input" if run_kind == "track" else ""
        raise RecordingError(f"{path}: a vscli {run_kind} run folder, not a recording ({expected}){hint}")
    raise RecordingError(f"{path}: no recording found ({expected})" + _image_folder_hint(path))


IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".pgm")


def _image_folder_hint(folder: Path) -> str:
    """What a folder of images without a TUM index holds, and how to make it readable."""
    counts: list[str] = []
    for place in [folder, *sorted(c for c in folder.iterdir() if c.is_dir() and not c.name.startswith("."))]:
        with contextlib.suppress(OSError):
            n = sum(1 for f in place.iterdir() if f.is_file() and f.suffix.lower() in IMAGE_SUFFIXES)
            if n > 1:  # a folder of frames, not a lone target image
                counts.append(f"{n} images in {'./' if place == folder else place.name + '/'}")
    if not counts:
        return ""
    return (
        f"; it holds {', '.join(counts[:4])}: list the colour images in rgb.txt and the depth images in "
        "depth.txt (`t path` per line, t in seconds) and the camera poses in groundtruth.txt to read it as "
        "a TUM folder (docs/recordings.md)"
    )


def open_sequence(path: Path, config: RecordingConfig | None = None) -> Sequence:
    """Open the recording at ``path`` (see :func:`detect_format`) as a lazily loaded Sequence.

    Depth is associated to colour by nearest stamp within ``config.tolerance_s``; colour frames
    without depth are left out and counted in ``Sequence.unmatched_frames``. Ground-truth tracks
    are kept raw; interpolate them at frame stamps with ``PoseTrack.interpolate``.
    """
    config = config or RecordingConfig()
    path = Path(path)
    kind, inner = detect_format(path)
    if kind == "tum":
        return read_tum(inner, config)
    if kind == "video":
        from vscli.recordings.video import read_video

        return read_video(inner, config)
    from vscli.recordings.bags import read_bag

    seq = read_bag(inner, kind, config)
    for place in (path if path.is_dir() else path.parent, inner.parent):
        if seq.target is None and (place / "target.yaml").is_file():
            seq.target = load_target(place / "target.yaml")
    return seq


@contextlib.contextmanager
def _staged(out: Path) -> Iterator[Path]:
    """A hidden staging folder whose contents land in ``out`` only when the block succeeds.

    ``out`` may not exist (the staging folder is renamed into place) or be an existing folder
    (e.g. a run folder being staged by ``vscli.runs.run_folder``): then each staged entry is moved
    into it, refusing to overwrite an entry already there.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise RecordingError(f"{out}: --out: expected a folder, found a file")
    parent = out if out.is_dir() else out.parent
    parent.mkdir(parents=True, exist_ok=True)
    stage = parent / f".{out.name}.partial-{uuid.uuid4().hex[:8]}"
    stage.mkdir()
    try:
        yield stage
        if out.is_dir():
            clashes = [c.name for c in stage.iterdir() if (out / c.name).exists()]
            if clashes:
                raise RecordingError(f"{out}: --out: already holds {clashes[0]}; choose an empty folder")
            for child in sorted(stage.iterdir()):
                os.replace(child, out / child.name)
            stage.rmdir()
        else:
            os.replace(stage, out)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise


def check_write_format(fmt: str, jpeg_quality: int | None = None) -> None:
    """Raise :class:`RecordingError` (one line) unless :func:`write_sequence` can write ``fmt`` with
    these options (a caller may check before it makes the frames)."""
    if fmt not in FORMATS:
        raise RecordingError(f"format {fmt!r}: expected one of {', '.join(FORMATS)}")
    if jpeg_quality is not None and fmt != "tum":
        raise RecordingError(
            f"jpeg_quality: JPEG colour frames are written to TUM folders only, not {fmt} "
            "(bags and MCAP files store the raw images; set jpeg_quality=null)"
        )


def write_sequence(
    seq: Sequence,
    out: Path,
    fmt: Format,
    *,
    progress: Callable[[int, int], None] | None = None,
    rosbag2_storage: Literal["sqlite3", "mcap"] = "sqlite3",
    png_compression: int = 0,
    jpeg_quality: int | None = None,
) -> None:
    """Write ``seq`` into the folder ``out`` as ``fmt``, atomically (nothing is left on failure).

    ``tum``: the TUM layout directly in ``out``. ``mcap``: ``out/sequence.mcap``; ``rosbag2``:
    the ROS 2 bag folder ``out/sequence/`` (``rosbag2_storage``); ``rosbag1``: ``out/sequence.bag``;
    for these the target goes beside the recording as ``target.yaml`` + ``target.png``.
    ``progress(done, total)`` is called after each frame. ``png_compression`` (TUM only): 0
    stores PNGs unfiltered and uncompressed (fastest to read), 1-9 trade read speed for size.
    ``jpeg_quality`` (TUM only): the colour frames as JPEG at this quality (lossy) instead of PNG.
    """
    check_write_format(fmt, jpeg_quality)
    if len(seq) == 0:
        raise RecordingError(f"{seq.name}: expected at least one frame to write")
    from vscli.recordings.target import write_target

    with _staged(Path(out)) as stage:
        if fmt == "tum":
            write_tum(
                seq, stage, progress=progress, png_compression=png_compression, jpeg_quality=jpeg_quality
            )
        else:
            from vscli.recordings.bags import write_bag

            write_bag(seq, stage / BAG_NAMES[fmt], fmt, progress=progress, storage=rosbag2_storage)
            if seq.target is not None:
                write_target(seq.target, stage)


def _coverage(track: PoseTrack | None, stamps: np.ndarray) -> dict[str, Any] | None:
    if track is None:
        return None
    n = len(track)
    dur = float(track.stamps_ns[-1] - track.stamps_ns[0]) * 1e-9 if n > 1 else 0.0
    inside = (
        (stamps >= track.stamps_ns[0]) & (stamps <= track.stamps_ns[-1]) if n else np.zeros(len(stamps), bool)
    )
    return {
        "count": n,
        "rate_hz": (n - 1) / dur if dur > 0 else None,
        "duration_s": dur,
        "frames_covered": int(inside.sum()),
        "coverage": float(inside.mean()) if len(stamps) else 0.0,
    }


def sequence_info(path: Path, config: RecordingConfig | None = None) -> dict[str, Any]:
    """What ``vscli dataset info`` prints: format, streams (counts, rates, durations), frames,
    resolution, intrinsics, ground-truth coverage of the frames and association statistics."""
    seq = open_sequence(Path(path), config)
    stamps = seq.stamps_ns
    n = len(seq)
    dur = float(stamps[-1] - stamps[0]) * 1e-9 if n > 1 else 0.0
    intr = seq.intrinsics
    twist = None
    if seq.camera_twist is not None:
        twist = {"count": len(seq.camera_twist)}
    info: dict[str, Any] = {
        "path": str(path),
        "format": seq.metadata.get("format"),
        "name": seq.name,
        "frames": n,
        "duration_s": dur,
        "rate_hz": (n - 1) / dur if dur > 0 else None,
        "resolution": [intr.width, intr.height],
        "intrinsics": {
            "fx": intr.fx,
            "fy": intr.fy,
            "cx": intr.cx,
            "cy": intr.cy,
            "distortion": list(intr.distortion),
        },
        "depth": seq.has_depth,
        "unmatched_frames": seq.unmatched_frames,
        "association": seq.metadata.get("association"),
        "streams": seq.metadata.get("streams", {}),
        "ground_truth": {
            "camera_poses": _coverage(seq.camera_poses, stamps),
            "object_poses": _coverage(seq.object_poses, stamps),
            "camera_twist": twist,
            "homographies": None
            if seq.homographies is None
            else int(np.all(np.isfinite(seq.homographies.reshape(n, 9)), axis=1).sum()),
            "vd_true": None if seq.vd_true is None else {"count": len(seq.vd_true)},
        },
        "target": None
        if seq.target is None
        else {
            "image": str(seq.target.source) if seq.target.source else None,
            "size_px": [int(seq.target.image.shape[1]), int(seq.target.image.shape[0])],
            "template_vertices": len(seq.target.template_px),
            "features": len(seq.target.features_px),
        },
    }
    if "topics" in seq.metadata:
        info["topics"] = seq.metadata["topics"]
    if seq.metadata.get("ground_truth_notes"):  # why a stream the recording seems to hold is absent
        info["ground_truth_notes"] = seq.metadata["ground_truth_notes"]
    return info
