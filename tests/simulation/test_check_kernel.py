"""The compiled check between samples (vscli/simulation/_check_kernel.py) against the NumPy path
(:func:`vscli.simulation.loop._period_rise`), and where the loop uses it."""

from __future__ import annotations

import numpy as np
import pytest

from vscli.config import load_config
from vscli.geometry import se3_exp
from vscli.simulation import SimulationConfig, simulate_loop
from vscli.simulation.loop import _blend_plan, _period_rise, load_rise_kernel
from vscli.simulation.plant import exp_twist_batch

kernel = load_rise_kernel()[0]
pytestmark = pytest.mark.skipif(kernel is None, reason="numba missing")

M, T = 34, 1 / 30  # the 1 kHz loop's times over a 30 fps period


def _period(rng: np.random.Generator, moving: bool, v_f: np.ndarray) -> dict[str, np.ndarray | None]:
    """A camera moving by a random twist over the period, the object (moving between knots or
    static), four target points and a reference, as the loop has them."""
    sub_t = np.linspace(0.0, T, M)
    start = se3_exp(rng.normal(0, 0.3, 6), 1.0)
    cam = start @ exp_twist_batch(rng.normal(0, 0.5, 6), sub_t)
    knots, seg, blend_w = _blend_plan(M)
    obj0 = se3_exp(np.r_[0.0, 0.0, 0.6, rng.normal(0, 0.2, 3)], 1.0)
    knot_poses = obj0 @ exp_twist_batch(rng.normal(0, 0.3, 6), sub_t[knots]) if moving else None
    pts = rng.uniform(-0.05, 0.05, (4, 3)) * [1, 1, 0]
    pts_world = pts @ obj0[:3, :3].T + obj0[:3, 3]
    rel0 = np.linalg.inv(cam[0]) @ obj0
    s_ref = pts @ rel0[:3, :3].T + rel0[:3, 3] + rng.normal(0, 0.002, (4, 3))
    return dict(
        poses=cam, knot_poses=knot_poses, seg=seg, blend_w=blend_w, pts=pts, pts_world=pts_world,
        s_ref=s_ref, v_f=v_f, sub_t=sub_t,
    )  # fmt: skip


def _compiled(case: dict[str, np.ndarray | None]) -> tuple[float, np.ndarray]:
    assert kernel is not None
    rel_last = np.full((4, 4), np.nan)
    knots = case["knot_poses"]
    rise = kernel(
        case["poses"],
        np.zeros((0, 4, 4)) if knots is None else knots,
        case["seg"],
        np.ascontiguousarray(np.asarray(case["blend_w"]).reshape(-1)),
        case["pts"],
        case["pts_world"],
        case["s_ref"],
        case["v_f"],
        case["sub_t"],
        rel_last,
    )
    return rise, rel_last


@pytest.mark.parametrize("moving", [True, False])
@pytest.mark.parametrize(
    "v_f",
    [np.zeros(6), np.array([0.02, -0.01, 0.03, 0.2, -0.1, 0.3]), np.array([0.02, -0.01, 0.03, 1e-6, 0, 0])],
    ids=["no feed-forward", "feed-forward", "feed-forward, tiny angle (series)"],
)
def test_the_compiled_check_is_the_numpy_check(moving: bool, v_f: np.ndarray) -> None:
    rng = np.random.default_rng(7)
    rises = []
    for _ in range(20):
        case = _period(rng, moving, v_f)
        expected, rel_expected = _period_rise(**case)  # type: ignore[arg-type]
        rise, rel_last = _compiled(case)
        assert rise == pytest.approx(expected, rel=1e-12, abs=1e-15)
        if moving:
            assert rel_expected is not None
            np.testing.assert_allclose(rel_last, rel_expected, rtol=0, atol=1e-12)
        else:
            assert rel_expected is None and np.isnan(rel_last).all()  # untouched
        rises.append(rise)
    # random motions make the error rise inside most periods: the figure compared is not a zero
    assert np.count_nonzero(np.array(rises) > 1e-4) > 10


def test_the_loop_runs_the_compiled_check_where_it_loads_numba_and_finds_the_same_rises() -> None:
    """paper_exp2's first 3 s on the iiwa 7 with its moving object: the compiled joint loop brings
    the compiled check, pinocchio's loop the NumPy one; the rises agree to round-off."""
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "vscli" / "configs" / "paper_exp2.yaml"
    sets = ["features.source=ideal", "duration_s=3"]
    compiled = simulate_loop(load_config(SimulationConfig, path, [*sets, "robot.compiled_joint_loop=true"]))
    numpy_ = simulate_loop(load_config(SimulationConfig, path, [*sets, "robot.compiled_joint_loop=false"]))
    assert compiled.extra["hidden_check"] == "compiled" and compiled.extra["joint_loop"] == "compiled"
    assert numpy_.extra["hidden_check"] == "numpy"
    a, b = compiled.table["hidden_rise"].to_numpy(), numpy_.table["hidden_rise"].to_numpy()
    assert len(a) == len(b) == 90 and np.count_nonzero(b > 0) > 10
    np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(
        compiled.table["vd_true_vx"].to_numpy(), numpy_.table["vd_true_vx"].to_numpy(), rtol=1e-6, atol=1e-12
    )


def test_a_check_kernel_that_fails_to_load_leaves_the_numpy_check(monkeypatch: pytest.MonkeyPatch) -> None:
    """A broken compile (here: the kernel raising) is caught at the set-up: the run takes the NumPy
    check and the summary says why."""
    from vscli.simulation import _check_kernel, summarise

    def broken(*args: object, **kwargs: object) -> None:
        raise RuntimeError("no locator available for file")

    monkeypatch.setattr(_check_kernel, "period_rise", broken)
    cfg = load_config(SimulationConfig, None, ["duration_s=0.2", "robot.compiled_joint_loop=true"])
    summary = summarise(cfg, simulate_loop(cfg))
    assert summary["status"] == "completed" and summary["joint_loop"] == "compiled"
    assert summary["hidden_check"] == "numpy"
    assert summary["hidden_check_note"] == "RuntimeError: no locator available for file"
    ideal = load_config(SimulationConfig, None, ["duration_s=0.2", "robot.kind=free_camera"])
    assert summarise(ideal, simulate_loop(ideal))["hidden_check"] == "numpy"  # numba not loaded


@pytest.mark.parametrize(
    "sets",
    [
        ["features.source=tracker", "duration_s=1", "robot.compiled_joint_loop=true"],
        ["duration_s=1", "robot.compiled_joint_loop=true", "controller.kind=classic", "object.motion=static"],
    ],
    ids=["tracker, moving object", "classic, static object"],
)
def test_the_loop_calls_the_layout_that_its_warm_up_loaded(sets: list[str]) -> None:
    """The loop's arguments have the warm-up's types and layouts: a run compiles no other
    specialisation (a first run after an install would otherwise compile one inside its loop,
    seconds of loop time)."""
    from pathlib import Path

    from vscli.simulation import _check_kernel

    path = Path(__file__).resolve().parents[2] / "vscli" / "configs" / "paper_exp2.yaml"
    load_rise_kernel()
    before = list(_check_kernel.period_rise.signatures)
    result = simulate_loop(load_config(SimulationConfig, path, sets))
    assert result.extra["hidden_check"] == "compiled" and result.status == "completed"
    assert list(_check_kernel.period_rise.signatures) == before and len(before) == 1
