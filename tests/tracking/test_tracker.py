"""The tracker on sequences rendered from a real photograph (vscli's renderer, exact ground truth)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("vscli.scene.synth", reason="the scene renderer is not available")

from vscli.recordings.sequence import Frame
from vscli.scene.config import DefectsConfig, IlluminationConfig, OccluderConfig, SceneConfig
from vscli.scene.synth import synthesise
from vscli.tracking.config import TrackConfig
from vscli.tracking.metrics import alignment_errors, tracking_metrics
from vscli.tracking.run import track_sequence
from vscli.tracking.tracker import Tracker

from .tracking_scenes import camera_path, rendered_sequence, true_points

OFF = DefectsConfig.off()


def _handheld(defects: DefectsConfig, seconds: float = 1.0, seed: int = 0):
    """The built-in hand-held scene: real photograph, smooth camera motion at 0.5 m."""
    return synthesise(SceneConfig(duration_s=seconds, defects=defects, seed=seed))


def _track(sequence, **overrides):
    tracks, _ = track_sequence(sequence, sequence.target, TrackConfig(**overrides))
    metrics, _ = tracking_metrics(tracks, sequence, sequence.target)
    return tracks, metrics


@pytest.mark.parametrize(("noise", "bound_px"), [(0.0, 0.1), (2.0, 0.5)])
def test_alignment_error_without_and_with_image_noise(noise: float, bound_px: float) -> None:
    _, m = _track(_handheld(OFF.model_copy(update={"noise_sigma": noise})))
    assert m["tracked_fraction"] == 1.0
    assert m["e_al_px"]["rmse"] < bound_px
    assert m["precision"]["2px"] == 1.0


@pytest.mark.parametrize(("gain", "offset"), [(0.5, 40.0), (1.5, -40.0), (0.5, -40.0), (1.5, 40.0)])
def test_no_loss_under_global_illumination_change(gain: float, offset: float) -> None:
    defects = OFF.model_copy(
        update={"noise_sigma": 2.0, "illumination": IlluminationConfig(gain=gain, offset=offset)}
    )
    _, m = _track(_handheld(defects, seconds=0.5))
    assert m["losses"] == 0 and m["tracked_fraction"] == 1.0
    assert m["e_al_px"]["rmse"] < 0.5


def test_illumination_drifting_during_the_sequence_is_tracked() -> None:
    light = IlluminationConfig(gain_amplitude=0.5, offset_amplitude=40.0, period_s=1.0)
    _, m = _track(_handheld(OFF.model_copy(update={"noise_sigma": 2.0, "illumination": light})))
    assert m["tracked_fraction"] == 1.0
    assert m["e_al_px"]["max"] < 0.5


def test_quarter_of_the_template_occluded_is_tracked_without_loss() -> None:
    card = OccluderConfig(fraction=0.25, period_s=1.0)
    _, m = _track(_handheld(OFF.model_copy(update={"noise_sigma": 2.0, "occluder": card})))
    assert m["losses"] == 0 and m["tracked_fraction"] == 1.0
    assert m["e_al_px"]["max"] < 1.5


def test_loss_detected_and_reinitialised_when_the_target_leaves_and_returns() -> None:
    # the camera slides sideways at 2 cm per frame until the target is out of view, then back
    path = [(0.02 * k, 0.0, 0.0) for k in range(20)] + [(0.38 - 0.02 * k, 0.0, 0.0) for k in range(10)]
    sequence = rendered_sequence(camera_path(path))
    tracks, m = _track(sequence)
    ok = np.array([t.ok for t in tracks])
    assert ok[:8].all()  # tracked while in view
    assert not ok[15:25].any()  # the target is out of view: reported lost
    assert ok[-2:].all()  # found again
    assert m["losses"] >= 1 and m["reinitialisations"] >= 1
    assert m["wrong_tracked_frames"] == 0  # never a wrong homography reported as tracked
    lost = [t for t in tracks if not t.ok]
    assert all(np.isnan(t.H).all() and np.isnan(t.pixels).all() and not t.valid.any() for t in lost)
    assert np.nanmax(m["e_al_px"]["max"]) < 1.0


def test_jump_out_of_view_is_reported_not_followed() -> None:
    path = [(0.0, 0.0, 0.0)] * 4 + [(0.5, 0.0, 0.0)] * 4 + [(0.01, 0.0, 0.0)] * 4
    tracks, m = _track(rendered_sequence(camera_path(path)))
    assert [t.ok for t in tracks] == [True] * 4 + [False] * 4 + [True] * 4
    assert tracks[8].reinitialised and m["reinitialisations"] == 1
    assert "zncc_min" in tracks[4].message or "view" in tracks[4].message


def test_3d_features_on_noise_free_depth_within_2_mm() -> None:
    _, m = _track(_handheld(OFF, seconds=0.5))
    assert m["feature_valid_fraction"] == 1.0
    assert m["feature_error_mm"]["max"] < 2.0


def test_3d_features_with_realistic_depth_noise_and_holes_within_5_mm() -> None:
    # sigma(z) = 0.008 z^2: 2 mm at 0.5 m (twice a D435i), 10% of the depth lost in blobs
    defects = OFF.model_copy(
        update={"noise_sigma": 2.0, "depth_noise_k": 0.008, "depth_holes_fraction": 0.10}
    )
    sequence = _handheld(defects, seconds=0.5)
    frame = sequence.frame(0)
    assert frame.depth_m is not None and 0.05 < np.isnan(frame.depth_m).mean() < 0.2
    _, m = _track(sequence)
    assert m["feature_valid_fraction"] == 1.0
    assert m["feature_error_mm"]["max"] < 5.0


def test_sequence_without_depth_tracks_in_2d_and_flags_3d_invalid() -> None:
    path = [(0.002 * k, 0.001 * k, 0.0) for k in range(6)]
    sequence = rendered_sequence(camera_path(path), depth=False)
    tracker = Tracker(sequence.target, sequence.intrinsics)
    for k, frame in enumerate(sequence.frames()):
        assert frame.depth_m is None
        tr = tracker.step(frame)
        assert tr.ok
        assert np.isnan(tr.points).all() and not tr.valid.any()
        truth = sequence.homographies[k] if sequence.homographies is not None else None
        assert truth is not None
        assert np.allclose(tr.H, truth, atol=1e-2 * np.abs(truth).max())
        # that tolerance (~2 on every entry) cannot catch a wrong h00..h21; the template corners can
        corners = np.asarray(sequence.target.template_px, float)
        assert alignment_errors(tr.H[None], truth[None], corners)[0] < 0.3  # measured <= 0.1 px


def test_frame_by_frame_api_matches_exact_rigid_motion() -> None:
    """The closed loop's use: step() per frame, 3D features against the exact camera-frame points."""
    path = [(0.003 * k, -0.002 * k, 0.004 * k) for k in range(8)]
    sequence = rendered_sequence(camera_path(path))
    tracker = Tracker(sequence.target, sequence.intrinsics, TrackConfig())
    for k in range(len(sequence)):
        frame = sequence.frame(k)
        tr = tracker.step(Frame(frame.stamp_ns, frame.rgb, frame.depth_m))
        assert tr.stamp_ns == frame.stamp_ns and tr.ok and tr.valid.all()
        assert tr.H[2, 2] == 1.0
        assert np.abs(tr.points - true_points(sequence, sequence.target, k)).max() < 2e-3


