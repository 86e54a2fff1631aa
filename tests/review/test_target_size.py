"""target.yaml ``size_m``: anything but two positive finite numbers is refused with one line."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from vscli.errors import TargetError
from vscli.recordings.target import load_target


def _write(folder: Path, size_m: object) -> Path:
    rng = np.random.default_rng(0)
    cv2.imwrite(str(folder / "t.png"), rng.integers(0, 255, (100, 120, 3), dtype=np.uint8))
    path = folder / "target.yaml"
    template = [[5, 5], [100, 5], [100, 90], [5, 90]]
    path.write_text(yaml.safe_dump({"image": "t.png", "template": template, "size_m": size_m}))
    return path


@pytest.mark.parametrize("size_m", [["a", 0.1], [0.0, 0.1], [-0.2, 0.1], [0.2, float("nan")], [None, 1]])
def test_bad_size_is_one_line_naming_the_field(tmp_path: Path, size_m: object) -> None:
    path = _write(tmp_path, size_m)
    with pytest.raises(TargetError, match="size_m: expected") as info:
        load_target(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_good_size_is_kept(tmp_path: Path) -> None:
    assert load_target(_write(tmp_path, [0.2, 0.15])).size_m == (0.2, 0.15)
