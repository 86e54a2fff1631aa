"""TUM RGB-D folders (extended with object poses, twists, homographies and a target).

Layout (docs/recordings.md): ``rgb.txt``/``depth.txt`` (``t path``), ``groundtruth.txt`` and
``object_groundtruth.txt`` (``t tx ty tz qx qy qz qw``), ``camera_twist.txt`` and
``vd_groundtruth.txt`` (``t vx vy vz wx wy wz``), ``homography.txt`` (``t h00 .. h22``),
``camera.yaml``, ``target.yaml``. Stamps are seconds with up to 9 decimals, read exactly to ns.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
import yaml
from numpy.typing import NDArray

from vscli._threads import usable_cores
from vscli.errors import RecordingError
from vscli.recordings.camera import check_distortion, check_intrinsics
from vscli.recordings.config import RecordingConfig
from vscli.recordings.sequence import CameraIntrinsics, Frame, PoseTrack, Sequence, TwistTrack
from vscli.recordings.target import load_target, write_target
from vscli.recordings.timing import associate, check_increasing, format_stamp, no_depth_paired, parse_stamp

if TYPE_CHECKING:
    from concurrent.futures import Future

__all__ = [
    "PRESETS",
    "read_intrinsics",
    "read_pose_file",
    "read_tum",
    "read_twist_file",
    "write_pose_file",
    "write_tum",
]

FloatArray = NDArray[np.float64]

PRESETS: dict[str, CameraIntrinsics] = {
    "fr1": CameraIntrinsics(fx=517.3, fy=516.5, cx=318.6, cy=255.3, width=640, height=480),
    "fr2": CameraIntrinsics(fx=520.9, fy=521.0, cx=325.1, cy=249.7, width=640, height=480),
    "fr3": CameraIntrinsics(fx=535.4, fy=539.2, cx=320.1, cy=247.6, width=640, height=480),
    "d435i": CameraIntrinsics.d435i(),
}


def _read_table(
    path: Path, columns: int, *, duplicates: bool = False
) -> tuple[NDArray[np.int64], list[list[str]]]:
    """Stamps (ns) and the remaining fields of a whitespace table with ``#`` comments.

    Stamps must increase; with ``duplicates`` a row repeating the previous stamp is dropped
    (the first one is kept: real motion-capture files, e.g. TUM fr2/desk, repeat a few)."""
    stamps: list[int] = []
    rows: list[list[str]] = []
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise RecordingError(f"{path}: cannot read: {err}") from err
    for lineno, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.replace(",", " ").split()
        if len(parts) != columns + 1:
            raise RecordingError(
                f"{path}: line {lineno}: expected {columns + 1} fields (t and {columns} values), "
                f"got {len(parts)}"
            )
        try:
            stamps.append(parse_stamp(parts[0]))
        except ValueError as err:
            raise RecordingError(
                f"{path}: line {lineno}: expected a time stamp in seconds (|t| <= 9223372036 s, "
                f"int64 nanoseconds), got {parts[0][:40]!r}"
            ) from err
        rows.append(parts[1:])
    arr = np.asarray(stamps, dtype=np.int64)
    if duplicates and len(arr) > 1:
        keep = np.concatenate([[True], np.diff(arr) != 0])
        arr, rows = arr[keep], [r for r, k in zip(rows, keep, strict=True) if k]
    check_increasing(arr, str(path))
    return arr, rows


def _floats(path: Path, rows: list[list[str]], columns: int) -> FloatArray:
    try:
        return np.asarray(rows, dtype=np.float64).reshape(len(rows), columns)
    except ValueError as err:
        raise RecordingError(
            f"{path}: expected {columns} numbers after the time stamp on every line"
        ) from err


def read_pose_file(path: Path) -> PoseTrack:
    """A TUM trajectory ``t tx ty tz qx qy qz qw`` (seconds, metres, quaternion xyzw) as a PoseTrack.

    A row repeating the previous stamp is dropped; a stamp going back is an error."""
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: pose file not found")
    stamps, rows = _read_table(path, 7, duplicates=True)
    values = _floats(path, rows, 7)
    quats = values[:, 3:]
    norms = np.linalg.norm(quats, axis=1)
    if np.any(norms < 1e-6) or not np.all(np.isfinite(values)):
        raise RecordingError(f"{path}: expected finite positions and non-zero quaternions qx qy qz qw")
    return PoseTrack(stamps_ns=stamps, positions=values[:, :3].copy(), quats_xyzw=quats / norms[:, None])


def read_twist_file(path: Path) -> TwistTrack:
    """A twist table ``t vx vy vz wx wy wz`` (seconds, m/s, rad/s, camera frame) as a TwistTrack."""
    stamps, rows = _read_table(Path(path), 6, duplicates=True)
    return TwistTrack(stamps_ns=stamps, twists=_floats(Path(path), rows, 6))


def _fmt(x: float) -> str:
    return repr(float(x))  # shortest text that reads back to the same double


def write_pose_file(path: Path, track: PoseTrack, header: str) -> None:
    """Write ``track`` as a TUM trajectory (exact ns stamps, floats that round-trip)."""
    lines = [f"# {header}", "# timestamp tx ty tz qx qy qz qw"]
    for t, p, q in zip(track.stamps_ns, track.positions, track.quats_xyzw, strict=True):
        lines.append(" ".join([format_stamp(int(t)), *map(_fmt, p), *map(_fmt, q)]))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def _write_rows(path: Path, stamps: NDArray[np.int64], values: FloatArray, header: list[str]) -> None:
    lines = [f"# {h}" for h in header]
    for t, row in zip(stamps, values, strict=True):
        lines.append(" ".join([format_stamp(int(t)), *map(_fmt, row)]))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def read_intrinsics(path: Path) -> CameraIntrinsics:
    """``camera.yaml``: fx fy cx cy width height, optional distortion (5 values) and depth_scale."""
    from vscli.config.base import load_yaml
    from vscli.errors import ConfigError

    try:
        data = load_yaml(path.read_text(encoding="utf-8"), str(path))
    except (OSError, UnicodeDecodeError) as err:
        raise RecordingError(f"{path}: cannot read as YAML: {err}") from err
    except ConfigError as err:
        raise RecordingError(str(err)) from err
    if not isinstance(data, dict):
        raise RecordingError(f"{path}: expected a mapping with fx, fy, cx, cy, width, height")
    for key in ("fx", "fy", "cx", "cy", "width", "height"):
        if not isinstance(data.get(key), int | float) or isinstance(data.get(key), bool):
            raise RecordingError(f"{path}: {key}: expected a number")
    for key in ("fx", "fy"):
        if not (math.isfinite(data[key]) and data[key] > 0):
            raise RecordingError(f"{path}: {key}: expected a focal length > 0 in pixels, got {data[key]}")
    for key in ("cx", "cy"):
        if not math.isfinite(data[key]):
            raise RecordingError(
                f"{path}: {key}: expected a finite principal point in pixels, got {data[key]}"
            )
    for key in ("width", "height"):
        value = data[key]
        if not (math.isfinite(value) and value == int(value) and value >= 1):
            raise RecordingError(f"{path}: {key}: expected a whole number of pixels >= 1, got {data[key]}")
    dist = data.get("distortion", []) or []
    if not isinstance(dist, list):
        raise RecordingError(f"{path}: distortion: expected a list of 4, 5, 8, 12 or 14 numbers")
    distortion = check_distortion(dist, str(path))
    scale = data.get("depth_scale", 5000.0)
    if not isinstance(scale, int | float) or scale <= 0:
        raise RecordingError(f"{path}: depth_scale: expected a number > 0 (5000 = 1 m)")
    intrinsics = CameraIntrinsics(
        fx=float(data["fx"]),
        fy=float(data["fy"]),
        cx=float(data["cx"]),
        cy=float(data["cy"]),
        width=int(data["width"]),
        height=int(data["height"]),
        distortion=distortion,
        depth_scale=float(scale),
    )
    return check_intrinsics(intrinsics, str(path))


def _intrinsics_for(folder: Path, config: RecordingConfig) -> CameraIntrinsics:
    if config.camera is not None:
        return read_intrinsics(Path(config.camera))
    if (folder / "camera.yaml").is_file():
        return read_intrinsics(folder / "camera.yaml")
    if config.intrinsics_preset is not None:
        return PRESETS[config.intrinsics_preset]
    name = folder.resolve().name.lower()
    for key, aliases in {
        "fr1": ("freiburg1", "fr1"),
        "fr2": ("freiburg2", "fr2"),
        "fr3": ("freiburg3", "fr3"),
    }.items():
        if any(a in name for a in aliases):
            return PRESETS[key]
    raise RecordingError(
        f"{folder / 'camera.yaml'}: not found and the folder name names no TUM camera; "
        "add camera.yaml or set intrinsics_preset (fr1, fr2, fr3, d435i)"
    )


def _image_table(folder: Path, name: str) -> tuple[NDArray[np.int64], list[Path]]:
    path = folder / name
    stamps, rows = _read_table(path, 1)
    return stamps, [folder / r[0] for r in rows]


def read_rgb(path: Path) -> NDArray[np.uint8]:
    """A colour image file as (H, W, 3) uint8 RGB."""
    if not Path(path).is_file():  # before OpenCV, which would print its own warning
        raise RecordingError(f"{path}: cannot read as an image (missing or corrupt)")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise RecordingError(f"{path}: cannot read as an image (missing or corrupt)")
    if img.dtype != np.uint8:
        raise RecordingError(f"{path}: expected an 8-bit colour image, got {img.dtype}")
    code = (
        cv2.COLOR_GRAY2RGB
        if img.ndim == 2
        else cv2.COLOR_BGRA2RGB
        if img.shape[2] == 4
        else cv2.COLOR_BGR2RGB
    )
    return np.asarray(cv2.cvtColor(img, code), dtype=np.uint8)


def read_depth_png(path: Path, depth_scale: float) -> NDArray[np.float32]:
    """A 16-bit depth PNG as (H, W) float32 metres (value / depth_scale), NaN where 0."""
    if not Path(path).is_file():  # before OpenCV, which would print its own warning
        raise RecordingError(f"{path}: cannot read as an image (missing or corrupt)")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise RecordingError(f"{path}: cannot read as an image (missing or corrupt)")
    if img.dtype != np.uint16 or img.ndim != 2:
        raise RecordingError(
            f"{path}: expected a single-channel 16-bit depth PNG, got {img.dtype} {img.shape}"
        )
    depth = img.astype(np.float32)
    depth *= np.float32(1.0 / depth_scale)
    depth[img == 0] = np.nan
    return depth


def _frame_loader(
    rgb_paths: list[Path],
    depth_paths: list[Path] | None,
    stamps: NDArray[np.int64],
    scale: float,
    size: tuple[int, int] | None = None,
) -> Callable[[int], Frame]:
    def load(i: int) -> Frame:
        rgb = read_rgb(rgb_paths[i])
        if size is not None and (rgb.shape[1], rgb.shape[0]) != size:
            raise RecordingError(
                f"{rgb_paths[i]}: image is {rgb.shape[1]}x{rgb.shape[0]}, expected {size[0]}x{size[1]} "
                "(camera intrinsics)"
            )
        depth = None
        if depth_paths is not None:
            depth = read_depth_png(depth_paths[i], scale)
            if depth.shape != rgb.shape[:2]:
                raise RecordingError(
                    f"{depth_paths[i]}: depth image is {depth.shape[1]}x{depth.shape[0]}, "
                    f"expected the colour image size {rgb.shape[1]}x{rgb.shape[0]}"
                )
        return Frame(stamp_ns=int(stamps[i]), rgb=rgb, depth_m=depth)

    return load


def _align(
    stamps: NDArray[np.int64], src_stamps: NDArray[np.int64], values: FloatArray, tol_ns: int
) -> FloatArray:
    """Rows of ``values`` at the frame ``stamps`` (nearest within ``tol_ns``), NaN elsewhere."""
    out = np.full((len(stamps), *values.shape[1:]), np.nan)
    ia, ib, _ = associate(stamps, src_stamps, tol_ns)
    out[ia] = values[ib]
    return out


# what TUM's associate.py output is usually saved as (ORB-SLAM's examples, ICL-NUIM): rows
# "t_a path_a t_b path_b" of colour and depth already paired, in either order
ASSOCIATION_FILES = ("associations.txt", "association.txt", "associate.txt")


def association_file(folder: Path) -> Path | None:
    """The associate.py output of a TUM-like folder without ``rgb.txt``, or None."""
    for name in ASSOCIATION_FILES:
        if (Path(folder) / name).is_file():
            return Path(folder) / name
    return None


def _pairs_file(folder: Path) -> Path | None:
    """The associate.py output a folder is read from: only when it has no ``rgb.txt`` (which wins)."""
    return None if (Path(folder) / "rgb.txt").is_file() else association_file(folder)


def _is_depth_image(path: Path) -> bool:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED) if path.is_file() else None
    if img is None:
        raise RecordingError(f"{path}: cannot read as an image (missing or corrupt)")
    return bool(img.dtype == np.uint16 and img.ndim == 2)


def _association_tables(
    path: Path,
) -> tuple[tuple[NDArray[np.int64], list[Path]], tuple[NDArray[np.int64], list[Path]]]:
    """(colour stamps, paths), (depth stamps, paths) of an associate.py output; which pair of
    columns is depth is told by the first row's images (a 16-bit single-channel image is depth)."""
    first_stamps, rows = _read_table(path, 3)
    if not rows:
        raise RecordingError(f"{path}: expected at least one row 't_rgb rgb_path t_depth depth_path'")
    try:
        second_stamps = np.asarray([parse_stamp(r[1]) for r in rows], dtype=np.int64)
    except ValueError as err:
        raise RecordingError(f"{path}: third field: expected a time stamp in seconds") from err
    check_increasing(second_stamps, f"{path} (third column)")
    first = (first_stamps, [path.parent / r[0] for r in rows])
    second = (second_stamps, [path.parent / r[2] for r in rows])
    a_depth, b_depth = _is_depth_image(first[1][0]), _is_depth_image(second[1][0])
    if a_depth == b_depth:
        raise RecordingError(
            f"{path}: line 1: expected one colour image and one 16-bit depth image, got "
            f"{'two depth' if a_depth else 'no depth'} images"
        )
    return (second, first) if a_depth else (first, second)


