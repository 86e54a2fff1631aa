"""A short run with the real tracker in the loop on rendered RGB-D frames."""

from __future__ import annotations

import numpy as np

from vscli.config import load_config
from vscli.simulation import SimulationConfig, simulate_loop, summarise

from .simhelpers import features


def test_tracker_in_the_loop_follows_the_reference_on_rendered_frames() -> None:
    cfg = load_config(
        SimulationConfig,
        None,
        [
            "features.source=tracker",
            "features.defects.noise_sigma=2",
            "duration_s=1.5",
            "controller.t_f=1.2",
            "task.goal.position_m=[0.04,-0.03,0.48]",
            "task.goal.rotation_deg=[5,-4,15]",
        ],
    )
    result = simulate_loop(cfg)
    summary = summarise(cfg, result)
    tab = result.table
    assert summary["status"] == "completed"
    assert (tab["n_measured"] == 6).all()
    # the tracked 3D features agree with the true ones to a millimetre ...
    assert np.abs(features(tab, "s") - features(tab, "strue")).max() < 2e-3
    # ... and the loop follows the reference on them
    assert summary["rmse_true_max_after_approach"] < 2e-3
    assert all(summary["checks"].values())


def test_roi_rendering_gives_the_same_closed_loop_as_whole_frames() -> None:
    """The ROI renderer (the default) draws the same pixels around the target, so the loop is the
    whole frames' loop."""
    base = [
        "features.source=tracker",
        "duration_s=0.6",
        "controller.t_f=1.2",
        "task.goal.position_m=[0.04,-0.03,0.48]",
    ]
    whole = simulate_loop(
        load_config(SimulationConfig, None, [*base, "features.render_roi_margin_px=null"])
    ).table
    roi_cfg = load_config(SimulationConfig, None, [*base, "features.render_roi_margin_px=32"])
    roi = simulate_loop(roi_cfg).table
    assert len(roi) == len(whole)
    # identical pixels near the target; the depth plane fit sees the same samples up to round-off
    np.testing.assert_allclose(features(roi, "s"), features(whole, "s"), atol=1e-5)
