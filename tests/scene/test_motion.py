"""Camera and object motions, and the ground-truth relative twist v_d of synthesised sequences."""

from __future__ import annotations

import numpy as np
import pytest

from vscli.errors import ConfigError
from vscli.geometry import invert_pose, se3_exp
from vscli.scene.config import CameraMotionConfig, ObjectMotionConfig, SceneConfig
from vscli.scene.motion import look_at, make_camera_motion, make_object_motion, poses_at, read_tum_poses
from vscli.scene.synth import build_scene, synthesise

from .conftest import DATA, need


def _features_in_camera(config: SceneConfig) -> tuple[np.ndarray, float]:
    """Ideal 3D features (N, n, 3) per frame of the scene, and the period T."""
    seq = synthesise(config)
    scene = build_scene(config)
    assert seq.camera_poses is not None and seq.object_poses is not None and seq.target is not None
    cams, objs = seq.camera_poses.matrices(), seq.object_poses.matrices()
    s = np.stack(
        [
            scene.renderer.target_points_camera(c, o, seq.target.features_px)
            for c, o in zip(cams, objs, strict=True)
        ]
    )
    return s, 1.0 / config.fps


@pytest.mark.parametrize("commanded", [False, True])
def test_vd_moves_the_ideal_features_by_the_exact_sampled_data_step(commanded: bool) -> None:
    config = SceneConfig(
        duration_s=1.0,
        camera_motion=CameraMotionConfig(kind="scripted", commanded=commanded),
        object_motion=ObjectMotionConfig(kind="handheld", rotation_amplitude_deg=(10.0, 10.0, 15.0)),
    )
    seq = synthesise(config)
    s, period = _features_in_camera(config)
    assert seq.vd_true is not None
    vd = seq.vd_true.twists
    vc = seq.camera_twist.twists if commanded and seq.camera_twist is not None else np.zeros_like(vd)
    assert (seq.camera_twist is not None) == commanded
    assert np.abs(vd).max() > 1e-3  # the object really moves
    for k in range(len(seq) - 1):
        motion = se3_exp(vc[k] + vd[k], period)  # the twist that moves the features, v = v_c + v_d
        rot, p = motion[:3, :3], motion[:3, 3]
        predicted = (s[k] - p) @ rot  # s_{k+1} = R^T (s_k - p), row-wise
        np.testing.assert_allclose(predicted, s[k + 1], atol=1e-12)


def test_static_object_with_commanded_camera_has_zero_vd() -> None:
    seq = synthesise(SceneConfig(duration_s=0.5, camera_motion=CameraMotionConfig(commanded=True)))
    assert seq.vd_true is not None and seq.camera_twist is not None
    np.testing.assert_allclose(seq.vd_true.twists, 0.0, atol=1e-12)
    assert np.abs(seq.camera_twist.twists).max() > 1e-3


def test_open_loop_vd_is_the_camera_twist_when_only_the_camera_moves() -> None:
    """Experiment 1 of the paper: object fixed, camera moved by hand, v_c = 0: v_d is the camera's
    own body twist (world frame = object frame)."""
    seq = synthesise(SceneConfig(duration_s=0.5))
    assert seq.vd_true is not None and seq.camera_poses is not None
    cams = seq.camera_poses.matrices()
    period = 1.0 / 30.0
    for k in range(len(seq) - 1):
        motion = se3_exp(seq.vd_true.twists[k], period)
        np.testing.assert_allclose(cams[k] @ motion, cams[k + 1], atol=1e-12)


def test_conveyor_moves_at_constant_velocity_after_its_start() -> None:
    cfg = ObjectMotionConfig(kind="conveyor", velocity_mps=(0.05, -0.01, 0.0), start_s=1.0)
    motion = make_object_motion(cfg, np.random.default_rng(0))
    np.testing.assert_allclose(motion.pose(0.5), np.eye(4))
    expected = np.eye(4)
    expected[:3, 3] = [0.05 * 2.0, -0.01 * 2.0, 0.0]
    np.testing.assert_allclose(motion.pose(3.0), expected, atol=1e-15)


