"""Landing function (30) and its quintic blend q(x)."""

from __future__ import annotations

import numpy as np
import pytest

from vscli.control import landing, quintic_step


def test_quintic_step_ends_and_flatness() -> None:
    assert quintic_step(0.0) == 0.0
    assert quintic_step(1.0) == 1.0
    assert quintic_step(-3.0) == 0.0 and quintic_step(7.0) == 1.0
    assert quintic_step(0.5) == pytest.approx(0.5)
    h = 1e-4
    for x in (0.0, 1.0):  # first and second derivatives vanish at the ends
        d1 = (quintic_step(x + h) - quintic_step(x - h)) / (2 * h)
        d2 = (quintic_step(x + h) - 2 * quintic_step(x) + quintic_step(x - h)) / h**2
        assert abs(d1) < 1e-7 and abs(d2) < 1e-3


def test_landing_is_beta_below_e_L_one_above_e_H_and_monotone_between() -> None:
    beta, e_l, e_h = 0.2, 0.005, 0.05
    assert landing(0.0, beta, e_l, e_h) == beta
    assert landing(e_l, beta, e_l, e_h) == beta
    assert landing(e_h, beta, e_l, e_h) == 1.0
    assert landing(1.0, beta, e_l, e_h) == 1.0
    values = [landing(e, beta, e_l, e_h) for e in np.linspace(0, 0.08, 300)]
    assert np.all(np.diff(values) >= 0)
    assert min(values) == beta and max(values) == 1.0
    mid = landing((e_l + e_h) / 2, beta, e_l, e_h)
    assert mid == pytest.approx(beta + (1 - beta) / 2)
    # β = 1 means l = 1 everywhere
    assert all(landing(e, 1.0, e_l, e_h) == 1.0 for e in (0.0, 0.01, 1.0))


def test_landing_refuses_bad_parameters() -> None:
    with pytest.raises(ValueError, match="beta"):
        landing(0.01, 0.0, 0.005, 0.05)
    with pytest.raises(ValueError, match="e_L < e_H"):
        landing(0.01, 0.5, 0.05, 0.05)
