"""The proposed controller (24) and the classic baseline, one sampling period at a time."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vscli.control.feedforward import _feedforward
from vscli.control.gain import (
    ErrorTerms,
    GainParams,
    GainStep,
    VelocityLimits,
    _error_terms_fast,
    _select_gain,
    _terms,
    cost_pi,
    dv_bound,
    saturate,
)
from vscli.model.sampled_data import check_points, check_twist
from vscli.reference import ReferenceTrajectory

__all__ = ["ClassicController", "ControlStep", "ProposedController", "lyapunov_change"]

FloatArray = NDArray[np.float64]


@dataclass(eq=False)  # arrays inside: compare fields explicitly
class ControlStep:
    """One control period: ``command`` (6,) camera twist (m/s, rad/s), the gain step, the
    feed-forward ``v_f`` (6,), the error ``e = s - s*`` (n, 3) m, the reference ``s_ref = s*_k``
    (n, 3) m and ``delta_s_ref = s*_{k+1} - s*_k`` (n, 3) m."""

    command: FloatArray
    gain: GainStep
    v_f: FloatArray
    e: FloatArray
    s_ref: FloatArray
    delta_s_ref: FloatArray


def load_kernels() -> tuple[tuple[Any, Any] | None, str | None]:
    """The proposed controller's compiled solvers (``error_terms``, ``feedforward`` of
    :mod:`vscli.control._control_kernel`), loaded and checked against the NumPy solvers
    (:func:`_kernels_disagreement`), and None; or None (the NumPy path runs) and why (numba
    missing, a compile that fails, kernels that disagree). Kernels that disagree are compiled
    afresh once and refused if they still do: numba checks a cached kernel against its own file
    only, not against the files whose functions it compiled in (``_solve_moments``, ``_log_fit``,
    ``_coefficients``; :func:`vscli.estimation.ekf.load_kernel` says more)."""
    try:
        from vscli._compile import agrees_or_recompiled
        from vscli.control._control_kernel import error_terms, feedforward

        worst = agrees_or_recompiled(  # error_terms first: feedforward calls it
            (error_terms, feedforward),
            lambda: _kernels_disagreement(error_terms, feedforward),
            _KERNELS_AGREE,
        )
        if worst is not None:
            return None, f"the compiled solvers disagree with the NumPy ones ({worst:.1e} relative)"
    except Exception as err:  # ImportError, numba's errors: keep the NumPy path
        return None, f"{type(err).__name__}: {err}".splitlines()[0]
    return (error_terms, feedforward), None


_KERNELS_AGREE = 1e-9  # relative; the two agree to ~1e-13 on the case below


def _kernels_disagreement(error_terms: Any, feedforward: Any) -> float:
    """The largest relative difference between the compiled and the NumPy ``L^† e`` (with ``‖e‖``,
    ``‖e_I‖``) and feed-forward on a fixed case: four features, an error, a rigid increment of
    0.02 rad and 4 mm per period (the closed form and its polishing step). NaN when not finite."""
    pts = np.array([[0.05, 0.04, 0.5], [-0.05, 0.04, 0.52], [-0.05, -0.04, 0.5], [0.05, -0.03, 0.47]])
    err = np.array([[1e-3, -2e-3, 5e-4], [2e-3, 1e-3, -1e-3], [-1e-3, 3e-3, 2e-3], [5e-4, -1e-3, 1e-3]])
    c, s = math.cos(0.02), math.sin(0.02)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    delta = (pts - np.array([0.004, -0.002, 0.001])) @ rot - pts  # s⁺ = Rᵀ (s - p)
    T = 1.0 / 30.0
    want = _error_terms_fast(err, pts, 0.0)
    _, lpinv_e, e_norm, e_i_norm = error_terms(err, pts)
    _, v_f = feedforward(pts, delta, T)
    pairs: list[tuple[Any, Any]] = [(want.lpinv_e, lpinv_e), (want.e_norm, e_norm), (want.e_I_norm, e_i_norm)]
    pairs.append((_feedforward(pts, delta, T), v_f))
    return max(float(np.max(np.abs(np.subtract(a, b))) / np.max(np.abs(a))) for a, b in pairs)


def lyapunov_change(e_k: ArrayLike, e_k1: ArrayLike) -> float:
    """ΔV_k = ‖e_{k+1}‖² - ‖e_k‖² (m²), with V(e) = eᵀe (proof of Proposition 1)."""
    a = np.asarray(e_k, dtype=float).reshape(-1)
    b = np.asarray(e_k1, dtype=float).reshape(-1)
    return float(b @ b - a @ a)


class ProposedController:
    """``v_c = -v̂_d + v_f + v_cl`` (24) with v_f from (26) and λ from the gain law (31).

    ``reference``: the time-varying reference (13); ``T`` s: sampling period; ``use_ekf``: add
    ``-v̂_d`` (the paper's second run) or not (its first run).
    """

    def __init__(
        self,
        reference: ReferenceTrajectory,
        T: float,
        limits: VelocityLimits,
        params: GainParams,
        use_ekf: bool = True,
    ) -> None:
        if not T > 0:
            raise ValueError(f"T: expected a period > 0 s, got {T}")
        self.reference = reference
        self.T = float(T)
        self.limits = limits
        self.params = params
        self.use_ekf = use_ekf
        #: the compiled solvers (``error_terms``, ``feedforward`` of
        #: :mod:`vscli.control._control_kernel`), set by :meth:`use_kernel`; None: NumPy
        self.kernels: tuple[Any, Any] | None = None

    def use_kernel(self) -> str | None:
        """Solve ``L^† e`` and the feed-forward's rigid fit through the compiled kernels from now
        on: None, or why they stay on NumPy (numba missing, a compile that fails). The commands
        are the NumPy path's to round-off."""
        self.kernels, note = load_kernels()
        return note

    # the kernels' arguments C-ordered, as in their warm-up (load_kernels): another layout would
    # make numba compile another specialisation inside the caller's loop
    def _error_terms(self, err: FloatArray, pts: FloatArray) -> ErrorTerms:
        if self.kernels is None:
            return _error_terms_fast(err, pts, self.params.noise_level)
        ok, lpinv_e, e_norm, e_I_norm = self.kernels[0](np.ascontiguousarray(err), np.ascontiguousarray(pts))
        if not ok:  # the NumPy path's lstsq
            return _error_terms_fast(err, pts, self.params.noise_level)
        return _terms(lpinv_e, e_norm, e_I_norm, pts.shape[0], self.params.noise_level)

    def _feedforward(self, pts: FloatArray, delta: FloatArray) -> FloatArray:
        if self.kernels is not None:
            ok, v_f = self.kernels[1](np.ascontiguousarray(pts), np.ascontiguousarray(delta), self.T)
            if ok:
                return np.asarray(v_f)
        return _feedforward(pts, delta, self.T)  # also where the kernel leaves the closed form

    def step(self, k: int, s: ArrayLike, vd_hat: ArrayLike) -> ControlStep:
        """Command for period k (t = kT) from the features ``s`` (n, 3) m and the estimate ``v̂_d`` (6,).

        The gain law takes ``L^† e`` from its closed form (:func:`vscli.control.gain._error_terms_fast`);
        inputs are validated here once. The feed-forward (26) is the closed-form rigid fit of
        :func:`vscli.control.feedforward.feedforward` (its iterative fallback starts cold from
        ``L^† Δs*/T``: the previous period's ``v_f`` was measured to be a worse start).
        """
        pts = check_points(s)
        if pts.shape != self.reference.s0.shape:
            raise ValueError(f"s: expected shape {self.reference.s0.shape}, got {pts.shape}")
        vd = check_twist(vd_hat, "vd_hat")
        s_ref = self.reference.at(k * self.T)
        delta = self.reference.at((k + 1) * self.T) - s_ref
        e = pts - s_ref
        # after t_f the reference is constant: v_f = 0 (what feedforward returns); the inputs are
        # validated above, so the solver is called without feedforward's checks
        v_f = self._feedforward(pts, delta) if delta.any() else np.zeros(6)
        v_open = v_f - vd if self.use_ekf else v_f
        terms = self._error_terms(e, pts)
        gain = _select_gain(terms, v_open, self.T, self.limits, self.params)
        return ControlStep(gain.command.copy(), gain, v_f, e, s_ref, delta)


class ClassicController:
    """Constant-gain 3D point servo ``v = -λ L^†(s) (s - s*)``, saturated like ViSP.

    ``s_target`` (n, 3) m; ``gain`` λ in 1/s; ``T`` s is only used to log ``x = λT`` and the
    stability quantities of the proposed law (with l = 1) for comparison. ``v̂_d`` is ignored.
    """

    def __init__(
        self, s_target: ArrayLike, gain: float, limits: VelocityLimits, T: float = 1.0 / 30.0
    ) -> None:
        if not gain > 0:
            raise ValueError(f"gain: expected λ > 0 (1/s), got {gain}")
        if not T > 0:
            raise ValueError(f"T: expected a period > 0 s, got {T}")
        self.s_target = check_points(s_target, "s_target").copy()
        self.gain = float(gain)
        self.limits = limits
        self.T = float(T)

    def step(self, k: int, s: ArrayLike, vd_hat: ArrayLike) -> ControlStep:
        """Command for period k from the features ``s`` (n, 3) m; ``vd_hat`` is not used."""
        pts = check_points(s)
        if pts.shape != self.s_target.shape:
            raise ValueError(f"s: expected shape {self.s_target.shape}, got {pts.shape}")
        check_twist(vd_hat, "vd_hat")
        e = pts - self.s_target
        terms = _error_terms_fast(e, pts, 0.0)
        v_cl = -self.gain * terms.lpinv_e
        command, scale = saturate(v_cl, self.limits)
        w1 = float(np.linalg.norm(terms.omega1))
        x = self.gain * self.T
        x_star = 1.0 / (1.0 + terms.alpha * w1)
        gain = GainStep(
            x=x,
            x_star=x_star,
            x_max=2.0 * x_star,
            alpha=terms.alpha,
            omega1_norm=w1,
            landing=1.0,
            pi=cost_pi(x, 1.0, terms.alpha, w1),
            saturated=scale < 1.0,
            command=command,
            v_cl=v_cl,
            dV_bound=dv_bound(x, terms.alpha, w1, terms.e_I_norm),
            e_norm=terms.e_norm,
            e_I_norm=terms.e_I_norm,
            limited=False,
            scale=scale,
        )
        zeros = np.zeros_like(pts)
        return ControlStep(command.copy(), gain, np.zeros(6), e, self.s_target.copy(), zeros)
