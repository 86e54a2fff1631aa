"""The batched object motion gives the scene's own poses, for every motion kind."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from vscli.geometry import se3_exp
from vscli.scene.config import ObjectMotionConfig
from vscli.scene.motion import make_object_motion
from vscli.simulation.motion_batch import object_poses_at


@pytest.mark.parametrize(
    "cfg",
    [
        ObjectMotionConfig(kind="static"),
        ObjectMotionConfig(kind="conveyor", start_s=1.0, velocity_mps=(0.02, -0.01, 0.005)),
        ObjectMotionConfig(kind="handheld", start_s=2.0, ramp_s=1.0, n_harmonics=5),
        ObjectMotionConfig(kind="handheld", start_s=0.0, ramp_s=0.0),
    ],
)
def test_batch_equals_pose_at_each_time(cfg: ObjectMotionConfig) -> None:
    base = se3_exp([0.1, -0.2, 0.5, 0.3, -0.1, 0.2], 1.0)
    motion = make_object_motion(cfg, np.random.default_rng(5), base)
    times = np.r_[np.linspace(0.0, 6.0, 401), 2.0 + 1e-9, 3.0]
    batch = object_poses_at(motion, times)
    single = np.stack([motion.pose(float(t)) for t in times])
    np.testing.assert_allclose(batch, single, rtol=0, atol=1e-14)


@dataclass
class _Spinning:
    """A motion the batch evaluator does not know: rotation about z at 1 rad/s."""

    def pose(self, t: float) -> np.ndarray:
        return se3_exp([0.0, 0.0, 0.0, 0.0, 0.0, 1.0], t)


def test_unknown_motion_is_evaluated_time_by_time() -> None:
    times = np.array([0.0, 0.5, 1.0])
    np.testing.assert_array_equal(
        object_poses_at(_Spinning(), times), np.stack([_Spinning().pose(t) for t in times])
    )


def test_the_loop_evaluates_the_object_for_blocks_of_periods_as_for_each_period() -> None:
    """ClosedLoop evaluates the object's knot poses for 256 periods at once: the same times and
    poses, to the bit, as one evaluation per period, across the blocks' seams."""
    from vscli.config import load_config
    from vscli.simulation import SimulationConfig, build_scenario
    from vscli.simulation.loop import ClosedLoop

    cfg = load_config(
        SimulationConfig, None, ["duration_s=10", "object.motion=handheld", "object.start_s=0.5"]
    )
    loop = ClosedLoop(cfg, build_scenario(cfg))
    assert cfg.n_periods > 256
    for k in (0, 1, 255, 256, 257, cfg.n_periods - 1, 3):
        expected = object_poses_at(loop.scenario.motion, k * loop.T + loop.sub_knots)
        np.testing.assert_array_equal(loop._object_poses(k), expected)
