"""Write a real-image Sequence in every format and read it back unchanged."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vscli.recordings import Sequence, open_sequence, write_sequence

from .conftest import make_sequence

FORMATS = ["tum", "mcap", "rosbag2", "rosbag1"]


def assert_same(a: Sequence, b: Sequence) -> None:
    assert len(a) == len(b)
    np.testing.assert_array_equal(a.stamps_ns, b.stamps_ns)
    assert a.intrinsics.fx == b.intrinsics.fx and a.intrinsics.cy == b.intrinsics.cy
    assert (a.intrinsics.width, a.intrinsics.height) == (b.intrinsics.width, b.intrinsics.height)
    np.testing.assert_allclose(a.intrinsics.distortion, b.intrinsics.distortion)
    for i in range(len(a)):
        fa, fb = a.frame(i), b.frame(i)
        assert fa.stamp_ns == fb.stamp_ns
        np.testing.assert_array_equal(fa.rgb, fb.rgb)
        assert fb.rgb.dtype == np.uint8 and fb.rgb.shape == fa.rgb.shape
        if fa.depth_m is None:
            assert fb.depth_m is None
        else:
            assert fb.depth_m is not None and fb.depth_m.dtype == np.float32
            np.testing.assert_array_equal(np.isnan(fa.depth_m), np.isnan(fb.depth_m))
            np.testing.assert_allclose(fa.depth_m, fb.depth_m, atol=0.5 / 5000, equal_nan=True)
    for name in ("camera_poses", "object_poses"):
        ta, tb = getattr(a, name), getattr(b, name)
        np.testing.assert_array_equal(ta.stamps_ns, tb.stamps_ns)
        np.testing.assert_allclose(ta.positions, tb.positions, rtol=0, atol=1e-12)
        np.testing.assert_allclose(ta.quats_xyzw, tb.quats_xyzw, rtol=0, atol=1e-12)
    for name in ("camera_twist", "vd_true"):
        ta, tb = getattr(a, name), getattr(b, name)
        np.testing.assert_array_equal(ta.stamps_ns, tb.stamps_ns)
        np.testing.assert_allclose(ta.twists, tb.twists, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.homographies, b.homographies, rtol=0, atol=1e-12)
    assert b.target is not None and a.target is not None
    np.testing.assert_array_equal(a.target.image, b.target.image)
    np.testing.assert_allclose(a.target.template_px, b.target.template_px)
    np.testing.assert_allclose(a.target.features_px, b.target.features_px)
    assert b.unmatched_frames == 0


@pytest.mark.parametrize("fmt", FORMATS)
def test_round_trip_every_format(tmp_path: Path, fmt: str, small_sequence: Sequence) -> None:
    out = tmp_path / "seq"
    done: list[tuple[int, int]] = []
    write_sequence(small_sequence, out, fmt, progress=lambda d, t: done.append((d, t)))  # type: ignore[arg-type]
    assert done[-1] == (len(small_sequence), len(small_sequence))
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "staging folder left behind"
    assert_same(small_sequence, open_sequence(out))


@pytest.mark.parametrize("fmt", FORMATS)
def test_round_trip_without_depth(tmp_path: Path, fmt: str) -> None:
    seq = make_sequence(n=3, depth=False)
    write_sequence(seq, tmp_path / "seq", fmt)  # type: ignore[arg-type]
    back = open_sequence(tmp_path / "seq")
    assert not back.has_depth
    assert back.frame(0).depth_m is None
    np.testing.assert_array_equal(back.frame(2).rgb, seq.frame(2).rgb)


def test_rosbag2_mcap_storage_round_trip(tmp_path: Path, small_sequence: Sequence) -> None:
    write_sequence(small_sequence, tmp_path / "seq", "rosbag2", rosbag2_storage="mcap")
    assert list((tmp_path / "seq" / "sequence").glob("*.mcap"))
    assert_same(small_sequence, open_sequence(tmp_path / "seq"))


def test_write_into_existing_run_folder(tmp_path: Path, small_sequence: Sequence) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / "config.resolved.yaml").write_text("a: 1\n")
    write_sequence(small_sequence, out, "tum")
    assert (out / "config.resolved.yaml").read_text() == "a: 1\n"
    assert_same(small_sequence, open_sequence(out))


def test_tum_colour_as_jpeg_adds_little_to_the_sensor_noise_in_a_third_of_the_space(tmp_path: Path) -> None:
    """``jpeg_quality=95`` (TUM only) on a rendered scene: the colour read back lies within 1.15x
    the sensor noise of the noise-free rendering (σ = 2 grey levels; JPEG adds ~0.8 in quadrature),
    the depth and the ground truth are those of the PNG folder, in under a third of its colour
    files' space."""
    from vscli.scene.config import SceneConfig
    from vscli.scene.synth import synthesise

    cfg = SceneConfig(duration_s=0.2)
    seq = synthesise(cfg)
    clean = synthesise(
        cfg.model_copy(update={"defects": cfg.defects.model_copy(update={"noise_sigma": 0.0})})
    )
    write_sequence(seq, tmp_path / "png", "tum", png_compression=1)
    write_sequence(seq, tmp_path / "jpeg", "tum", png_compression=1, jpeg_quality=95)
    png, jpeg = open_sequence(tmp_path / "png"), open_sequence(tmp_path / "jpeg")
    assert sorted(p.suffix for p in (tmp_path / "jpeg" / "rgb").iterdir()) == [".jpg"] * len(seq)

    def rms(a: np.ndarray, b: np.ndarray) -> float:
        return float(np.sqrt(np.mean((a.astype(float) - b) ** 2)))

    for i in range(len(seq)):
        truth, noise = clean.frame(i).rgb, rms(seq.frame(i).rgb, clean.frame(i).rgb)
        assert 1.9 < noise < 2.1
        back = jpeg.frame(i).rgb
        assert noise < rms(back, truth) < 1.15 * noise and not np.array_equal(back, png.frame(i).rgb)
        np.testing.assert_array_equal(jpeg.frame(i).depth_m, png.frame(i).depth_m)
    np.testing.assert_array_equal(jpeg.homographies, png.homographies)

    def size(folder: str) -> int:
        return sum(p.stat().st_size for p in (tmp_path / folder / "rgb").iterdir())

    assert size("jpeg") < size("png") / 3


def test_jpeg_colour_is_for_tum_folders_only(tmp_path: Path, small_sequence: Sequence) -> None:
    from vscli.errors import RecordingError

    with pytest.raises(
        RecordingError, match="jpeg_quality: JPEG colour frames are written to TUM folders only"
    ):
        write_sequence(small_sequence, tmp_path / "seq", "mcap", jpeg_quality=95)
    assert list(tmp_path.iterdir()) == []
