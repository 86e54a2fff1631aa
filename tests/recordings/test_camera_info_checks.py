"""ROS ``camera_info`` goes through the same intrinsics check as ``camera.yaml``: bags written by
the real rosbags writer with a bad distortion vector or principal point are one-line errors
naming the bag and the topic, and a good 5-value plumb-bob vector is kept."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from vscli.errors import RecordingError
from vscli.recordings import open_sequence

from . import test_real_writers as rw

TOPICS = ("/camera/depth/image", "/camera/rgb/image_color", "/camera/rgb/camera_info")


def _bag_with_info(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, d: list[float], cx: float) -> Path:
    original = rw.Msgs.info

    def info(self: Any, t: int) -> Any:
        msg = original(self, t)
        msg.d = np.asarray(d, np.float64)
        msg.k = np.array([rw.FX, 0, cx, 0, rw.FY, rw.CY, 0, 0, 1], np.float64)
        return msg

    monkeypatch.setattr(rw.Msgs, "info", info)
    path = tmp_path / "bag"
    rw.write_rosbags(path, "rosbag2-sqlite3", rw.recording("rgb8", *TOPICS))
    return path


def test_camera_info_distortion_is_kept(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    seq = open_sequence(_bag_with_info(tmp_path, monkeypatch, [0.1, -0.05, 0.001, 0.002, 0.01], rw.CX))
    assert seq.intrinsics.distortion == pytest.approx((0.1, -0.05, 0.001, 0.002, 0.01))
    assert seq.intrinsics.distorted


@pytest.mark.parametrize(
    ("d", "cx", "message"),
    [
        ([0.1, 0.2, 0.3], rw.CX, r"camera_info: distortion: expected 4, 5, 8, 12 or 14"),
        ([0.0] * 5, 500.0, r"camera_info: cx: expected a principal point within the 64x48 image"),
    ],
)
def test_bad_camera_info_is_a_one_line_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, d: list[float], cx: float, message: str
) -> None:
    with pytest.raises(RecordingError, match=message):
        open_sequence(_bag_with_info(tmp_path, monkeypatch, d, cx))
