"""The public names other areas code against stay importable with their documented signatures."""

from __future__ import annotations

import inspect

import vscli.control as control
import vscli.model as model
import vscli.reference as reference


def test_model_public_names() -> None:
    for name in (
        "skew",
        "skew_bar",
        "interaction_matrix",
        "p3",
        "dp3_domega",
        "P_matrix",
        "exp_neg_skew",
        "step",
        "step_euler",
    ):
        assert name in model.__all__ and callable(getattr(model, name))
    assert list(inspect.signature(model.step).parameters) == ["s", "twist", "T"]
    assert list(inspect.signature(model.P_matrix).parameters) == ["omega", "T", "n"]


def test_reference_and_control_public_names() -> None:
    for name in ("fit_rigid", "quintic", "ReferenceTrajectory"):
        assert name in reference.__all__
    ref_fields = list(inspect.signature(reference.ReferenceTrajectory).parameters)
    assert ref_fields == ["s0", "axis", "theta_f", "p_f", "t_f"]
    for name in (
        "quintic_step",
        "landing",
        "feedforward",
        "VelocityLimits",
        "GainParams",
        "GainStep",
        "select_gain",
        "ControlStep",
        "ProposedController",
        "ClassicController",
        "lyapunov_change",
    ):
        assert name in control.__all__
    gain_fields = list(inspect.signature(control.GainStep).parameters)
    assert gain_fields[:11] == [
        "x",
        "x_star",
        "x_max",
        "alpha",
        "omega1_norm",
        "landing",
        "pi",
        "saturated",
        "command",
        "v_cl",
        "dV_bound",
    ]
    assert list(inspect.signature(control.GainParams).parameters) == ["beta", "e_L", "e_H", "noise_level"]
    assert list(inspect.signature(control.ProposedController).parameters) == [
        "reference",
        "T",
        "limits",
        "params",
        "use_ekf",
    ]
    assert list(inspect.signature(control.ControlStep).parameters) == [
        "command",
        "gain",
        "v_f",
        "e",
        "s_ref",
        "delta_s_ref",
    ]
