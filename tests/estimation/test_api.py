"""The public names other areas rely on (the closed-loop simulation, the CLI, batch sweeps)."""

from __future__ import annotations

import dataclasses
import inspect

import vscli.estimation as estimation
from vscli.config import config_kind


def test_public_names_exist() -> None:
    for name in estimation.__all__:
        assert getattr(estimation, name) is not None, name
    assert config_kind("estimate") is estimation.EstimateConfig


def test_filter_signatures_and_step_fields() -> None:
    init = inspect.signature(estimation.VelocityEKF.__init__)
    assert list(init.parameters)[:3] == ["self", "n_features", "config"]
    step = inspect.signature(estimation.VelocityEKF.step).parameters
    assert list(step)[:4] == ["self", "y", "v_c", "T"]
    # anything after the documented four is optional (the Student-t smoother's gamma_scale)
    assert all(p.default is not inspect.Parameter.empty for p in list(step.values())[4:])
    assert list(inspect.signature(estimation.VelocityEKF.initialise).parameters) == ["self", "s0", "vd0"]
    fields = {f.name for f in dataclasses.fields(estimation.EkfStep)}
    expected = {
        "vd_hat",
        "vd_var",
        "vd_cov",
        "s_hat",
        "innovation_norm",
        "nis",
        "n_measured",
        "reset",
        "reason",
    }
    assert expected <= fields
    assert list(inspect.signature(estimation.run_estimation).parameters) == ["config", "out", "progress"]
