"""Lens distortion round trip: frames rendered through a strongly distorting lens (k1 = -0.3,
barrel) track to the ideal-pinhole ground truth when camera.yaml carries the coefficients, and
worse without them (the coefficients are used, not ignored)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

pytest.importorskip("vscli.scene.synth", reason="the scene renderer is not available")

from vscli.cli.main import app
from vscli.errors import RecordingError
from vscli.recordings import open_sequence
from vscli.scene.config import CameraConfig, DefectsConfig, SceneConfig
from vscli.scene.synth import synthesise_to

runner = CliRunner()


@pytest.fixture(scope="module")
def distorted(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("lens") / "seq"
    cfg = SceneConfig(
        duration_s=0.3, camera=CameraConfig(distortion=(-0.3, 0.0, 0.0, 0.0, 0.0)), defects=DefectsConfig()
    )
    synthesise_to(cfg, out, "tum")
    return out


def _track(seq: Path, out: Path, camera: Path | None = None) -> dict:
    args = ["track", str(seq), "--out", str(out)] + (["--camera", str(camera)] if camera else [])
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    return json.loads((out / "metrics.json").read_text())


def test_distortion_coefficients_in_camera_yaml_are_honoured(distorted: Path, tmp_path: Path) -> None:
    camera = yaml.safe_load((distorted / "camera.yaml").read_text())
    assert camera["distortion"][0] == pytest.approx(-0.3)
    assert open_sequence(distorted).intrinsics.distorted
    with_lens = _track(distorted, tmp_path / "with")
    assert with_lens["tracked_fraction"] == 1.0
    assert with_lens["e_al_px"]["max"] < 0.5
    camera["distortion"] = [0.0] * 5
    (tmp_path / "pinhole.yaml").write_text(yaml.safe_dump(camera))
    without = _track(distorted, tmp_path / "without", tmp_path / "pinhole.yaml")
    worse = without["e_al_px"]["rmse"] if without["tracked_fraction"] > 0 else float("inf")
    assert worse > 2 * with_lens["e_al_px"]["rmse"] and worse > 0.5


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("distortion", [0.1, 0.2, 0.3], r"distortion: expected 4, 5, 8, 12 or 14"),
        ("fx", -5.0, r"fx: expected .*> 0"),
        ("cx", 5000.0, r"cx: expected a principal point within the 640x480 image"),
    ],
)
def test_bad_intrinsics_are_one_line_errors_naming_the_field(
    tmp_path: Path, field: str, value: object, message: str
) -> None:
    from vscli.recordings.tum import read_intrinsics

    cam = {"fx": 600.0, "fy": 600.0, "cx": 320.0, "cy": 240.0, "width": 640, "height": 480, field: value}
    path = tmp_path / "camera.yaml"
    path.write_text(yaml.safe_dump(cam))
    with pytest.raises(RecordingError, match=message):
        read_intrinsics(path)


def test_a_frame_of_another_size_is_an_error_naming_the_frame(distorted: Path, tmp_path: Path) -> None:
    import shutil

    import cv2

    seq = tmp_path / "seq"
    shutil.copytree(distorted, seq)
    rgb_lines = [ln.split() for ln in (seq / "rgb.txt").read_text().splitlines() if not ln.startswith("#")]
    name = rgb_lines[2][1]
    img = cv2.imread(str(seq / name))
    assert img is not None
    cv2.imwrite(str(seq / name), cv2.resize(img, (480, 640)))  # portrait frame in a landscape camera
    with pytest.raises(RecordingError, match=rf"{name}: image is 480x640, expected 640x480"):
        open_sequence(seq).frame(2)
