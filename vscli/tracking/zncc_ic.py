"""Inverse-compositional homography alignment of a masked template, ZNCC residual (eq. 18).

The warp is ViSP's 8-parameter homography ``W(p) = [[1+p0, p3, p6], [p1, 1+p4, p7], [p2, p5, 1]]``
(``u`` = column), applied in template coordinates centred on the template and scaled to about
unit size, so that the 8x8 normal equations stay well conditioned.

Inverse compositional (Baker & Matthews 2004): the linearisation is taken on the *template* side,
``T̃(W(x; Δp)) ≈ T̃(x) + J̃(x) Δp``, so the Jacobian is evaluated once at the reference (per pyramid
level) and the current estimate is updated by ``W ← W ∘ W(Δp)⁻¹``.

ZNCC residual: both the template and the warped image are normalised to zero mean and unit
variance over the pixels in use, ``r = Ĩ(W(x; p)) − T̃(x)``, and ``‖r‖² = 2N(1 − ZNCC)``, so
minimising it maximises ZNCC (18). The Jacobian of the *normalised* template is the raw one with
the mean and the template direction projected out (the derivative of the normalisation)::

    J̃ = (G − 1 μ_Gᵀ − T̃ cᵀ) / σ_T,   μ_G = ⟨G⟩_w,   c = ⟨T̃ G⟩_w,
    J̃ᵀ W J̃ = (Gᵀ W G − S μ_G μ_Gᵀ − S c cᵀ) / σ_T²,   S = Σ w,

with ``G = ∇T ∂W/∂p`` at ``p = 0``. Since ``J̃ ⊥ T̃``, the step that maximises the linearised
ZNCC ``(T̃ + J̃Δp)·Ĩ / ‖T̃ + J̃Δp‖`` is ``Δp = (J̃ᵀWJ̃)⁻¹ J̃ᵀWr / ρ``: the Gauss-Newton step of the
normalised residual, enlarged by ``1/ρ`` far from the optimum (the "enhanced" step of ECC).
With weights (robust IRLS, pixels out of view) the means, variances and the Hessian are recomputed
from ``G`` in closed form (O(8² N) with precomputed per-pixel products ``G Gᵀ``, no pixel loops).
Robust (Tukey or Huber) weights are switched on only when the plain ZNCC of a frame is poor
(occlusion): on clean frames they would down-weight the informative edge pixels.
The SSD variant (``residual="ssd"``) uses the raw intensities and ``J = G``.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import Any, Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from vscli.errors import TargetError

__all__ = [
    "AlignResult",
    "TemplateAligner",
    "homography_from_params",
    "polygon_mask",
    "single_thread_blas",
    "start_level",
    "to_gray_float",
]

FloatArray = NDArray[np.float64]
Residual = Literal["zncc", "ssd"]
Robust = Literal["off", "huber", "tukey"]

_MIN_PIXELS = 32
_TRIU = np.triu_indices(8)
_DIAG = np.diag_indices(8)
_COARSE_PIXELS = 1500
_CELL_PIXELS = 2048  # pixels sampled for the per-quadrant ZNCC of the final fit
_CELLS_BELOW_ZNCC = 0.95  # ... computed only for fits ending below this ZNCC
_COARSE_TOLERANCE = 0.1  # level px: a coarse level only brings the next one into its basin
_MIN_RHO = 0.1
# coarse levels: IRLS weights (Huber) only from a really poor start, where they widen the basin;
# from a fair start they would only slow convergence
_COARSE_ROBUST_BELOW = 0.7  # caps the ZNCC step enlargement 1/ρ at 10
_BLAS: Any = None
_ALL_VALID = np.ones(1, bool)  # stands for 'every pixel in view' (only read when nv == n)
_BLAS_STATE = threading.local()  # per-thread nesting depth of single_thread_blas


class _SingleThreadBlas:
    """Holds BLAS to one thread while entered; re-entrant (only the outermost entry of a thread
    touches the libraries) and cheap: one ctypes call per BLAS library instead of threadpoolctl's
    full library scan per ``limit``."""

    def __enter__(self) -> _SingleThreadBlas:
        depth = getattr(_BLAS_STATE, "depth", 0)
        _BLAS_STATE.depth = depth + 1
        self._restore: list[tuple[Any, int]] = []
        if depth:
            return self
        for lib in blas_libraries():
            threads = int(lib.get_num_threads())
            if threads != 1:
                lib.set_num_threads(1)
                self._restore.append((lib, threads))
        return self

    def __exit__(self, *exc: object) -> None:
        _BLAS_STATE.depth -= 1
        for lib, threads in self._restore:
            lib.set_num_threads(threads)


def blas_libraries() -> Any:
    """The thread controls of the BLAS libraries loaded (threadpoolctl's scan, ~15 ms, made once
    per process: a tracker makes it at its construction rather than on its first frame)."""
    global _BLAS
    if _BLAS is None:
        from threadpoolctl import ThreadpoolController

        _BLAS = ThreadpoolController().select(user_api="blas").lib_controllers
    return _BLAS


def single_thread_blas() -> Any:
    """A context limiting BLAS to one thread: the products here are tall and thin (n x 8), and
    OpenBLAS threads on a shared machine make them 10-30x slower."""
    return _SingleThreadBlas()


def _sym(upper: NDArray[np.floating]) -> FloatArray:
    """The symmetric 8x8 matrix from its 36 upper-triangle entries (row-major)."""
    out = np.zeros((8, 8))
    out[_TRIU] = upper
    return out + np.triu(out, 1).T


def _quadrants(right: NDArray[np.bool_], below: NDArray[np.bool_]) -> NDArray[np.float32]:
    """(4, n) one-hot rows of the template quadrant of each pixel (left/right x above/below)."""
    label = right.astype(np.intp) + 2 * below.astype(np.intp)
    return np.ascontiguousarray((label[None, :] == np.arange(4)[:, None]).astype(np.float32))


def homography_from_params(p: FloatArray) -> FloatArray:
    """ViSP's homography warp ``[[1+p0, p3, p6], [p1, 1+p4, p7], [p2, p5, 1]]`` from p (8,)."""
    return np.array([[1.0 + p[0], p[3], p[6]], [p[1], 1.0 + p[4], p[7]], [p[2], p[5], 1.0]], dtype=np.float64)