@pytest.mark.parametrize(("method", "bound_px"), [("ssd-ic", 0.2), ("ecc", 0.2), ("keypoints", 1.0)])
def test_baselines_track_a_clean_sequence(method: str, bound_px: float) -> None:
    _, m = _track(_handheld(OFF, seconds=0.4), method=method)
    assert m["tracked_fraction"] == 1.0
    assert m["e_al_px"]["rmse"] < bound_px


@pytest.mark.parametrize(
    "template",
    [
        [[60.0, 60.0], [340.0, 80.0], [180.0, 280.0]],  # a triangle
        [[40.0, 32.0], [359.0, 32.0], [359.0, 150.0], [200.0, 150.0], [200.0, 287.0], [40.0, 287.0]],  # an L
    ],
)
def test_non_rectangular_templates_are_tracked(template) -> None:
    import dataclasses

    sequence = _handheld(OFF.model_copy(update={"noise_sigma": 2.0}), seconds=0.4)
    assert sequence.target is not None
    poly = np.array(template)
    target = dataclasses.replace(
        sequence.target, template_px=poly, features_px=poly.mean(axis=0, keepdims=True)
    )
    tracks, _ = track_sequence(sequence, target, TrackConfig())
    metrics, _ = tracking_metrics(tracks, sequence, target)
    assert metrics["tracked_fraction"] == 1.0
    assert metrics["e_al_px"]["max"] < 0.3


@pytest.mark.parametrize(
    "options", [{"pyramid_levels": 1, "sampling": 1}, {"robust": "off"}, {"robust": "huber"}]
)
def test_tracker_options_keep_tracking(options) -> None:
    _, m = _track(_handheld(OFF.model_copy(update={"noise_sigma": 2.0}), seconds=0.4), **options)
    assert m["tracked_fraction"] == 1.0
    assert m["e_al_px"]["rmse"] < 0.2
