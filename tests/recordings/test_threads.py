"""Reading and writing TUM folders on worker threads: ``Sequence.frames(ahead=N)`` decodes the next
frames while the caller works on the current one (``vscli track``), ``write_tum`` encodes the PNGs
while the next frame is made (``vscli dataset synth``); the same frames, files and errors, and no
thread left behind."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from vscli.batch.execute import RunTask, execute_run
from vscli.errors import RecordingError
from vscli.recordings import CameraIntrinsics, Frame, Sequence, open_sequence, write_sequence
from vscli.recordings.sequence import one_thread_loads
from vscli.recordings.timing import format_stamp
from vscli.recordings.tum import png_params
from vscli.tracking.config import TrackConfig

from .test_real_writers import H, Msgs, W, write_mcap_ros2, write_rosbags

N_FRAMES = 12


def _written(tmp_path: Path, fmt: str) -> Path:
    """A sequence of noisy 64x48 RGB-D frames written by the project's writer as ``fmt``."""
    rng = np.random.default_rng(5)
    stamps = 1_700_000_000_000_000_000 + np.arange(N_FRAMES, dtype=np.int64) * 33_333_333
    frames = [
        Frame(
            int(t),
            rng.integers(0, 256, (48, 64, 3), dtype=np.uint8),
            (np.round(rng.uniform(0.3, 3.0, (48, 64)) * 5000) / 5000).astype(np.float32),
        )
        for t in stamps
    ]
    intrinsics = CameraIntrinsics(fx=60.0, fy=60.0, cx=31.5, cy=23.5, width=64, height=48)
    seq = Sequence(name="s", intrinsics=intrinsics, stamps_ns=stamps, load_frame=lambda i: frames[i])
    out = tmp_path / fmt
    write_sequence(seq, out, fmt, png_compression=1)  # type: ignore[arg-type]
    return out


def _threads(prefix: str) -> set[str]:
    return {t.name for t in threading.enumerate() if t.name.startswith(prefix)}


def _readers() -> set[str]:
    return _threads("vscli-read")


def test_frames_read_ahead_are_the_frames_read_one_at_a_time(tmp_path: Path) -> None:
    folder = _written(tmp_path, "tum")
    plain = list(open_sequence(folder).frames())
    seen_readers = []
    ahead = []
    for frame in open_sequence(folder).frames(ahead=4):
        seen_readers.append(_readers())
        ahead.append(frame)
    _assert_same_frames(ahead, plain)
    assert any(seen_readers), "the frames were not decoded on worker threads"
    assert not _readers(), "a decoding thread outlived the iteration"


def _assert_same_frames(got: list[Frame], expected: list[Frame]) -> None:
    assert len(got) == len(expected) == N_FRAMES
    for a, b in zip(got, expected, strict=True):
        assert a.stamp_ns == b.stamp_ns
        np.testing.assert_array_equal(a.rgb, b.rgb)
        np.testing.assert_array_equal(a.depth_m, b.depth_m)


def test_a_corrupt_frame_read_ahead_raises_where_it_is_reached(tmp_path: Path) -> None:
    """An unreadable file raises the reader's error when the caller reaches its frame, after the
    frames before it, as one-at-a-time loading does (a worker's error is not lost or early)."""
    folder = _written(tmp_path, "tum")
    seq = open_sequence(folder)
    broken = sorted((folder / "rgb").glob("*.png"))[7]
    broken.write_bytes(b"not a png")
    got = []
    with pytest.raises(RecordingError, match=broken.name):
        for frame in seq.frames(ahead=4):
            got.append(frame.stamp_ns)
    assert got == seq.stamps_ns[:7].tolist()
    assert not _readers()


def test_stopping_early_leaves_no_decoding_thread(tmp_path: Path) -> None:
    frames = open_sequence(_written(tmp_path, "tum")).frames(ahead=4)
    first = next(frames)
    assert first.rgb.shape == (48, 64, 3) and _readers()
    frames.close()  # (what a for loop that breaks or raises does to the generator)
    assert not _readers()