def colour_table(folder: Path) -> tuple[NDArray[np.int64], list[Path], str]:
    """Stamps (ns), image paths and the file they come from: ``rgb.txt``, else an associate.py
    output (:data:`ASSOCIATION_FILES`)."""
    folder = Path(folder)
    pairs = _pairs_file(folder)
    if pairs is None:
        stamps, paths = _image_table(folder, "rgb.txt")
        return stamps, paths, "rgb.txt"
    (stamps, paths), _ = _association_tables(pairs)
    return stamps, paths, pairs.name


def read_tum(folder: Path, config: RecordingConfig | None = None) -> Sequence:
    """Open a TUM RGB-D folder (see module docstring) as a lazily loaded Sequence."""
    config = config or RecordingConfig()
    folder = Path(folder)
    intrinsics = _intrinsics_for(folder, config)
    pairs = _pairs_file(folder)
    if pairs is not None:  # colour and depth already paired by associate.py
        (rgb_stamps, rgb_paths), (depth_table_stamps, depth_table_paths) = _association_tables(pairs)
        rgb_name = depth_name = pairs.name
    else:
        rgb_stamps, rgb_paths = _image_table(folder, "rgb.txt")
        rgb_name, depth_name = "rgb.txt", "depth.txt"
    if len(rgb_stamps) == 0:
        raise RecordingError(f"{folder / rgb_name}: expected at least one image")
    metadata: dict[str, Any] = {"format": "tum", "streams": {}}
    metadata["streams"]["rgb"] = _stream_stats(rgb_name, rgb_stamps)
    has_depth = pairs is not None or (folder / "depth.txt").is_file()
    depth_paths: list[Path] | None = None
    stamps = rgb_stamps
    unmatched = 0
    if has_depth:
        if pairs is not None:
            depth_stamps, all_depth = depth_table_stamps, depth_table_paths
        else:
            depth_stamps, all_depth = _image_table(folder, "depth.txt")
        metadata["streams"]["depth"] = _stream_stats(depth_name, depth_stamps)
        ia, ib, missing = associate(rgb_stamps, depth_stamps, config.tolerance_ns)
        metadata["association"] = _assoc_stats(rgb_stamps, depth_stamps, ia, ib, config.tolerance_s)
        unmatched = len(missing)
        if len(ia) == 0:
            raise no_depth_paired(str(folder / depth_name), config.tolerance_s, rgb_stamps, depth_stamps)
        stamps = rgb_stamps[ia]
        rgb_paths = [rgb_paths[i] for i in ia]
        depth_paths = [all_depth[i] for i in ib]
    load = _frame_loader(
        rgb_paths, depth_paths, stamps, intrinsics.depth_scale, (intrinsics.width, intrinsics.height)
    )
    load(0)  # every frame's size is checked against the camera as it is loaded

    def optional(name: str, reader: Callable[[Path], Any]) -> Any:
        path = folder / name
        if not path.is_file():
            return None
        track = reader(path)
        metadata["streams"][name.removesuffix(".txt")] = _stream_stats(name, track.stamps_ns)
        return track

    homographies = None
    if (folder / "homography.txt").is_file():
        h_stamps, rows = _read_table(folder / "homography.txt", 9)
        metadata["streams"]["homography"] = _stream_stats("homography.txt", h_stamps)
        values = _floats(folder / "homography.txt", rows, 9).reshape(-1, 3, 3)
        homographies = _align(stamps, h_stamps, values, config.tolerance_ns)
    target = load_target(folder / "target.yaml") if (folder / "target.yaml").is_file() else None
    return Sequence(
        name=folder.resolve().name,
        intrinsics=intrinsics,
        stamps_ns=stamps,
        load_frame=load,
        camera_poses=optional("groundtruth.txt", read_pose_file),
        object_poses=optional("object_groundtruth.txt", read_pose_file),
        camera_twist=optional("camera_twist.txt", read_twist_file),
        target=target,
        homographies=homographies,
        vd_true=optional("vd_groundtruth.txt", read_twist_file),
        source=folder,
        unmatched_frames=unmatched,
        has_depth=has_depth,
        metadata=metadata,
        parallel_loads=True,  # each frame is its own files
    )