def _inv_warp(p: FloatArray) -> FloatArray:
    """Inverse of :func:`homography_from_params` (p), by the adjugate, without temporaries."""
    p0, p1, p2, p3, p4, p5, p6, p7 = p.tolist()
    return _inv3_entries(1.0 + p0, p3, p6, p1, 1.0 + p4, p7, p2, p5, 1.0)


def _inv3_entries(
    a: float, b: float, c: float, d: float, e: float, f: float, g: float, h: float, i: float
) -> FloatArray:
    co0, co3, co6 = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * co0 + b * co3 + c * co6
    r = 1.0 / det
    return np.array(
        [
            [co0 * r, (c * h - b * i) * r, (b * f - c * e) * r],
            [co3 * r, (a * i - c * g) * r, (c * d - a * f) * r],
            [co6 * r, (b * g - a * h) * r, (a * e - b * d) * r],
        ]
    )


def _similarity_start(poly: FloatArray, H: FloatArray) -> FloatArray:
    """The similarity transform (3, 3) closest to ``H`` in least squares on the polygon's vertices:
    the start of the last retry, without the shape distortion of a poor initial estimate."""
    pts = np.c_[poly, np.ones(len(poly))] @ H.T
    dst = pts[:, :2] / pts[:, 2:]
    x, y = poly[:, 0], poly[:, 1]
    one, zero = np.ones(len(poly)), np.zeros(len(poly))
    M = np.r_[np.c_[x, -y, one, zero], np.c_[y, x, zero, one]]
    a_, b_, tx, ty = np.linalg.lstsq(M, np.r_[dst[:, 0], dst[:, 1]], rcond=None)[0]
    return np.array([[a_, -b_, tx], [b_, a_, ty], [0.0, 0.0, 1.0]])


def start_level(moved_px: float, n_levels: int) -> int | None:
    """Coarsest pyramid level worth starting from when the prediction moved the template corners
    by ``moved_px`` since the last frame (None: all levels, e.g. for a non-finite motion).

    The motion bounds how far off a constant-velocity prediction can be; level l (pixels 2^l
    larger) is needed once ``moved_px > 2^l``, so slow motion is refined at full resolution only
    (the 1/ρ-enlarged ZNCC step converges from a few pixels).
    """
    if not np.isfinite(moved_px):
        return None
    level = 0
    while level < n_levels - 1 and moved_px > 2.0 ** (level + 1):
        level += 1
    return level


def to_gray_float(image: NDArray[np.generic]) -> NDArray[np.float32]:
    """Grey levels (H, W) float32 in [0, 255] of an RGB (H, W, 3) or grey (H, W) image."""
    if image.ndim == 3:
        image = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)
    return np.asarray(image, dtype=np.float32)


def polygon_mask(
    polygon_px: FloatArray, shape: tuple[int, int], origin: tuple[float, float] = (0, 0)
) -> NDArray[np.bool_]:
    """Boolean mask (rows, cols) of the pixel centres inside ``polygon_px`` (M, 2) ``[u, v]``,
    for a grid whose pixel (0, 0) is at ``origin`` (u, v). Sub-pixel vertices (4 fractional bits)."""
    mask = np.zeros(shape, np.uint8)
    pts = np.round((np.asarray(polygon_px, float) - np.asarray(origin, float)) * 16.0).astype(np.int32)
    cv2.fillPoly(mask, [pts.reshape(-1, 1, 2)], 1, lineType=cv2.LINE_8, shift=4)
    return mask.astype(bool)


def _gray_u8(image: NDArray[Any]) -> NDArray[Any]:
    """Grey levels of an RGB (H, W, 3) or grey (H, W) region (uint8 stays uint8, for pyrDown)."""
    if image.ndim == 3:
        return cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)
    return image if image.dtype == np.uint8 else image.astype(np.float32)


def _blur(image: NDArray[np.float32], sigma: float) -> NDArray[np.float32]:
    if sigma <= 0:
        return image
    k = 2 * int(np.ceil(2.0 * sigma)) + 1  # same kernel on template and frame: truncation is harmless
    return np.asarray(cv2.GaussianBlur(image, (k, k), sigma, borderType=cv2.BORDER_REPLICATE), np.float32)


