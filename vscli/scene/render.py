"""RGB-D rendering of a planar textured target in front of a textured wall, with sensor defects.

The target image is mapped onto the frame by the homography ``H = K [r1 r2 t] A`` (``A`` takes target
pixels to object-plane metres, ``[r1 r2 t]`` from ``camera_from_object``), normalised to ``h22 = 1``
(docs/conventions.md). It is drawn with ``cv2.warpPerspective`` (bilinear) from a level of a
half-octave Gaussian pyramid of the texture chosen by the local minification, so a far target
is not aliased. Depth is exact plane geometry: for a plane ``n·X = d`` (camera frame) the inverse
depth ``1/z = (K^-T n / d) · [u, v, 1]`` is affine in the pixel, quantised to ``1/depth_scale``.

Defects (each off when its parameter is 0): Gaussian image noise, global illumination gain/offset
(with a slow drift), a flat card sliding across the template in front of it (occludes colour and
depth), motion blur along the target's image motion during the exposure, depth noise
``σ(z) = k z²`` and depth holes (random blobs).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from vscli.geometry import se3_exp
from vscli.recordings.sequence import CameraIntrinsics, Target
from vscli.scene.config import DefectsConfig
from vscli.scene.target import object_from_target_px, target_points_object

__all__ = ["DeferredDepth", "RenderedFrame", "Renderer", "noise_texture", "plane_homography"]

FloatArray = NDArray[np.float64]
_PAD = 64  # margin of the pre-drawn noise fields, so each frame reads them at a random offset
_LEVELS_PER_OCTAVE = 2
_SHIFT = 4  # fixed-point bits for sub-pixel polygon filling
_ALONE_MARGIN = 2  # px around the target alone: its drawing window (1 px) is not clipped
_Window = tuple[int, int, int, int]
_LEVELS = np.arange(256, dtype=np.uint8).reshape(16, 16)  # every 8-bit level, to probe a pixel map
_GREY_WEIGHTS = np.array([0.299, 0.587, 0.114])  # cv2.COLOR_RGB2GRAY's luma weights


@dataclass(frozen=True)
class RenderedFrame:
    """One rendered frame.

    ``rgb`` (H, W, 3) uint8 RGB; ``depth_m`` (H, W) float32 metres along the optical axis, NaN = no
    depth; ``homography`` (3, 3) target pixels -> frame pixels with ``h22 = 1``;
    ``template_visible_fraction`` the share of the template polygon that is in the image, in front
    of the camera and not occluded.
    """

    rgb: NDArray[np.uint8]
    depth_m: NDArray[np.float32]
    homography: FloatArray
    template_visible_fraction: float


def plane_homography(K: FloatArray, camera_from_plane: FloatArray, plane_from_px: FloatArray) -> FloatArray:
    """Homography (3, 3), unnormalised, from plane-texture pixels to image pixels.

    ``plane_from_px`` (4, 3) maps ``[u, v, 1]`` to homogeneous plane-frame points ``[x, y, 0, 1]``.
    """
    return np.asarray(K @ camera_from_plane[:3, :] @ plane_from_px)


def _normalised(h: FloatArray) -> FloatArray:
    return np.asarray(h / h[2, 2])


def noise_texture(width: int, height: int, rng: np.random.Generator) -> NDArray[np.uint8]:
    """Seeded smooth colour noise (height, width, 3) uint8: octaves of bicubically upsampled
    random grids with a 1/f-like spectrum, for a textured (not flat) background."""
    acc = np.zeros((height, width, 3), np.float32)
    size, weight = 4, 1.0
    while size <= max(width, height):
        h = max(2, round(size * height / max(width, height)))
        w = max(2, round(size * width / max(width, height)))
        grid = rng.standard_normal((h, w, 3)).astype(np.float32)
        acc += weight * cv2.resize(grid, (width, height), interpolation=cv2.INTER_CUBIC)
        size *= 2
        weight *= 0.6
    # mix the channels so colours are correlated like a real scene's, then stretch to 8 bits
    mix = np.array([[1.0, 0.6, 0.4], [0.5, 1.0, 0.5], [0.3, 0.6, 1.0]], np.float32)
    acc = acc @ mix.T
    lo, hi = np.percentile(acc, [1, 99])
    return np.clip((acc - lo) / (hi - lo) * 215.0 + 20.0, 0, 255).astype(np.uint8)


class _GreyTexture:
    """The grey levels (cv2.COLOR_RGB2GRAY) of a colour texture, and per illumination the grey
    texture that a grey pipeline (warp, blur, then the illumination's affine law on grey) turns
    into the grey of the colour pipeline (the law on each channel, saturated to [0, 255], then
    grey): each texel where a channel saturates gets ``(Σ_c w_c clip(g c_c + o) - o) / g``."""

    def __init__(self, rgb: NDArray[np.uint8]) -> None:
        self._rgb = rgb if rgb.ndim == 3 else None
        self.grey = np.asarray(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), np.uint8) if rgb.ndim == 3 else rgb
        # each texel's brightest and darkest channel: where the law can saturate
        self._hi = rgb.max(axis=2) if rgb.ndim == 3 else rgb
        self._lo = rgb.min(axis=2) if rgb.ndim == 3 else rgb
        self._kept: (
            tuple[
                tuple[int, int],
                NDArray[np.intp],
                NDArray[np.intp],
                NDArray[np.uint8],
                NDArray[np.uint8],
                NDArray[np.float32],
            ]
            | None
        )
        self._kept = None

    def lit(self, gain: float, offset: float, window: _Window | None = None) -> NDArray[np.uint8]:
        """The grey texture (or its ``window`` ``(x0, y0, x1, y1)``, texels) for illumination
        ``gain``, ``offset``: a new array, or a view of the plain grey where nothing saturates."""
        x0, y0, x1, y1 = window if window is not None else (0, 0, self.grey.shape[1], self.grey.shape[0])
        plain = self.grey[y0:y1, x0:x1]
        rgb = self._rgb
        if rgb is None or (gain == 1.0 and offset == 0.0):
            return plain
        # channel value c saturates where round(g c + o) > 255 or < 0 (c integer: thresholds too)
        top = math.floor((255.5 - offset) / gain)  # c >= top saturates high
        bottom = math.ceil((-0.5 - offset) / gain)  # c <= bottom saturates low
        rows, cols, colour = self._saturating(top, bottom, window)
        if len(rows) == 0:
            return plain
        lit = np.clip(np.round(colour * np.float32(gain) + np.float32(offset)), 0.0, 255.0)
        value = (lit @ _GREY_WEIGHTS.astype(np.float32) - np.float32(offset)) / np.float32(gain)
        out = plain.copy()
        out[rows, cols] = np.clip(np.round(value), 0, 255).astype(np.uint8)
        return out

    def _saturating(
        self, top: int, bottom: int, window: _Window | None = None
    ) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.float32]]:
        """The texels (rows, cols; relative to ``window``) with a channel >= ``top`` or <=
        ``bottom`` and their colours (n, 3) float32, picked from the candidates of the widest
        thresholds asked for so far (the renderer asks for its illumination's extremes first),
        by rows first (the candidates are in row order), so a frame scans few texels."""
        kept = self._kept
        if kept is None or top < kept[0][0] or bottom > kept[0][1]:
            assert self._rgb is not None
            wide = (top, bottom) if kept is None else (min(top, kept[0][0]), max(bottom, kept[0][1]))
            rows, cols = np.nonzero((self._hi >= wide[0]) | (self._lo <= wide[1]))
            kept = self._kept = (
                wide,
                rows,
                cols,
                self._hi[rows, cols],
                self._lo[rows, cols],
                self._rgb[rows, cols].astype(np.float32),
            )
        wide, rows, cols, hi, lo, colour = kept
        pick: NDArray[np.bool_] | None = None
        if window is not None:
            x0, y0, x1, y1 = window
            a, b = np.searchsorted(rows, (y0, y1))
            rows, cols, hi, lo, colour = rows[a:b] - y0, cols[a:b] - x0, hi[a:b], lo[a:b], colour[a:b]
            pick = (cols >= 0) & (cols < x1 - x0)
        if (top, bottom) != wide:
            near = (hi >= top) | (lo <= bottom)
            pick = near if pick is None else pick & near
        if pick is not None:
            rows, cols, colour = rows[pick], cols[pick], colour[pick]
        return rows, cols, colour

    def prepare(self, gains: tuple[float, float], offsets: tuple[float, float]) -> None:
        """Pick the candidate texels once for illuminations with gain and offset in these ranges."""
        if self._rgb is None:
            return
        corners = [(g, o) for g in gains for o in offsets if g > 0]
        top = min(math.floor((255.5 - o) / g) for g, o in corners)
        bottom = max(math.ceil((-0.5 - o) / g) for g, o in corners)
        self._saturating(top, bottom)


class _Pyramid:
    """Half-octave Gaussian-filtered levels of a texture, each with the 3x3 map from its pixels to
    level-0 pixels, and the opaque copies its coverage is warped from. Each level is filtered from
    level 0 when it is first asked for: a near target never needs the coarse levels, whose wide
    Gaussians (σ up to 16 px) made the renderer's set-up the slowest part of a short run."""

    def __init__(self, image: NDArray[np.uint8]) -> None:
        self._image = image
        h, w = image.shape[:2]
        self._sizes: list[tuple[int, int]] = [(w, h)]
        while True:
            r = 2.0 ** (-len(self._sizes) / _LEVELS_PER_OCTAVE)
            wl, hl = round(w * r), round(h * r)
            if min(wl, hl) < 8:
                break
            self._sizes.append((wl, hl))
        self._levels: dict[int, tuple[NDArray[np.uint8], FloatArray]] = {0: (image, np.eye(3))}
        self._opaque: dict[tuple[int, bool], NDArray[np.uint8]] = {}
        self._grey: dict[int, _GreyTexture] = {}

    def __len__(self) -> int:
        return len(self._sizes)

    def level(self, index: int) -> tuple[NDArray[np.uint8], FloatArray]:
        """Level ``index``: the image and the map from its pixels to level-0 pixels."""
        kept = self._levels.get(index)
        if kept is not None:
            return kept
        image = self._image
        h, w = image.shape[:2]
        wl, hl = self._sizes[index]
        sx, sy = w / wl, h / hl
        # Gaussian anti-alias filter (σ = half the step, as the 5-tap pyramid kernel at 2x), then
        # bilinear decimation: a box filter (INTER_AREA) aliases visibly more at fractional steps
        blurred = cv2.GaussianBlur(
            image, (0, 0), sigmaX=0.5 * sx, sigmaY=0.5 * sy, borderType=cv2.BORDER_REFLECT
        )
        img = np.asarray(cv2.resize(blurred, (wl, hl), interpolation=cv2.INTER_LINEAR), np.uint8)
        # cv2.resize maps destination pixel x to source (x + 0.5) * s - 0.5 (pixel centres)
        to0 = np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])
        self._levels[index] = (img, to0)
        return img, to0

    def grey(
        self, index: int, make: Callable[[NDArray[np.uint8]], _GreyTexture] = _GreyTexture
    ) -> _GreyTexture:
        """Level ``index`` in grey levels (cv2.COLOR_RGB2GRAY of the colour level), made by
        ``make`` from the colour level when first asked for."""
        kept = self._grey.get(index)
        if kept is None:
            kept = self._grey[index] = make(self.level(index)[0])
        return kept

    def opaque(self, index: int, grey: bool) -> NDArray[np.uint8]:
        """The coverage source of level ``index`` for :func:`_draw_over`: the level with an opaque
        alpha channel (RGBA) when a colour level is drawn in colour, else a 255 image of its size
        (a grey level, or a colour level drawn in grey levels). Warped with a constant (zero)
        border, it gives the coverage that BORDER_TRANSPARENT blends with, on OpenCV's fast path."""
        key = (index, grey)
        if key not in self._opaque:
            img = self.level(index)[0]
            self._opaque[key] = (
                np.asarray(cv2.cvtColor(img, cv2.COLOR_RGB2RGBA), np.uint8)
                if not grey and img.ndim == 3
                else np.full(img.shape[:2], 255, np.uint8)
            )
        return self._opaque[key]


