"""The synthetic target: texture, template polygon, features and their metric placement.

Target pixel ``(u, v)`` lies at ``((u - W/2) ρ, (v - H/2) ρ, 0)`` in the object frame, with
``ρ = width_m / W`` metres per target pixel (docs/conventions.md).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from vscli.errors import TargetError
from vscli.recordings.sequence import Target
from vscli.scene.config import TargetConfig

__all__ = [
    "BUILTIN_TEXTURE",
    "build_target",
    "default_features",
    "default_template",
    "load_texture",
    "metres_per_pixel",
    "object_from_target_px",
    "target_points_object",
]

BUILTIN_TEXTURE = "graffiti.png"
FloatArray = NDArray[np.float64]


def load_texture(spec: str | Path) -> NDArray[np.uint8]:
    """The target image (H, W, 3) uint8 RGB: ``"builtin"`` (the shipped photograph) or an image path."""
    if str(spec) == "builtin":
        data = (resources.files("vscli.scene") / "data" / BUILTIN_TEXTURE).read_bytes()
        bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
        source = f"builtin texture {BUILTIN_TEXTURE}"
    else:
        path = Path(spec)
        if not path.is_file():
            raise TargetError(f"{path}: target.texture: image file not found")
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        source = str(path)
    if bgr is None:
        raise TargetError(f"{source}: target.texture: not a readable image")
    return np.ascontiguousarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))


def default_template(width: int, height: int, inset: float = 0.1) -> FloatArray:
    """A quad (4, 2) ``[u, v]`` inset by ``inset`` of the size from each border of the target image."""
    u0, u1 = inset * width, (1.0 - inset) * width - 1.0
    v0, v1 = inset * height, (1.0 - inset) * height - 1.0
    return np.array([[u0, v0], [u1, v0], [u1, v1], [u0, v1]])


def default_features(template_px: ArrayLike, n: int = 6) -> FloatArray:
    """``n`` well-spread pixels (n, 2) inside the template polygon (M, 2): the same choice as for a
    recorded ``target.yaml`` without features (:func:`vscli.recordings.target.default_features`)."""
    from vscli.recordings.target import default_features as recorded_default

    return recorded_default(np.asarray(template_px, dtype=float).reshape(-1, 2), n)


def metres_per_pixel(target: Target) -> float:
    """ρ, metres per target pixel (the target must know its ``size_m``)."""
    if target.size_m is None:
        raise TargetError("target: size_m: expected the metric size of the target image for rendering")
    return float(target.size_m[0]) / target.image.shape[1]


def object_from_target_px(target: Target) -> FloatArray:
    """The 4x3 matrix mapping homogeneous target pixels ``[u, v, 1]`` to object points ``[x, y, 0, 1]``."""
    rho = metres_per_pixel(target)
    h, w = target.image.shape[:2]
    return np.array(
        [[rho, 0.0, -w / 2.0 * rho], [0.0, rho, -h / 2.0 * rho], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    )


def target_points_object(target: Target, target_px: ArrayLike) -> FloatArray:
    """Object-frame points (n, 3) in metres of target pixels (n, 2) ``[u, v]`` (on the plane z = 0)."""
    px = np.asarray(target_px, dtype=float).reshape(-1, 2)
    hom = np.concatenate([px, np.ones((len(px), 1))], axis=1)
    return (object_from_target_px(target) @ hom.T).T[:, :3]


def _check_inside(image: NDArray[np.uint8], template: FloatArray, features: FloatArray) -> None:
    h, w = image.shape[:2]
    if np.any(template < -0.5) or np.any(template[:, 0] > w - 0.5) or np.any(template[:, 1] > h - 0.5):
        raise TargetError(f"target.template: expected vertices inside the {w}x{h} target image")
    contour = template.astype(np.float32).reshape(-1, 1, 2)
    for u, v in features:
        if cv2.pointPolygonTest(contour, (float(u), float(v)), False) < 0:
            raise TargetError(f"target.features: [{u:g}, {v:g}] is outside the template polygon")


def build_target(cfg: TargetConfig) -> Target:
    """The :class:`Target` of a scene: texture, template, features and metric size."""
    image = load_texture(cfg.texture)
    h, w = image.shape[:2]
    template = default_template(w, h) if cfg.template is None else np.asarray(cfg.template, dtype=float)
    if cfg.template is not None and abs(cv2.contourArea(template.astype(np.float32))) <= 0:
        raise TargetError("target.template: the polygon has no area")
    features = (
        default_features(template, cfg.n_features)
        if cfg.features is None
        else np.asarray(cfg.features, float)
    )
    _check_inside(image, template, features)
    rho = cfg.width_m / w
    source = None if cfg.texture == "builtin" else Path(cfg.texture)
    return Target(
        image=image,
        template_px=template,
        features_px=features.reshape(-1, 2),
        source=source,
        size_m=(cfg.width_m, h * rho),
    )
