"""Teach-pendant camera motion: piecewise-constant body twists, each jog undone by the next."""

from __future__ import annotations

import numpy as np

from vscli.geometry import body_twist_between
from vscli.scene.config import CameraMotionConfig
from vscli.scene.motion import make_camera_motion, poses_at


def test_pendant_twist_is_piecewise_constant_and_jogs_come_back() -> None:
    cfg = CameraMotionConfig(kind="pendant", pendant_jog_s=1.0, pendant_pause_s=0.5)
    motion = make_camera_motion(cfg, np.random.default_rng(3))
    starts, twists = motion.starts, motion.twists
    # inside every segment the body twist between two instants is that segment's twist (exact rigid motion)
    for i in range(8):
        a, b = starts[i] + 0.1, starts[i + 1] - 0.1
        pa, pb = poses_at(motion, [a, b])
        np.testing.assert_allclose(body_twist_between(pa, pb, b - a), twists[i], atol=1e-9)
    # one axis at a time, jog speeds as configured, rests in between
    moving = twists[np.abs(twists).sum(axis=1) > 0]
    assert np.all((np.abs(moving) > 0).sum(axis=1) == 1)
    assert set(np.round(np.abs(moving).max(axis=1), 6)) <= {0.03, round(np.deg2rad(5.0), 6)}
    # each pair of jogs (there and back, with its rests) returns the camera to where it was
    start = poses_at(motion, [0.0])[0]
    back = poses_at(motion, [2 * (1.0 + 0.5)])[0]
    np.testing.assert_allclose(back, start, atol=1e-12)
    # continuous pose (velocity steps, no position jumps)
    p = poses_at(motion, [starts[1] - 1e-9, starts[1] + 1e-9])
    np.testing.assert_allclose(p[0], p[1], atol=1e-9)