def _stream_stats(source: str, stamps: NDArray[np.int64]) -> dict[str, Any]:
    n = len(stamps)
    duration = float(stamps[-1] - stamps[0]) * 1e-9 if n > 1 else 0.0
    return {
        "source": source,
        "count": n,
        "start_s": float(stamps[0]) * 1e-9 if n else None,
        "duration_s": duration,
        "rate_hz": (n - 1) / duration if duration > 0 else None,
    }


def _assoc_stats(
    a: NDArray[np.int64], b: NDArray[np.int64], ia: NDArray[np.int64], ib: NDArray[np.int64], tol_s: float
) -> dict[str, Any]:
    dt = np.abs(a[ia] - b[ib]).astype(float) * 1e-6
    return {
        "tolerance_s": tol_s,
        "matched": len(ia),
        "unmatched_rgb": len(a) - len(ia),
        "unused_depth": len(b) - len(ib),
        "mean_dt_ms": float(dt.mean()) if len(dt) else None,
        "max_dt_ms": float(dt.max()) if len(dt) else None,
    }


def png_params(level: int) -> list[int]:
    """OpenCV PNG options: level 0 stores the pixels unfiltered (fastest to read, files about 1.8x
    larger); 1-9 are zlib levels with the SUB filter, level 1 with zlib's run-length strategy
    (on noisy sensor images it gives 9% smaller files than level 1's LZ77 matching and decodes
    about 1.5x faster; docs/performance.md)."""
    if not 0 <= level <= 9:
        raise RecordingError(f"png_compression: expected 0..9, got {level}")
    if level == 0:
        return [cv2.IMWRITE_PNG_COMPRESSION, 0, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_NONE]
    params = [cv2.IMWRITE_PNG_COMPRESSION, level, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_SUB]
    if level == 1:
        params += [cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE]
    return params


