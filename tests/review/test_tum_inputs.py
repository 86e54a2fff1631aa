"""TUM folders with bad camera.yaml values or missing images: one error line, nothing else."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from vscli.errors import RecordingError
from vscli.recordings.tum import read_depth_png, read_intrinsics, read_rgb

GOOD = {"fx": 615.0, "fy": 615.0, "cx": 320.0, "cy": 240.0, "width": 640, "height": 480}


def _camera(tmp_path: Path, **changes: object) -> Path:
    path = tmp_path / "camera.yaml"
    path.write_text(yaml.safe_dump({**GOOD, **changes}))
    return path


@pytest.mark.parametrize(
    ("key", "value"),
    [("fx", 0.0), ("fy", -615.0), ("fx", float("inf")), ("width", 0), ("height", -480), ("width", 640.5)],
)
def test_camera_yaml_needs_positive_focal_lengths_and_image_size(
    tmp_path: Path, key: str, value: object
) -> None:
    path = _camera(tmp_path, **{key: value})
    with pytest.raises(RecordingError, match=f"{key}: expected") as info:
        read_intrinsics(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_good_camera_yaml_is_read(tmp_path: Path) -> None:
    intr = read_intrinsics(_camera(tmp_path, width=640.0))
    assert (intr.fx, intr.width, intr.height) == (615.0, 640, 480)
    np.testing.assert_array_equal(intr.K, [[615.0, 0.0, 320.0], [0.0, 615.0, 240.0], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize("reader", ["rgb", "depth"])
def test_a_missing_image_is_one_line_without_an_opencv_warning(
    tmp_path: Path, reader: str, capfd: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "rgb" / "1.000000000.png"
    with pytest.raises(RecordingError, match="missing") as info:
        read_rgb(missing) if reader == "rgb" else read_depth_png(missing, 5000.0)
    assert str(missing) in str(info.value)
    out, err = capfd.readouterr()
    assert out == "" and err == "", f"extra output besides the error: {err!r}"
