"""Whole synthesised sequences: determinism, the TUM round trip, the `dataset synth` command."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from vscli.cli.main import app
from vscli.config import dump_defaults
from vscli.recordings import open_sequence, write_sequence
from vscli.scene.config import SceneConfig
from vscli.scene.synth import synthesise, synthesise_to

runner = CliRunner()
SHORT = SceneConfig(duration_s=0.2)  # 6 frames


def test_frames_are_deterministic_per_index_and_seed() -> None:
    a, b = synthesise(SHORT), synthesise(SHORT)
    late_first = [b.frame(4), b.frame(1)]  # any load order gives the same frames
    for fa, fb in zip([a.frame(4), a.frame(1)], late_first, strict=True):
        np.testing.assert_array_equal(fa.rgb, fb.rgb)
        np.testing.assert_array_equal(fa.depth_m, fb.depth_m)
    np.testing.assert_array_equal(a.homographies, b.homographies)
    other = synthesise(SHORT.model_copy(update={"seed": 1}))
    assert not np.array_equal(other.frame(4).rgb, a.frame(4).rgb)
    assert not np.allclose(other.homographies, a.homographies)


def test_noise_differs_between_frames() -> None:
    still = synthesise(SceneConfig.model_validate({"duration_s": 0.1, "camera_motion": {"kind": "static"}}))
    f0, f1 = still.frame(0).rgb.astype(int), still.frame(1).rgb.astype(int)
    assert 0 < np.abs(f0 - f1).mean() < 10  # same view, fresh noise (and slightly other lighting)


def test_tum_round_trip_is_exact(tmp_path: Path) -> None:
    seq = synthesise(SHORT)
    write_sequence(seq, tmp_path / "tum", "tum")
    back = open_sequence(tmp_path / "tum")
    assert len(back) == len(seq)
    np.testing.assert_array_equal(back.stamps_ns, seq.stamps_ns)
    for i in range(len(seq)):
        fa, fb = seq.frame(i), back.frame(i)
        np.testing.assert_array_equal(fa.rgb, fb.rgb)
        assert fb.depth_m is not None and fa.depth_m is not None
        np.testing.assert_array_equal(fa.depth_m, fb.depth_m)  # bit-exact, NaN holes included
    assert back.homographies is not None and seq.homographies is not None
    np.testing.assert_allclose(back.homographies, seq.homographies, rtol=0, atol=1e-12)
    assert back.vd_true is not None and seq.vd_true is not None
    np.testing.assert_allclose(back.vd_true.twists, seq.vd_true.twists, rtol=0, atol=1e-12)
    assert back.target is not None and seq.target is not None
    np.testing.assert_array_equal(back.target.image, seq.target.image)
    np.testing.assert_allclose(back.target.features_px, seq.target.features_px)


def test_dataset_synth_writes_a_tum_folder_with_every_ground_truth_file(tmp_path: Path) -> None:
    out = tmp_path / "synth"
    result = runner.invoke(
        app,
        [
            "dataset",
            "synth",
            "--out",
            str(out),
            "--set",
            "duration_s=0.2",
            "--set",
            "camera_motion.commanded=true",
        ],
    )
    assert result.exit_code == 0, result.output
    for name in (
        "rgb.txt",
        "depth.txt",
        "groundtruth.txt",
        "object_groundtruth.txt",
        "camera_twist.txt",
        "homography.txt",
        "vd_groundtruth.txt",
        "camera.yaml",
        "target.yaml",
        "config.resolved.yaml",
        "meta.json",
        "summary.json",
    ):
        assert (out / name).is_file(), name
    target = yaml.safe_load((out / "target.yaml").read_text())
    assert (out / target["image"]).is_file()
    rows = [line for line in (out / "homography.txt").read_text().splitlines() if not line.startswith("#")]
    assert len(rows) == 6 and len(rows[0].split()) == 10
    assert len(list((out / "rgb").iterdir())) == 6
    assert len(open_sequence(out)) == 6


def test_dataset_synth_writes_jpeg_colour_and_lossless_depth_by_default(tmp_path: Path) -> None:
    """The default TUM folder: colour as JPEG at quality 95, depth as zlib-compressed 16-bit PNG;
    ``jpeg_quality=null`` gives lossless PNG colour, ``png_compression=0`` stored PNGs."""
    runs = {
        "default": [],
        "lossless": ["--set", "jpeg_quality=null"],
        "stored": ["--set", "jpeg_quality=null", "--set", "png_compression=0"],
    }
    for name, extra in runs.items():
        result = runner.invoke(
            app, ["dataset", "synth", "--out", str(tmp_path / name), "--set", "duration_s=0.1", *extra]
        )
        assert result.exit_code == 0, result.output

    def files(folder: str, sub: str) -> list[Path]:
        return sorted((tmp_path / folder / sub).iterdir())

    def size(folder: str, sub: str) -> int:
        return sum(p.stat().st_size for p in files(folder, sub))

    assert {p.suffix for p in files("default", "rgb")} == {".jpg"}
    assert {p.suffix for p in files("lossless", "rgb")} == {".png"}
    assert {p.suffix for p in files("default", "depth")} == {".png"}
    assert size("default", "rgb") < size("lossless", "rgb") / 3
    # zlib keeps at least a third off the stored PNGs, losslessly
    assert size("lossless", "rgb") + size("lossless", "depth") < 0.67 * (
        size("stored", "rgb") + size("stored", "depth")
    )
    jpeg, png, stored = (open_sequence(tmp_path / name) for name in runs)
    assert len(jpeg) == len(png) == len(stored) == 3
    for i in range(len(png)):
        np.testing.assert_array_equal(png.frame(i).rgb, stored.frame(i).rgb)
        np.testing.assert_array_equal(png.frame(i).depth_m, stored.frame(i).depth_m)
        np.testing.assert_array_equal(jpeg.frame(i).depth_m, png.frame(i).depth_m)
        lossy = jpeg.frame(i).rgb.astype(float) - png.frame(i).rgb
        assert 0.5 < float(np.sqrt(np.mean(lossy**2))) < 3.0  # JPEG's loss, within the sensor noise's size
    result = runner.invoke(
        app, ["dataset", "synth", "--out", str(tmp_path / "bad"), "--set", "png_compression=10"]
    )
    assert result.exit_code == 1 and "png_compression" in result.stderr


def test_jpeg_colour_asked_for_a_bag_is_one_line_and_leaves_nothing(tmp_path: Path) -> None:
    """The default quality applies to TUM folders (MCAP: tested below); asked for explicitly with
    another format it is refused before any frame is rendered."""
    out = tmp_path / "o"
    result = runner.invoke(
        app,
        ["dataset", "synth", "--out", str(out), "--format", "mcap", "--set", "jpeg_quality=95"],
    )
    assert result.exit_code == 1
    assert "jpeg_quality: JPEG colour frames are written to TUM folders only" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and not out.exists()
    result = runner.invoke(
        app,
        [
            "dataset",
            "synth",
            "--out",
            str(out),
            "--format",
            "mcap",
            "--set",
            "duration_s=0.1",
            "--set",
            "jpeg_quality=null",
        ],
    )
    assert result.exit_code == 0, result.output
    assert len(open_sequence(out)) == 3


def test_dataset_synth_from_a_config_file(tmp_path: Path) -> None:
    config = tmp_path / "scene.yaml"
    config.write_text("duration_s: 0.1\nobject_motion:\n  kind: conveyor\n", encoding="utf-8")
    result = runner.invoke(
        app, ["dataset", "synth", str(config), "--out", str(tmp_path / "o"), "--format", "mcap"]
    )
    assert result.exit_code == 0, result.output
    assert len(open_sequence(tmp_path / "o")) == 3
    # the default JPEG quality is a TUM folder's: this run's resolved config says null
    resolved = yaml.safe_load((tmp_path / "o" / "config.resolved.yaml").read_text())
    assert resolved["jpeg_quality"] is None


def test_bad_config_is_one_line_and_leaves_nothing(tmp_path: Path) -> None:
    config = tmp_path / "scene.yaml"
    config.write_text("object_motion:\n  kind: teleport\n", encoding="utf-8")
    out = tmp_path / "out"
    result = runner.invoke(app, ["dataset", "synth", str(config), "--out", str(out)])
    assert result.exit_code == 1
    assert len(result.stderr.strip().splitlines()) == 1
    assert "object_motion.kind" in result.stderr
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.yaml"]


def test_missing_texture_is_one_line_and_leaves_nothing(tmp_path: Path) -> None:
    out = tmp_path / "out"
    result = runner.invoke(
        app, ["dataset", "synth", "--out", str(out), "--set", f"target.texture={tmp_path / 'none.png'}"]
    )
    assert result.exit_code == 1
    assert "target.texture" in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_replay_shorter_than_the_sequence_is_one_line_and_leaves_nothing(tmp_path: Path) -> None:
    poses = tmp_path / "short.txt"
    poses.write_text("0.0 0 0 0 0 0 0 1\n0.5 0.01 0 0 0 0 0 1\n", encoding="utf-8")
    out = tmp_path / "out"
    result = runner.invoke(
        app,
        ["dataset", "synth", "--out", str(out), "--set", "camera_motion.kind=replay",
         "--set", f"camera_motion.trajectory={poses}", "--set", "duration_s=1"],
    )  # fmt: skip
    assert result.exit_code == 1
    assert "camera_motion.trajectory" in result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["short.txt"]


def test_dumped_scene_config_loads_back_to_the_defaults() -> None:
    text = dump_defaults(SceneConfig, "scene")
    assert SceneConfig.model_validate(yaml.safe_load(text)) == SceneConfig()
    assert text.count("# ") > 60  # every key carries its description


def test_a_failure_while_rendering_leaves_nothing_in_out(tmp_path: Path) -> None:
    class RenderInterruptedError(Exception):
        pass

    def interrupt(done: int, total: int) -> None:
        if done == 3:
            raise RenderInterruptedError

    out = tmp_path / "out"
    with pytest.raises(RenderInterruptedError):
        synthesise_to(SHORT, out, "tum", progress=interrupt)
    assert list(tmp_path.iterdir()) == []


def test_start_time_offsets_the_stamps_only() -> None:
    late = synthesise(SHORT.model_copy(update={"start_time_s": 1_700_000_000.5}))
    early = synthesise(SHORT)
    np.testing.assert_array_equal(late.stamps_ns - early.stamps_ns, 1_700_000_000_500_000_000)
    np.testing.assert_array_equal(late.frame(2).rgb, early.frame(2).rgb)
    assert late.vd_true is not None and early.vd_true is not None
    np.testing.assert_array_equal(late.vd_true.twists, early.vd_true.twists)