def _bag(tmp_path: Path, kind: str, broken: int | None = None) -> Path:
    """A RealSense-like recording of N_FRAMES noisy 64x48 frames written by the real writers
    (rosbags: ROS 1 and ROS 2 SQLite; mcap-ros2: plain MCAP): PNG-compressed colour, 16UC1 depth,
    camera_info; frame ``broken``'s colour bytes are not an image."""
    rng = np.random.default_rng(11)
    items: list[tuple[str, str, int, Any]] = []
    for i in range(N_FRAMES):
        t = 1_700_000_000_000_000_000 + i * 33_333_333
        rgb = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
        mm = rng.integers(300, 6000, (H, W)).astype(np.uint16)

        def colour(b: Msgs, t: int = t, a: np.ndarray = rgb, bad: bool = i == broken) -> Any:
            msg = b.compressed(t, a)
            if bad:
                msg = b.m(
                    "sensor_msgs/msg/CompressedImage",
                    header=b.header(t, "camera_color_optical_frame"),
                    format="rgb8; png compressed bgr8",
                    data=b.arr(np.frombuffer(b"not an image", np.uint8)),
                )
            return msg

        items.append(("/camera/color/image_raw/compressed", "sensor_msgs/msg/CompressedImage", t + 1, colour))
        items.append(
            (
                "/camera/aligned_depth_to_color/image_raw",
                "sensor_msgs/msg/Image",
                t + 2,
                lambda b, t=t, d=mm: b.image(t, d, "16UC1"),
            )
        )
        items.append(
            ("/camera/color/camera_info", "sensor_msgs/msg/CameraInfo", t + 3, lambda b, t=t: b.info(t))
        )
    path = tmp_path / {"rosbag1": "x.bag", "mcap": "x.mcap"}.get(kind, "x")
    if kind == "mcap":
        write_mcap_ros2(path, items)
    else:
        write_rosbags(path, kind, items)
    return path


@pytest.mark.parametrize("kind", ["rosbag2-sqlite3", "rosbag1", "mcap"])
def test_a_bags_frames_decoded_ahead_are_its_frames_read_one_at_a_time(tmp_path: Path, kind: str) -> None:
    """A bag or MCAP file (one open file, whose reader keeps a position) is read on the caller's
    thread, in order, and its messages decoded ahead on workers: the same frames."""
    path = _bag(tmp_path, kind)
    plain = list(open_sequence(path).frames())
    seq = open_sequence(path)
    read, readers = seq.read_raw, []
    assert read is not None

    def recorded(i: int) -> Any:  # the sequence's own reader, noting the thread it runs on
        readers.append((i, threading.current_thread()))
        return read(i)

    seq.read_raw = recorded
    seen, ahead = [], []
    for frame in seq.frames(ahead=4):
        seen.append(_readers())
        ahead.append(frame)
    assert readers == [(i, threading.current_thread()) for i in range(N_FRAMES)]
    _assert_same_frames(ahead, plain)
    assert any(seen), "the messages were not decoded on worker threads"
    assert not _readers(), "a decoding thread outlived the iteration"


@pytest.mark.parametrize("fmt", ["mcap", "rosbag2"])
def test_a_bag_of_raw_images_is_read_on_the_callers_thread(tmp_path: Path, fmt: str) -> None:
    """Raw images (the project's writer stores sensor_msgs Image) decode mostly in the interpreter:
    read one frame at a time on the caller's thread, ``ahead`` or not (faster than handing them
    to workers; docs/performance.md, round 9)."""
    folder = _written(tmp_path, fmt)
    seq = open_sequence(next(p for p in folder.iterdir() if p.name.startswith("sequence")))
    assert seq.read_raw is None and not seq.parallel_loads
    seen = [bool(_readers()) for _ in seq.frames(ahead=4)]
    assert len(seen) == N_FRAMES and not any(seen)


def test_a_corrupt_message_decoded_ahead_raises_where_it_is_reached(tmp_path: Path) -> None:
    path = _bag(tmp_path, "rosbag2-sqlite3", broken=7)
    seq = open_sequence(path)
    got = []
    with pytest.raises(RecordingError, match=r"frame 7 .*cannot decode the compressed image"):
        for frame in seq.frames(ahead=4):
            got.append(frame.stamp_ns)
    assert got == seq.stamps_ns[:7].tolist()
    assert not _readers()


def test_within_one_thread_loads_frames_are_read_on_the_callers_thread(tmp_path: Path) -> None:
    folder = _written(tmp_path, "tum")
    with one_thread_loads():
        with one_thread_loads():
            pass
        seen = [bool(_readers()) for _ in open_sequence(folder).frames(ahead=4)]
    assert len(seen) == N_FRAMES and not any(seen)
    assert any(bool(_readers()) for _ in open_sequence(folder).frames(ahead=4))  # (and after it, again)


def read_ahead_seen(config: TrackConfig, out: Path) -> dict[str, bool]:
    """A batch runner (``execute_run``'s contract): read the config's sequence as ``vscli track``
    does and say whether a decoding thread ran."""
    assert config.sequence is not None
    return {"threads": any(bool(_readers()) for _ in open_sequence(config.sequence).frames(ahead=4))}


