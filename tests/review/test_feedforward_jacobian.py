"""The feed-forward solver's hand-written residual and Jacobian of (26) equal vscli.model's
(its docstring's claim, "tested against both to 1e-12", had no direct test)."""

from __future__ import annotations

import numpy as np
import pytest

from vscli.control.feedforward import _Problem, feedforward_residual
from vscli.model import step_jacobian_twist

T = 1.0 / 30.0


@pytest.mark.parametrize("spin", [3.0, 0.5, 1e-3, 1e-9, 0.0])
def test_residual_and_jacobian_equal_the_model(spin: float) -> None:
    rng = np.random.default_rng([17, int(spin * 1e9) % 997])
    for n in (2, 5):
        s = rng.normal(scale=0.1, size=(n, 3)) + np.array([0.0, 0.0, 0.6])
        delta = rng.normal(scale=0.01, size=(n, 3))
        prob = _Problem(s, delta.reshape(-1), T)
        for _ in range(5):
            v = np.concatenate([rng.normal(scale=0.3, size=3), rng.normal(scale=1.0, size=3) * spin])
            np.testing.assert_allclose(
                prob.residual(v), feedforward_residual(s, delta, T, v).reshape(-1), rtol=0, atol=1e-15
            )
            model = step_jacobian_twist(s, v, T)
            np.testing.assert_allclose(prob.jacobian(v), model, rtol=0, atol=1e-12 * np.abs(model).max())
