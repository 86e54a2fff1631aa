"""``target.yaml``: the reference image, the template polygon and the target feature pixels.

When the file gives no ``features``, :func:`default_features` picks a well-spread set inside the
template: a 41x41 lattice over the template's bounding box, kept where the point lies at least
10% of the box's smaller side inside the polygon, then farthest-point sampling of
``DEFAULT_FEATURE_COUNT`` points starting from the lattice point nearest the polygon's centroid.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from numpy.typing import NDArray

from vscli.errors import TargetError
from vscli.recordings.sequence import Target
from vscli.runs import atomic_write_bytes, atomic_write_text

__all__ = ["DEFAULT_FEATURE_COUNT", "default_features", "load_target", "write_target"]

DEFAULT_FEATURE_COUNT = 9

FloatArray = NDArray[np.float64]


def default_features(template_px: FloatArray, count: int = DEFAULT_FEATURE_COUNT) -> FloatArray:
    """``count`` well-spread pixels (count, 2) ``[u, v]`` strictly inside the polygon ``template_px``."""
    poly = np.asarray(template_px, dtype=np.float64)
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    side = float(min(hi - lo))
    us = np.linspace(lo[0], hi[0], 41)
    vs = np.linspace(lo[1], hi[1], 41)
    grid = np.stack(np.meshgrid(us, vs), axis=-1).reshape(-1, 2)
    contour = poly.astype(np.float32).reshape(-1, 1, 2)
    dist = np.array([cv2.pointPolygonTest(contour, (float(u), float(v)), True) for u, v in grid])
    for margin in (0.1 * side, 0.02 * side, 1e-9):
        inside = grid[dist >= margin]
        if len(inside) >= count:
            break
    if len(inside) == 0:
        raise TargetError("template: expected a polygon with a non-empty interior")
    centroid = _polygon_centroid(poly)
    chosen = [int(np.argmin(np.linalg.norm(inside - centroid, axis=1)))]
    nearest = np.linalg.norm(inside - inside[chosen[0]], axis=1)
    while len(chosen) < min(count, len(inside)):
        nxt = int(np.argmax(nearest))
        chosen.append(nxt)
        nearest = np.minimum(nearest, np.linalg.norm(inside - inside[nxt], axis=1))
    return inside[chosen].copy()


def _polygon_centroid(poly: FloatArray) -> FloatArray:
    x, y = poly[:, 0], poly[:, 1]
    xs, ys = np.roll(x, -1), np.roll(y, -1)
    cross = x * ys - xs * y
    area = cross.sum() / 2.0
    if abs(area) < 1e-12:
        return poly.mean(axis=0)
    return np.array([((x + xs) * cross).sum(), ((y + ys) * cross).sum()]) / (6.0 * area)


def _points(data: Any, key: str, origin: Path, minimum: int) -> FloatArray:
    try:
        arr = np.asarray(data, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise TargetError(f"{origin}: {key}: expected a list of [u, v] pixel pairs") from err
    if arr.ndim != 2 or arr.shape[1] != 2 or len(arr) < minimum or not np.all(np.isfinite(arr)):
        raise TargetError(f"{origin}: {key}: expected at least {minimum} finite [u, v] pixel pairs")
    return arr


def load_target(path: Path) -> Target:
    """Read ``target.yaml`` (or the folder holding it): ``image`` (path relative to the file),
    ``template`` ``[[u, v], ...]`` (>= 3 vertices, target-image pixels), optional ``features``
    ``[[u, v], ...]`` inside the template (default: :func:`default_features`), optional
    ``size_m: [width, height]``. Raises TargetError with one line on any problem."""
    path = Path(path)
    if path.is_dir():
        path = path / "target.yaml"
    if not path.is_file():
        raise TargetError(f"{path}: target file not found")
    from vscli.config.base import load_yaml
    from vscli.errors import ConfigError

    try:
        data = load_yaml(path.read_text(encoding="utf-8"), str(path))
    except (ConfigError, UnicodeDecodeError) as err:
        raise TargetError(str(err) if isinstance(err, ConfigError) else f"{path}: not valid YAML") from err
    if not isinstance(data, dict):
        raise TargetError(f"{path}: expected a mapping with keys image, template, features")
    unknown = set(data) - {"image", "template", "features", "size_m"}
    if unknown:
        raise TargetError(
            f"{path}: {sorted(unknown)[0]}: unknown key (expected image, template, features, size_m)"
        )
    if not isinstance(data.get("image"), str):
        raise TargetError(f"{path}: image: expected the path of the target image, relative to the file")
    image_path = path.parent / data["image"]
    if not image_path.is_file():
        raise TargetError(f"{path}: image: file not found: {image_path}")
    bgr = cv2.imread(str(image_path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise TargetError(f"{path}: image: cannot decode {image_path} as an image")
    rgb = np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), dtype=np.uint8)
    if "template" not in data:
        raise TargetError(f"{path}: template: expected a polygon [[u, v], ...] of at least 3 vertices")
    template = _points(data["template"], "template", path, 3)
    problem = polygon_problem(template)
    if problem is not None:
        raise TargetError(f"{path}: template: {problem}")
    h, w = rgb.shape[:2]
    if np.any(template < -0.5) or np.any(template[:, 0] > w - 0.5) or np.any(template[:, 1] > h - 0.5):
        raise TargetError(f"{path}: template: expected vertices inside the {w}x{h} image")
    if data.get("features") is None:
        features = default_features(template)
    else:
        features = _points(data["features"], "features", path, 1)
        contour = template.astype(np.float32).reshape(-1, 1, 2)
        for i, (u, v) in enumerate(features):
            if cv2.pointPolygonTest(contour, (float(u), float(v)), False) < 0:
                raise TargetError(
                    f"{path}: features[{i}]: expected a pixel inside the template, got [{u}, {v}]"
                )
    size_m = data.get("size_m")
    size: tuple[float, float] | None = None
    if size_m is not None:
        numbers = isinstance(size_m, list) and len(size_m) == 2
        numbers = numbers and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in size_m)
        if not numbers or not all(math.isfinite(v) and v > 0 for v in size_m):
            raise TargetError(f"{path}: size_m: expected [width, height] in metres (> 0), got {size_m!r}")
        size = (float(size_m[0]), float(size_m[1]))
    return Target(image=rgb, template_px=template, features_px=features, source=path, size_m=size)


MAX_TEMPLATE_VERTICES = 1000


def polygon_problem(points: Any, *, check_area: bool = True) -> str | None:
    """Why ``points`` (V, 2) px is not a simple polygon (self-intersecting, zero area unless
    ``check_area`` is off, too many vertices), or None. Every pair of non-adjacent edges is tested
    for contact."""
    pts = np.asarray(points, dtype=float)
    n = len(pts)
    if n > MAX_TEMPLATE_VERTICES:
        return f"expected at most {MAX_TEMPLATE_VERTICES} vertices, got {n}"
    a, b = pts, np.roll(pts, -1, axis=0)
    i, j = np.triu_indices(n, k=2)
    keep = ~((i == 0) & (j == n - 1))  # the last edge meets the first at vertex 0
    i, j = i[keep], j[keep]

    def side(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        return np.sign((q[:, 0] - p[:, 0]) * (r[:, 1] - p[:, 1]) - (q[:, 1] - p[:, 1]) * (r[:, 0] - p[:, 0]))

    p1, p2, q1, q2 = a[i], b[i], a[j], b[j]
    d1, d2, d3, d4 = side(q1, q2, p1), side(q1, q2, p2), side(p1, p2, q1), side(p1, p2, q2)
    crossing = (d1 * d2 < 0) & (d3 * d4 < 0)

    def on(p: np.ndarray, q: np.ndarray, r: np.ndarray, d: np.ndarray) -> np.ndarray:
        inside = (np.minimum(p, q) <= r) & (r <= np.maximum(p, q))
        return (d == 0) & inside.all(axis=1)

    touching = on(q1, q2, p1, d1) | on(q1, q2, p2, d2) | on(p1, p2, q1, d3) | on(p1, p2, q2, d4)
    bad = crossing | touching
    if bad.any():
        k = int(np.argmax(bad))
        return f"expected a simple polygon, edges {int(i[k])} and {int(j[k])} intersect"
    area = 0.5 * abs(float(np.sum(a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1])))
    if check_area and not area > 1e-9:
        return "expected a polygon of non-zero area"
    return None


def write_target(target: Target, folder: Path, *, image_name: str = "target.png") -> Path:
    """Write ``target.yaml`` and the target image (lossless PNG) into ``folder``; return the yaml path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    ok, png = cv2.imencode(".png", cv2.cvtColor(np.ascontiguousarray(target.image), cv2.COLOR_RGB2BGR))
    if not ok:
        raise TargetError(f"{folder / image_name}: cannot encode the target image as PNG")
    atomic_write_bytes(folder / image_name, png.tobytes())
    data: dict[str, Any] = {
        "image": image_name,
        "template": [[float(u), float(v)] for u, v in target.template_px],
        "features": [[float(u), float(v)] for u, v in target.features_px],
    }
    if target.size_m is not None:
        data["size_m"] = [float(target.size_m[0]), float(target.size_m[1])]
    out = folder / "target.yaml"
    atomic_write_text(out, yaml.safe_dump(data, sort_keys=False, default_flow_style=None))
    return out
