"""Poses recovered from point sets: the object pose from its feature points seen in the camera.

A planar target's feature points are known in the object frame (docs/conventions.md, target
frame); the tracker lifts them to 3D in the camera frame by intersecting the rays of the tracked
homography with the plane fitted to the depth (MODEL.md section 3, "plane + H"). The rigid motion
that maps the first set onto the second is the estimated ``camera_from_object``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from vscli import reference
from vscli.errors import SimulationError

__all__ = ["fit_rigid", "fit_rigid_series", "project"]

FloatArray = NDArray[np.float64]


def fit_rigid(src: FloatArray, dst: FloatArray, *, with_scale: bool = False) -> FloatArray | None:
    """Least-squares rigid motion (4, 4) ``[R t]`` with ``dst ≈ R src + t`` for matched points (n, 3)
    (Kabsch). With ``with_scale`` it also fits a scale, ``dst ≈ s R src + t`` (Umeyama), for a target
    of unknown metric size; the pose returned is still ``[R t]``.

    Rows with a NaN in either set are ignored; returns None with fewer than 3 usable points or
    when they are (nearly) collinear.
    """
    src = np.asarray(src, float).reshape(-1, 3)
    dst = np.asarray(dst, float).reshape(-1, 3)
    use = np.all(np.isfinite(src), axis=1) & np.all(np.isfinite(dst), axis=1)
    if use.sum() < 3:
        return None
    a, b = src[use], dst[use]
    if not with_scale:
        try:
            rot, p = reference.fit_rigid(a, b)  # the reference's own Kabsch fit, eq. (16)
        except SimulationError:  # collinear: the rotation about the line is free
            return None
        out = np.eye(4)
        out[:3, :3], out[:3, 3] = rot, p
        return out
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    a0, b0 = a - ca, b - cb
    sv_a = np.linalg.svd(a0, compute_uv=False)
    if sv_a[1] <= 1e-9 * max(sv_a[0], 1e-300):  # collinear: the rotation about the line is free
        return None
    u, sv, vt = np.linalg.svd(b0.T @ a0)
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    corr = np.diag([1.0, 1.0, d])
    rot = u @ corr @ vt
    scale = float(np.trace(np.diag(sv) @ corr) / np.sum(a0**2))
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = cb - scale * rot @ ca
    return out


def fit_rigid_series(src: FloatArray, dst: FloatArray, *, with_scale: bool = False) -> FloatArray:
    """:func:`fit_rigid` of fixed points ``src`` (n, 3) to each row of ``dst`` (N, n, 3):
    poses (N, 4, 4), NaN where a frame has too few usable points."""
    src = np.asarray(src, float).reshape(-1, 3)
    dst = np.asarray(dst, float).reshape(len(dst), -1, 3)
    out = np.full((len(dst), 4, 4), np.nan)
    complete = np.all(np.isfinite(dst), axis=(1, 2)) & bool(np.all(np.isfinite(src)))
    if not with_scale and complete.any() and fit_rigid(src, src) is not None:
        # frames with every point: one batched Kabsch (the same fit, without a Python loop)
        ca = src.mean(axis=0)
        b = dst[complete]
        cb = b.mean(axis=1)
        cov = np.einsum("kni,nj->kij", b - cb[:, None], src - ca)
        u, _, vt = np.linalg.svd(cov)
        d = np.sign(np.linalg.det(u @ vt))
        d[d == 0] = 1.0
        u[:, :, 2] *= d[:, None]
        rot = u @ vt
        out[complete, :3, :3] = rot
        out[complete, :3, 3] = cb - rot @ ca
        out[complete, 3] = [0.0, 0.0, 0.0, 1.0]
    else:
        complete[:] = False
    for k in np.flatnonzero(~complete):
        pose = fit_rigid(src, dst[k], with_scale=with_scale)
        if pose is not None:
            out[k] = pose
    return out


def project(points: FloatArray, K: FloatArray) -> FloatArray:
    """Pixels (..., 2) ``[u, v]`` of camera-frame points (..., 3) m through the pinhole ``K`` (3, 3);
    NaN for points at or behind the camera."""
    pts = np.asarray(points, float)
    z = pts[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * pts[..., 0] / z + K[0, 2]
        v = K[1, 1] * pts[..., 1] / z + K[1, 2]
    out = np.stack([u, v], axis=-1)
    out[~(z > 0)] = np.nan
    return out
