"""A ROS 2 bag with compressed images, as image_transport records them, from a TUM folder.

    python benchmarks/make_compressed_bag.py TUM_FOLDER OUT_BAG [--storage sqlite3|mcap]

Written by rosbags' writer: ``sensor_msgs/CompressedImage`` colour (the folder's JPEG bytes as
stored; a PNG colour frame is re-encoded as JPEG at quality 90, ``format "rgb8; jpeg compressed
bgr8"``), ``compressedDepth`` depth (16UC1 PNG in millimetres after the 12-byte header of
compressed_depth_image_transport), ``CameraInfo``; ``target.yaml`` and the ground-truth poses stay
in the TUM folder (``vscli track`` needs only the images to be timed). The input for
``bench_read.py OUT_BAG --ahead 0`` against ``--ahead 4`` (a bag's messages read on the caller's
thread, decoded ahead on the workers).
"""

from __future__ import annotations

import argparse
import shutil
import struct
from pathlib import Path

import cv2
import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from vscli.recordings import open_sequence


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("tum", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--storage", choices=["sqlite3", "mcap"], default="sqlite3")
    args = parser.parse_args()
    seq = open_sequence(args.tum)
    rgb_files = [
        args.tum / line.split()[1]
        for line in (args.tum / "rgb.txt").read_text().splitlines()
        if line.strip() and not line.startswith("#")
    ]
    ts = get_typestore(Stores.ROS2_HUMBLE)
    types = ts.types
    k = seq.intrinsics
    if args.out.exists():
        shutil.rmtree(args.out)
    plugin = StoragePlugin.MCAP if args.storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(args.out, version=9, storage_plugin=plugin) as writer:
        c_rgb = writer.add_connection(
            "/camera/color/image_raw/compressed", "sensor_msgs/msg/CompressedImage", typestore=ts
        )
        c_depth = writer.add_connection(
            "/camera/aligned_depth_to_color/image_raw/compressedDepth",
            "sensor_msgs/msg/CompressedImage",
            typestore=ts,
        )
        c_info = writer.add_connection(
            "/camera/color/camera_info", "sensor_msgs/msg/CameraInfo", typestore=ts
        )
        for i, frame in enumerate(seq.frames()):
            t = int(frame.stamp_ns)
            stamp = types["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
            header = types["std_msgs/msg/Header"](stamp=stamp, frame_id="camera_color_optical_frame")
            if rgb_files[i].suffix.lower() in (".jpg", ".jpeg"):
                jpeg = np.frombuffer(rgb_files[i].read_bytes(), np.uint8)
            else:
                ok, buf = cv2.imencode(
                    ".jpg", cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 90]
                )
                assert ok
                jpeg = buf.reshape(-1)
            colour = types["sensor_msgs/msg/CompressedImage"](
                header=header, format="rgb8; jpeg compressed bgr8", data=jpeg
            )
            assert frame.depth_m is not None
            mm = np.nan_to_num(np.round(frame.depth_m * 1000.0), nan=0.0).astype(np.uint16)
            ok, png = cv2.imencode(".png", mm)
            assert ok
            data = np.frombuffer(struct.pack("<iff", 0, 0.0, 0.0) + png.tobytes(), np.uint8)
            depth = types["sensor_msgs/msg/CompressedImage"](
                header=header, format="16UC1; compressedDepth png", data=data
            )
            info = types["sensor_msgs/msg/CameraInfo"](
                header=header,
                height=k.height,
                width=k.width,
                distortion_model="plumb_bob",
                d=np.zeros(5),
                k=np.array([k.fx, 0, k.cx, 0, k.fy, k.cy, 0, 0, 1], dtype=float),
                r=np.eye(3).reshape(-1),
                p=np.array([k.fx, 0, k.cx, 0, 0, k.fy, k.cy, 0, 0, 0, 1, 0], dtype=float),
                binning_x=0,
                binning_y=0,
                roi=types["sensor_msgs/msg/RegionOfInterest"](
                    x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
                ),
            )
            writer.write(c_info, t, ts.serialize_cdr(info, "sensor_msgs/msg/CameraInfo"))
            writer.write(c_rgb, t + 1, ts.serialize_cdr(colour, "sensor_msgs/msg/CompressedImage"))
            writer.write(c_depth, t + 2, ts.serialize_cdr(depth, "sensor_msgs/msg/CompressedImage"))
    print(f"{len(seq)} frames -> {args.out}")


if __name__ == "__main__":
    main()