def _pyramid(image: NDArray[Any], levels: int, sigma: float) -> list[NDArray[np.float32]]:
    """Grey pyramid of an RGB or grey uint8 image: level 0 blurred by ``sigma``, level l the l-th
    cv2.pyrDown of the grey image (its own 5x5 Gaussian; computed in uint8, which is fast and
    precise enough for the coarse levels). Level-l pixel (i, j) is level-0 pixel (2^l i, 2^l j)
    (cv2.pyrDown centres its kernel). Template and frame go through this same recipe."""
    gray = np.asarray(image)
    if gray.ndim == 3:
        gray = cv2.cvtColor(np.ascontiguousarray(gray), cv2.COLOR_RGB2GRAY)
    out = [_blur(gray.astype(np.float32), sigma)]
    level = gray if gray.dtype == np.uint8 else gray.astype(np.float32)
    for _ in range(levels - 1):
        level = cv2.pyrDown(level)
        out.append(np.asarray(level, np.float32))
    return out


@dataclass(frozen=True)
class AlignResult:
    """Outcome of one alignment. ``H`` (3, 3) maps target-image pixels to frame pixels (h22 = 1);
    ``zncc`` is the final ZNCC over the template pixels in view; ``visible_fraction`` the fraction
    of template pixels inside the frame; ``iterations`` the total over pyramid levels;
    ``converged``: the full-resolution level stopped on its tolerance (not on its iteration cap
    nor on the damping limit); ``cells_zncc``: the ZNCC of each textured quadrant of the template
    (split at its centre) at the final fit, for the consistency check of the tracker (empty when
    the fit ends at ZNCC >= 0.95, where it is not needed)."""

    H: FloatArray
    zncc: float
    iterations: int
    visible_fraction: float
    converged: bool
    cells_zncc: tuple[float, ...] = ()


@dataclass
class _Level:
    scale: float  # 2**l: level-l pixel x is level-0 pixel scale * x
    norm: FloatArray  # (3, 3) level-l template pixels -> normalised template coordinates
    norm_inv: FloatArray  # (3, 3) its inverse
    grid: FloatArray  # (3, 3) grid index (col, row, 1) -> level-l template pixels
    grid_size: tuple[int, int]  # (cols, rows) of the sampling grid
    index: NDArray[np.intp]  # (n,) flat indices of the grid cells inside the template polygon
    T: NDArray[np.float32]  # (n,) template grey levels
    GT: NDArray[np.float32]  # (8, n) dT/dp at p = 0, transposed (contiguous rows: fast products)
    PT: NDArray[np.float32]  # (36, n) per-pixel upper triangle of G Gᵀ: Gᵀ W G = PT @ w
    corners_n: FloatArray  # (M, 3) template polygon vertices, normalised homogeneous
    GtG: FloatArray  # (8, 8) Gᵀ G, for the unweighted fully visible case
    sum_g: FloatArray  # (8,) column sums of G
    ones: NDArray[np.float32]  # (n,) unit weights
    # fast path (every pixel in view, plain weights): the normalised template is fixed
    GT64: FloatArray  # (10, n) G transposed, then T̃ and ones, float64 (one product per step)
    tn: FloatArray  # (n,) normalised template T̃ over all pixels
    b_t: FloatArray  # (8,) Gᵀ T̃
    sd_t: float  # σ_T over all pixels
    H_zncc: FloatArray  # (8, 8) J̃ᵀ J̃ over all pixels
    # per-call constants: normalised template coordinates <-> full-resolution target px
    from_target: FloatArray = field(default_factory=lambda: np.eye(3))  # (3, 3) diag(s, s, 1) norm⁻¹
    to_target: FloatArray = field(default_factory=lambda: np.eye(3))  # (3, 3) norm diag(1/s, 1/s, 1)
    # inverses of the damped fixed Hessian H_zncc, by damping (fast path: no 8x8 solve per step)
    damped_inv: dict[float, FloatArray] = field(default_factory=dict)
    # the template on its sampling grid (rows, cols) and its mask (None: every cell), for the search
    T_grid: NDArray[np.float32] = field(default_factory=lambda: np.zeros((1, 1), np.float32))
    mask_grid: NDArray[np.uint8] | None = None
    # quadrant check on a regular sub-sample of at most _CELL_PIXELS pixels: their indices (m,)
    # and (4, m) one-hot quadrant rows
    cell_index: NDArray[np.intp] = field(default_factory=lambda: np.zeros(0, np.intp))
    cell_onehot: NDArray[np.float32] = field(default_factory=lambda: np.zeros((4, 0), np.float32))
    cell_t: NDArray[np.float32] = field(default_factory=lambda: np.zeros(0, np.float32))  # (m,) template
    cell_stats: list[list[float]] = field(default_factory=list)  # per quadrant: count, Σ T, Σ T²

    @property
    def n(self) -> int:
        return len(self.index)