def test_handheld_motion_starts_at_rest_smoothly_and_stays_within_its_amplitude() -> None:
    cfg = ObjectMotionConfig(kind="handheld", start_s=2.0, ramp_s=1.0, amplitude_m=(0.03, 0.02, 0.01))
    motion = make_object_motion(cfg, np.random.default_rng(4))
    np.testing.assert_allclose(motion.pose(1.9), np.eye(4))
    dt = 1e-3
    times = np.arange(0.0, 20.0, dt)
    pos = poses_at(motion, times)[:, :3, 3]
    assert np.all(np.abs(pos) <= np.array(cfg.amplitude_m) + 1e-12)
    assert np.abs(pos).max() > 0.005
    vel = np.gradient(pos, dt, axis=0)
    acc = np.gradient(vel, dt, axis=0)
    start = round(2.0 / dt)
    # C2 at the start: velocity and acceleration both rise continuously from zero
    assert np.abs(vel[start]).max() < 1e-6 and np.abs(acc[start]).max() < 1e-2
    jumps = np.abs(np.diff(acc, axis=0)).max()
    assert jumps < 50 * dt  # acceleration changes by at most ~0.05 m/s^2 per ms: no kinks
    rot = poses_at(motion, [10.0])[0, :3, :3]
    assert np.allclose(rot.T @ rot, np.eye(3), atol=1e-12)


def test_motions_are_deterministic_in_the_seed() -> None:
    cfg = ObjectMotionConfig(kind="handheld")
    a = make_object_motion(cfg, np.random.default_rng(1)).pose(3.3)
    b = make_object_motion(cfg, np.random.default_rng(1)).pose(3.3)
    c = make_object_motion(cfg, np.random.default_rng(2)).pose(3.3)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_scripted_camera_keeps_looking_at_the_target() -> None:
    motion = make_camera_motion(
        CameraMotionConfig(rotation_amplitude_deg=(0.0, 0.0, 0.0)), np.random.default_rng(0)
    )
    np.testing.assert_allclose(motion.pose(0.0), look_at([0.0, 0.0, -0.5], [0.0, 0.0, 0.0]), atol=1e-15)
    for t in (1.0, 4.5, 9.0):
        pose = motion.pose(t)
        centre_in_camera = invert_pose(pose) @ np.array([0.0, 0.0, 0.0, 1.0])
        np.testing.assert_allclose(centre_in_camera[:2], 0.0, atol=1e-12)
        assert 0.4 < centre_in_camera[2] < 0.6


def test_replayed_trajectory_keeps_the_recorded_displacement_scaled() -> None:
    path = need(DATA / "trajectories" / "freiburg1_xyz-groundtruth.txt")
    cfg = CameraMotionConfig(kind="replay", trajectory=str(path), scale=0.5, rotation_scale=0.0)
    motion = make_camera_motion(cfg, np.random.default_rng(0))
    np.testing.assert_allclose(motion.pose(0.0), look_at([0.0, 0.0, -0.5], [0.0, 0.0, 0.0]), atol=1e-12)
    # the recorded displacement over 2 s (the file's first row is the replay's t = 0)
    track = read_tum_poses(path)
    t0 = int(track.stamps_ns[0])
    poses, _ = track.interpolate(np.array([t0, t0 + 2_000_000_000]))
    recorded = np.linalg.norm((invert_pose(poses[0]) @ poses[1])[:3, 3])
    replayed = np.linalg.norm(motion.pose(2.0)[:3, 3] - motion.pose(0.0)[:3, 3])
    assert recorded > 0.01
    assert replayed == pytest.approx(0.5 * recorded, rel=1e-9)
    with pytest.raises(ConfigError, match="covers"):
        motion.pose(1e4)