def jpeg_params(quality: int) -> list[int]:
    """OpenCV JPEG options for colour frames at ``quality`` (50-100; OpenCV's 4:2:0 chroma)."""
    if not 50 <= quality <= 100:
        raise RecordingError(f"jpeg_quality: expected 50..100, got {quality}")
    return [cv2.IMWRITE_JPEG_QUALITY, int(quality)]


def _frame_images(
    seq: Sequence, i: int, folder: Path, colour: tuple[str, list[int]], depth_params: list[int]
) -> tuple[str, list[tuple[Path, NDArray[Any], list[int]]]]:
    """Frame ``i``'s stamp and what to write for it into ``folder``, each image with its OpenCV
    options: ``rgb/STAMP.EXT`` (BGR; ``colour`` = (EXT, options)) and, with depth,
    ``depth/STAMP.png`` (16-bit units of ``depth_scale``, 0 = no depth); new arrays, whatever
    buffers the sequence reuses."""
    frame = seq.frame(i)
    stamp = format_stamp(frame.stamp_ns)
    ext, colour_params = colour
    bgr = np.asarray(cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR))
    images = [(folder / f"rgb/{stamp}.{ext}", bgr, colour_params)]
    if seq.has_depth:
        if frame.depth_m is None:
            raise RecordingError(f"{seq.name}: frame {i}: expected a depth image (the sequence has depth)")
        if frame.depth_m.shape != frame.rgb.shape[:2]:
            raise RecordingError(
                f"{seq.name}: frame {i}: depth image is {frame.depth_m.shape[1]}x{frame.depth_m.shape[0]}, "
                f"expected the colour image size {frame.rgb.shape[1]}x{frame.rgb.shape[0]}"
            )
        units = np.nan_to_num(frame.depth_m.astype(np.float64) * seq.intrinsics.depth_scale, nan=0.0)
        raw = np.clip(np.rint(units), 0, 65535).astype(np.uint16)
        images.append((folder / f"depth/{stamp}.png", raw, depth_params))
    return stamp, images