@dataclass
class _DepthJob:
    """What one frame's depth needs besides the renderer: its geometry (the planes and where the
    target and the card were drawn) and its random draws, so that the depth can be made over any
    window later and equal the whole frame's there."""

    view: _Window
    homography: FloatArray
    cam_from_obj: FloatArray
    cam_from_bg: FloatArray | None = None
    target: tuple[_Window, NDArray[np.uint8]] | None = None  # drawn window (frame px) and its mask
    behind: tuple[NDArray[np.bool_], NDArray[np.float32]] | None = None  # part behind the camera
    card: tuple[_Window, NDArray[np.uint8]] | None = None
    occluder_px: FloatArray | None = None
    depth_noise_offset: tuple[int, int] | None = None
    holes_cells: NDArray[np.float32] | None = None
    holes_field: tuple[NDArray[np.float32], float] | None = None


class DeferredDepth:
    """The depth of one frame of :meth:`Renderer.render_grey`, made when asked for and only over
    the pixels asked for: the closed loop's tracker reads it inside the tracked template only."""

    def __init__(self, renderer: Renderer, job: _DepthJob) -> None:
        self._renderer = renderer
        self._job = job

    @property
    def view(self) -> tuple[int, int, int, int]:
        """The rendered region ``(x0, y0, x1, y1)`` (frame pixels, end exclusive); no depth outside."""
        return self._job.view

    def frame(self, window: tuple[int, int, int, int] | None = None, step: int = 1) -> NDArray[np.float32]:
        """Depth (H, W) float32 m, NaN = no depth: over ``window`` (frame pixels, end exclusive;
        None = the whole rendered region; with ``step`` > 1 only its pixels ``(x0 + step j, y0 +
        step i)``) the values :meth:`Renderer.render` gives there, NaN elsewhere. A buffer of the
        renderer, overwritten by its next call."""
        r = self._renderer
        view = self._job.view
        if window is None:
            window = view
        x0, y0 = max(window[0], view[0]), max(window[1], view[1])
        x1, y1 = min(window[2], view[2]), min(window[3], view[3])
        if step > 1:  # the grid keeps its origin: start on its first pixel inside the view
            x0 = window[0] + -((window[0] - x0) // step) * step
            y0 = window[1] + -((window[1] - y0) // step) * step
        w_px, h_px = r.size
        if r._loop_depth is None:
            r._loop_depth = np.full((h_px, w_px), np.nan, np.float32)
            r._loop_depth_cut = (slice(0, h_px), slice(0, w_px))
        out = r._loop_depth
        out[r._loop_depth_cut] = np.nan
        cut = (slice(y0, y1, step), slice(x0, x1, step))
        if x1 > x0 and y1 > y0:
            out[cut] = r._depth_over(self._job, (x0, y0, x1, y1), step)
        r._loop_depth_cut = cut
        return out


def _clear_outside(buffer: NDArray[Any], last: _Window, now: _Window, value: float) -> None:
    """Set ``buffer`` to ``value`` on the pixels of window ``last`` outside window ``now`` (at most
    four bands), so that a buffer reused frame after frame keeps ``value`` outside ``now``."""
    lx0, ly0, lx1, ly1 = last
    nx0, ny0, nx1, ny1 = now
    if nx1 <= nx0 or ny1 <= ny0:
        buffer[ly0:ly1, lx0:lx1] = value
        return
    for y0, y1, x0, x1 in (
        (ly0, min(ly1, ny0), lx0, lx1),
        (max(ly0, ny1), ly1, lx0, lx1),
        (max(ly0, ny0), min(ly1, ny1), lx0, min(lx1, nx0)),
        (max(ly0, ny0), min(ly1, ny1), max(lx0, nx1), lx1),
    ):
        if y1 > y0 and x1 > x0:
            buffer[y0:y1, x0:x1] = value


def _apply(h: FloatArray, pts: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Map points (n, 2) by homography h; returns pixels (n, 2) and the homogeneous scale w (n,)."""
    hom = pts @ h[:, :2].T + h[:, 2]
    return hom[:, :2] / hom[:, 2:3], hom[:, 2]


class Renderer:
    """Renders RGB-D frames of a planar target (and a background wall) with ground truth.

    ``intrinsics``: the camera (frames are ``width x height``; distortion is ignored, the images are
    ideal pinhole). ``target``: the target, its ``size_m`` set. ``defects``: None = none at all.
    ``background``: an (h, w, 3) uint8 RGB wall texture, ``"noise"`` (seeded smooth noise) or None
    (black, no depth). The wall is the plane ``z = 0`` of ``world_from_background`` (default: 1 m
    behind the world origin, facing the camera), ``background_size_m`` wide and high.
    ``seed``: seeds the noise fields and the wall; each frame's randomness comes from
    ``render(..., rng=)`` or, when omitted, from ``(seed, t)`` so a frame depends only on its inputs.
    ``roi_margin_px`` (opt-in, default None = the whole frame): render only the target's bounding box
    grown by this many pixels (to even pixel bounds); the rest of the frame is black with no depth
    (NaN). Inside that region the frame is the whole-frame rendering (up to ±1-level round-off of the
    wall's warp), noise and holes included; motion blur and the occluder card are clipped to it.
    """

    def __init__(
        self,
        intrinsics: CameraIntrinsics,
        target: Target,
        defects: DefectsConfig | None = None,
        background: NDArray[np.uint8] | str | None = "noise",
        *,
        seed: int = 0,
        world_from_background: ArrayLike | None = None,
        background_size_m: tuple[float, float] = (4.0, 3.0),
        roi_margin_px: int | None = None,
    ) -> None:
        self.intrinsics = intrinsics
        if roi_margin_px is not None and roi_margin_px < 0:
            raise ValueError(f"roi_margin_px: expected None or >= 0, got {roi_margin_px}")
        self.roi_margin_px = roi_margin_px
        self.target = target
        self.defects = defects if defects is not None else DefectsConfig.off()
        self.seed = int(seed)
        self.size = (int(intrinsics.width), int(intrinsics.height))
        self.K = intrinsics.K
        self._K_inv = np.linalg.inv(self.K)
        self._tex_levels = _Pyramid(np.ascontiguousarray(target.image))
        self._obj_from_px = object_from_target_px(target)
        th, tw = target.image.shape[:2]
        self._tex_corners = np.array([[0.0, 0.0], [tw - 1.0, 0.0], [tw - 1.0, th - 1.0], [0.0, th - 1.0]])
        self._template = np.asarray(target.template_px, float).reshape(-1, 2)
        self._template_centre = self._template.mean(axis=0)
        self._template_centre_object = target_points_object(target, self._template_centre[None, :])[0]
        self._template_samples = self._sample_template(self._template)
        rng = np.random.default_rng([self.seed, 7])
        bw_m, bh_m = background_size_m
        if isinstance(background, str) and background != "noise":
            raise ValueError(
                f"background: expected an (h, w, 3) uint8 image, 'noise' or None, got {background!r}"
            )
        self._background_smooth = isinstance(background, str)
        if isinstance(background, str):
            px_per_m = 200.0  # smooth noise: half the density seen at 1.5 m is plenty
            background = noise_texture(round(bw_m * px_per_m), round(bh_m * px_per_m), rng)
        self._background = None if background is None else np.ascontiguousarray(background)
        if self._background is not None:
            bh, bw = self._background.shape[:2]
            rho = bw_m / bw
            self._bg_from_px = np.array(
                [[rho, 0.0, -bw / 2.0 * rho], [0.0, bh_m / bh, -bh_m / 2.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
            )
        default_wall = np.eye(4)
        default_wall[2, 3] = 1.0
        self.world_from_background = (
            default_wall if world_from_background is None else np.asarray(world_from_background, float)
        )
        w, h = self.size
        self._xs = np.arange(w, dtype=np.float32)[None, :]
        self._ys = np.arange(h, dtype=np.float32)[:, None]
        d = self.defects
        if d.noise_sigma > 0:
            bank = np.clip(
                np.round(rng.standard_normal((h + 2 * _PAD, w + 2 * _PAD, 3)) * d.noise_sigma), -255, 255
            )
            # split in positive and negative parts: two saturating uint8 ops instead of an int16 add
            self._noise_up = np.maximum(bank, 0).astype(np.uint8)
            self._noise_down = np.maximum(-bank, 0).astype(np.uint8)
        if d.depth_noise_k > 0:
            # pre-scaled by k / depth_scale: σ(z) = k z² in metres is (k / scale) units² in units
            self._depth_noise = rng.standard_normal((h + 2 * _PAD, w + 2 * _PAD)).astype(np.float32)
            self._depth_noise *= np.float32(d.depth_noise_k / float(intrinsics.depth_scale))
        self._noise_grey: tuple[NDArray[np.uint8], NDArray[np.uint8]] | None = None
        self._background_grey: _GreyTexture | None = None
        # render_grey's output buffers and the regions their last frames filled
        self._loop_grey: NDArray[np.uint8] | None = None
        self._loop_view: _Window = (0, 0, w, h)
        self._loop_depth: NDArray[np.float32] | None = None
        self._loop_depth_cut: tuple[slice, slice] = (slice(0, h), slice(0, w))
        self._nan_frame = np.full((h, w), np.nan, np.float32)
        # the wall is static in the world: once the camera has stayed put for two frames its colour
        # and inverse depth are kept and reused until it moves
        self._wall_key: bytes | None = None
        self._wall_kept: NDArray[np.uint8] | None = None

    # -- geometry ------------------------------------------------------------------------------

    def homography(self, world_from_camera: ArrayLike, world_from_object: ArrayLike) -> FloatArray:
        """Ground-truth homography (3, 3), target pixels -> frame pixels, ``h22 = 1``."""
        cam_from_obj = _rigid_inverse(np.asarray(world_from_camera, float)) @ np.asarray(
            world_from_object, float
        )
        return _normalised(plane_homography(self.K, cam_from_obj, self._obj_from_px))

    def target_points_camera(
        self, world_from_camera: ArrayLike, world_from_object: ArrayLike, target_px: ArrayLike
    ) -> FloatArray:
        """Exact 3D points (n, 3), camera frame, metres, of target pixels (n, 2) ``[u, v]``: the ideal
        3D features ``s_i`` (MODEL.md section 3)."""
        cam_from_obj = _rigid_inverse(np.asarray(world_from_camera, float)) @ np.asarray(
            world_from_object, float
        )
        pts = target_points_object(self.target, target_px)
        return np.asarray(pts @ cam_from_obj[:3, :3].T + cam_from_obj[:3, 3])

    def _inverse_depth(
        self,
        camera_from_plane: FloatArray,
        offset_m: float = 0.0,
        window: _Window | None = None,
        step: int = 1,
    ) -> NDArray[np.float32]:
        """Inverse depth (H, W), or over ``window`` (every ``step``-th pixel of it), of the plane
        ``z = -offset_m`` of ``camera_from_plane``; <= 0 where the pixel's ray misses the plane in
        front of the camera. The same float32 operations on each pixel whatever the window."""
        x0, y0, x1, y1 = window if window is not None else (0, 0, self.size[0], self.size[1])
        n = camera_from_plane[:3, 2]
        d = float(n @ camera_from_plane[:3, 3]) - offset_m
        xs, ys = self._xs[:, x0:x1:step], self._ys[y0:y1:step]
        if d == 0.0:
            return np.zeros((ys.shape[0], xs.shape[1]), np.float32)
        m = (self._K_inv.T @ n) / d
        row = np.float32(m[0]) * xs
        col = np.float32(m[1]) * ys + np.float32(m[2])
        return row + col

    def _window(self, pts: FloatArray, margin: int = 1, view: _Window | None = None) -> _Window | None:
        """Pixel bounding box ``(x0, y0, x1, y1)`` (end exclusive) of points (n, 2) clipped to the
        frame (or to ``view``, frame pixels), or None when it is empty."""
        vx0, vy0, vx1, vy1 = view if view is not None else (0, 0, self.size[0], self.size[1])
        lo = np.floor(pts.min(axis=0)).astype(int) - margin
        hi = np.ceil(pts.max(axis=0)).astype(int) + margin + 1
        x0, y0 = max(int(lo[0]), vx0), max(int(lo[1]), vy0)
        x1, y1 = min(int(hi[0]), vx1), min(int(hi[1]), vy1)
        return (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None

    def _roi(self, corners: FloatArray, margin: int | None = None) -> _Window | None:
        """The region rendered in ROI mode: the target's bounding box grown by ``roi_margin_px`` (or
        ``margin``), on even pixel bounds (the wall's half-resolution grid), or None (render the
        whole frame)."""
        w_px, h_px = self.size
        if self.roi_margin_px is None or w_px % 2 or h_px % 2:
            return None
        win = self._window(corners, margin=self.roi_margin_px if margin is None else margin)
        if win is None:
            return None
        x0, y0, x1, y1 = win
        return (x0 - x0 % 2, y0 - y0 % 2, x1 + x1 % 2, y1 + y1 % 2)

    # -- rendering -----------------------------------------------------------------------------

    def render(
        self,
        world_from_camera: ArrayLike,
        world_from_object: ArrayLike,
        t: float = 0.0,
        camera_twist: ArrayLike | None = None,
        *,
        rng: np.random.Generator | None = None,
    ) -> RenderedFrame:
        """Render one RGB-D frame at time ``t`` (s; drives the defects' schedules).

        ``camera_twist`` (6,) ``[v; ω]`` (m/s, rad/s, camera frame): the camera's body twist relative
        to the object during the exposure, used for motion blur (None = no blur).
        """
        image, job = self._compose(world_from_camera, world_from_object, t, camera_twist, rng, grey=False)
        view = job.view
        depth = self._depth_over(job, view)
        visible = self._visible_fraction(job.homography, job.occluder_px)
        w_px, h_px = self.size
        if view != (0, 0, w_px, h_px):
            vx0, vy0, vx1, vy1 = view
            full_rgb = np.zeros((h_px, w_px, 3), np.uint8)
            full_rgb[vy0:vy1, vx0:vx1] = image
            full_depth = np.full((h_px, w_px), np.nan, np.float32)
            full_depth[vy0:vy1, vx0:vx1] = depth
            image, depth = full_rgb, full_depth
        return RenderedFrame(
            rgb=image, depth_m=depth, homography=job.homography, template_visible_fraction=visible
        )

    def prepare_grey(self, world_from_camera: ArrayLike, world_from_object: ArrayLike) -> None:
        """Make now what :meth:`render_grey` makes on its first frame and keeps for the others: the
        wall's grey texture, the grey noise field and the target's grey texture at the pyramid
        level seen from these poses (the closed loop's set-up calls this with its initial poses)."""
        if self._background is not None and self._background_grey is None:
            self._background_grey = self._grey_texture(self._background)
        if self.defects.noise_sigma > 0:
            self._noise_banks(grey=True)
        level = self._level(self.homography(world_from_camera, world_from_object))
        self._tex_levels.grey(level, self._grey_texture)

    def render_grey(
        self,
        world_from_camera: ArrayLike,
        world_from_object: ArrayLike,
        t: float = 0.0,
        camera_twist: ArrayLike | None = None,
        *,
        rng: np.random.Generator | None = None,
        target_only: bool = False,
    ) -> tuple[NDArray[np.uint8], DeferredDepth]:
        """What a grey-level tracker reads, for the closed loop: the grey frame (H, W) uint8 and its
        depth, made on demand over the pixels asked for (:class:`DeferredDepth`).

        ``target_only`` (ROI mode, the whole target in front of the camera): the target alone, over
        its bounding box (even bounds), with its defects: no wall and no margin around it, where a
        tracker locked on the target's interior reads nothing (``vscli.simulation.tracked``); the
        target's own pixels, but its border, are those of the full rendering.

        The same scene, defects and random draws as :meth:`render`, so the depth is bit-identical
        to its depth on every pixel; the image is rendered on grey textures: it is
        ``cv2.cvtColor(render(...).rgb, RGB2GRAY)`` up to the round-off of each step (the colour
        noise enters as its grey projection ``round(0.299 n_R + 0.587 n_G + 0.114 n_B)``). The grey
        frame is a buffer of this renderer, overwritten by its next ``render_grey``; in ROI mode only
        the rendered region changes (the rest stays 0)."""
        image, job = self._compose(
            world_from_camera, world_from_object, t, camera_twist, rng, grey=True, target_only=target_only
        )
        w_px, h_px = self.size
        if self._loop_grey is None:
            self._loop_grey = np.zeros((h_px, w_px), np.uint8)
            self._loop_view = (0, 0, w_px, h_px)
        _clear_outside(self._loop_grey, self._loop_view, job.view, 0)
        vx0, vy0, vx1, vy1 = job.view
        self._loop_grey[vy0:vy1, vx0:vx1] = image
        self._loop_view = job.view
        return self._loop_grey, DeferredDepth(self, job)

    def _compose(
        self,
        world_from_camera: ArrayLike,
        world_from_object: ArrayLike,
        t: float,
        camera_twist: ArrayLike | None,
        rng: np.random.Generator | None,
        *,
        grey: bool,
        target_only: bool = False,
    ) -> tuple[NDArray[np.uint8], _DepthJob]:
        """The image of the rendered region (``job.view``, frame pixels): colour (h, w, 3) or grey
        (h, w) uint8; and what its depth needs (the random draws of the depth defects included)."""
        d = self.defects
        if rng is None and (d.noise_sigma > 0 or d.depth_noise_k > 0 or d.depth_holes_fraction > 0):
            # (a frame without random defects draws nothing: no generator needed)
            rng = np.random.default_rng([self.seed, round(t * 1e9) & ((1 << 63) - 1)])
        w_c = np.asarray(world_from_camera, float)
        cam_from_world = _rigid_inverse(w_c)
        cam_from_obj = cam_from_world @ np.asarray(world_from_object, float)
        h_raw = plane_homography(self.K, cam_from_obj, self._obj_from_px)
        homography = _normalised(h_raw)
        corners, corner_w = _apply(h_raw, self._tex_corners)
        in_front = bool(np.all(corner_w > 0))
        # the rendered region (frame pixels): the whole frame unless in the opt-in ROI mode
        roi = self._roi(corners, _ALONE_MARGIN if target_only else None) if in_front else None
        target_only = target_only and roi is not None  # else the frame as always
        view = roi if roi is not None else (0, 0, self.size[0], self.size[1])
        vx0, vy0, vx1, vy1 = view
        vw, vh = vx1 - vx0, vy1 - vy0
        job = _DepthJob(view=view, homography=homography, cam_from_obj=cam_from_obj)
        gain, offset = self._illumination(t)

        # background wall
        if self._background is not None and not target_only:
            cam_from_bg = cam_from_world @ self.world_from_background
            job.cam_from_bg = cam_from_bg
            if roi is not None:
                rgb = self._wall(cam_from_bg, view, grey, t)
            else:
                key = cam_from_bg.tobytes() + bytes([grey])
                if key == self._wall_key and self._wall_kept is not None:
                    rgb = self._wall_kept.copy()
                else:
                    rgb = self._wall(cam_from_bg, view, grey, t)
                    self._wall_kept = rgb.copy() if key == self._wall_key else None
                    self._wall_key = key
        else:
            rgb = np.zeros((vh, vw) if grey else (vh, vw, 3), np.uint8)

        # target
        if in_front:
            # the whole target is in front of the camera: draw it inside its bounding box only
            win = self._window(corners, view=view)
            if win is not None:
                x0, y0, x1, y1 = win
                level = self._level(homography)
                tex, to0 = self._tex_levels.level(level)
                shift = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]])
                inside = (slice(y0 - vy0, y1 - vy0), slice(x0 - vx0, x1 - vx0))
                # over the black of a frame without the wall, the warp itself is the composite
                black = self._background is None or target_only
                _draw_over(
                    self._tex_levels.grey(level, self._grey_texture).lit(gain, offset) if grey else tex,
                    None if black else self._tex_levels.opaque(level, grey),
                    shift @ h_raw @ to0,
                    rgb[inside],
                )
                mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
                local = np.round((corners - [x0, y0]) * (1 << _SHIFT)).astype(np.int32)
                cv2.fillConvexPoly(mask, local, 255, cv2.LINE_8, _SHIFT)
                job.target = (win, mask)
        else:
            # part of the target is behind the camera: draw only where its plane is in front
            tex = (
                self._tex_levels.grey(0, self._grey_texture).lit(gain, offset)
                if grey
                else self._tex_levels.level(0)[0]
            )
            inv_target = self._inverse_depth(cam_from_obj)
            layer = cv2.warpPerspective(tex, h_raw, self.size, flags=cv2.INTER_LINEAR)
            ones = np.full(tex.shape[:2], 255, np.uint8)
            cover = cv2.warpPerspective(ones, h_raw, self.size, flags=cv2.INTER_NEAREST)
            on_target = (cover > 0) & (inv_target > 0)
            rgb[on_target] = layer[on_target]
            job.behind = (on_target, inv_target)

        # moving occluder card
        occluder_px = self._occluder_polygon(cam_from_obj, t)
        job.occluder_px = occluder_px
        if occluder_px is not None:
            pts = np.round((occluder_px - [vx0, vy0]) * (1 << _SHIFT)).astype(np.int32)
            colour = tuple(float(c) for c in d.occluder.colour)
            if grey:  # the grey that the illumination below maps to the lit card's grey
                lit = np.clip(np.round(np.array(colour) * gain + offset), 0, 255)
                colour = ((float(np.dot(_GREY_WEIGHTS, lit)) - offset) / gain,)
            cv2.fillConvexPoly(rgb, pts, colour, cv2.LINE_AA, _SHIFT)
            card_win = self._window(occluder_px, view=view)
            if card_win is not None:
                x0, y0, x1, y1 = card_win
                card = np.zeros((y1 - y0, x1 - x0), np.uint8)
                local = np.round((occluder_px - [x0, y0]) * (1 << _SHIFT)).astype(np.int32)
                cv2.fillConvexPoly(card, local, 255, cv2.LINE_8, _SHIFT)
                job.card = (card_win, card)

        if d.motion_blur_exposure_s > 0 and camera_twist is not None:
            self._blur(
                rgb,
                w_c,
                np.asarray(world_from_object, float),
                np.asarray(camera_twist, float),
                corners,
                view,
                cam_from_obj,
            )
        if gain != 1.0 or offset != 0.0:
            lut = np.clip(np.round(np.arange(256) * gain + offset), 0, 255).astype(np.uint8)
            # the same map by convertScaleAbs (~1.7x faster than LUT) when it is the same on all 256
            # levels (it is not where the offset is negative: it takes |value|)
            if np.array_equal(cv2.convertScaleAbs(_LEVELS, alpha=gain, beta=offset).ravel(), lut):
                cv2.convertScaleAbs(rgb, dst=rgb, alpha=gain, beta=offset)
            else:
                cv2.LUT(rgb, lut, dst=rgb)
        if d.noise_sigma > 0:
            assert rng is not None
            oy, ox = rng.integers(0, 2 * _PAD + 1, size=2)
            cut = (slice(oy + vy0, oy + vy1), slice(ox + vx0, ox + vx1))
            up, down = self._noise_banks(grey)
            cv2.add(rgb, up[cut], dst=rgb)
            cv2.subtract(rgb, down[cut], dst=rgb)
        # the depth defects' random draws, in the order the whole-frame renderer has always made
        # them, so that the depth made later over any window is that of the whole frame
        if d.depth_noise_k > 0:
            assert rng is not None
            oy, ox = rng.integers(0, 2 * _PAD + 1, size=2)
            job.depth_noise_offset = (int(oy), int(ox))
        if d.depth_holes_fraction > 0:
            assert rng is not None
            job.holes_cells = self._holes_cells(rng)
        return rgb, job

    def _depth_over(self, job: _DepthJob, window: _Window, step: int = 1) -> NDArray[np.float32]:
        """Depth (h, w) float32 m over ``window`` (frame pixels, inside ``job.view``; with ``step``
        > 1 its pixels ``(x0 + step j, y0 + step i)`` only): the wall, the target, then the card, as
        the whole frame has them on those pixels (each plane's inverse depth is affine in the
        pixel, and every defect is drawn per pixel, so any pixel's depth is the whole frame's)."""
        x0, y0, x1, y1 = window
        if job.cam_from_bg is not None:
            inv_depth = self._inverse_depth(job.cam_from_bg, window=window, step=step)
        else:
            inv_depth = np.zeros((len(range(y0, y1, step)), len(range(x0, x1, step))), np.float32)
        if job.target is not None:
            self._paste_plane(inv_depth, window, step, job.cam_from_obj, 0.0, *job.target)
        if job.behind is not None:
            on_target, inv_target = job.behind
            cut = (slice(y0, y1, step), slice(x0, x1, step))
            np.copyto(inv_depth, inv_target[cut], where=on_target[cut])
        if job.card is not None:
            gap = self.defects.occluder.gap_m
            self._paste_plane(inv_depth, window, step, job.cam_from_obj, gap, *job.card)
        return self._depth(inv_depth, job, window, step)

    def _paste_plane(
        self,
        inv_depth: NDArray[np.float32],
        window: _Window,
        step: int,
        camera_from_plane: FloatArray,
        offset_m: float,
        drawn: _Window,
        mask: NDArray[np.uint8],
    ) -> None:
        """Copy the inverse depth of the plane ``z = -offset_m`` into ``inv_depth`` (over ``window``,
        every ``step``-th pixel) where ``mask`` (over ``drawn``, frame pixels) is set."""
        x0, y0, _, _ = window
        rows, cols = inv_depth.shape
        # the window's pixels inside ``drawn``: indices j0..j1 (columns) and i0..i1 (rows)
        j0, j1 = max(0, -((x0 - drawn[0]) // step)), min(cols, -((x0 - drawn[2]) // step))
        i0, i1 = max(0, -((y0 - drawn[1]) // step)), min(rows, -((y0 - drawn[3]) // step))
        if j1 <= j0 or i1 <= i0:
            return
        bx0, by0 = x0 + step * j0, y0 + step * i0
        bx1, by1 = x0 + step * (j1 - 1) + 1, y0 + step * (i1 - 1) + 1
        cv2.copyTo(
            self._inverse_depth(camera_from_plane, offset_m, window=(bx0, by0, bx1, by1), step=step),
            np.ascontiguousarray(
                mask[by0 - drawn[1] : by1 - drawn[1] : step, bx0 - drawn[0] : bx1 - drawn[0] : step]
            ),
            inv_depth[i0:i1, j0:j1],
        )

    def _noise_banks(self, grey: bool) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
        """The positive and negative parts of the image-noise field: per channel (colour), or its
        grey projection ``round(0.299 n_R + 0.587 n_G + 0.114 n_B)`` (made when first asked for)."""
        if not grey:
            return self._noise_up, self._noise_down
        if self._noise_grey is None:
            bank = self._noise_up.astype(np.float32) - self._noise_down.astype(np.float32)
            g = np.round(bank @ _GREY_WEIGHTS.astype(np.float32))
            self._noise_grey = (np.maximum(g, 0).astype(np.uint8), np.maximum(-g, 0).astype(np.uint8))
        return self._noise_grey

    def _wall(
        self, cam_from_bg: FloatArray, view: _Window, grey: bool = False, t: float = 0.0
    ) -> NDArray[np.uint8]:
        """The wall's colour (h, w, 3) uint8, or grey (h, w), over ``view`` (frame pixels; the
        whole frame, or an even-aligned ROI)."""
        w_px, h_px = self.size
        vx0, vy0, vx1, vy1 = view
        full = view == (0, 0, w_px, h_px)
        h_bg = plane_homography(self.K, cam_from_bg, self._bg_from_px)
        if self._background_smooth:
            # smooth noise magnified ~2x: warp at half resolution and upsample (same pixel-centre
            # convention as cv2.resize: half-res pixel x sees full-res x/2 - 1/4)
            half = np.array([[0.5, 0.0, -0.25], [0.0, 0.5, -0.25], [0.0, 0.0, 1.0]]) @ h_bg
            half_w, half_h = (w_px + 1) // 2, (h_px + 1) // 2
            if full:
                small = self._warp_wall(half, (half_w, half_h), grey, t)
                rgb = np.asarray(cv2.resize(small, self.size, interpolation=cv2.INTER_LINEAR), np.uint8)
            else:
                # the half-res block under the view plus one pixel each side (where the frame has
                # one), upsampled 2x: the same pixels as the whole frame's upsample there
                hx0, hy0 = max(vx0 // 2 - 1, 0), max(vy0 // 2 - 1, 0)
                hx1, hy1 = min(vx1 // 2 + 1, half_w), min(vy1 // 2 + 1, half_h)
                size = (hx1 - hx0, hy1 - hy0)
                block = np.array([[1.0, 0.0, -hx0], [0.0, 1.0, -hy0], [0.0, 0.0, 1.0]]) @ half
                small = self._warp_wall(block, size, grey, t)
                up = cv2.resize(small, (2 * size[0], 2 * size[1]), interpolation=cv2.INTER_LINEAR)
                ox, oy = vx0 - 2 * hx0, vy0 - 2 * hy0
                rgb = np.ascontiguousarray(up[oy : oy + vy1 - vy0, ox : ox + vx1 - vx0])
        else:
            shift = np.array([[1.0, 0.0, -vx0], [0.0, 1.0, -vy0], [0.0, 0.0, 1.0]]) @ h_bg
            rgb = np.asarray(self._warp_wall(shift, (vx1 - vx0, vy1 - vy0), grey, t), np.uint8)
        return rgb

    def _warp_wall(
        self, tex_to_dst: FloatArray, size: tuple[int, int], grey: bool, t: float
    ) -> NDArray[np.uint8]:
        """The wall texture warped (bilinear) by ``tex_to_dst`` onto ``size`` pixels. In grey, from
        the texels under the output only (lit for time ``t``, see :class:`_GreyTexture`): the
        illumination's saturation is corrected on those texels, not on the whole wall."""
        assert self._background is not None
        texture = self._background
        if grey:
            if self._background_grey is None:
                self._background_grey = self._grey_texture(texture)
            crop = _texels_under(tex_to_dst, size, texture.shape)
            gain, offset = self._illumination(t)
            if crop is None:
                texture = self._background_grey.lit(gain, offset)
            else:
                x0, y0, _, _ = crop
                texture = self._background_grey.lit(gain, offset, crop)
                tex_to_dst = tex_to_dst @ np.array([[1.0, 0.0, x0], [0.0, 1.0, y0], [0.0, 0.0, 1.0]])
        return np.asarray(
            cv2.warpPerspective(
                texture,
                tex_to_dst,
                size,
                flags=cv2.INTER_LINEAR,
                borderMode=_wall_border(tex_to_dst, size, texture.shape),
            ),
            np.uint8,
        )

    def _level(self, homography: FloatArray) -> int:
        """The finest pyramid level whose texels span at least 1/sqrt(2) frame pixel at the template
        centre (so the bilinear warp never minifies by more than that: little aliasing, sharp)."""
        h = homography
        u, v = self._template_centre
        w = h[2, 0] * u + h[2, 1] * v + h[2, 2]
        x = (h[0, 0] * u + h[0, 1] * v + h[0, 2]) / w
        y = (h[1, 0] * u + h[1, 1] * v + h[1, 2]) / w
        jac = np.array(
            [[h[0, 0] - x * h[2, 0], h[0, 1] - x * h[2, 1]], [h[1, 0] - y * h[2, 0], h[1, 1] - y * h[2, 1]]]
        )
        scale = np.sqrt(abs(np.linalg.det(jac))) / abs(w)
        if not np.isfinite(scale) or scale <= 0:
            return 0
        level = int(np.floor(_LEVELS_PER_OCTAVE * np.log2(1.0 / scale)))
        return int(min(max(level, 0), len(self._tex_levels) - 1))

    def _grey_texture(self, rgb: NDArray[np.uint8]) -> _GreyTexture:
        """A :class:`_GreyTexture` of ``rgb`` prepared for this renderer's illumination range."""
        texture = _GreyTexture(rgb)
        ill = self.defects.illumination
        texture.prepare(
            (ill.gain - ill.gain_amplitude, ill.gain + ill.gain_amplitude),
            (ill.offset - ill.offset_amplitude, ill.offset + ill.offset_amplitude),
        )
        return texture

    def _illumination(self, t: float) -> tuple[float, float]:
        ill = self.defects.illumination
        phase = np.sin(2.0 * np.pi * t / ill.period_s)
        return ill.gain + ill.gain_amplitude * phase, ill.offset + ill.offset_amplitude * phase

    def _occluder_polygon(self, cam_from_obj: FloatArray, t: float) -> FloatArray | None:
        """Frame pixels (4, 2) of the occluder card at time t, or None (off / not in front)."""
        occ = self.defects.occluder
        if occ.fraction <= 0:
            return None
        area = abs(cv2.contourArea(self._template.astype(np.float32))) * occ.fraction
        height = np.sqrt(area / occ.aspect)
        width = occ.aspect * height
        lo, hi = self._template.min(axis=0), self._template.max(axis=0)
        sweep = max(0.0, (hi[0] - lo[0] - width) / 2.0)
        cu = (lo[0] + hi[0]) / 2.0 + sweep * np.sin(2.0 * np.pi * t / occ.period_s)
        cv = self._template_centre[1]
        px = np.array(
            [
                [cu - width / 2, cv - height / 2],
                [cu + width / 2, cv - height / 2],
                [cu + width / 2, cv + height / 2],
                [cu - width / 2, cv + height / 2],
            ]
        )
        pts = target_points_object(self.target, px)
        pts[:, 2] = -occ.gap_m  # the card floats gap_m in front of the target plane
        cam = pts @ cam_from_obj[:3, :3].T + cam_from_obj[:3, 3]
        if np.any(cam[:, 2] <= 1e-3):
            return None
        img = cam @ self.K.T
        return np.asarray(img[:, :2] / img[:, 2:3])

    def _blur(
        self,
        rgb: NDArray[np.uint8],
        world_from_camera: FloatArray,
        world_from_object: FloatArray,
        twist: FloatArray,
        corners: FloatArray,
        view: _Window,
        camera_from_object: FloatArray,
    ) -> None:
        """Blur the target's region in place along its image motion over the exposure (a line kernel);
        ``rgb`` covers ``view`` (frame pixels)."""
        half = self.defects.motion_blur_exposure_s / 2.0
        c = self._template_centre[None, :]
        if self._blur_below(camera_from_object, twist, 2.0 * half, 0.2):
            return  # the exact ends below would be < 0.25 px apart too: no blur
        ends = []
        for s in (-half, half):
            cam_from_obj = _rigid_inverse(world_from_camera @ se3_exp(twist, s)) @ world_from_object
            h = _normalised(plane_homography(self.K, cam_from_obj, self._obj_from_px))
            ends.append(_apply(h, c)[0][0])
        delta = ends[1] - ends[0]
        length = float(np.linalg.norm(delta))
        if length < 0.25 or not np.isfinite(length):
            return
        kernel = _line_kernel(delta)
        r = kernel.shape[0] // 2
        vx0, vy0, vx1, vy1 = view
        x0, y0 = np.floor(corners.min(axis=0)).astype(int) - r - 1
        x1, y1 = np.ceil(corners.max(axis=0)).astype(int) + r + 2
        x0, y0, x1, y1 = max(x0, vx0), max(y0, vy0), min(x1, vx1), min(y1, vy1)
        if x1 - x0 <= 2 * r or y1 - y0 <= 2 * r:
            return
        region = (slice(y0 - vy0, y1 - vy0), slice(x0 - vx0, x1 - vx0))
        rgb[region] = cv2.filter2D(rgb[region], -1, kernel, borderType=cv2.BORDER_REFLECT)

    def _blur_below(
        self,
        camera_from_object: FloatArray,
        twist: FloatArray,
        exposure_s: float,
        limit_px: float,
    ) -> bool:
        """Whether the template centre's image motion over the exposure is below ``limit_px`` to
        first order (camera twist ``[v; ω]``, camera frame: ``dP/dt = -(v + ω × P)``), so that the
        exact motion is below the 0.25 px at which :meth:`_blur` blurs (the second-order terms are
        ~|ω| T_e and |v| T_e / z of it, < 1 % for a hand or an arm, far below the 25 % margin)."""
        rot, t = camera_from_object[:3, :3], camera_from_object[:3, 3]
        x, y, z = (rot @ self._template_centre_object + t).tolist()
        if not z > 1e-3:
            return False
        v0, v1, v2, w0, w1, w2 = twist.tolist()
        # dP/dt = -(v + ω × P), written out (np.cross's dispatch costs more than the rest)
        dx, dy, dz = -(v0 + w1 * z - w2 * y), -(v1 + w2 * x - w0 * z), -(v2 + w0 * y - w1 * x)
        du = self.K[0, 0] * (dx * z - x * dz) / (z * z)
        dv = self.K[1, 1] * (dy * z - y * dz) / (z * z)
        length = math.hypot(du, dv) * exposure_s
        return math.isfinite(length) and length < limit_px

    def _depth(
        self, inv_depth: NDArray[np.float32], job: _DepthJob, view: _Window, step: int = 1
    ) -> NDArray[np.float32]:
        """Depth (h, w) float32 m from the inverse depth over ``view`` (frame pixels; every
        ``step``-th), with noise, 16-bit quantisation and holes (from the frame's draws in ``job``)."""
        d = self.defects
        vx0, vy0, vx1, vy1 = view
        scale = float(self.intrinsics.depth_scale)
        # depth in 16-bit units, scale / (1/z); OpenCV gives 0 for 1/z = 0 (caught below)
        units = np.asarray(cv2.divide(scale, inv_depth), np.float32)
        if d.depth_noise_k > 0:
            # σ(z) = k z² in metres is (k / scale) units² in units (the field is pre-scaled by it)
            assert job.depth_noise_offset is not None
            oy, ox = job.depth_noise_offset
            field = self._depth_noise[oy + vy0 : oy + vy1 : step, ox + vx0 : ox + vx1 : step]
            noise = cv2.multiply(units, field if step == 1 else np.ascontiguousarray(field))
            cv2.multiply(noise, units, dst=noise)
            cv2.add(units, noise, dst=units)
        # quantise as the 16-bit PNG stores it, then scale back in float32 exactly as the readers
        # do (units * float32(1 / depth_scale)), so a written and re-read frame is bit-identical
        np.round(units, out=units)
        lo, hi, _, _ = cv2.minMaxLoc(units)
        if lo <= 0 or hi > 65535:  # behind the camera or not storable in 16 bits
            units[(units <= 0) | (units > 65535)] = np.nan
        units *= np.float32(1.0 / scale)
        depth = units
        if d.depth_holes_fraction > 0:
            assert job.holes_cells is not None
            holes = self._holes(job, view, step)
            if step == 1:
                cv2.copyTo(self._nan_frame[vy0:vy1, vx0:vx1], holes, depth)
            else:
                depth[holes.view(bool)] = np.nan
        return depth.astype(np.float32, copy=False)

    def _holes_cells(self, rng: np.random.Generator) -> NDArray[np.float32]:
        """The frame's random blob grid (cells_y, cells_x) of the depth holes."""
        d = self.defects
        w_px, h_px = self.size
        cells = (max(2, round(w_px / d.depth_hole_size_px)), max(2, round(h_px / d.depth_hole_size_px)))
        return rng.random((cells[1], cells[0]), dtype=np.float32)

    def _holes(self, job: _DepthJob, view: _Window | None = None, step: int = 1) -> NDArray[np.uint8]:
        """Random blobs covering about ``depth_holes_fraction`` of the image: mask (H, W), or over
        ``view`` (frame pixels), 1 = hole. The blob field and its threshold are the whole frame's
        either way (so a view sees the whole frame's holes); only the comparison is cut to it."""
        if job.holes_field is None:
            d = self.defects
            field = job.holes_cells
            assert field is not None
            cells = (field.shape[1], field.shape[0])
            # bicubic to 4x the grid first (round blobs, cheap at that size), then bilinear to full size
            fine = cv2.resize(field, (4 * cells[0], 4 * cells[1]), interpolation=cv2.INTER_CUBIC)
            field = np.asarray(cv2.resize(fine, self.size, interpolation=cv2.INTER_LINEAR), np.float32)
            sample = field[::4, ::4].ravel()
            k = min(len(sample) - 1, int(d.depth_holes_fraction * len(sample)))
            job.holes_field = (field, float(np.partition(sample, k)[k]))
        field, threshold = job.holes_field
        if view is not None:
            x0, y0, x1, y1 = view
            field = field[y0:y1:step, x0:x1:step]
        return (field < np.float32(threshold)).view(np.uint8)

    @staticmethod
    def _sample_template(template: FloatArray) -> FloatArray:
        """About 4000 target pixels (n, 2) on a regular grid inside the template polygon."""
        area = abs(cv2.contourArea(template.astype(np.float32)))
        step = max(np.sqrt(area / 4000.0), 0.25)
        lo, hi = template.min(axis=0), template.max(axis=0)
        uu, vv = np.meshgrid(
            np.arange(lo[0] + step / 2, hi[0], step), np.arange(lo[1] + step / 2, hi[1], step)
        )
        grid = np.stack([uu.ravel(), vv.ravel()], axis=1)
        return np.asarray(grid[_inside_polygon(template, grid)])

    def _visible_fraction(self, homography: FloatArray, occluder_px: FloatArray | None) -> float:
        pts = self._template_samples
        if len(pts) == 0:
            return 0.0
        w_px, h_px = self.size
        if occluder_px is None:
            # the samples lie in the template's convex hull: when its vertices are all in front and
            # in the image, so is every sample (the hull maps to the hull of the mapped vertices)
            px, w = _apply(homography, self._template)
            if (
                np.all(w > 0)
                and px.min() >= -0.5
                and px[:, 0].max() <= w_px - 0.5
                and px[:, 1].max() <= h_px - 0.5
            ):
                return 1.0
        px, w = _apply(homography, pts)
        vis = (
            (w > 0)
            & (px[:, 0] >= -0.5)
            & (px[:, 0] <= w_px - 0.5)
            & (px[:, 1] >= -0.5)
            & (px[:, 1] <= h_px - 0.5)
        )
        if occluder_px is not None:
            vis &= ~_inside_convex(occluder_px, px)
        return float(vis.mean())


def _rigid_inverse(pose: FloatArray) -> FloatArray:
    """``geometry.invert_pose`` of one pose (4, 4), the same values, without its batch machinery."""
    rot_t = pose[:3, :3].T
    t = pose[:3, 3]
    out = np.zeros((4, 4))
    out[:3, :3] = rot_t
    out[:3, 3] = -(rot_t[:, 0] * t[0] + rot_t[:, 1] * t[1] + rot_t[:, 2] * t[2])
    out[3, 3] = 1.0
    return out


def _output_in_source(
    src_to_dst: FloatArray, dst_size: tuple[int, int]
) -> tuple[list[float], list[float]] | None:
    """Where the corner pixels of a ``dst_size`` output map in the source of the warp
    ``src_to_dst`` (x's and y's, through the adjugate, on Python floats: this runs for every
    frame's wall), or None when their homogeneous z's differ in sign (the output sees the plane's
    horizon). With z of one sign the output rectangle maps to the convex quad of these corners."""
    (a, b, c), (d, e, f), (g, h, i) = src_to_dst.tolist()
    # the adjugate: the inverse up to the factor 1 / det, which the division by z cancels
    inv = (e * i - f * h, c * h - b * i, b * f - c * e, f * g - d * i, a * i - c * g, c * d - a * f,
           d * h - e * g, b * g - a * h, a * e - b * d)  # fmt: skip
    w, ht = dst_size
    xs, ys, signs = [], [], set()
    for u, v in ((0.0, 0.0), (w - 1.0, 0.0), (w - 1.0, ht - 1.0), (0.0, ht - 1.0)):
        z = inv[6] * u + inv[7] * v + inv[8]
        if not z or z != z:
            return None
        signs.add(z > 0)
        xs.append((inv[0] * u + inv[1] * v + inv[2]) / z)
        ys.append((inv[3] * u + inv[4] * v + inv[5]) / z)
    return (xs, ys) if len(signs) == 1 else None


def _texels_under(
    src_to_dst: FloatArray, dst_size: tuple[int, int], src_shape: tuple[int, ...], margin: int = 3
) -> _Window | None:
    """The texture window ``(x0, y0, x1, y1)`` (texels, end exclusive) holding every texel that a
    bilinear warp by ``src_to_dst`` onto ``dst_size`` pixels reads, with ``margin`` texels to spare
    (clipped to the texture); None when the output sees the plane's horizon (use it all)."""
    src = _output_in_source(src_to_dst, dst_size)
    if src is None:
        return None
    x, y = src
    sh, sw = src_shape[:2]
    x0, y0 = max(math.floor(min(x)) - margin, 0), max(math.floor(min(y)) - margin, 0)
    x1, y1 = min(math.ceil(max(x)) + margin + 1, sw), min(math.ceil(max(y)) + margin + 1, sh)
    if x1 - x0 < 2 or y1 - y0 < 2:
        return None
    return (x0, y0, x1, y1)


def _wall_border(src_to_dst: FloatArray, dst_size: tuple[int, int], src_shape: tuple[int, ...]) -> int:
    """The border mode for warping the wall: BORDER_CONSTANT (OpenCV's fast path) when every output
    pixel's bilinear support lies inside the texture, so the border is never read and the result is
    that of BORDER_REFLECT (up to the kernels' fixed-point round-off); otherwise BORDER_REFLECT."""
    src = _output_in_source(src_to_dst, dst_size)
    if src is None:
        return cv2.BORDER_REFLECT
    x, y = src
    sh, sw = src_shape[:2]
    inside = min(x) >= 1.0 and min(y) >= 1.0 and max(x) <= sw - 2.0 and max(y) <= sh - 2.0
    return cv2.BORDER_CONSTANT if inside else cv2.BORDER_REFLECT


def _draw_over(
    tex: NDArray[np.uint8], opaque: NDArray[np.uint8] | None, src_to_dst: FloatArray, dst: NDArray[np.uint8]
) -> None:
    """Warp ``tex`` (bilinear) over ``dst`` (a view into the frame) in place, as BORDER_TRANSPARENT
    does: pixels whose bilinear support misses the texture keep ``dst``; pixels whose support straddles
    the texture's edge blend, the taps outside it taking ``dst``'s value (anti-aliased edges).

    Done with constant-border warps (OpenCV's fast path, 1.6x (grey) to 2.5x (RGBA) faster than
    BORDER_TRANSPARENT, whose kernel also rounds differently): the warp of the texture is its
    premultiplied colour and the warp of ``opaque`` (the texture with an opaque alpha channel
    (RGBA), or, for a grey texture, a 255 image of its size) the coverage ``a``, so ``dst = colour
    + (1 - a) dst``. ``opaque`` None: ``dst`` is black, where that is the colour warp itself."""
    size = (dst.shape[1], dst.shape[0])
    if opaque is None:
        cv2.warpPerspective(
            tex, src_to_dst, size, dst=dst, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT
        )
        return

    def warp(src: NDArray[np.uint8]) -> NDArray[np.uint8]:
        out = cv2.warpPerspective(
            src, src_to_dst, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT
        )
        return np.asarray(out, np.uint8)

    if tex.ndim == 2:
        colour, alpha = warp(tex), warp(opaque)
    else:
        warped = warp(opaque)
        alpha = np.asarray(cv2.extractChannel(warped, 3), np.uint8)
        colour = np.asarray(cv2.cvtColor(warped, cv2.COLOR_RGBA2RGB), np.uint8)
    cv2.copyTo(colour, (alpha == 255).view(np.uint8), dst)
    edge = cv2.findNonZero(cv2.inRange(alpha, 1, 254))
    if edge is not None:
        edge = edge.reshape(-1, 2)
        xs, ys = edge[:, 0], edge[:, 1]
        keep = (255.0 - alpha[ys, xs].astype(np.float32)) * np.float32(1.0 / 255.0)
        blend = colour[ys, xs] + (keep if colour.ndim == 2 else keep[:, None]) * dst[ys, xs]
        dst[ys, xs] = np.minimum(np.round(blend), 255.0).astype(np.uint8)


def _inside_polygon(poly: FloatArray, pts: FloatArray) -> NDArray[np.bool_]:
    """Which points (n, 2) lie inside the simple polygon (m, 2), by the even-odd crossing rule (as
    matplotlib's ``Path.contains_points`` for points off the boundary; importing matplotlib cost
    the renderer's set-up more than the rest of it)."""
    x, y = pts[:, 0][:, None], pts[:, 1][:, None]
    xi, yi = poly[:, 0][None, :], poly[:, 1][None, :]
    xj, yj = np.roll(poly[:, 0], -1)[None, :], np.roll(poly[:, 1], -1)[None, :]
    straddles = (yi > y) != (yj > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = xi + (y - yi) * (xj - xi) / (yj - yi)
    return np.asarray(np.count_nonzero(straddles & (x < x_cross), axis=1) % 2 == 1)


def _inside_convex(poly: FloatArray, pts: FloatArray) -> NDArray[np.bool_]:
    """Which points (n, 2) lie inside the convex polygon (m, 2) (either orientation)."""
    edges = np.roll(poly, -1, axis=0) - poly
    rel = pts[:, None, :] - poly[None, :, :]
    cross = edges[None, :, 0] * rel[:, :, 1] - edges[None, :, 1] * rel[:, :, 0]
    return np.asarray(np.all(cross >= 0, axis=1) | np.all(cross <= 0, axis=1))


def _line_kernel(delta: FloatArray) -> NDArray[np.float32]:
    """Normalised kernel (k, k) of a uniform line segment of extent ``delta`` (2,) px, centred."""
    length = float(np.linalg.norm(delta))
    r = int(np.ceil(length / 2.0)) + 1
    k = 2 * r + 1
    kernel = np.zeros((k, k), np.float64)
    n = max(8, int(np.ceil(4 * length)))
    s = (np.arange(n) + 0.5) / n - 0.5
    x = r + s * delta[0]
    y = r + s * delta[1]
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    np.add.at(kernel, (y0, x0), (1 - fx) * (1 - fy))
    np.add.at(kernel, (y0, x0 + 1), fx * (1 - fy))
    np.add.at(kernel, (y0 + 1, x0), (1 - fx) * fy)
    np.add.at(kernel, (y0 + 1, x0 + 1), fx * fy)
    return (kernel / kernel.sum()).astype(np.float32)