class TemplateAligner:
    """A masked template prepared for inverse-compositional alignment (ZNCC or SSD residual).

    ``target_gray``: (H, W) grey target image; ``polygon_px``: (M, 2) template polygon ``[u, v]``
    in target pixels. The template pyramid, Jacobians and normalisation are precomputed once.
    """

    def __init__(
        self,
        target_gray: NDArray[np.generic],
        polygon_px: FloatArray,
        *,
        residual: Residual = "zncc",
        levels: int = 3,
        sampling: int = 2,
        blur_sigma_px: float = 1.0,
        min_level_size_px: int = 24,
        damping: float = 1e-3,
        tolerance_px: float = 0.02,
        max_iterations: int = 30,
        robust: Robust = "tukey",
        robust_below_zncc: float = 0.9,
        search_below_zncc: float = 0.0,
        search_radius_px: float = 32.0,
    ) -> None:
        self.search_below_zncc = float(search_below_zncc)
        self.search_radius_px = float(search_radius_px)
        self.residual: Residual = residual
        self.blur_sigma_px = float(blur_sigma_px)
        self.damping = float(damping)
        self.tolerance_px = float(tolerance_px)
        self.max_iterations = int(max_iterations)
        self.robust: Robust = robust
        self.robust_below_zncc = float(robust_below_zncc)
        self._robust_now: bool | None = None
        self._robust_kind: Robust = robust
        poly = np.asarray(polygon_px, dtype=np.float64).reshape(-1, 2)
        self.polygon_px = poly
        self._poly_h = np.c_[poly, np.ones(len(poly))]
        gray = np.asarray(target_gray)
        lo, hi = poly.min(axis=0), poly.max(axis=0)
        side = float(min(hi - lo))
        n_levels = 1
        while n_levels < levels and side / 2**n_levels >= min_level_size_px:
            n_levels += 1
        pyr = _pyramid(gray, n_levels, self.blur_sigma_px)
        self.levels: list[_Level] = []
        centre = 0.5 * (lo + hi)
        half = 0.5 * float(max(hi - lo))
        for lvl, img in enumerate(pyr):
            scale = float(2**lvl)
            # coarse levels keep the stride while they have pixels to spare (>= _COARSE_PIXELS)
            area = abs(float(cv2.contourArea((poly / scale).astype(np.float32))))
            stride = max(1, min(sampling, int(np.sqrt(area / _COARSE_PIXELS)))) if lvl else sampling
            self.levels.append(
                self._prepare_level(img, poly / scale, scale, stride, centre / scale, half / scale)
            )
        if len(self.levels[0].index) < _MIN_PIXELS:
            raise TargetError(
                f"template: expected a polygon covering at least {_MIN_PIXELS} sampled pixels, "
                f"got {len(self.levels[0].index)}"
            )

    @staticmethod
    def _prepare_level(
        img: NDArray[np.float32], poly: FloatArray, scale: float, stride: int, centre: FloatArray, half: float
    ) -> _Level:
        h, w = img.shape
        lo = np.maximum(np.floor(poly.min(axis=0)), 0.0)
        hi = np.minimum(np.ceil(poly.max(axis=0)), [w - 1, h - 1])
        cols = int((hi[0] - lo[0]) // stride) + 1
        rows = int((hi[1] - lo[1]) // stride) + 1
        grid = np.array([[stride, 0.0, lo[0]], [0.0, stride, lo[1]], [0.0, 0.0, 1.0]])
        full = polygon_mask(poly, (int(hi[1] - lo[1]) + 1, int(hi[0] - lo[0]) + 1), (lo[0], lo[1]))
        mask = full[::stride, ::stride][:rows, :cols]
        index = np.flatnonzero(mask)
        x0, y0 = int(lo[0]), int(lo[1])
        patch = img[y0 : y0 + rows * stride : stride, x0 : x0 + cols * stride : stride]
        gx_img = cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=1, scale=0.5, borderType=cv2.BORDER_REPLICATE)
        gy_img = cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=1, scale=0.5, borderType=cv2.BORDER_REPLICATE)
        sl = (slice(y0, y0 + rows * stride, stride), slice(x0, x0 + cols * stride, stride))
        T = patch.ravel()[index].astype(np.float64)
        gx = gx_img[sl].ravel()[index].astype(np.float64)
        gy = gy_img[sl].ravel()[index].astype(np.float64)
        # normalised template coordinates x_n = (x - centre) / half
        norm = np.array([[1 / half, 0.0, -centre[0] / half], [0.0, 1 / half, -centre[1] / half], [0, 0, 1.0]])
        jj, ii = np.divmod(index, cols)
        pts = np.stack([ii * stride + lo[0], jj * stride + lo[1]], axis=1)
        u = (pts[:, 0] - centre[0]) / half
        v = (pts[:, 1] - centre[1]) / half
        gxn, gyn = gx * half, gy * half  # gradient with respect to normalised coordinates
        G = np.stack(
            [
                gxn * u,
                gyn * u,
                -(gxn * u + gyn * v) * u,
                gxn * v,
                gyn * v,
                -(gxn * u + gyn * v) * v,
                gxn,
                gyn,
            ],
            axis=1,
        )
        corners = np.c_[poly, np.ones(len(poly))] @ norm.T
        PT = np.ascontiguousarray((G[:, _TRIU[0]] * G[:, _TRIU[1]]).T.astype(np.float32))
        n = len(T)
        sub = np.arange(0, n, max(1, n // _CELL_PIXELS))
        onehot = _quadrants(u[sub] > float(np.mean(corners[:, 0])), v[sub] > float(np.mean(corners[:, 1])))
        T_flat = np.zeros(rows * cols, np.float32)
        T_flat[index] = T
        T_grid = T_flat.reshape(rows, cols)
        sd_t = float(np.std(T)) + 1e-9
        tn = (T - T.mean()) / sd_t
        mu_g = G.mean(axis=0)
        c = G.T @ tn / n
        H_zncc = (G.T @ G - n * np.outer(mu_g, mu_g) - n * np.outer(c, c)) / sd_t**2
        return _Level(
            scale,
            norm,
            np.linalg.inv(norm),
            grid,
            (cols, rows),
            index,
            T.astype(np.float32),
            np.ascontiguousarray(G.T.astype(np.float32)),
            PT,
            corners,
            G.T @ G,
            G.sum(axis=0),
            np.ones(len(T), np.float32),
            np.ascontiguousarray(np.vstack([G.T, tn, np.ones(n)])),
            tn,
            G.T @ tn,
            sd_t,
            H_zncc,
            np.diag([scale, scale, 1.0]) @ np.linalg.inv(norm),
            norm @ np.diag([1 / scale, 1 / scale, 1.0]),
            {},
            T_grid,
            None if mask.all() else mask.astype(np.uint8),
            sub,
            onehot,
            T[sub].astype(np.float32),
            (onehot @ np.stack((np.ones(len(sub)), T[sub], T[sub] ** 2), axis=1)).T.tolist(),
        )

    # ------------------------------------------------------------------------------------------
    def align(
        self, frame_gray: NDArray[np.generic], H_init: FloatArray, *, start_level: int | None = None
    ) -> AlignResult:
        """Refine ``H_init`` (3, 3), target px -> frame px, on ``frame_gray`` (H, W) grey (uint8 or
        float), coarse to fine from ``start_level`` (default: the coarsest), always finishing at
        full resolution."""
        with single_thread_blas():
            res = self._align(frame_gray, H_init, start_level)
            coarsest = len(self.levels) - 1
            if (
                self.search_below_zncc > 0.0
                and coarsest > 0
                and (start_level is None or start_level >= coarsest)
                and not res.zncc >= self.search_below_zncc
                and bool(np.all(np.isfinite(H_init)))
            ):
                # a poor fit from the whole pyramid: retry after an exhaustive translation search
                # at the coarsest level, from the start and then from the similarity closest to it
                # (without the start's shape distortion), keeping the best fit
                level = self.levels[coarsest]
                radius = int(np.ceil(self.search_radius_px / (level.scale * level.grid[0, 0])))
                for start in (H_init, _similarity_start(self.polygon_px, H_init)):
                    again = self._align(frame_gray, start, None, radius)
                    if again.zncc > res.zncc:
                        res = again
                    if res.zncc >= self.search_below_zncc:
                        break
            return res

    @property
    def n_levels(self) -> int:
        """Pyramid levels in use (the template's size limits them)."""
        return len(self.levels)

    def _align(
        self,
        frame_gray: NDArray[np.generic],
        H_init: FloatArray,
        start_level: int | None,
        search_radius: int = 0,
    ) -> AlignResult:
        frame = np.asarray(frame_gray)
        H = np.asarray(H_init, dtype=np.float64)
        if not np.all(np.isfinite(H)) or abs(H[2, 2]) < 1e-12:
            return AlignResult(np.full((3, 3), np.nan), -1.0, 0, 0.0, False)
        H = H / H[2, 2]
        self._last_eval: tuple[NDArray[np.float32], NDArray[np.bool_]] | None = None
        # Work on the frame region around the predicted template only: the coarse levels from a
        # crop with the margin the coarsest level can recover, the (blurred) full-resolution
        # level from a tighter crop around the estimate the coarse levels leave.
        top = (
            len(self.levels) - 1
            if start_level is None
            else int(np.clip(start_level, 0, len(self.levels) - 1))
        )
        window = self._window(frame.shape, H, top)
        if window is None:
            return AlignResult(H, -1.0, 0, 0.0, False)
        x0, y0, x1, y1 = window
        gray = _gray_u8(frame[y0:y1, x0:x1])
        coarse = [gray]
        for _ in range(top):
            coarse.append(cv2.pyrDown(coarse[-1]))
        iterations = 0
        converged = False
        zncc = -1.0
        visible = 0.0
        for lvl in range(top, -1, -1):
            level = self.levels[lvl]
            if lvl:
                img = np.asarray(coarse[lvl], np.float32)
                offset = (x0, y0)
            else:
                fine = self._window(frame.shape, H, 0) if top else window
                if fine is None:
                    break
                fx0, fy0, fx1, fy1 = fine
                if fx0 >= x0 and fy0 >= y0 and fx1 <= x1 and fy1 <= y1:
                    region = gray[fy0 - y0 : fy1 - y0, fx0 - x0 : fx1 - x0]
                else:
                    region = _gray_u8(frame[fy0:fy1, fx0:fx1])
                img = _blur(region.astype(np.float32), self.blur_sigma_px)
                offset = (fx0, fy0)
            s = level.scale
            to_level = np.array([[1 / s, 0, -offset[0] / s], [0, 1 / s, -offset[1] / s], [0, 0, 1.0]])
            from_level = np.array([[s, 0, offset[0]], [0, s, offset[1]], [0, 0, 1.0]])
            # normalised template coordinates -> level-l target px -> full-resolution target px
            A = to_level @ H @ level.from_target
            if lvl == top and search_radius > 0:
                A_s, best, here = self._translation_search(level, img, A, search_radius)
                if best > here + 0.02:
                    A = A_s
            # robust weights are decided at the full-resolution level only: on coarse levels a low
            # ZNCC mostly means misalignment, and IRLS weights would slow convergence there
            self._robust_now = None
            self._robust_kind = self.robust if lvl == 0 else "huber"
            self._last_eval = None
            A, its, converged, zncc, visible = self._align_level(level, img, A)
            iterations += its
            H = from_level @ A @ level.to_target
            if not np.all(np.isfinite(H)) or abs(H[2, 2]) < 1e-12:
                return AlignResult(np.full((3, 3), np.nan), -1.0, iterations, 0.0, False)
            H = H / H[2, 2]
            if visible == 0.0:
                break
        # near-perfect fits need no quadrant check (a wrong fit stalled on part of the template
        # scores far lower, docs/tracking.md), which keeps clean frames at full speed
        cells = (
            self._cells_zncc(self.levels[0], *self._last_eval)
            if self._last_eval is not None and zncc < _CELLS_BELOW_ZNCC
            else ()
        )
        return AlignResult(H, float(zncc), iterations, float(visible), converged, cells)

    @staticmethod
    def _cells_zncc(level: _Level, Iw: NDArray[np.float32], valid: NDArray[np.bool_]) -> tuple[float, ...]:
        """ZNCC of each template quadrant with enough texture and pixels in view (at least a
        quarter of the template's grey-level variance, 32 pixels): a converged fit matches every
        quadrant alike, a fit stalled on part of the template does not."""
        if len(Iw) != level.n:
            return ()
        sub = level.cell_index
        x = Iw[sub]
        if valid is _ALL_VALID:
            onehot, t, stats = level.cell_onehot, level.cell_t, level.cell_stats
        else:
            seen = valid[sub]
            onehot, t, x = level.cell_onehot[:, seen], level.cell_t[seen], x[seen]
            stats = (onehot @ np.stack((np.ones_like(t), t, t * t), axis=1)).T.tolist()
        if len(x) < _MIN_PIXELS:
            return ()
        # per-quadrant sums in one small product, the rest on Python floats (4 cells)
        sums = (np.stack((x, x * x, t * x)) @ onehot.T).tolist()
        n, st, stt = stats
        out = []
        var_all = sum(stt) / sum(n) - (sum(st) / sum(n)) ** 2
        for k in range(4):
            if n[k] < _MIN_PIXELS:
                continue
            vt = stt[k] - st[k] * st[k] / n[k]
            vi = sums[1][k] - sums[0][k] ** 2 / n[k]
            if vt / n[k] < 0.25 * var_all or vi <= 0 or vt <= 0:
                continue
            out.append((sums[2][k] - st[k] * sums[0][k] / n[k]) / math.sqrt(vt * vi))
        return tuple(out)

    def _window(self, shape: tuple[int, ...], H: FloatArray, top: int) -> tuple[int, int, int, int] | None:
        """The frame region (x0, y0, x1, y1) around the template mapped by ``H``, with a margin for
        the motion the coarsest level ``top`` can recover (x0, y0 multiples of 2^top), or None."""
        h, w = shape[:2]
        pts = self._poly_h @ H.T
        if float(pts[:, 2].min()) <= 1e-9:
            return None
        uv = pts[:, :2] / pts[:, 2:]
        (lo_u, lo_v), (hi_u, hi_v) = uv.min(axis=0).tolist(), uv.max(axis=0).tolist()
        margin = (0.05 + 0.1 * top) * max(hi_u - lo_u, hi_v - lo_v) + 8.0 * 2**top
        align = 2**top
        x0 = int(min(max(math.floor((lo_u - margin) / align) * align, 0), w))
        y0 = int(min(max(math.floor((lo_v - margin) / align) * align, 0), h))
        x1 = int(min(max(math.ceil(hi_u + margin), 0), w))
        y1 = int(min(max(math.ceil(hi_v + margin), 0), h))
        if x1 - x0 < 4 or y1 - y0 < 4:
            return None
        return x0, y0, x1, y1

    def _translation_search(
        self, level: _Level, img: NDArray[np.float32], A: FloatArray, radius: int
    ) -> tuple[FloatArray, float, float]:
        """Exhaustive ZNCC search over the integer shifts (±``radius`` grid cells) of the template
        against the level image rectified by ``A``: (shifted A, best ZNCC, ZNCC at no shift)."""
        cols, rows = level.grid_size
        shift = np.array([[1.0, 0.0, -radius], [0.0, 1.0, -radius], [0.0, 0.0, 1.0]])
        search = cv2.warpPerspective(
            img,
            A @ level.norm @ level.grid @ shift,
            (cols + 2 * radius, rows + 2 * radius),
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_REPLICATE,
        )
        if level.mask_grid is None:
            score = cv2.matchTemplate(search, level.T_grid, cv2.TM_CCOEFF_NORMED)
        else:
            score = cv2.matchTemplate(search, level.T_grid, cv2.TM_CCOEFF_NORMED, mask=level.mask_grid)
        score = np.nan_to_num(score, nan=-1.0, posinf=-1.0, neginf=-1.0)
        _, best, _, (dx, dy) = cv2.minMaxLoc(score)
        step = level.grid[0, 0] * level.norm[0, 0]  # one grid cell in normalised coordinates
        T = np.array([[1.0, 0.0, (dx - radius) * step], [0.0, 1.0, (dy - radius) * step], [0.0, 0.0, 1.0]])
        return A @ T, float(best), float(score[radius, radius])

    def _warp(self, level: _Level, img: NDArray[np.float32], A: FloatArray) -> NDArray[np.float32]:
        M = A @ level.norm @ level.grid
        out = cv2.warpPerspective(
            img,
            M,
            level.grid_size,
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=float("nan"),
        )
        flat = np.asarray(out, np.float32).ravel()
        # a template filling its grid (a rectangle) samples every cell: no gather copy
        return flat if level.mask_grid is None else flat[level.index]

    def _robust_weights(self, r: NDArray[np.float32], wv: NDArray[np.float32]) -> NDArray[np.float32]:
        """IRLS weights (n,) of the residual r (n,) for the pixels in view (wv = 1)."""
        a = np.abs(r)
        # MAD scale from a sub-sample: the median needs no more than a few thousand pixels
        sample = a[wv > 0][:: max(1, int(wv.sum()) // 2048)]
        half = len(sample) // 2
        scale = 1.4826 * float(np.partition(sample, half)[half]) + 1e-6
        a = a * np.float32(1 / scale)
        w = wv.copy()
        if self._robust_kind == "huber":
            k = np.float32(1.345)
            w *= np.minimum(np.float32(1), k / np.maximum(a, np.float32(1e-12)))
        else:
            k = np.float32(4.685)
            w *= np.square(np.maximum(np.float32(1) - np.square(a / k), np.float32(0)))
        return w

    @staticmethod
    def _normalise(
        T: NDArray[np.float32], I0: NDArray[np.float32], w: NDArray[np.float32], S: float
    ) -> tuple[NDArray[np.float32], NDArray[np.float32], float, float]:
        """Weighted zero-mean, unit-variance template and image: (T̃, Ĩ, σ_T, ZNCC)."""
        tc = T - np.float32(float(w @ T) / S)
        ic = I0 - np.float32(float(w @ I0) / S)
        wt = w * tc
        sd_t = float(np.sqrt(max(float(wt @ tc), 0.0) / S)) + 1e-9
        sd_i = float(np.sqrt(max(float((w * ic) @ ic), 0.0) / S)) + 1e-9
        return tc * np.float32(1 / sd_t), ic * np.float32(1 / sd_i), sd_t, float(wt @ ic) / (S * sd_t * sd_i)

    def _evaluate(
        self,
        level: _Level,
        Iw: NDArray[np.float32],
        valid: NDArray[np.bool_],
        all_valid: bool,
        robust: bool,
    ) -> tuple[FloatArray, FloatArray, float, float]:
        """Hessian (8, 8), gradient b (8,) of the (robustly weighted, when ``robust``) residual, the
        plain score (ZNCC over the pixels in view, or minus the mean squared SSD residual) and the
        score the step acceptance compares (the robustly weighted ZNCC when robust)."""
        if all_valid and not robust and self.residual == "zncc":
            return self._evaluate_fast(level, Iw)
        GT, T = level.GT, level.T
        if all_valid:
            I0 = Iw
        else:
            I0 = Iw.copy()
            I0[~valid] = 0.0
        wv = level.ones if all_valid else valid.astype(np.float32)
        S = float(level.n) if all_valid else float(wv.sum())
        plain_weights = not robust
        if self.residual == "ssd":
            r = I0 - T
            score = -float((wv * r) @ r) / S
            w = wv if plain_weights else self._robust_weights(r, wv)
            Hh = level.GtG if plain_weights and all_valid else _sym(level.PT @ w)
            return Hh, (GT @ (w * r)).astype(np.float64), score, score
        tn, In, sd_t, score = self._normalise(T, I0, wv, S)
        accept = score
        if plain_weights:
            w = wv
        else:
            w = self._robust_weights(In - tn, wv)
            S = float(w.sum())
            tn, In, sd_t, accept = self._normalise(T, I0, w, S)
        wr = w * (In - tn)
        g = GT @ wr
        if plain_weights and all_valid:
            GtWG, sum_g = level.GtG, level.sum_g
            c = (GT @ tn) / S
        else:
            GtWG = _sym(level.PT @ w)
            sum_g = (GT @ w).astype(np.float64)
            c = (GT @ (w * tn)) / S
        mu_g = sum_g / S
        Hh = (GtWG - S * np.outer(mu_g, mu_g) - S * np.outer(c, c)) / sd_t**2
        b = (g - c * float(tn @ wr)) / sd_t
        # The linearised ZNCC (T̃ + J̃Δp)·Ĩ / ‖T̃ + J̃Δp‖ is maximised by Δp = H⁻¹ J̃ᵀĨ / ρ (J̃ ⊥ T̃),
        # the Gauss-Newton step scaled by 1/ρ (as in ECC): far larger steps far from the optimum.
        b *= 1.0 / max(accept, _MIN_RHO)
        return Hh, b.astype(np.float64), score, accept

    @staticmethod
    def _evaluate_fast(level: _Level, Iw: NDArray[np.float32]) -> tuple[FloatArray, FloatArray, float, float]:
        """:meth:`_evaluate` when every pixel is in view with plain weights: T̃ and J̃ᵀJ̃ are fixed,
        and the image enters only through Σ I, I·I, I·T̃ and Gᵀ I (no per-pixel temporaries)."""
        img = Iw.astype(np.float64)
        n = float(len(img))
        proj = level.GT64 @ img  # (10,): Gᵀ I, T̃·I, Σ I in one pass
        mu = float(proj[9]) / n
        sd_i = float(np.sqrt(max(float(img @ img) / n - mu * mu, 0.0))) + 1e-9
        i_t = float(proj[8])  # = Σ (I - μ) T̃ since Σ T̃ = 0
        rho = i_t / (n * sd_i)
        # J̃ᵀ r with r = (I - μ)/σ_I - T̃, J̃ = (G - 1μ_Gᵀ - T̃cᵀ)/σ_T (J̃ ⊥ 1, J̃ ⊥ T̃)
        g = (proj[:8] - mu * level.sum_g) / sd_i - level.b_t
        c = level.b_t / n
        b = (g - c * (i_t / sd_i - n)) / level.sd_t
        b *= 1.0 / max(rho, _MIN_RHO)
        return level.H_zncc, b, rho, rho

    def _align_level(
        self, level: _Level, img: NDArray[np.float32], A: FloatArray
    ) -> tuple[FloatArray, int, bool, float, float]:
        n = len(level.index)
        lam = self.damping
        best_A: FloatArray | None = None
        best_score = -np.inf
        best_step: tuple[FloatArray, FloatArray] | None = None
        converged = False
        zncc = -1.0
        visible = 0.0
        its = 0
        while its < self.max_iterations:
            its += 1
            Iw = self._warp(level, img, A)
            if np.isfinite(Iw.sum()):
                valid, nv = _ALL_VALID, n
            else:
                valid = np.isfinite(Iw)
                nv = int(valid.sum())
            visible = nv / n
            if nv < max(_MIN_PIXELS, 8):
                return (best_A if best_A is not None else A), its, False, -1.0, visible
            evaluated = None
            if self._robust_now is None:
                # robust weights only when the plain fit is poor (occlusion, specular spots): on
                # clean data they down-weight the informative edge pixels and cost accuracy
                self._robust_now = self.robust != "off" and self.residual == "ssd"
                if self.robust != "off" and self.residual == "zncc":
                    evaluated = self._evaluate(level, Iw, valid, nv == n, False)
                    below = self.robust_below_zncc if level.scale == 1.0 else _COARSE_ROBUST_BELOW
                    self._robust_now = evaluated[2] < below
                    if self._robust_now:
                        evaluated = None
            if evaluated is None:
                evaluated = self._evaluate(level, Iw, valid, nv == n, self._robust_now)
            Hh, b, plain, score = evaluated
            if (
                best_A is not None
                and score < best_score - 1e-6 * abs(best_score) - 1e-7
                and best_step is not None
            ):
                # the last step made things worse: return to the best estimate, damp more
                A = best_A
                lam *= 10.0
                Hh, b = best_step
                if lam > 1e6:
                    # no step improves the score any more: a (local) optimum, judged by the score
                    converged = True
                    break
            else:
                best_A, best_score, best_step = A, score, (Hh, b)
                self._last_eval = (Iw, valid)
                zncc = (
                    self._zncc(level, Iw, valid) if self.residual == "ssd" and level.scale == 1.0 else plain
                )
                lam = max(lam * 0.3, self.damping)
            if Hh is level.H_zncc:
                # fast path: the Hessian is fixed, so are its damped inverses
                cached = level.damped_inv.get(lam)
                if cached is None:
                    damped = Hh.copy()
                    damped[_DIAG] *= 1.0 + lam
                    try:
                        cached = np.asarray(np.linalg.inv(damped), np.float64)
                    except np.linalg.LinAlgError:
                        break
                    if len(level.damped_inv) < 32:
                        level.damped_inv[lam] = cached
                dp = cached @ b
            else:
                damped = Hh.copy()
                damped[_DIAG] *= 1.0 + lam
                try:
                    dp = np.asarray(np.linalg.solve(damped, b), np.float64)
                except np.linalg.LinAlgError:
                    break
            if not np.isfinite(dp.sum()):
                break
            A_new = A @ _inv_warp(dp)
            before = level.corners_n @ A.T
            after = level.corners_n @ A_new.T
            if after[:, 2].min() <= 1e-12 or before[:, 2].min() <= 1e-12:
                break
            d = after[:, :2] / after[:, 2:] - before[:, :2] / before[:, 2:]
            move = float(np.sqrt((d * d).sum(axis=1).max()))
            A = A_new
            # coarse levels only need to bring the finer one into its basin
            if move * level.scale < (
                self.tolerance_px if level.scale == 1.0 else _COARSE_TOLERANCE * level.scale
            ):
                converged = True
                best_A = A
                break
        final = best_A if best_A is not None else A
        return final, its, converged, zncc, visible

    @staticmethod
    def _zncc(level: _Level, Iw: NDArray[np.float32], valid: NDArray[np.bool_]) -> float:
        if valid is _ALL_VALID:
            t, i = level.T.astype(np.float64), Iw.astype(np.float64)
        else:
            t, i = level.T[valid].astype(np.float64), Iw[valid].astype(np.float64)
        t = t - t.mean()
        i = i - i.mean()
        den = float(np.sqrt((t @ t) * (i @ i)))
        return float(t @ i) / den if den > 0 else 0.0