def test_a_batch_job_beside_others_reads_on_its_own_thread(tmp_path: Path) -> None:
    """``batch --jobs N`` (N > 1) and Dask keep one thread per job: the runs' frames are not decoded
    ahead on other threads; a run alone (``--jobs 1``) still decodes ahead."""
    folder = _written(tmp_path, "tum")
    for shares, expected in ((True, False), (False, True)):
        task = RunTask(
            "r",
            "vscli.tracking.config:TrackConfig",
            f"{__name__}:read_ahead_seen",
            {"sequence": str(folder)},
            str(tmp_path / f"run-{shares}"),
            shares_cores=shares,
        )
        result = execute_run(task)
        assert result["status"] == "ok", result["error"]
        assert result["summary"] == {"threads": expected}


def _sequence(n: int, broken: int | None = None) -> Sequence:
    """``n`` noisy 64x48 RGB-D frames made on demand into the same two buffers (each frame
    overwrites the last); frame ``broken`` has no depth (an error)."""
    rng = np.random.default_rng(9)
    rgbs = rng.integers(0, 256, (n, 48, 64, 3), dtype=np.uint8)
    depths = (np.round(rng.uniform(0.3, 3.0, (n, 48, 64)) * 5000) / 5000).astype(np.float32)
    stamps = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 33_333_333
    intrinsics = CameraIntrinsics(fx=60.0, fy=60.0, cx=31.5, cy=23.5, width=64, height=48)

    rgb, depth = np.empty_like(rgbs[0]), np.empty_like(depths[0])  # reused, as a renderer's buffers

    def load(i: int) -> Frame:
        rgb[...], depth[...] = rgbs[i], depths[i]
        return Frame(int(stamps[i]), rgb, None if i == broken else depth)

    return Sequence(name="s", intrinsics=intrinsics, stamps_ns=stamps, load_frame=load)


def test_the_pngs_written_on_workers_are_opencvs_encoding_of_each_frame(tmp_path: Path) -> None:
    """Every file is ``cv2.imencode`` of its own frame (no frame written under another's name or
    from a reused buffer), and the progress counts the frames written, in order, to the last."""
    seq = _sequence(N_FRAMES)
    done: list[int] = []
    write_sequence(seq, tmp_path / "seq", "tum", png_compression=1, progress=lambda d, t: done.append(d))
    assert done == sorted(done) and done[-1] == N_FRAMES and len(set(done)) == len(done)
    params = png_params(1)
    for i, name in enumerate(sorted((tmp_path / "seq" / "rgb").iterdir())):
        frame = seq.frame(i)
        assert name.stem == format_stamp(frame.stamp_ns)
        bgr = cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR)
        assert name.read_bytes() == cv2.imencode(".png", bgr, params)[1].tobytes()
        assert frame.depth_m is not None
        units = np.rint(frame.depth_m.astype(np.float64) * 5000).astype(np.uint16)
        depth_png = tmp_path / "seq" / "depth" / name.name
        assert depth_png.read_bytes() == cv2.imencode(".png", units, params)[1].tobytes()
    assert not _threads("vscli-write")


def test_a_frame_that_fails_mid_write_leaves_nothing(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match="frame 7: expected a depth image"):
        write_sequence(_sequence(N_FRAMES, broken=7), tmp_path / "seq", "tum", png_compression=1)
    assert list(tmp_path.iterdir()) == []
    assert not _threads("vscli-write")


def test_a_read_that_fails_ahead_raises_when_its_item_is_asked_for() -> None:
    """``Prefetch`` with ``read``: a read that fails while its item is started ahead (a truncated
    bag's message) raises when that item is asked for, after the items before it, as reading one
    at a time does; the reads run on the caller's thread, the items on the pool."""
    from concurrent.futures import ThreadPoolExecutor

    from vscli._threads import Prefetch

    caller, ran = threading.current_thread(), []

    def read(k: int) -> int:
        assert threading.current_thread() is caller
        if k == 5:
            raise RecordingError("message 5 vanished")
        return 10 * k

    def decode(k: int, raw: int) -> int:
        ran.append(threading.current_thread() is caller)
        return raw + k

    with ThreadPoolExecutor(2) as pool:
        fetch = Prefetch(decode, 9, pool, 4, read=read)
        got = []
        with pytest.raises(RecordingError, match="message 5 vanished"):
            for k in range(9):
                got.append(fetch(k))
        fetch.cancel()
    assert got == [0, 11, 22, 33, 44]
    assert ran and not any(ran)  # every decode on the pool
