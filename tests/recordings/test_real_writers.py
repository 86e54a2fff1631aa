"""Readers on bags written by the real writers: rosbags (ROS 1, ROS 2 sqlite3 and mcap) and
mcap-ros2-support (plain MCAP), with the encodings real cameras produce."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from scipy.spatial.transform import Rotation

from vscli.recordings import RecordingConfig, open_sequence, read_poses

from .conftest import GRAFFITI, need

W, H = 64, 48
STAMPS = [1_600_000_000_000_000_001 + i * 33_000_000 for i in range(4)]
FX, FY, CX, CY = 61.5, 62.5, 31.0, 24.0
Q_STATIC = Rotation.from_euler("xyz", [-90, 0, -90], degrees=True).as_quat()  # camera_link -> optical
P_STATIC = np.array([0.0, 0.015, 0.0])


def real_frames() -> tuple[list[np.ndarray], list[np.ndarray]]:
    image = cv2.cvtColor(cv2.imread(str(need(GRAFFITI))), cv2.COLOR_BGR2RGB)
    rng = np.random.default_rng(3)
    rgbs = [np.ascontiguousarray(image[30 * i : 30 * i + H, 40 * i : 40 * i + W]) for i in range(len(STAMPS))]
    depths = []
    for _ in STAMPS:
        mm = rng.integers(300, 6000, (H, W)).astype(np.uint16)
        mm[rng.random((H, W)) < 0.15] = 0
        depths.append(mm)
    return rgbs, depths


def camera_link_poses() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(4)
    return rng.normal(size=(len(STAMPS), 3)), Rotation.random(len(STAMPS), random_state=5).as_quat()


class Msgs:
    """Builds messages with a rosbags typestore (ROS 1 or ROS 2) or as plain dicts (mcap_ros2)."""

    def __init__(self, ts: Any | None, ros1: bool = False) -> None:
        self.ts, self.ros1 = ts, ros1

    def m(self, name: str, **kw: Any) -> Any:
        return kw if self.ts is None else self.ts.types[name](**kw)

    def arr(self, a: np.ndarray) -> Any:
        if self.ts is None:
            return a.tobytes() if a.dtype == np.uint8 else a.tolist()
        return a

    def header(self, t: int, frame: str) -> Any:
        stamp = self.m("builtin_interfaces/msg/Time", sec=t // 10**9, nanosec=t % 10**9)
        extra = {"seq": 0} if self.ros1 else {}
        return self.m("std_msgs/msg/Header", stamp=stamp, frame_id=frame, **extra)

    def image(self, t: int, a: np.ndarray, encoding: str) -> Any:
        return self.m(
            "sensor_msgs/msg/Image",
            header=self.header(t, "camera_color_optical_frame"),
            height=a.shape[0],
            width=a.shape[1],
            encoding=encoding,
            is_bigendian=0,
            step=a.strides[0],
            data=self.arr(np.ascontiguousarray(a).view(np.uint8).reshape(-1)),
        )

    def compressed(self, t: int, a: np.ndarray) -> Any:
        ok, png = cv2.imencode(".png", cv2.cvtColor(a, cv2.COLOR_RGB2BGR))
        assert ok
        return self.m(
            "sensor_msgs/msg/CompressedImage",
            header=self.header(t, "camera_color_optical_frame"),
            format="rgb8; png compressed bgr8",
            data=self.arr(png.reshape(-1)),
        )

    def info(self, t: int) -> Any:
        k = np.array([FX, 0, CX, 0, FY, CY, 0, 0, 1], dtype=np.float64)
        arrays = {
            "d": np.array([0.1, -0.05, 0.001, 0.002, 0.0]),
            "k": k,
            "r": np.eye(3).reshape(-1),
            "p": np.array([FX, 0, CX, 0, 0, FY, CY, 0, 0, 0, 1, 0], dtype=np.float64),
        }
        if self.ros1:
            arrays = {key.upper(): v for key, v in arrays.items()}
        roi = self.m(
            "sensor_msgs/msg/RegionOfInterest", x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        )
        return self.m(
            "sensor_msgs/msg/CameraInfo",
            header=self.header(t, "camera_color_optical_frame"),
            height=H,
            width=W,
            distortion_model="plumb_bob",
            binning_x=0,
            binning_y=0,
            roi=roi,
            **{key: self.arr(v) for key, v in arrays.items()},
        )

    def tf(self, t: int, parent: str, child: str, p: np.ndarray, q: np.ndarray) -> Any:
        tr = self.m("geometry_msgs/msg/Vector3", x=float(p[0]), y=float(p[1]), z=float(p[2]))
        rot = self.m(
            "geometry_msgs/msg/Quaternion", x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])
        )
        ts = self.m(
            "geometry_msgs/msg/TransformStamped",
            header=self.header(t, parent),
            child_frame_id=child,
            transform=self.m("geometry_msgs/msg/Transform", translation=tr, rotation=rot),
        )
        return self.m("tf2_msgs/msg/TFMessage", transforms=[ts])


def recording(
    rgb_enc: str, depth_topic: str, rgb_topic: str, info_topic: str
) -> list[tuple[str, str, int, Any]]:
    """(topic, type, log time, builder) for a RealSense- or TUM-like recording."""
    rgbs, depths = real_frames()
    pos, quat = camera_link_poses()
    out: list[tuple[str, str, int, Any]] = []
    out.append(
        (
            "/tf_static",
            "tf2_msgs/msg/TFMessage",
            STAMPS[0],
            lambda b: b.tf(STAMPS[0], "camera_link", "camera_color_optical_frame", P_STATIC, Q_STATIC),
        )
    )
    for i, t in enumerate(STAMPS):
        rgb, depth = rgbs[i], depths[i]
        if rgb_enc == "compressed":
            out.append(
                (
                    rgb_topic,
                    "sensor_msgs/msg/CompressedImage",
                    t + 5,
                    lambda b, t=t, a=rgb: b.compressed(t, a),
                )
            )
        else:
            a = {"rgb8": rgb, "bgr8": rgb[..., ::-1], "mono8": cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)}[rgb_enc]
            a = np.ascontiguousarray(a)
            out.append(
                (
                    rgb_topic,
                    "sensor_msgs/msg/Image",
                    t + 5,
                    lambda b, t=t, a=a, e=rgb_enc: b.image(t, a, e),
                )
            )
        # depth stamped 3 ms after the colour image: associated within the 20 ms window
        out.append(
            (
                depth_topic,
                "sensor_msgs/msg/Image",
                t + 7,
                lambda b, t=t, d=depth: b.image(t + 3_000_000, d, "16UC1"),
            )
        )
        out.append((info_topic, "sensor_msgs/msg/CameraInfo", t + 6, lambda b, t=t: b.info(t)))
        out.append(
            (
                "/tf",
                "tf2_msgs/msg/TFMessage",
                t,
                lambda b, t=t, i=i: b.tf(t, "world", "camera_link", pos[i], quat[i]),
            )
        )
    return out


def write_rosbags(path: Path, kind: str, items: list[tuple[str, str, int, Any]]) -> None:
    if kind == "rosbag1":
        ts = get_typestore(Stores.ROS1_NOETIC)
        ts.register(
            get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage")
        )
        writer: Any = Writer1(path)
    else:
        ts = get_typestore(Stores.ROS2_HUMBLE)
        plugin = StoragePlugin.MCAP if kind == "rosbag2-mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
    builder = Msgs(ts, ros1=kind == "rosbag1")
    with writer:
        conns: dict[str, Any] = {}
        for topic, msgtype, t, build in sorted(items, key=lambda x: x[2]):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            msg = build(builder)
            raw = ts.serialize_ros1(msg, msgtype) if kind == "rosbag1" else ts.serialize_cdr(msg, msgtype)
            writer.write(conns[topic], t, raw)


def write_mcap_ros2(path: Path, items: list[tuple[str, str, int, Any]]) -> None:
    from mcap_ros2.writer import Writer

    ts = get_typestore(Stores.ROS2_HUMBLE)
    builder = Msgs(None)
    with open(path, "wb") as f:
        writer = Writer(f)
        schemas: dict[str, Any] = {}
        for topic, msgtype, t, build in sorted(items, key=lambda x: x[2]):
            if msgtype not in schemas:
                schemas[msgtype] = writer.register_msgdef(
                    msgtype, ts.generate_msgdef(msgtype, ros_version=2)[0]
                )
            writer.write_message(topic, schemas[msgtype], build(builder), log_time=t, publish_time=t)
        writer.finish()


TUM_TOPICS = ("/camera/depth/image", "/camera/rgb/image_color", "/camera/rgb/camera_info")
RS_TOPICS = (
    "/camera/camera/aligned_depth_to_color/image_raw",
    "/camera/camera/color/image_raw",
    "/camera/camera/color/camera_info",
)
CASES = [
    ("rosbag1", "bgr8", TUM_TOPICS, "x.bag"),
    ("rosbag2-sqlite3", "compressed", RS_TOPICS, "x"),
    ("rosbag2-mcap", "mono8", RS_TOPICS, "x"),
    ("mcap", "rgb8", RS_TOPICS, "x.mcap"),
    ("mcap", "bgr8", TUM_TOPICS, "x.mcap"),
]


@pytest.mark.parametrize(("kind", "rgb_enc", "topics", "name"), CASES)
def test_reader_on_real_writer_files(
    tmp_path: Path, kind: str, rgb_enc: str, topics: tuple[str, ...], name: str
) -> None:
    depth_topic, rgb_topic, info_topic = topics
    if rgb_enc == "compressed":
        rgb_topic += "/compressed"
    items = recording(rgb_enc, depth_topic, rgb_topic, info_topic)
    path = tmp_path / name
    if kind == "mcap":
        write_mcap_ros2(path, items)
    else:
        write_rosbags(path, kind, items)
    seq = open_sequence(path)
    rgbs, depths = real_frames()
    assert seq.metadata["format"] == kind
    assert len(seq) == len(STAMPS) and seq.unmatched_frames == 0
    np.testing.assert_array_equal(seq.stamps_ns, STAMPS)  # header stamps, not log times
    assert (seq.intrinsics.fx, seq.intrinsics.fy, seq.intrinsics.cx, seq.intrinsics.cy) == (FX, FY, CX, CY)
    assert seq.intrinsics.distortion == (0.1, -0.05, 0.001, 0.002, 0.0)
    for i, frame in enumerate(seq.frames()):
        expected = (
            rgbs[i]
            if rgb_enc != "mono8"
            else cv2.cvtColor(cv2.cvtColor(rgbs[i], cv2.COLOR_RGB2GRAY), cv2.COLOR_GRAY2RGB)
        )
        np.testing.assert_array_equal(frame.rgb, expected)
        assert frame.depth_m is not None
        mm = depths[i]
        np.testing.assert_array_equal(np.isnan(frame.depth_m), mm == 0)
        np.testing.assert_allclose(frame.depth_m[mm > 0], mm[mm > 0] / 1000.0, rtol=1e-6)
    # world_from_optical = world_from_camera_link (dynamic TF) * camera_link_from_optical (static TF)
    pos, quat = camera_link_poses()
    assert seq.camera_poses is not None
    np.testing.assert_array_equal(seq.camera_poses.stamps_ns, STAMPS)
    rot = Rotation.from_quat(quat) * Rotation.from_quat(Q_STATIC)
    np.testing.assert_allclose(
        seq.camera_poses.positions, pos + Rotation.from_quat(quat).apply(P_STATIC), atol=1e-12
    )
    np.testing.assert_allclose(
        (Rotation.from_quat(seq.camera_poses.quats_xyzw) * rot.inv()).magnitude(), 0, atol=1e-9
    )


def test_read_poses_from_tf_and_pose_topic(tmp_path: Path) -> None:
    items = recording("rgb8", *TUM_TOPICS[:1], "/camera/rgb/image_color", "/camera/rgb/camera_info")
    write_rosbags(tmp_path / "x.bag", "rosbag1", items)
    pos, quat = camera_link_poses()
    track = read_poses(tmp_path / "x.bag", ("/world", "camera_link"))  # leading '/' of ROS 1 frames ignored
    np.testing.assert_allclose(track.positions, pos)
    np.testing.assert_allclose(track.quats_xyzw, quat)
    with pytest.raises(
        Exception, match="no TF chain from 'world' to 'nowhere'; frames present: camera_color"
    ):
        read_poses(tmp_path / "x.bag", ("world", "nowhere"))


def test_camera_pose_topic_from_config(tmp_path: Path) -> None:
    ts = get_typestore(Stores.ROS2_HUMBLE)
    items = recording("rgb8", *RS_TOPICS)
    pos, quat = camera_link_poses()
    b = Msgs(ts)
    for i, t in enumerate(STAMPS):

        def pose(b: Msgs, t: int = t, i: int = i) -> Any:
            p = b.m("geometry_msgs/msg/Point", x=pos[i, 0], y=pos[i, 1], z=pos[i, 2])
            q = b.m("geometry_msgs/msg/Quaternion", x=quat[i, 0], y=quat[i, 1], z=quat[i, 2], w=quat[i, 3])
            return b.m(
                "geometry_msgs/msg/PoseStamped",
                header=b.header(t, "world"),
                pose=b.m("geometry_msgs/msg/Pose", position=p, orientation=q),
            )

        items.append(("/mocap/camera", "geometry_msgs/msg/PoseStamped", t, pose))
    del b
    write_rosbags(tmp_path / "bag", "rosbag2-sqlite3", items)
    seq = open_sequence(tmp_path / "bag", RecordingConfig(camera_pose_topic="/mocap/camera"))
    assert seq.camera_poses is not None
    np.testing.assert_allclose(seq.camera_poses.positions, pos)
    np.testing.assert_allclose(seq.camera_poses.quats_xyzw, quat)
