"""The names other packages code against: a test that fails when one disappears or changes."""

from __future__ import annotations

import inspect

import vscli.recordings as rec


def test_public_names_exist() -> None:
    for name in rec.__all__:
        assert hasattr(rec, name), name
    for name in (
        "RecordingConfig", "open_sequence", "write_sequence", "load_target", "write_target",
        "associate", "sequence_info", "read_pose_file", "read_poses", "Sequence", "PoseTrack",
    ):  # fmt: skip
        assert name in rec.__all__


def test_signatures() -> None:
    assert list(inspect.signature(rec.open_sequence).parameters) == ["path", "config"]
    write = inspect.signature(rec.write_sequence).parameters
    assert (
        list(write)[:3] == ["seq", "out", "fmt"] and write["progress"].kind is inspect.Parameter.KEYWORD_ONLY
    )
    assert list(inspect.signature(rec.associate).parameters) == ["stamps_a_ns", "stamps_b_ns", "tolerance_ns"]
    assert list(inspect.signature(rec.sequence_info).parameters) == ["path", "config"]
    cfg = rec.RecordingConfig()
    assert cfg.tolerance_s == 0.02 and cfg.tolerance_ns == 20_000_000
    assert cfg.rgb_topics[:2] == ("/camera/rgb/image_color", "/camera/camera/color/image_raw")
    assert cfg.depth_topics[:2] == ("/camera/depth/image", "/camera/camera/aligned_depth_to_color/image_raw")
    assert rec.FORMATS == ("tum", "mcap", "rosbag2", "rosbag1")
