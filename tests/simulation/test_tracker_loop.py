"""A short run with the real tracker in the loop on rendered RGB-D frames."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vscli.config import load_config
from vscli.simulation import SimulationConfig, simulate_loop, summarise

from .simhelpers import features

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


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


_SHORT_TRACKED = [
    "features.source=tracker",
    "duration_s=0.6",
    "controller.t_f=1.2",
    "task.goal.position_m=[0.04,-0.03,0.48]",
    "features.defects.noise_sigma=2",
    "features.defects.motion_blur_exposure_s=0.01",
]


def _tracked_loop(extra: list[str]) -> tuple[object, object]:
    from vscli.simulation import tracked

    made: list[tracked.TrackedFeatures] = []
    create = tracked.TrackedFeatures.create

    def keep(*args: object, **kwargs: object) -> tracked.TrackedFeatures:
        made.append(create(*args, **kwargs))  # type: ignore[arg-type]
        return made[-1]

    tracked.TrackedFeatures.create = keep  # type: ignore[method-assign]
    try:
        table = simulate_loop(load_config(SimulationConfig, None, [*_SHORT_TRACKED, *extra])).table
    finally:
        tracked.TrackedFeatures.create = create  # type: ignore[method-assign]
    return table, made[0]


def test_rendering_the_target_alone_while_locked_on_keeps_the_full_renderings_loop() -> None:
    """While the tracker is locked on the target it reads the target's interior only, so the
    frames without the wall and the margin (the default) give the full rendering's loop, to the
    bit here (the target's pixels are the full rendering's, its border's too but for the blur)."""
    alone, features_alone = _tracked_loop([])
    full, features_full = _tracked_loop(["features.render_target_only=false"])
    # (this approach is fast: on frames where the last fit lags the target by more than the
    # template's inset allows, the target is rendered in full)
    assert 0.3 * len(alone) < features_alone.alone < len(alone)  # type: ignore[attr-defined, arg-type]
    assert features_full.alone == 0  # type: ignore[attr-defined]
    assert len(alone) == len(full) == 18  # type: ignore[arg-type]
    np.testing.assert_array_equal(alone.to_numpy(), full.to_numpy())  # type: ignore[attr-defined]


def test_a_template_reaching_the_targets_border_is_always_rendered_in_full() -> None:
    """A template that fills the target image: the aligner's samples read its border, where the
    target alone differs from the full rendering, so no frame is rendered as the target alone."""
    full_template = "target.template=[[0,0],[399,0],[399,319],[0,319]]"
    table, made = _tracked_loop([full_template])
    assert made.alone == 0 and made.frames == len(table) > 10  # type: ignore[attr-defined, arg-type]
    inset = "target.template=[[60,50],[339,50],[339,269],[60,269]]"
    table, made = _tracked_loop([inset])
    assert made.alone == len(table) - 1  # type: ignore[attr-defined, arg-type]
    table, made = _tracked_loop([inset, "features.render_roi_margin_px=null"])  # whole frames
    assert made.alone == 0  # type: ignore[attr-defined]


def test_a_frame_searched_for_keypoints_is_tracked_again_on_the_full_rendering() -> None:
    """With every fit doubted (zncc_confident = 1) the tracker verifies each frame by keypoints
    over the whole image, which needs the wall: each such frame is tracked again, from the same
    state, on the full rendering, so the loop is the full rendering's to the bit."""
    doubt = ["features.tracking.zncc_confident=1.0"]
    alone, features_alone = _tracked_loop(doubt)
    full, _ = _tracked_loop([*doubt, "features.render_target_only=false"])
    assert features_alone.retracked == features_alone.alone > 0  # type: ignore[attr-defined]
    np.testing.assert_array_equal(alone.to_numpy(), full.to_numpy())  # type: ignore[attr-defined]


def test_the_loops_fast_render_gives_the_tracker_what_whole_frames_give() -> None:
    """TrackedFeatures renders grey frames and the depth over the tracked template only; the
    tracker's 3D features are bit for bit those it lifts from the whole rendered depth frame."""
    from vscli.geometry import se3_exp
    from vscli.recordings.sequence import Frame
    from vscli.simulation import build_scenario
    from vscli.simulation.tracked import TrackedFeatures

    cfg = load_config(
        SimulationConfig,
        None,
        [
            "features.source=tracker",
            "features.defects.noise_sigma=2",
            "features.defects.depth_noise_k=0.004",
            "features.defects.depth_holes_fraction=0.05",
        ],
    )
    scenario = build_scenario(cfg)
    fast = TrackedFeatures.create(cfg, scenario, np.random.default_rng(0))
    whole = TrackedFeatures.create(cfg, scenario, np.random.default_rng(0))
    twist = np.array([0.02, -0.01, 0.03, 0.05, -0.04, 0.1])
    lifted = 0
    for k in range(5):
        t = k / 30.0
        cam = scenario.world_from_camera0 @ se3_exp(twist, t)
        obj = scenario.world_from_object0
        points, note = fast.measure(k, t, cam, obj, twist)
        grey, depth = whole.renderer.render_grey(cam, obj, t, twist)
        track = whole.tracker.step(Frame(round(t * 1e9), grey, depth.frame()))
        assert note == "" and track.ok
        expected = np.where(track.valid[:, None], track.points, np.nan)
        np.testing.assert_array_equal(points, expected)
        lifted += int(track.valid.sum())
    assert lifted == 5 * len(scenario.points_object)


def test_a_tracker_that_loses_the_target_stops_the_run_with_the_cause() -> None:
    """The frames wash out (the offset drift saturates every pixel): the tracker loses the target,
    and after features.max_lost_frames the run stops, named as such, not judged on its error."""
    small = ["camera.width=320", "camera.height=240", "camera.fx=307.5", "camera.fy=307.5"]
    small += ["camera.cx=160", "camera.cy=120"]
    cfg = load_config(
        SimulationConfig,
        None,
        [
            *small,
            "features.source=tracker",
            "duration_s=1",
            "controller.t_f=0.8",
            "task.goal.position_m=[0.04,-0.03,0.48]",
            "task.goal.rotation_deg=[5,-4,15]",
            "features.defects.illumination.offset_amplitude=300",
            "features.defects.illumination.period_s=1",
            "features.max_lost_frames=3",
        ],
    )
    summary = summarise(cfg, simulate_loop(cfg))
    assert summary["status"] == "stopped" and summary["outcome"] == "stopped"
    assert summary["outcome_cause"] == "tracker lost the target for 3 frames at t = 0.200 s"


def test_a_tracker_that_never_finds_the_target_stops_at_once_and_says_so(tmp_path: Path) -> None:
    """A card covers 95% of the template from the first frame: the run stops before its first
    period; the CLI names the cause and prints n/a, not "nan mm", for the figures it cannot have."""
    from typer.testing import CliRunner

    from vscli.cli.main import app

    sets = ["camera.width=320", "camera.height=240", "camera.fx=307.5", "camera.fy=307.5", "camera.cx=160"]
    sets += ["camera.cy=120", "features.source=tracker", "duration_s=1", "controller.t_f=0.8"]
    sets += ["task.goal.position_m=[0.04,-0.03,0.48]", "task.goal.rotation_deg=[5,-4,15]"]
    sets += ["features.defects.occluder.fraction=0.95", "features.defects.occluder.period_s=2"]
    args = ["simulate", "--out", str(tmp_path / "run")]
    for item in sets:
        args += ["--set", item]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2, result.output
    lines = result.stdout.splitlines()
    assert lines[0] == (
        "outcome: stopped (no features measured at t = 0.000 s "
        "(the tracker did not initialise on the target))"
    )
    assert "final RMSE n/a" in lines[1] and "real time factor n/a" in lines[1] and "nan" not in lines[1]


def test_the_loops_set_up_makes_what_its_first_frame_would_make() -> None:
    """The per-run work of the tracker in the loop is done at its set-up, not in its first period
    (where it cost ~50 ms of paper_exp2's loop time): the grey textures of the wall and of the
    target's level seen from the initial poses, the grey noise field and the BLAS libraries'
    scan. The first frame then makes none of them, and is the frame a lazy renderer draws."""
    from vscli.scene.render import Renderer
    from vscli.simulation import build_scenario
    from vscli.simulation.tracked import TrackedFeatures
    from vscli.tracking import zncc_ic

    cfg = load_config(SimulationConfig, CONFIGS / "paper_exp2.yaml", [])
    scenario = build_scenario(cfg)
    zncc_ic._BLAS = None  # (as in a new process)
    made = TrackedFeatures.create(cfg, scenario, np.random.default_rng(0))
    renderer = made.renderer
    assert zncc_ic._BLAS is not None
    made_then = (dict(renderer._tex_levels._grey), renderer._background_grey, renderer._noise_grey)
    assert all(made_then) and len(made_then[0]) == 1
    poses = (scenario.world_from_camera0, scenario.world_from_object0)
    grey, _ = renderer.render_grey(*poses, 0.0, np.zeros(6))
    assert renderer._tex_levels._grey == made_then[0]
    assert (renderer._background_grey, renderer._noise_grey) == made_then[1:]
    lazy = Renderer(
        renderer.intrinsics,
        renderer.target,
        renderer.defects,
        seed=renderer.seed,
        world_from_background=renderer.world_from_background,
        roi_margin_px=renderer.roi_margin_px,
    )
    np.testing.assert_array_equal(lazy.render_grey(*poses, 0.0, np.zeros(6))[0], grey)
