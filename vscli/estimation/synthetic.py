"""Ideal 3D features under exact rigid motion, for tests, benchmarks and studies of the EKF.

The camera moves relative to the object with a piecewise-constant body twist (zero-order hold);
``object_from_camera`` advances as ``object_from_camera · exp(T·twist)`` (``vscli.geometry``) and
the features are the object's points expressed in the camera frame. No sampled-data model is
involved, so these are an independent oracle for the filter's process model (20).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vscli.geometry import invert_pose, se3_exp

__all__ = ["orbit_twist", "rigid_motion_features", "square_target"]

FloatArray = NDArray[np.float64]


def square_target(n: int = 4, half_size_m: float = 0.1) -> FloatArray:
    """n points (n, 3) on the object's plane z = 0 (m): the 4 corners of a square first, then
    points on a circle of radius ``half_size_m`` (a well-spread planar target)."""
    corners = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]) * half_size_m
    if n <= 4:
        xy = corners[:n]
    else:
        angle = 2.0 * np.pi * (np.arange(n - 4) + 0.5) / (n - 4)
        ring = 0.7 * half_size_m * np.stack([np.cos(angle), np.sin(angle)], axis=1)
        xy = np.concatenate([corners, ring])
    return np.concatenate([xy, np.zeros((len(xy), 1))], axis=1)


def orbit_twist(omega: ArrayLike, centre_camera: ArrayLike) -> FloatArray:
    """Body twist (6,) rotating the camera by ``omega`` (rad/s, camera frame) about the point
    ``centre_camera`` (m, camera frame), which then stays still in the image: ``v = c × ω``."""
    w = np.asarray(omega, dtype=float)
    c = np.asarray(centre_camera, dtype=float)
    return np.concatenate([np.cross(c, w), w])


def rigid_motion_features(
    points_object: ArrayLike,
    object_from_camera0: ArrayLike,
    twists: ArrayLike,
    periods_s: ArrayLike,
) -> tuple[FloatArray, FloatArray]:
    """Features seen from a camera moving with a zero-order-hold relative twist.

    ``points_object`` (n, 3) m in the object frame; ``object_from_camera0`` (4, 4) the start pose;
    ``twists`` (K, 6) the camera's body twist relative to the object over each period (m/s,
    rad/s, camera frame); ``periods_s`` (K,) their lengths. Returns the features (K+1, n, 3) in m,
    camera frame, and the poses ``object_from_camera`` (K+1, 4, 4).
    """
    pts = np.asarray(points_object, dtype=float)
    tw = np.asarray(twists, dtype=float).reshape(-1, 6)
    periods = np.broadcast_to(np.asarray(periods_s, dtype=float), (len(tw),))
    poses = np.empty((len(tw) + 1, 4, 4))
    poses[0] = np.asarray(object_from_camera0, dtype=float)
    for k in range(len(tw)):
        poses[k + 1] = poses[k] @ se3_exp(tw[k], float(periods[k]))
    cam_from_obj = invert_pose(poses)
    s = np.einsum("kab,nb->kna", cam_from_obj[:, :3, :3], pts) + cam_from_obj[:, None, :3, 3]
    return np.asarray(s), poses
