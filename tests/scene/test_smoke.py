"""The default scene synthesises a complete in-memory sequence."""

from __future__ import annotations

import numpy as np

from vscli.scene.config import SceneConfig
from vscli.scene.synth import synthesise


def test_default_scene_has_frames_and_ground_truth() -> None:
    seq = synthesise(SceneConfig(duration_s=0.2))
    assert len(seq) == 6
    frame = seq.frame(3)
    assert frame.rgb.shape == (480, 640, 3) and frame.rgb.dtype == np.uint8
    assert frame.depth_m is not None and frame.depth_m.dtype == np.float32
    assert seq.homographies is not None and seq.homographies.shape == (6, 3, 3)
    assert seq.vd_true is not None and seq.vd_true.twists.shape == (6, 6)
    assert seq.target is not None and seq.target.size_m is not None
