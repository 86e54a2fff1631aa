"""Read speed of one recorded sequence as ``vscli track`` reads it: ``open_sequence`` and every frame.

    python benchmarks/bench_read.py SEQUENCE [--ahead 4] [--rounds 3]

``--ahead 0`` loads one frame at a time on this thread (``Sequence.frames()``); ``--ahead N``
decodes a TUM folder's next N frames on worker threads (``Sequence.frames(ahead=N)``, what
``vscli track`` does with N = 4). OpenCV runs single-threaded, as under the CLI. Prints per round
the frames/s (wall, open included), the CPU time per frame of the whole process (its threads
included) and the load average. For a peer in the same run, see ``bench_recordings.py`` (a bare
``cv2.imread`` loop).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import cv2

from vscli.recordings import open_sequence


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sequence", type=Path)
    parser.add_argument("--ahead", type=int, default=4, help="frames decoded ahead (0: one at a time)")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    for r in range(args.rounds):
        wall, cpu = time.perf_counter(), time.process_time()
        seq = open_sequence(args.sequence)
        frames = seq.frames(ahead=args.ahead) if args.ahead else seq.frames()  # (older trees: no ahead)
        n = sum(1 for _ in frames)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        print(
            f"ahead {args.ahead} round {r + 1}: {n} frames, {n / wall:.1f} frames/s wall, "
            f"{cpu / n * 1e3:.1f} ms CPU per frame, load {os.getloadavg()[0]:.2f}"
        )


if __name__ == "__main__":
    main()
