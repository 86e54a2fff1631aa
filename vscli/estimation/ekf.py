"""The EKF of the object's relative velocity on the sampled-data feature model, eqs. (19)-(22).

State ``x = [η; ζ; s]`` (6 + 3n,): the object's relative twist ``v_d = [η; ζ]`` (m/s, rad/s,
camera frame) and the n feature points ``s`` (metres, camera frame, row-major ``s.reshape(-1)``).
Per vision period ``T`` with the commanded camera twist ``v_c`` held over it (zero-order hold):

- (19) ``v_d,k+1 = v_d,k + ν_k``, ``ν ~ N(0, Γ)``;
- (20) ``s_k+1 = s_k + P(ω_c + ζ) L(s_k) (v_c + v_d) + σ_k``, ``σ ~ N(0, I_n ⊗ Σ)``;
- (21) ``y_k = s_k + χ_k``, ``χ ~ N(0, I_n ⊗ X)``.

The machinery is a small extended Kalman filter of our own (:class:`_KalmanBase`, the attributes
and equations of filterpy's ``ExtendedKalmanFilter`` that vscli uses; filterpy, which imports
``scipy.stats`` at start-up, is the tests' oracle only): ``predict_x`` is the nonlinear model (20),
which also sets ``F`` to the Jacobian (22) evaluated at the same (pre-prediction) state; the update
is called separately with the rows of the features measured in this frame (never a combined
predict-update, which would evaluate the Jacobian at the wrong state).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.lib.stride_tricks import as_strided
from numpy.typing import ArrayLike, NDArray

from vscli._lapack import dpotrf as _potrf  # scipy.linalg.lapack's, without scipy.linalg's import
from vscli._lapack import dpotrs as _potrs
from vscli._lapack import dtrtrs as _trtrs
from vscli.estimation.config import EstimateConfig
from vscli.model import p3

_add_reduce = np.add.reduce  # ndarray.sum without its Python-level wrapper

__all__ = [
    "EkfHistory",
    "EkfStep",
    "MotionModel",
    "ProcessModel",
    "VelocityEKF",
    "process_jacobian",
    "process_model",
]

FloatArray = NDArray[np.float64]
ProcessModel = Literal["exact", "euler"]
MotionModel = Literal["random_walk", "constant_acceleration"]

# Variance (m²) given to a feature never measured yet: its position is effectively unknown.
_UNKNOWN_FEATURE_VAR = 1.0
_DEFAULT_PERIOD_S = 1.0 / 30.0
# The update drops the Joseph form's correction term (zero but for rounding, see update_features)
# unless an innovation variance exceeds the smallest measurement variance this many times: then
# P - K H P loses about log10 of that ratio digits to cancellation, and the Joseph form keeps them.
_JOSEPH_ABOVE = 1e4


# what the compiled step reports (vscli.estimation._ekf_kernel.exact_step): predicted and
# updated; predicted, the state not finite; predicted, the update left to NumPy (the Joseph
# branch, or S not positive definite)
_KERNEL_UPDATED, _KERNEL_NOT_FINITE, _KERNEL_UPDATE_IN_NUMPY = 0, 1, 2


def load_kernel() -> tuple[Any, str | None]:
    """The compiled step (:func:`vscli.estimation._ekf_kernel.exact_step`), loaded and checked
    against the NumPy filter (:func:`_kernel_disagreement`), and None; or None (the NumPy path
    runs) and why (numba missing, a compile that fails, a kernel that disagrees).

    numba checks a cached kernel against its own file only, not against the files whose functions
    it compiled in (:func:`_exact_blocks` here, vscli/_compile.py): after an edit of this module
    alone (a ``git pull`` into an editable install) the cache would hold the old model. A kernel
    that disagrees is therefore compiled afresh once (``recompile``, which also rewrites the
    cache), and refused if it still disagrees."""
    try:
        from vscli._compile import agrees_or_recompiled
        from vscli.estimation._ekf_kernel import exact_step

        worst = agrees_or_recompiled((exact_step,), lambda: _kernel_disagreement(exact_step), _KERNEL_AGREES)
        if worst is not None:
            return None, f"the compiled step disagrees with the NumPy filter ({worst:.1e} relative)"
    except Exception as err:  # ImportError, numba's errors: keep the NumPy path
        return None, f"{type(err).__name__}: {err}".splitlines()[0]
    return exact_step, None


_KERNEL_AGREES = 1e-9  # relative; the two paths agree to ~1e-12 on the case below


def _kernel_disagreement(kernel: Any) -> float:
    """The largest difference (relative to the largest entry) between the state and covariance
    of the NumPy filter and of one stepping through ``kernel``, over a fixed case: three features,
    two frames after the first, one with ``|ω| T`` above 0.5 (the closed forms of (23)) and one
    below (the series). NaN when either is not finite."""
    s = np.array([[0.05, 0.04, 0.5], [-0.05, 0.04, 0.52], [-0.05, -0.04, 0.5]])
    numpy_filter, compiled = VelocityEKF(3), VelocityEKF(3)
    compiled.kernel = kernel
    worst = 0.0
    for vc in (
        np.zeros(6),
        np.array([0.1, 0.0, -0.05, 9.0, 12.0, -6.0]),
        np.array([0.02, -0.01, 0.03, 0.2, -0.1, 0.3]),
    ):
        numpy_filter.step(s, vc, _DEFAULT_PERIOD_S)
        compiled.step(s, vc, _DEFAULT_PERIOD_S)
        for want, got in ((numpy_filter.kf.x, compiled.kf.x), (numpy_filter.kf.P, compiled.kf.P)):
            worst = max(worst, float(np.max(np.abs(want - got)) / np.max(np.abs(want))))
    return worst


def _split_state(x: ArrayLike) -> tuple[FloatArray, FloatArray]:
    arr = np.asarray(x, dtype=float)
    if arr.ndim != 1 or arr.size < 9 or (arr.size - 6) % 3:
        raise ValueError(f"x: expected shape (6 + 3n,) with n >= 1, got {arr.shape}")
    return arr[:6], arr[6:].reshape(-1, 3)


def _batch_skew(s: FloatArray) -> FloatArray:
    """S(s_i) for each row of s (n, 3) -> (n, 3, 3)."""
    out = np.zeros((s.shape[0], 9))
    out[:, _SKEW_AT] = s[:, _SKEW_FROM] * _SKEW_SIGN
    return out.reshape(-1, 3, 3)


# S(s) flattened row-major: entries 1, 2, 3, 5, 6, 7 are -z, y, z, -x, -y, x
_SKEW_AT = np.array([1, 2, 3, 5, 6, 7])
_SKEW_FROM = np.array([2, 1, 2, 0, 1, 0])
_SKEW_SIGN = np.array([-1.0, 1.0, 1.0, -1.0, -1.0, 1.0])


def _skew3(a: FloatArray) -> FloatArray:
    x, y, z = a.tolist()
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


_EYE3 = np.eye(3)


class _Jacobian:
    """A (6+3n)² Jacobian buffer with writable views of the blocks of (22) that change per step.

    Everything else (identity rows for v_d, zeros between features) is written once; each step
    overwrites only the blocks, so no (6+3n)² array is allocated per step.
    """

    def __init__(self, n: int) -> None:
        dim = 6 + 3 * n
        self.F = np.eye(dim)
        item = self.F.itemsize
        # ∂f_i/∂η (n, 3, 3), ∂f_i/∂ζ (n, 3, 3) and the diagonal blocks ∂f_i/∂s_i (n, 3, 3)
        self.d_eta = as_strided(self.F[6:, 0:3], (n, 3, 3), (3 * dim * item, dim * item, item))
        self.d_zeta = as_strided(self.F[6:, 3:6], (n, 3, 3), (3 * dim * item, dim * item, item))
        self.d_s = as_strided(self.F[6:, 6:], (n, 3, 3), (3 * (dim + 1) * item, dim * item, item))


# Taylor coefficients in x² of sinc(x), f(x) = (1 - cos x)/x², g(x) = (x - sin x)/x³, f'(x)/x and
# g'(x)/x (the functions of the closed form (23) and of its derivative), used below x = 0.5 where
# the closed forms lose accuracy; 9 terms truncate at x^18 (< 1e-20 there).
_SERIES_BELOW = 0.5
_SERIES = np.array(
    [
        [(-1) ** k / math.factorial(2 * k + 1) for k in range(9)],
        [(-1) ** k / math.factorial(2 * k + 2) for k in range(9)],
        [(-1) ** k / math.factorial(2 * k + 3) for k in range(9)],
        [(-1) ** (k + 1) * 2 * (k + 1) / math.factorial(2 * k + 4) for k in range(9)],
        [(-1) ** (k + 1) * 2 * (k + 1) / math.factorial(2 * k + 5) for k in range(9)],
    ]
)


# The rows of _SERIES as Python floats, for the unrolled Horner evaluation in _zoh_scalars.
_SERIES_ROWS = tuple(tuple(row) for row in _SERIES.tolist())


def _horner9(c: tuple[float, ...], x2: float) -> float:
    c0, c1, c2, c3, c4, c5, c6, c7, c8 = c
    return c0 + x2 * (c1 + x2 * (c2 + x2 * (c3 + x2 * (c4 + x2 * (c5 + x2 * (c6 + x2 * (c7 + x2 * c8)))))))


def _zoh_scalars(x2: float) -> tuple[float, float, float, float, float]:
    """sinc(x), f(x), g(x), f'(x)/x, g'(x)/x of (23) at ``x² = |ω|² T²``, as Python floats (the
    series of _SERIES below x = 0.5, the closed forms above)."""
    if x2 < _SERIES_BELOW**2:
        r0, r1, r2, r3, r4 = _SERIES_ROWS
        return _horner9(r0, x2), _horner9(r1, x2), _horner9(r2, x2), _horner9(r3, x2), _horner9(r4, x2)
    x = math.sqrt(x2)
    sx, cx = math.sin(x), math.cos(x)
    return (
        sx / x,
        (1.0 - cx) / x2,
        (x - sx) / (x2 * x),
        (x * sx - 2.0 * (1.0 - cx)) / (x2 * x2),
        (1.0 - cx) / (x2 * x2) - 3.0 * (x - sx) / (x2 * x2 * x),
    )


def _propagate_exact(
    x: FloatArray, v_c: FloatArray, T: float, jac: _Jacobian
) -> tuple[FloatArray, FloatArray]:
    """f(x) of (19)-(20) with the exact model and its Jacobian (22) written into ``jac.F``.

    The model (20) and Jacobian (22) in closed forms that need few array operations (the filter
    calls this once per vision period):
    (20) is ``s_i+ = E s_i - P t`` with ``E = e^{-S(ω)T} = I - P S(ω)`` and ``t`` the linear part
    of ``v_c + v_d`` (``L(s) v = -(S(ω) s + t)``); its derivative in ω is
    ``∂(E s_i)/∂ω = E S(s_i) Pᵀ = S(E s_i) E Pᵀ`` (``T J_r(-ωT) = Pᵀ``, ``J_r`` the right Jacobian
    of SO(3)) minus ``D = ∂(P t)/∂ω`` from (23): ``a S(t) + b ((ω·t) I + ω tᵀ - 2 t ωᵀ) +
    (T⁵ g'/x S(ω)² t - T⁴ f'/x S(ω) t) ωᵀ``. The 3x3 blocks are Python floats (P, E and E Pᵀ are
    polynomials ``μ0 I + μ1 S + μ2 S²`` in ``S = S(ω)``, ``S³ = -|ω|² S``); the n features take
    two products. Tests hold the Jacobian equal to central differences, to the model's
    ``step_jacobian_twist`` and to the ``∂P/∂ω`` route (``dp3_domega``) of docs/estimation.md.
    """
    vx, vy, vz, wx, wy, wz = (v_c + x[:6]).tolist()
    s = x[6:].reshape(-1, 3)
    blocks = np.array(_exact_blocks(vx, vy, vz, wx, wy, wz, T))
    n = s.shape[0]
    x_next = x.copy()  # v_d,k+1 = v_d,k (19); the features are overwritten below
    es = s @ blocks[:9].reshape(3, 3)  # (E s_i)ᵀ
    np.subtract(es, blocks[18:21], out=x_next[6:].reshape(n, 3))
    jac.d_eta[...] = blocks[9:18].reshape(3, 3)
    jac.d_s[...] = blocks[:9].reshape(3, 3).T
    # ∂f_i/∂ζ = S(E s_i) E Pᵀ - D, [i, a, j]
    np.subtract(
        (es @ blocks[30:].reshape(3, 9)).reshape(n, 3, 3), blocks[21:30].reshape(3, 3), out=jac.d_zeta
    )
    return x_next, jac.F


def _exact_blocks(
    vx: float, vy: float, vz: float, wx: float, wy: float, wz: float, T: float
) -> tuple[float, ...]:
    """The 3x3 blocks of :func:`_propagate_exact` at the twist ``v_c + v_d`` (6 Python floats)
    over ``T``, flat (39,): ``Eᵀ`` (9, row-major), ``-P`` (9), ``P t`` (3), ``D`` (9) and ``G M``
    (3x9). Plain float arithmetic, which :mod:`vscli.estimation._ekf_kernel` compiles as it is
    (the same source)."""
    n2 = wx * wx + wy * wy + wz * wz
    sinc, f, g, df, dg = _zoh_scalars(n2 * T * T)
    T2 = T * T
    a, b, c = T2 * f, T2 * T * g, T * sinc
    c1, c2 = -(T2 * T2) * df, T2 * T2 * T * dg
    xy, xz, yz = wx * wy, wx * wz, wy * wz
    q0, q1, q2 = wx * wx - n2, wy * wy - n2, wz * wz - n2  # diagonal of S² = ωωᵀ - |ω|² I
    # P = T I - a S + b S² (23) and E = I - c S + a S², c = T sinc(|ω| T)
    p00, p11, p22 = T + b * q0, T + b * q1, T + b * q2
    p01, p10 = a * wz + b * xy, -a * wz + b * xy
    p02, p20 = -a * wy + b * xz, a * wy + b * xz
    p12, p21 = a * wx + b * yz, -a * wx + b * yz
    e00, e11, e22 = 1.0 + a * q0, 1.0 + a * q1, 1.0 + a * q2
    e01, e10 = c * wz + a * xy, -c * wz + a * xy
    e02, e20 = -c * wy + a * xz, c * wy + a * xz
    e12, e21 = c * wx + a * yz, -c * wx + a * yz
    # M = E Pᵀ = T I + μ1 S + μ2 S²  ((1, -c, a) times (T, a, b) in the basis I, S, S²)
    mu1 = a - c * T - n2 * (a * a - c * b)
    mu2 = b - c * a + a * T - n2 * a * b
    m00, m11, m22 = T + mu2 * q0, T + mu2 * q1, T + mu2 * q2
    m01, m10 = -mu1 * wz + mu2 * xy, mu1 * wz + mu2 * xy
    m02, m20 = mu1 * wy + mu2 * xz, -mu1 * wy + mu2 * xz
    m12, m21 = -mu1 * wx + mu2 * yz, mu1 * wx + mu2 * yz
    # D = ∂(P t)/∂ω
    wt = wx * vx + wy * vy + wz * vz
    r0 = c1 * (wy * vz - wz * vy) + c2 * (wx * wt - n2 * vx)
    r1 = c1 * (wz * vx - wx * vz) + c2 * (wy * wt - n2 * vy)
    r2 = c1 * (wx * vy - wy * vx) + c2 * (wz * wt - n2 * vz)
    bwt = b * wt
    return (
            # Eᵀ (rows: s @ Eᵀ = (E s_i)ᵀ)
            e00, e10, e20, e01, e11, e21, e02, e12, e22,
            # -P = ∂f_i/∂η
            -p00, -p01, -p02, -p10, -p11, -p12, -p20, -p21, -p22,
            # P t
            p00 * vx + p01 * vy + p02 * vz,
            p10 * vx + p11 * vy + p12 * vz,
            p20 * vx + p21 * vy + p22 * vz,
            # D[a, j]
            bwt - b * vx * wx + r0 * wx,
            -a * vz + b * (wx * vy - 2.0 * vx * wy) + r0 * wy,
            a * vy + b * (wx * vz - 2.0 * vx * wz) + r0 * wz,
            a * vz + b * (wy * vx - 2.0 * vy * wx) + r1 * wx,
            bwt - b * vy * wy + r1 * wy,
            -a * vx + b * (wy * vz - 2.0 * vy * wz) + r1 * wz,
            -a * vy + b * (wz * vx - 2.0 * vz * wx) + r2 * wx,
            a * vx + b * (wz * vy - 2.0 * vz * wy) + r2 * wy,
            bwt - b * vz * wz + r2 * wz,
            # G M (3, 9), [k, (a, j)] = (S(e_k) M)[a, j], so that S(u) M = Σ_k u_k (G M)[k]
            0.0, 0.0, 0.0, -m20, -m21, -m22, m10, m11, m12,
            m20, m21, m22, 0.0, 0.0, 0.0, -m00, -m01, -m02,
            -m10, -m11, -m12, m00, m01, m02, 0.0, 0.0, 0.0,
    )  # fmt: skip


def _propagate(
    x: FloatArray, v_c: FloatArray, T: float, model: ProcessModel, jac: _Jacobian | None
) -> tuple[FloatArray, FloatArray | None]:
    """f(x) of (19)-(20) and, when ``jac`` is given, its Jacobian (22) at x written into ``jac.F``."""
    if model == "exact" and jac is not None:
        return _propagate_exact(x, v_c, T, jac)
    vd = x[:6]
    s = x[6:].reshape(-1, 3)
    tw = v_c + vd
    w = tw[3:]
    # L(s) (v_c + v_d) = s × ω - v per point (n, 3); s_i × ω = S(ω)ᵀ s_i, i.e. rows s @ S(ω)
    sw = _skew3(w)
    lv = s @ sw - tw[:3]
    x_next = np.empty_like(x)
    x_next[:6] = vd
    if model == "euler":
        x_next[6:] = (s + T * lv).ravel()
        if jac is None:
            return x_next, None
        d_eta = -T * _EYE3
        d_s = _EYE3 - T * _skew3(w)
        d_zeta = T * _batch_skew(s)  # L(s)[0; e_j] = S(s_i) e_j
    else:  # the exact model without a Jacobian (the Jacobian's case is _propagate_exact)
        x_next[6:] = (s + lv @ p3(w, T).T).ravel()
        return x_next, None

    jac.d_eta[:] = d_eta
    jac.d_zeta[:] = d_zeta
    jac.d_s[:] = d_s
    return x_next, jac.F


def _propagate_ca(
    x: FloatArray, v_c: FloatArray, T: float, model: ProcessModel, jac: _Jacobian | None
) -> tuple[FloatArray, FloatArray | None]:
    """The constant-acceleration motion model: state ``[v_d; a_d; s]`` (12 + 3n,),
    ``v_d,k+1 = v_d,k + T a_d,k``, ``a_d,k+1 = a_d,k`` (plus noise), and the features moved by
    (20) under ``v_c + v_d,k`` as in the random-walk model. Jacobian: ``[[I, T I, 0], [0, I, 0],
    [∂f/∂v_d, 0, ∂f/∂s]]`` with the blocks of (22)."""
    sub = np.concatenate([x[:6], x[12:]])
    sub_next, F_rw = _propagate(sub, v_c, T, model, jac)
    x_next = np.concatenate([sub_next[:6] + T * x[6:12], x[6:12], sub_next[6:]])
    if F_rw is None:
        return x_next, None
    dim = x.size
    F = np.eye(dim)
    F[0:6, 6:12] = T * np.eye(6)
    F[12:, 0:6] = F_rw[6:, 0:6]
    F[12:, 12:] = F_rw[6:, 6:]
    return x_next, F


def _motion_offset(motion: MotionModel) -> int:
    return 12 if motion == "constant_acceleration" else 6


def _check_state(x: ArrayLike, motion: MotionModel) -> FloatArray:
    arr = np.asarray(x, dtype=float)
    o = _motion_offset(motion)
    if arr.ndim != 1 or arr.size < o + 3 or (arr.size - o) % 3:
        raise ValueError(f"x: expected shape ({o} + 3n,) with n >= 1, got {arr.shape}")
    return arr


def process_model(
    x: ArrayLike, v_c: ArrayLike, T: float, model: ProcessModel = "exact", motion: MotionModel = "random_walk"
) -> FloatArray:
    """The process model (19)-(20) without noise: ``x`` (6+3n,) -> ``x_{k+1}`` (6+3n,).

    ``v_c`` (6,) is the commanded camera twist held over the period ``T`` (s); the features move
    under ``v_c + v_d`` and ``P`` is evaluated at ``ω_c + ζ``. ``model="euler"`` uses ``T I``
    instead of ``P(ω)`` (forward Euler). ``motion="constant_acceleration"``: state
    ``[v_d; a_d; s]`` (12+3n,), see :func:`_propagate_ca`.
    """
    arr = _check_state(x, motion)
    if motion == "constant_acceleration":
        return _propagate_ca(arr, _twist(v_c), float(T), model, None)[0]
    _split_state(arr)
    x_next, _ = _propagate(arr, _twist(v_c), float(T), model, None)
    return x_next


def process_jacobian(
    x: ArrayLike, v_c: ArrayLike, T: float, model: ProcessModel = "exact", motion: MotionModel = "random_walk"
) -> FloatArray:
    """Jacobian (22) of :func:`process_model` at ``x``, shape (d, d), d = 6+3n (12+3n with
    ``motion="constant_acceleration"``)."""
    arr = _check_state(x, motion)
    n = (arr.size - _motion_offset(motion)) // 3
    if motion == "constant_acceleration":
        F = _propagate_ca(arr, _twist(v_c), float(T), model, _Jacobian(n))[1]
    else:
        F = _propagate(arr, _twist(v_c), float(T), model, _Jacobian(n))[1]
    assert F is not None
    return F


def _twist(v: ArrayLike) -> FloatArray:
    arr = np.asarray(v, dtype=float)
    if arr.shape != (6,):
        raise ValueError(f"v_c: expected shape (6,), got {arr.shape}")
    return arr


@dataclass(frozen=True)
class EkfStep:
    """The filter's output for one frame.

    ``vd_hat`` (6,) the estimated relative twist ``[η; ζ]`` (m/s, rad/s, camera frame);
    ``vd_var`` (6,) and ``vd_cov`` (6, 6) its covariance diagonal and block; ``s_hat`` (n, 3) the
    filtered features (m, camera frame); ``innovation_norm`` |y - ŝ⁻| (m) over the measured
    coordinates and ``nis`` its normalised square (chi-square with ``3 n_measured`` dof), both
    NaN when the frame was predicted only; ``reset`` when the filter was (re)started at this
    frame, with the ``reason``.
    """

    vd_hat: FloatArray
    vd_var: FloatArray
    vd_cov: FloatArray
    s_hat: FloatArray
    innovation_norm: float
    nis: float
    n_measured: int
    reset: bool
    reason: str


class EkfHistory:
    """What the Rauch-Tung-Striebel smoother needs, one row per :meth:`VelocityEKF.step`.

    ``F[k]`` (6+3n, 6+3n) is the Jacobian (22) of the prediction into row k (evaluated at the
    posterior of row k-1), ``FP[k]`` the product ``F[k] P_post[k-1]`` the prediction computed
    (the smoother's gain needs it), ``x_prior[k]``, ``P_prior[k]`` the predicted state and covariance,
    ``x_post[k]``, ``P_post[k]`` those after the update (equal to the prior on a predicted-only
    row), ``Q6[k]`` the velocity block of the process noise of that prediction. ``start[k]``:
    the filter (re)started at row k (no prediction into it; ``F`` is the identity and the prior
    the posterior); ``active[k]``: the filter had started by row k (False while waiting for a
    first measurement). Stored in arrays grown by doubling, read as views.
    """

    def __init__(self, dim: int) -> None:
        self.dim = dim
        self.rows = 0
        self._F = np.empty((0, dim, dim))
        self._FP = np.empty((0, dim, dim))
        self._x_prior = np.empty((0, dim))
        self._P_prior = np.empty((0, dim, dim))
        self._x_post = np.empty((0, dim))
        self._P_post = np.empty((0, dim, dim))
        self._Q6 = np.empty((0, 6, 6))
        self._start = np.empty(0, bool)
        self._active = np.empty(0, bool)

    def _grow(self) -> None:
        cap = max(64, 2 * len(self._start))
        for name in ("_F", "_FP", "_x_prior", "_P_prior", "_x_post", "_P_post", "_Q6", "_start", "_active"):
            old = getattr(self, name)
            new = np.empty((cap, *old.shape[1:]), dtype=old.dtype)  # rows >= self.rows unread
            new[: self.rows] = old[: self.rows]
            setattr(self, name, new)

    def record(self, kf: _SampledDataEKF, active: bool, start: bool) -> None:
        """Append the filter's state after one step (prior, posterior, Jacobian)."""
        if self.rows == len(self._start):
            self._grow()
        k = self.rows
        self._active[k], self._start[k] = active, start
        self._x_post[k] = kf.x
        self._P_post[k] = kf.P
        if start or not active:
            self._F[k] = np.eye(self.dim)
            self._FP[k] = kf.P
            self._x_prior[k] = kf.x
            self._P_prior[k] = kf.P
            self._Q6[k] = np.nan
        else:
            self._F[k] = kf.F
            self._FP[k] = kf.FP
            self._x_prior[k] = kf.x_prior
            self._P_prior[k] = kf.P_prior
            self._Q6[k] = kf.Q[:6, :6]
        self.rows = k + 1

    @property
    def F(self) -> FloatArray:
        return self._F[: self.rows]

    @property
    def FP(self) -> FloatArray:
        return self._FP[: self.rows]

    @property
    def x_prior(self) -> FloatArray:
        return self._x_prior[: self.rows]

    @property
    def P_prior(self) -> FloatArray:
        return self._P_prior[: self.rows]

    @property
    def x_post(self) -> FloatArray:
        return self._x_post[: self.rows]

    @property
    def P_post(self) -> FloatArray:
        return self._P_post[: self.rows]

    @property
    def Q6(self) -> FloatArray:
        """The velocity block of the process noise of the prediction into each row (Γ over that
        period, times the step's ``gamma_scale``); NaN on rows without a prediction."""
        return self._Q6[: self.rows]

    @property
    def start(self) -> NDArray[np.bool_]:
        return self._start[: self.rows]

    @property
    def active(self) -> NDArray[np.bool_]:
        return self._active[: self.rows]


class _KalmanBase:
    """The state of an extended Kalman filter and its dense Joseph-form update.

    The attributes (names, shapes, defaults) and the update's arithmetic of filterpy's
    ``ExtendedKalmanFilter`` (same operations in the same order) that vscli uses: ``x`` (dim_x,),
    ``P``, ``F``, ``Q`` (dim_x, dim_x), and after an update ``y``, ``z``, ``S``, ``SI``, ``K``;
    ``x_prior``, ``P_prior`` (after a prediction), ``x_post``, ``P_post`` (after an update).
    """

    def __init__(self, dim_x: int, dim_z: int) -> None:
        self.dim_x = dim_x
        self.dim_z = dim_z
        self.x: FloatArray = np.zeros(dim_x)
        self.P: FloatArray = np.eye(dim_x)
        self.F: FloatArray | None = np.eye(dim_x)  # None: a model without a Jacobian
        self.Q: FloatArray = np.eye(dim_x)
        self.y: FloatArray = np.zeros(dim_z)
        self.z: FloatArray = np.full(dim_z, np.nan)
        self.S: FloatArray = np.zeros((dim_z, dim_z))
        self.SI = np.zeros((dim_z, dim_z))
        self.K = np.zeros((dim_x, dim_z))
        self.x_prior = self.x.copy()
        self.P_prior = self.P.copy()
        self.x_post = self.x.copy()
        self.P_post = self.P.copy()

    def update_dense(
        self,
        z: FloatArray,
        H: NDArray[np.floating[Any]],
        hx: FloatArray,
        R: NDArray[np.floating[Any]],
    ) -> None:
        """The EKF update for a measurement ``z`` with Jacobian ``H``, prediction ``hx = h(x)``
        and noise ``R`` (eq. (21): ``h(x) = H x``), dense: ``S = H P Hᵀ + R``, ``K = P Hᵀ S⁻¹``
        (S inverted), ``x += K (z - hx)`` and the Joseph form
        ``P = (I - KH) P (I - KH)ᵀ + K R Kᵀ``; filterpy's ``update``, operation for operation.
        Sets ``S``, ``SI``, ``K``, ``y``, ``z``, ``x``, ``P``, ``x_post``, ``P_post``."""
        import scipy.linalg  # only here, off the filter's usual path (~0.2-0.3 s to import)

        PHT = np.dot(self.P, H.T)
        self.S = np.dot(H, PHT) + R
        self.SI = SI = scipy.linalg.inv(self.S)
        self.K = K = PHT.dot(SI)
        self.y = z - hx
        self.x = self.x + np.dot(K, self.y)
        I_KH = np.eye(self.dim_x) - np.dot(K, H)
        self.P = np.dot(I_KH, self.P).dot(I_KH.T) + np.dot(K, R).dot(K.T)
        self.z = np.array(z, dtype=float)
        self.x_post = self.x.copy()
        self.P_post = self.P.copy()


class _SampledDataEKF(_KalmanBase):
    """The EKF whose prediction is the nonlinear model (20) with its Jacobian (22).

    :meth:`update_features` is the update (:meth:`_KalmanBase.update_dense`, filterpy's) for the
    measurement (21), written for its structure: the same equations (Joseph form), the same
    attributes set, fewer copies.
    """

    def __init__(
        self, dim_x: int, dim_z: int, model: ProcessModel, motion: MotionModel = "random_walk"
    ) -> None:
        self._si: FloatArray | None = None  # S⁻¹ (filterpy's SI), None: not computed yet
        self._k: FloatArray | None = None  # the gain (filterpy's K), None: not computed yet
        self._hp = np.zeros((dim_z, dim_x))  # H P of the last update, for K
        self._nis = math.nan  # uᵀu of the last update, NaN: compute from the factor
        super().__init__(dim_x, dim_z)
        self._chol = np.eye(dim_z)
        self.model: ProcessModel = model
        self.motion: MotionModel = motion
        self._jacobian = _Jacobian(dim_z // 3)
        self.FP = np.eye(dim_x)  # F P of the last prediction (before adding Q and Fᵀ)
        self._r_seen: object = None
        self._r_min_value = 0.0

    def _r_min(self, R: NDArray[np.floating[Any]]) -> float:
        """The smallest measurement variance of ``R``, cached for the last ``R`` object seen."""
        if R is not self._r_seen:
            self._r_seen, self._r_min_value = R, float(np.diagonal(R).min())
        return self._r_min_value

    @property
    def SI(self) -> FloatArray:
        """S⁻¹, from the Cholesky factor of the last :meth:`update_features` when first asked for."""
        if self._si is None:
            self._si = _potrs(self._chol, np.eye(self._chol.shape[0]), lower=0)[0]
        return self._si

    @SI.setter
    def SI(self, value: FloatArray) -> None:
        self._si = value

    @property
    def K(self) -> FloatArray:
        """The Kalman gain ``P Hᵀ S⁻¹`` of the last :meth:`update_features`, solved when first asked for."""
        if self._k is None:
            self._k = _potrs(self._chol, self._hp, lower=0)[0].T
        return self._k

    @K.setter
    def K(self, value: FloatArray) -> None:
        self._k = value

    def nis(self) -> float:
        """``yᵀ S⁻¹ y`` of the last update (the squared Mahalanobis distance of the innovation)."""
        if not math.isnan(self._nis):
            return self._nis
        y = self.y
        if self._si is None:
            return float(y @ _potrs(self._chol, y, lower=0)[0])
        return float(y @ self._si @ y)

    def predict_x(self, u: Any = 0) -> None:
        # u = (v_c, T). F is the Jacobian at the state *before* this prediction, as it must be.
        v_c, T = u
        if self.motion == "constant_acceleration":
            self.x, self.F = _propagate_ca(self.x, v_c, T, self.model, self._jacobian)
        else:
            self.x, self.F = _propagate(self.x, v_c, T, self.model, self._jacobian)

    def predict(self, u: Any = 0) -> None:
        """filterpy's ``ExtendedKalmanFilter.predict``: ``x, F`` from :meth:`predict_x`,
        ``P = F P Fᵀ + Q``, ``x_prior``, ``P_prior`` copies; the same products, fewer temporaries."""
        self.predict_x(u)
        F = self.F
        assert F is not None  # set by predict_x
        self.FP = FP = np.matmul(F, self.P)  # F P of the posterior, kept for the smoother
        P = np.matmul(FP, F.T)
        P += self.Q
        self.P = P
        self.x_prior = self.x.copy()
        self.P_prior = P.copy()

    def update_features(
        self, z: FloatArray, rows: NDArray[np.intp] | slice, R: NDArray[np.floating[Any]]
    ) -> None:
        """filterpy's EKF update for ``h(x) = x[rows]`` (``H = [0 | I]`` restricted to the measured
        coordinates ``rows`` of the state), ``z`` (m,), ``R`` (m, m).

        The same equations as :meth:`_KalmanBase.update_dense` (filterpy's ``update``) with ``H``
        a row selection, so ``H P`` and ``P Hᵀ`` are slices of ``P`` and ``S = P[r, r] + R``. With
        the Cholesky factor ``S = Uᵀ U`` (LAPACK potrf), ``W = U⁻ᵀ H P`` and ``u = U⁻ᵀ y`` (two triangular
        solves): ``x += K y = Wᵀ u``, ``P -= K H P = Wᵀ W`` and the NIS is ``uᵀ u``. filterpy's
        Joseph form ``(I - KH) P (I - KH)ᵀ + K R Kᵀ`` differs from this by a term that vanishes
        but for rounding; it is used when an innovation variance exceeds ``_JOSEPH_ABOVE`` times
        the smallest measurement variance (a feature whose prior is far wider than its noise, as
        after a loss), where ``P - KHP`` cancels. Sets ``S``, ``SI``, ``K``, ``y``, ``z``, ``x``,
        ``P``, ``x_post``, ``P_post`` (``SI`` and ``K`` on demand), as filterpy does. Falls back to
        the dense update (:meth:`_KalmanBase.update_dense`, filterpy's) when S is not positive
        definite.
        """
        P = self.P
        hp = P[rows]  # H P (m, dim)
        S = hp[:, rows] + R
        chol, info = _potrf(S, lower=0, clean=0)
        if info != 0:
            self.update_dense(z, np.eye(self.dim_x)[rows], self.x[rows], R)
            self._nis = math.nan
            return
        y = z - self.x[rows]
        self._chol, self._si, self._hp, self._k = chol, None, hp, None  # SI, K on demand
        if max(S.diagonal().tolist()) > _JOSEPH_ABOVE * self._r_min(R):
            kt, _ = _potrs(chol, hp, lower=0)  # Kᵀ = S⁻¹ H P (S and P symmetric)
            K = self._k = kt.T
            self.x = self.x + K @ y
            a = P - K @ hp  # (I - KH) P
            self.P = a - (a[:, rows] - K @ R) @ kt  # = A - A[:, r] Kᵀ + K R Kᵀ
            self._nis = math.nan  # computed by nis() from the factor
        else:
            w, _ = _trtrs(chol, hp, lower=0, trans=1)
            u, _ = _trtrs(chol, y, lower=0, trans=1)
            wt = w.T
            self.x = self.x + wt @ u
            self.P = P - wt @ w
            self._nis = float(u @ u)
        self.S, self.y = S, y
        self.z = np.array(z, dtype=float)
        self.x_post = self.x.copy()
        self.P_post = self.P.copy()


class VelocityEKF:
    """Sampled-data EKF of the object's relative velocity v_d (eqs. (19)-(22)).

    Call :meth:`step` once per vision frame with the measured features, the camera twist held
    over the period that ended with this frame and that period's length. The first call (or
    :meth:`initialise`) starts the filter from the measurement.
    """

    def __init__(
        self,
        n_features: int,
        config: EstimateConfig | None = None,
        *,
        reference_period_s: float | None = None,
        record: bool = False,
    ) -> None:
        if n_features < 1:
            raise ValueError(f"n_features: expected >= 1, got {n_features}")
        self.config = config if config is not None else EstimateConfig()
        self.n = n_features
        self.motion: MotionModel = self.config.motion_model
        self._o = o = _motion_offset(self.motion)  # first feature coordinate in the state
        self.dim = o + 3 * n_features
        self.model: ProcessModel = self.config.model
        self._gamma = self.config.gamma_matrix()
        self._sigma = self.config.sigma_block()
        self._chi = self.config.chi_block()
        self._p0_v = self.config.initial_velocity_cov()
        self._vd0 = np.asarray(self.config.initial_velocity, dtype=float)
        self._t_ref = self.config.reference_period_s or reference_period_s
        eye_n = np.eye(n_features)
        self._q_ref = np.zeros((self.dim, self.dim))
        self._q_ref[:6, :6] = self._gamma
        self._q_ref[o:, o:] = np.kron(eye_n, self._sigma)
        self._jerk = np.diag(
            [self.config.jerk_density[0]] * 3 + [self.config.jerk_density[1]] * 3
        )  # constant acceleration: spectral density of the acceleration's white-noise rate
        self._r_full = np.kron(eye_n, self._chi)
        self._rows_full = slice(o, self.dim)
        self._outliers = 0
        self._q_period = math.nan
        self._q_scale = 1.0
        self._none_valid = np.zeros(n_features, bool)
        self._all_valid = np.ones(n_features, bool)
        self._last_seen = np.full((n_features, 3), np.nan)
        self.kf = _SampledDataEKF(self.dim, 3 * n_features, self.model, self.motion)
        self.initialised = False
        #: per-step priors, posteriors and Jacobians for the smoother (``record=True``), else None
        self.history: EkfHistory | None = EkfHistory(self.dim) if record else None
        #: the compiled step (:func:`vscli.estimation._ekf_kernel.exact_step`), set by :meth:`use_kernel`
        self.kernel: Any = None

    def use_kernel(self) -> str | None:
        """Run the usual step (the exact model, random-walk motion, every feature measured)
        through the compiled kernel from now on: None, or why it stays on NumPy (numba missing,
        another model). The results are the NumPy path's to round-off."""
        if self.model != "exact" or self._o != 6:
            return f"the kernel runs the exact model with random-walk motion, not {self.model}/{self.motion}"
        self.kernel, note = load_kernel()
        return note

    # -- state access ------------------------------------------------------------------------
    @property
    def x(self) -> FloatArray:
        """The state ``[η; ζ; s]`` (6 + 3n,), a copy."""
        return np.array(self.kf.x, dtype=float)

    @property
    def P(self) -> FloatArray:
        """The state covariance (6 + 3n, 6 + 3n), a copy."""
        return np.array(self.kf.P, dtype=float)

    # -- start -------------------------------------------------------------------------------
    def initialise(self, s0: ArrayLike, vd0: ArrayLike | None = None) -> None:
        """Start from features ``s0`` (n, 3) in m (NaN rows: unknown yet) and ``vd0`` (6,)
        (default: the config's ``initial_velocity``), with the config's initial covariance."""
        s = np.asarray(s0, dtype=float)
        if s.shape != (self.n, 3):
            raise ValueError(f"s0: expected shape ({self.n}, 3), got {s.shape}")
        vd = self._vd0 if vd0 is None else _twist(vd0)
        valid = np.all(np.isfinite(s), axis=1)
        s = s.copy()
        if not valid.all():
            fallback = self._last_seen.copy()
            unknown = ~valid & ~np.all(np.isfinite(fallback), axis=1)
            if valid.any():
                fallback[unknown] = s[valid].mean(axis=0)
            else:
                fallback[unknown] = (0.0, 0.0, 1.0)
            s[~valid] = fallback[~valid]
        o = self._o
        accel = np.zeros(o - 6)  # constant acceleration: a_d starts at 0
        x = np.concatenate([vd, accel, s.ravel()])
        P = np.zeros((self.dim, self.dim))
        P[:6, :6] = self._p0_v
        if o == 12:
            lin, ang = self.config.initial_acceleration_std
            P[6:12, 6:12] = np.diag([lin**2] * 3 + [ang**2] * 3)
        P[o:, o:] = np.kron(np.eye(self.n), self._chi)
        idx = o + np.flatnonzero((~valid).repeat(3))
        P[idx, :] = 0.0
        P[:, idx] = 0.0
        P[idx, idx] = _UNKNOWN_FEATURE_VAR
        self.kf.x = x
        self.kf.P = P
        self.kf.x_post = x.copy()
        self.kf.P_post = P.copy()
        self._last_seen[valid] = s[valid]
        self._outliers = 0
        self.initialised = True

    def restart(self, y: ArrayLike, reason: str = "restarted by the caller") -> EkfStep:
        """Start again from the measured features ``y`` (n, 3) as a divergence restart does,
        without a prediction (recorded as a start row); the Student-t smoother's weighted passes
        restart where the causal filter did, so that their segments are the causal filter's."""
        meas, valid, n_meas = self._measured(y)
        if meas is None:
            raise ValueError("y: expected the measured features (n, 3), got None")
        out = self._restart(meas, valid, n_meas, reason)
        if self.history is not None:
            self.history.record(self.kf, True, True)
        return out

    # -- one frame ---------------------------------------------------------------------------
    def step(self, y: ArrayLike | None, v_c: ArrayLike, T: float, gamma_scale: float = 1.0) -> EkfStep:
        """Process one frame: predict over ``T`` (s) with ``v_c`` (6,), then update with ``y``.

        ``y`` (n, 3) are the measured features in m (camera frame); rows with a NaN or a
        non-positive depth are not measured; ``None`` is a lost frame (predict only). ``v_c`` is
        the camera twist held over the period that ended with this frame (zeros: open loop).
        ``gamma_scale`` multiplies Γ over this period only (the Student-t smoother's weights
        ``1 / λ_k``, :mod:`vscli.estimation.smoother`); 1 is the paper's filter.
        """
        out = self._step(y, v_c, T, gamma_scale)
        if self.history is not None:
            self.history.record(self.kf, self.initialised, out.reset)
        return out

    def _measured(self, y: ArrayLike | None) -> tuple[FloatArray | None, NDArray[np.bool_], int]:
        """The measurement as an array (None: a lost frame), which features it measures (finite
        with a positive depth) and how many."""
        if y is None:
            return None, self._none_valid, 0
        meas = np.asarray(y, dtype=float)
        if meas.shape != (self.n, 3):
            raise ValueError(f"y: expected shape ({self.n}, 3), got {meas.shape}")
        flat = meas.ravel().tolist()  # n x 3 floats: Python's sum and min beat two reductions
        if math.isfinite(sum(flat)) and min(flat[2::3]) > 0.0:
            return meas, self._all_valid, self.n  # the usual frame: every feature measured
        valid = np.isfinite(meas).all(axis=1) & (meas[:, 2] > 0.0)
        return meas, valid, int(valid.sum())

    def _step(self, y: ArrayLike | None, v_c: ArrayLike, T: float, gamma_scale: float) -> EkfStep:
        meas, valid, n_meas = self._measured(y)
        if not self.initialised:
            if meas is None or n_meas < self.config.min_features:
                return self._output(math.nan, math.nan, 0, False, "waiting for a first measurement")
            start = np.where(valid[:, None], meas, np.nan)
            self.initialise(start)
            return self._output(math.nan, math.nan, n_meas, True, "initialised")

        vc = _twist(v_c)
        T = float(T)
        if not (T > 0.0 and math.isfinite(T)):
            raise ValueError(f"T: expected a finite period > 0 s, got {T}")
        if self._t_ref is None:
            self._t_ref = T
        if self._q_period != T or self._q_scale != gamma_scale:
            self.kf.Q = self._process_noise(T, gamma_scale)
            self._q_period, self._q_scale = T, gamma_scale
        updated = False
        if self.kernel is not None and meas is not None and n_meas == self.n >= self.config.min_features:
            code = self._kernel_step(meas, vc, T)
            if code == _KERNEL_NOT_FINITE:
                return self._restart(meas, valid, n_meas, "non-finite state after the prediction")
            updated = code == _KERNEL_UPDATED
        else:
            self.kf.predict(u=(vc, T))
            if not self._finite():
                return self._restart(meas, valid, n_meas, "non-finite state after the prediction")

        if n_meas < self.config.min_features:
            self.kf.x_post = self.kf.x.copy()
            self.kf.P_post = self.kf.P.copy()
            why = "lost frame" if meas is None else f"{n_meas} valid features < min_features"
            return self._output(math.nan, math.nan, 0, False, f"predicted only: {why}")

        assert meas is not None
        if not updated:
            if n_meas == self.n:
                self.kf.update_features(meas.ravel(), self._rows_full, self._r_full)
            else:
                rows = self._o + np.flatnonzero(valid.repeat(3))
                self.kf.update_features(meas[valid].ravel(), rows, np.kron(np.eye(n_meas), self._chi))
            # keep P symmetric over long runs (the update is symmetric only up to rounding)
            P = self.kf.P
            P_sym = P + P.T
            P_sym *= 0.5
            self.kf.P = P_sym
            self.kf.P_post = P_sym.copy()
        innov = self.kf.y  # float64 (3 n_meas,), set by update_features
        nis = self.kf.nis()
        innovation_norm = math.sqrt(float(innov @ innov))
        if n_meas == self.n:
            self._last_seen[:] = meas
        else:
            self._last_seen[valid] = meas[valid]
        if not self._finite() or not math.isfinite(nis):
            return self._restart(meas, valid, n_meas, "non-finite state after the update")

        if nis > self.config.reset.nis_per_dof * 3 * n_meas:
            self._outliers += 1
        else:
            self._outliers = 0
        consecutive = self.config.reset.consecutive
        if consecutive and self._outliers >= consecutive:
            reason = (
                f"NIS above {self.config.reset.nis_per_dof:g} x its degrees of freedom "
                f"for {self._outliers} consecutive frames"
            )
            return self._restart(meas, valid, n_meas, reason, innovation_norm, nis)
        return self._output(innovation_norm, nis, n_meas, False, "")

    # -- helpers -----------------------------------------------------------------------------
    def _kernel_step(self, meas: FloatArray, vc: FloatArray, T: float) -> int:
        """The prediction and, unless the kernel leaves it to NumPy, the update and symmetrised
        ``P`` of :meth:`_step` by the compiled kernel, every attribute that :meth:`_SampledDataEKF.predict`
        and :meth:`~_SampledDataEKF.update_features` set set alike. Returns the kernel's code."""
        kf = self.kf
        # C-ordered, as in the kernel's warm-up (load_kernel): a strided twist would make numba
        # compile another specialisation inside the caller's loop
        z = np.ascontiguousarray(meas).reshape(-1)
        R = self._r_full
        code, nis, xp, Pp, FP, xu, Pu, S, y, U = self.kernel(
            kf.x, kf.P, np.ascontiguousarray(vc), T, kf.Q, z, R, _JOSEPH_ABOVE, kf._jacobian.F
        )
        kf.F, kf.FP = kf._jacobian.F, FP
        if code != _KERNEL_UPDATED:  # the prediction, as predict() leaves it (xu, Pu: its copies)
            kf.x, kf.P, kf.x_prior, kf.P_prior = xp, Pp, xu, Pu
            return int(code)
        kf.x_prior, kf.P_prior = xp, Pp  # the prediction, no longer the state
        kf.x, kf.P = xu, Pu
        kf._chol, kf._si, kf._hp, kf._k, kf._nis = U, None, Pp[self._o :], None, nis
        kf.S, kf.y = S, y
        kf.z = z.copy()
        kf.x_post, kf.P_post = xu.copy(), Pu.copy()
        return int(code)

    def _process_noise(self, T: float, gamma_scale: float = 1.0) -> FloatArray:
        """Q over a period T: Γ and Σ scaled by T / reference period (Γ also by ``gamma_scale``);
        with constant acceleration also the white-jerk blocks ``q [[T³/3, T²/2], [T²/2, T]]`` on
        (v_d, a_d)."""
        assert self._t_ref is not None
        Q = self._q_ref * (T / self._t_ref)
        if gamma_scale != 1.0:
            Q[:6, :6] *= gamma_scale
        if self._o == 12:
            q = self._jerk
            Q[:6, :6] += q * T**3 / 3.0
            Q[:6, 6:12] = q * T**2 / 2.0
            Q[6:12, :6] = q * T**2 / 2.0
            Q[6:12, 6:12] = q * T
        return Q

    def _finite(self) -> bool:
        # a sum is NaN or infinite as soon as one entry is (or when the filter blew up anyway)
        return math.isfinite(sum(self.kf.x.tolist())) and math.isfinite(float(_add_reduce(self.kf.P, None)))

    def _restart(
        self,
        meas: FloatArray | None,
        valid: NDArray[np.bool_],
        n_meas: int,
        reason: str,
        innovation_norm: float = math.nan,
        nis: float = math.nan,
    ) -> EkfStep:
        start = np.full((self.n, 3), np.nan)
        if meas is not None:
            start[valid] = meas[valid]
        self.initialise(start)
        return self._output(innovation_norm, nis, n_meas, True, reason)

    def _output(self, innovation_norm: float, nis: float, n_meas: int, reset: bool, reason: str) -> EkfStep:
        if self.initialised:
            x = self.kf.x.copy()  # float64 (6 + 3n,), set by this class
            cov = self.kf.P[:6, :6].copy()
            vd, s = x[:6], x[self._o :].reshape(self.n, 3)
            vd_var = cov.diagonal().copy()
        else:
            vd = np.full(6, np.nan)
            cov = np.full((6, 6), np.nan)
            s = np.full((self.n, 3), np.nan)
            vd_var = np.full(6, np.nan)
        return EkfStep(
            vd_hat=vd,
            vd_var=vd_var,
            vd_cov=cov,
            s_hat=s,
            innovation_norm=innovation_norm,
            nis=nis,
            n_measured=n_meas,
            reset=reset,
            reason=reason,
        )
