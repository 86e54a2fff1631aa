"""Rigid-motion conventions used across vscli (see ``docs/conventions.md``).

- Poses are 4x4 homogeneous matrices named ``<to>_from_<from>``: ``world_from_camera`` maps
  camera coordinates to world coordinates (it is the camera pose in the world).
- Quaternions are ``(x, y, z, w)`` at every boundary (TUM, ROS, SciPy order).
- Twists are body twists ``[vx, vy, vz, wx, wy, wz]`` (m/s, rad/s) in the moving frame; a pose moves
  under a constant body twist as ``world_from_camera @ exp(twist * dt)``.
- Camera frames are OpenCV optical frames: x right, y down, z forward.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

# scipy.spatial.transform is imported in the functions that use it: importing it loads all of
# scipy.spatial (~0.3-0.6 s), which a report or `vscli --help` never needs (docs/performance.md).

__all__ = [
    "body_twist_between",
    "check_pose",
    "invert_pose",
    "pose_from_tq",
    "se3_exp",
    "se3_log",
    "tq_from_pose",
]

FloatArray = NDArray[np.float64]

#: Suffixes of twist columns in every table and file, in twist order (m/s, then rad/s).
TWIST_COMPONENTS = ("vx", "vy", "vz", "wx", "wy", "wz")


def check_pose(pose: ArrayLike, name: str = "pose", atol: float = 1e-6) -> FloatArray:
    """Return ``pose`` as a (4, 4) float array, or raise ``ValueError`` if it is not rigid."""
    arr = np.asarray(pose, dtype=float)
    if arr.shape != (4, 4):
        raise ValueError(f"{name}: expected shape (4, 4), got {arr.shape}")
    rot = arr[:3, :3]
    if not np.allclose(rot.T @ rot, np.eye(3), atol=atol) or np.linalg.det(rot) < 0:
        raise ValueError(f"{name}: expected a rotation in the upper-left 3x3 block")
    if not np.allclose(arr[3], [0.0, 0.0, 0.0, 1.0], atol=atol):
        raise ValueError(f"{name}: expected a last row [0, 0, 0, 1], got {arr[3].tolist()}")
    return arr


def pose_from_tq(t: ArrayLike, q_xyzw: ArrayLike) -> FloatArray:
    """Pose(s) from translation (..., 3) in m and quaternion (..., 4) in xyzw order -> (..., 4, 4)."""
    from scipy.spatial.transform import Rotation

    t = np.asarray(t, dtype=float)
    q = np.asarray(q_xyzw, dtype=float)
    batch = t.shape[:-1]
    out = np.zeros((*batch, 4, 4))
    out[..., :3, :3] = Rotation.from_quat(q.reshape(-1, 4)).as_matrix().reshape((*batch, 3, 3))
    out[..., :3, 3] = t
    out[..., 3, 3] = 1.0
    return out


def tq_from_pose(pose: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Translation (..., 3) in m and quaternion (..., 4) xyzw of pose(s) (..., 4, 4)."""
    from scipy.spatial.transform import Rotation

    arr = np.asarray(pose, dtype=float)
    batch = arr.shape[:-2]
    q = Rotation.from_matrix(arr[..., :3, :3].reshape(-1, 3, 3)).as_quat().reshape((*batch, 4))
    return arr[..., :3, 3].copy(), q


def invert_pose(pose: ArrayLike) -> FloatArray:
    """Inverse of rigid transform(s) (..., 4, 4): ``a_from_b`` -> ``b_from_a``."""
    arr = np.asarray(pose, dtype=float)
    out = np.zeros_like(arr)
    rot_t = np.swapaxes(arr[..., :3, :3], -1, -2)
    out[..., :3, :3] = rot_t
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", rot_t, arr[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def _skew(a: FloatArray) -> FloatArray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def se3_exp(twist: ArrayLike, dt: float = 1.0) -> FloatArray:
    """Rigid motion ``exp(dt * [v; w]^)`` (4, 4) of a constant body twist (6,) over ``dt`` s."""
    xi = np.asarray(twist, dtype=float).reshape(6) * dt
    v, w = xi[:3], xi[3:]
    theta = float(np.linalg.norm(w))
    wx = _skew(w)
    if theta < 1e-6:
        # series to third order; exact to ~1e-19 at this size
        rot = np.eye(3) + wx + wx @ wx / 2.0
        jac = np.eye(3) + wx / 2.0 + wx @ wx / 6.0
    else:
        a = np.sin(theta) / theta
        b = (1.0 - np.cos(theta)) / theta**2
        c = (theta - np.sin(theta)) / theta**3
        rot = np.eye(3) + a * wx + b * wx @ wx
        jac = np.eye(3) + b * wx + c * wx @ wx
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = jac @ v
    return out


def se3_log(pose: ArrayLike) -> FloatArray:
    """Body twist (6,) ``[v; w]`` with ``se3_exp(twist) == pose`` (rotation angle below pi)."""
    from scipy.spatial.transform import Rotation

    arr = np.asarray(pose, dtype=float)
    w = Rotation.from_matrix(arr[:3, :3]).as_rotvec()
    theta = float(np.linalg.norm(w))
    wx = _skew(w)
    if theta < 1e-6:
        jac_inv = np.eye(3) - wx / 2.0 + wx @ wx / 12.0
    else:
        half = theta / 2.0
        coef = (1.0 - half * np.cos(half) / np.sin(half)) / theta**2
        jac_inv = np.eye(3) - wx / 2.0 + coef * wx @ wx
    return np.concatenate([jac_inv @ arr[:3, 3], w])


def body_twist_between(a_from_b0: ArrayLike, a_from_b1: ArrayLike, dt: float) -> FloatArray:
    """Constant body twist (6,) of frame b that moves pose ``a_from_b0`` to ``a_from_b1`` in ``dt`` s."""
    rel = invert_pose(a_from_b0) @ np.asarray(a_from_b1, dtype=float)
    return se3_log(rel) / dt