def _write_images(images: list[tuple[Path, NDArray[Any], list[int]]]) -> None:
    """Encode and write each ``(path, image, OpenCV params)`` (the path's extension chooses PNG or
    JPEG)."""
    for path, image, params in images:
        if not cv2.imwrite(str(path), image, params):
            raise RecordingError(f"{path}: cannot write the image")


def write_tum(
    seq: Sequence,
    folder: Path,
    *,
    progress: Callable[[int, int], None] | None = None,
    png_compression: int = 0,
    jpeg_quality: int | None = None,
) -> None:
    """Write ``seq`` as a TUM folder into the (existing, empty) ``folder``: PNG colour (lossless),
    or JPEG colour at ``jpeg_quality`` (lossy, :func:`jpeg_params`), 16-bit PNG depth scaled by
    ``intrinsics.depth_scale`` (0 = no depth), every ground-truth file. ``png_compression``: see
    :func:`png_params`."""
    intr = seq.intrinsics
    (folder / "rgb").mkdir()
    rgb_lines = ["# color images", f"# file: '{seq.name}'", "# timestamp filename"]
    depth_lines = ["# depth maps", f"# file: '{seq.name}'", "# timestamp filename"]
    if seq.has_depth:
        (folder / "depth").mkdir()
    n = len(seq)
    png = png_params(png_compression)
    colour = ("png", png) if jpeg_quality is None else ("jpg", jpeg_params(jpeg_quality))
    # the images are encoded and written on worker threads (one per core; OpenCV's encoders release
    # the interpreter's lock) while this thread makes the next frame; at most two per worker wait
    from concurrent.futures import ThreadPoolExecutor

    workers = usable_cores()
    with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="vscli-write") as pool:
        pending: collections.deque[Future[None]] = collections.deque()
        try:
            for i in range(n):
                stamp, images = _frame_images(seq, i, folder, colour, png)
                for lines, (path, _, _) in zip((rgb_lines, depth_lines), images, strict=False):
                    lines.append(f"{stamp} {path.relative_to(folder).as_posix()}")
                pending.append(pool.submit(_write_images, images))
                while len(pending) > 2 * workers or (i == n - 1 and pending):
                    pending.popleft().result()
                    if progress is not None:
                        progress(i + 1 - len(pending), n)
        finally:  # a failure: nothing more is started (the caller removes the folder)
            for future in pending:
                future.cancel()
    (folder / "rgb.txt").write_text("\n".join(rgb_lines) + "\n", encoding="utf-8")
    if seq.has_depth:
        (folder / "depth.txt").write_text("\n".join(depth_lines) + "\n", encoding="utf-8")
    camera = {
        "fx": intr.fx,
        "fy": intr.fy,
        "cx": intr.cx,
        "cy": intr.cy,
        "width": intr.width,
        "height": intr.height,
        "distortion": [float(d) for d in intr.distortion],
        "depth_scale": intr.depth_scale,
    }
    (folder / "camera.yaml").write_text(yaml.safe_dump(camera, sort_keys=False), encoding="utf-8")
    if seq.camera_poses is not None:
        write_pose_file(folder / "groundtruth.txt", seq.camera_poses, "camera pose world_from_camera")
    if seq.object_poses is not None:
        write_pose_file(folder / "object_groundtruth.txt", seq.object_poses, "object pose world_from_object")
    if seq.camera_twist is not None:
        _write_rows(
            folder / "camera_twist.txt",
            seq.camera_twist.stamps_ns,
            seq.camera_twist.twists,
            ["commanded camera twist, camera frame", "timestamp vx vy vz wx wy wz"],
        )
    if seq.vd_true is not None:
        _write_rows(
            folder / "vd_groundtruth.txt",
            seq.vd_true.stamps_ns,
            seq.vd_true.twists,
            ["true relative twist v_d, camera frame", "timestamp vx vy vz wx wy wz"],
        )
    if seq.homographies is not None:
        hom = np.asarray(seq.homographies, dtype=np.float64).reshape(len(seq), 9)
        keep = np.all(np.isfinite(hom), axis=1)
        _write_rows(
            folder / "homography.txt",
            seq.stamps_ns[keep],
            hom[keep],
            ["target-image pixels to frame pixels", "timestamp h00 h01 h02 h10 h11 h12 h20 h21 h22"],
        )
    if seq.target is not None:
        write_target(seq.target, folder)
