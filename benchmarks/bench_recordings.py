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

from vscli.recordings import CameraIntrinsics, Frame, Sequence, open_sequence, write_sequence

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"


def make_sequence(n: int) -> Sequence:
    """``n`` 640x480 frames cut from a real photograph, with a smooth depth ramp and 10% holes."""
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

    return Sequence(name="bench", intrinsics=CameraIntrinsics.d435i(), stamps_ns=stamps, load_frame=load)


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
        t0 = time.perf_counter()
        write_sequence(seq, root / "tum", "tum")
        t_tum = time.perf_counter() - t0
        t0 = time.perf_counter()
        write_sequence(seq, root / "mcap", "mcap")
        t_mcap = time.perf_counter() - t0
        print(
            f"wrote {args.frames} frames: tum {args.frames / t_tum:.0f} frames/s, mcap {args.frames / t_mcap:.0f} frames/s"
        )
        rows = [
            ("TUM folder (PNG)", lambda: read_all(root / "tum"), lambda: baseline_tum(root / "tum")),
            (
                "MCAP (rgb8 + 32FC1)",
                lambda: read_all(root / "mcap"),
                lambda: baseline_mcap(root / "mcap" / "sequence.mcap"),
            ),
        ]
        print(f"{'reader':24s} {'vscli frames/s':>15s} {'baseline frames/s':>18s} {'ratio':>7s}")
        for name, ours, base in rows:
            r_ours, r_base = rate(ours, args.repeat), rate(base, args.repeat)
            print(f"{name:24s} {r_ours:15.0f} {r_base:18.0f} {r_ours / r_base:7.2f}")


if __name__ == "__main__":
    main()
