"""Round 3 fast paths of the closed loop against the straightforward computation."""

from __future__ import annotations

import numpy as np

from vscli.reference import ReferenceTrajectory
from vscli.simulation.loop import _memo_reference

T = 1.0 / 30.0


def test_precomputed_reference_is_the_reference_bit_for_bit() -> None:
    """s*(kT) from the stacked precomputation equals ReferenceTrajectory.at at every vision
    instant, before and after t_f, and callers get copies."""
    rng = np.random.default_rng(5)
    s0 = rng.normal(scale=0.05, size=(6, 3)) + np.array([0.0, 0.0, 0.6])
    rot = np.array([[0.8, -0.6, 0.0], [0.6, 0.8, 0.0], [0.0, 0.0, 1.0]])
    goal = s0 @ rot.T + np.array([0.02, -0.01, 0.1])
    plain = ReferenceTrajectory.from_features(s0, goal, 1.7)
    memo = _memo_reference(s0, goal, 1.7)
    memo.precompute(T, 80)
    assert len(memo._pre) == 51  # k T < t_f = 51 T for k = 0 … 50
    for k in range(81):
        for t in (k * T, (k + 1) * T):
            np.testing.assert_array_equal(memo.at(t), plain.at(t))
    first = memo.at(0.0)
    first += 1.0
    np.testing.assert_array_equal(memo.at(0.0), plain.at(0.0))
