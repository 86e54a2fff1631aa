"""Read speed of 640x480 RGB-D frames from MCAP and from a TUM folder (frames/s, one core).

Each reader is compared, in the same run, with a plain baseline that does the least work to get
the same pixels: a bare ``cv2.imread`` loop over the TUM PNGs, and a raw ``mcap`` iteration
(``iter_messages`` + ``np.frombuffer``, no decoding of the ROS message). Usage:

    python benchmarks/bench_recordings.py [--frames 150] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from vscli.recordings import (
    CameraIntrinsics,
    Frame,
    PoseTrack,
    Sequence,
    TwistTrack,
    open_sequence,
    write_sequence,
)

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"


def make_sequence(n: int) -> Sequence:
    """``n`` 640x480 frames cut from a real photograph, a smooth depth ramp with 10% holes."""
    src = DATA / "hpatches" / "v_graffiti" / "1.png"
    image = cv2.cvtColor(cv2.imread(str(src)), cv2.COLOR_BGR2RGB) if src.exists() else None
    rng = np.random.default_rng(0)
    if image is None:  # no shared data: a textured random image of the same size
        image = rng.integers(0, 256, (640, 800, 3), dtype=np.uint8)
    ys, xs = np.mgrid[0:480, 0:640]
    base = (0.8 + 0.002 * xs + 0.001 * ys).astype(np.float32)
    stamps = 1_000_000_000 + np.arange(n, dtype=np.int64) * 33_333_333

    def load(i: int) -> Frame:
        off = i % 100
        rgb = np.ascontiguousarray(image[off : off + 480, off : off + 640])
        depth = np.round((base + 0.001 * i) * 5000) / 5000
        depth[rng.random(depth.shape) < 0.1] = np.nan
        return Frame(int(stamps[i]), rgb, depth.astype(np.float32))

    # ground truth as a synthesised sequence has it: camera and object poses, v_d, homographies
    quats = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    poses = PoseTrack(stamps.copy(), rng.normal(size=(n, 3)), quats)
    return Sequence(
        name="bench",
        intrinsics=CameraIntrinsics.d435i(),
        stamps_ns=stamps,
        load_frame=load,
        camera_poses=poses,
        object_poses=poses,
        vd_true=TwistTrack(stamps.copy(), rng.normal(size=(n, 6))),
        homographies=np.repeat(np.eye(3)[None], n, axis=0),
    )


def rate(fn: Callable[[], int], repeat: int) -> float:
    """Best frames/s over ``repeat`` runs of ``fn`` (which returns the number of frames read)."""
    best = 0.0
    for _ in range(repeat):
        t0 = time.process_time()
        n = fn()
        best = max(best, n / (time.process_time() - t0))
    return best


def read_all(path: Path) -> int:
    seq = open_sequence(path)
    total = 0
    for frame in seq.frames():
        total += int(frame.rgb[0, 0, 0]) >= 0
    return total


def baseline_tum(folder: Path) -> int:
    n = 0
    for rgb, depth in zip(
        sorted((folder / "rgb").iterdir()), sorted((folder / "depth").iterdir()), strict=True
    ):
        a = cv2.imread(str(rgb), cv2.IMREAD_UNCHANGED)
        b = cv2.imread(str(depth), cv2.IMREAD_UNCHANGED)
        n += a is not None and b is not None
    return n


def baseline_mcap(path: Path) -> int:
    from mcap.reader import make_reader

    n = 0
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            if "image" in channel.topic:
                np.frombuffer(message.data, dtype=np.uint8)
                n += channel.topic.startswith("/camera/rgb/image")
    return n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    cv2.setNumThreads(1)
    seq = make_sequence(args.frames)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        for name, fmt, kw in (
            ("tum", "tum", {}),
            ("tum-z1", "tum", {"png_compression": 1}),
            ("mcap", "mcap", {}),
        ):
            t0 = time.perf_counter()
            write_sequence(seq, root / name, fmt, **kw)  # type: ignore[arg-type]
            size = sum(f.stat().st_size for f in (root / name).rglob("*") if f.is_file()) / args.frames / 1e6
            print(
                f"wrote {name:7s} {args.frames / (time.perf_counter() - t0):6.0f} frames/s, "
                f"{size:.2f} MB/frame"
            )
        third_party = root / "zstd.mcap"
        rewrite_zstd(root / "mcap" / "sequence.mcap", third_party)
        rows = [
            ("TUM, stored PNG (default)", lambda: read_all(root / "tum"), lambda: baseline_tum(root / "tum")),
            (
                "TUM, PNG zlib level 1",
                lambda: read_all(root / "tum-z1"),
                lambda: baseline_tum(root / "tum-z1"),
            ),
            (
                "MCAP by vscli (LZ4)",
                lambda: read_all(root / "mcap"),
                lambda: baseline_mcap(root / "mcap" / "sequence.mcap"),
            ),
            ("MCAP, zstd, no vscli tag", lambda: read_all(third_party), lambda: baseline_mcap(third_party)),
        ]
        print(
            f"{'reader (640x480 RGB-D)':28s} {'vscli frames/s':>15s} {'baseline frames/s':>18s} {'ratio':>7s}"
        )
        for name, ours, base in rows:
            r_ours, r_base = rate(ours, args.repeat), rate(base, args.repeat)
            print(f"{name:28s} {r_ours:15.0f} {r_base:18.0f} {r_ours / r_base:7.2f}")


def rewrite_zstd(src: Path, dst: Path) -> None:
    """Copy an MCAP file with mcap_ros2's default writer settings (zstd, no vscli metadata): what
    another tool would produce; opening it needs one pass for the header stamps."""
    from mcap.reader import make_reader
    from mcap_ros2.writer import Writer

    with open(src, "rb") as fin, open(dst, "wb") as fout:
        reader = make_reader(fin)
        writer = Writer(fout)
        schemas: dict[int, object] = {}
        for schema, channel, message in reader.iter_messages():
            assert schema is not None
            if schema.id not in schemas:
                schemas[schema.id] = writer._writer.register_schema(schema.name, schema.encoding, schema.data)
            writer._writer.add_message(
                channel_id=_channel(writer, channel, schemas[schema.id]),
                log_time=message.log_time,
                data=message.data,
                publish_time=message.publish_time,
            )
        writer.finish()


_CHANNELS: dict[tuple[int, str], int] = {}


def _channel(writer: object, channel: object, schema_id: object) -> int:
    key = (id(writer), channel.topic)  # type: ignore[attr-defined]
    if key not in _CHANNELS:
        _CHANNELS[key] = writer._writer.register_channel(  # type: ignore[attr-defined]
            topic=channel.topic,
            message_encoding=channel.message_encoding,
            schema_id=schema_id,  # type: ignore[attr-defined]
        )
    return _CHANNELS[key]


if __name__ == "__main__":
    main()
