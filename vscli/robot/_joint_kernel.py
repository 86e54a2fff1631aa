"""Compiled (numba) kernel of the 1 kHz joint-velocity loop of :class:`vscli.robot.RobotModel`.

Forward kinematics and the camera-frame (pinocchio ``LOCAL``) Jacobian of a chain of 1-DoF joints,
written out from the joint placements, axes and frame placement of the pinocchio model the URDF
loads (:func:`chain_of`), and the whole low-level loop of one vision period in one call: per
substep the pose, the Jacobian, ``q̇ = Jᵀ (J Jᵀ + μ² I)⁻¹ [v; ω]`` by a 6x6 Cholesky solve, the
speed scaling, the first-order lag, the integration and the position limits — the arithmetic of
:meth:`vscli.robot.RobotModel.joint_velocity_loop_reference`, to round-off (tested against
pinocchio and that loop to 1e-12 in ``tests/robot/test_joint_kernel.py``).

Compiled with ``cache=True``: the first call in a fresh install compiles (seconds, once; numba
keeps the machine code in ``__pycache__`` or its user cache directory), later processes load it.
This module imports numba; :mod:`vscli.robot.kinematics` imports it only when an arm runs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from vscli._lapack import cython_tables_for_numba

__all__ = ["Chain", "bounds_of", "camera_limits", "chain_of", "fk_jacobian", "joint_loop"]

FloatArray = NDArray[np.float64]

# before numba loads this module's first kernel: its BLAS check without all of scipy.linalg
cython_tables_for_numba()

# joint kinds of the chain arrays
REVOLUTE = 0
PRISMATIC = 1
_KINDS = {
    "JointModelRX": (REVOLUTE, (1.0, 0.0, 0.0)),
    "JointModelRY": (REVOLUTE, (0.0, 1.0, 0.0)),
    "JointModelRZ": (REVOLUTE, (0.0, 0.0, 1.0)),
    "JointModelPX": (PRISMATIC, (1.0, 0.0, 0.0)),
    "JointModelPY": (PRISMATIC, (0.0, 1.0, 0.0)),
    "JointModelPZ": (PRISMATIC, (0.0, 0.0, 1.0)),
}


@dataclass(frozen=True, eq=False)
class Chain:
    """The kinematic tree as arrays (joint 0 is pinocchio's universe): ``parents`` (nj,),
    ``placements`` (nj, 4, 4) ``parent_from_joint`` at q = 0, ``axes`` (nj, 3) unit axis in the
    joint frame, ``kinds`` (nj,) 0 revolute / 1 prismatic, ``idx_q`` (nj,) index of the joint's
    coordinate in q, ``support`` (nj,) 1 for the joints that move the camera, ``cam_joint`` the
    joint carrying the camera frame and ``cam_placement`` (4, 4) ``joint_from_camera``."""

    parents: NDArray[np.int64]
    placements: FloatArray
    axes: FloatArray
    kinds: NDArray[np.int64]
    idx_q: NDArray[np.int64]
    support: NDArray[np.int64]
    cam_joint: int
    cam_placement: FloatArray


def chain_of(model: Any, frame_id: int) -> Chain | None:
    """The :class:`Chain` of a pinocchio model and the frame ``frame_id``, or None when a joint is
    not a 1-DoF revolute or prismatic joint (the caller keeps pinocchio's loop then)."""
    nj = int(model.njoints)
    parents = np.zeros(nj, dtype=np.int64)
    placements = np.zeros((nj, 4, 4))
    placements[0] = np.eye(4)
    axes = np.zeros((nj, 3))
    kinds = np.zeros(nj, dtype=np.int64)
    idx_q = np.zeros(nj, dtype=np.int64)
    for i in range(1, nj):
        joint = model.joints[i]
        name = joint.shortname()
        if name in _KINDS:
            kind, axis = _KINDS[name]
        elif name in ("JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"):
            kind = REVOLUTE if name == "JointModelRevoluteUnaligned" else PRISMATIC
            ax, ay, az = (float(a) for a in joint.extract().axis)
            axis = (ax, ay, az)
        else:
            return None
        if joint.nq != 1 or joint.nv != 1:
            return None
        parents[i] = int(model.parents[i])
        placements[i] = np.asarray(model.jointPlacements[i].homogeneous)
        axes[i] = axis
        kinds[i] = kind
        idx_q[i] = int(joint.idx_q)
    frame = model.frames[frame_id]
    cam_joint = int(frame.parentJoint)
    support = np.zeros(nj, dtype=np.int64)
    for j in model.supports[cam_joint]:
        if int(j) > 0:
            support[int(j)] = 1
    return Chain(
        parents, placements, axes, kinds, idx_q, support, cam_joint, np.asarray(frame.placement.homogeneous)
    )


@njit(cache=True)
def _fk_jac(  # pragma: no cover - compiled; tested through fk_jacobian and joint_loop
    q: FloatArray,
    parents: NDArray[np.int64],
    placements: FloatArray,
    axes: FloatArray,
    kinds: NDArray[np.int64],
    idx_q: NDArray[np.int64],
    support: NDArray[np.int64],
    cam_joint: int,
    cam_placement: FloatArray,
    omi: FloatArray,
    pose: FloatArray,
    jac: FloatArray,
) -> None:
    """``base_from_camera(q)`` into ``pose`` (4, 4) and the LOCAL camera Jacobian into ``jac``
    (6, nq); ``omi`` (nj, 4, 4) is workspace (base_from_joint of every joint)."""
    nj = parents.shape[0]
    m = np.empty((3, 4))
    loc = np.empty((3, 4))
    for i in range(4):
        for j in range(4):
            omi[0, i, j] = 1.0 if i == j else 0.0
    for k in range(1, nj):
        p = parents[k]
        # parent_from_joint(q) = placement · motion(q): rotation about / translation along the axis
        ax, ay, az = axes[k, 0], axes[k, 1], axes[k, 2]
        x = q[idx_q[k]]
        if kinds[k] == 0:
            c, s = np.cos(x), np.sin(x)
            t = 1.0 - c
            m[0, 0], m[0, 1], m[0, 2] = c + t * ax * ax, t * ax * ay - s * az, t * ax * az + s * ay
            m[1, 0], m[1, 1], m[1, 2] = t * ax * ay + s * az, c + t * ay * ay, t * ay * az - s * ax
            m[2, 0], m[2, 1], m[2, 2] = t * ax * az - s * ay, t * ay * az + s * ax, c + t * az * az
            m[0, 3] = m[1, 3] = m[2, 3] = 0.0
        else:
            for i in range(3):
                for j in range(3):
                    m[i, j] = 1.0 if i == j else 0.0
            m[0, 3], m[1, 3], m[2, 3] = x * ax, x * ay, x * az
        # local = placement · m (4x4 rigid, last row 0 0 0 1)
        for i in range(3):
            for j in range(4):
                acc = placements[k, i, 0] * m[0, j] + placements[k, i, 1] * m[1, j]
                acc += placements[k, i, 2] * m[2, j]
                if j == 3:
                    acc += placements[k, i, 3]
                loc[i, j] = acc
        for i in range(3):
            for j in range(4):
                acc = omi[p, i, 0] * loc[0, j] + omi[p, i, 1] * loc[1, j] + omi[p, i, 2] * loc[2, j]
                if j == 3:
                    acc += omi[p, i, 3]
                omi[k, i, j] = acc
        omi[k, 3, 0] = omi[k, 3, 1] = omi[k, 3, 2] = 0.0
        omi[k, 3, 3] = 1.0
    cj = cam_joint
    for i in range(3):
        for j in range(4):
            acc = omi[cj, i, 0] * cam_placement[0, j] + omi[cj, i, 1] * cam_placement[1, j]
            acc += omi[cj, i, 2] * cam_placement[2, j]
            if j == 3:
                acc += omi[cj, i, 3]
            pose[i, j] = acc
    pose[3, 0] = pose[3, 1] = pose[3, 2] = 0.0
    pose[3, 3] = 1.0
    px, py, pz = pose[0, 3], pose[1, 3], pose[2, 3]
    nq = jac.shape[1]
    for c in range(nq):
        for r in range(6):
            jac[r, c] = 0.0
    for k in range(1, nj):
        if support[k] == 0:
            continue
        ax, ay, az = axes[k, 0], axes[k, 1], axes[k, 2]
        # the joint axis in the base frame
        wx = omi[k, 0, 0] * ax + omi[k, 0, 1] * ay + omi[k, 0, 2] * az
        wy = omi[k, 1, 0] * ax + omi[k, 1, 1] * ay + omi[k, 1, 2] * az
        wz = omi[k, 2, 0] * ax + omi[k, 2, 1] * ay + omi[k, 2, 2] * az
        if kinds[k] == 0:
            # v = w × (p_camera - o_joint), ω = w
            dx, dy, dz = px - omi[k, 0, 3], py - omi[k, 1, 3], pz - omi[k, 2, 3]
            vx, vy, vz = wy * dz - wz * dy, wz * dx - wx * dz, wx * dy - wy * dx
            ox, oy, oz = wx, wy, wz
        else:
            vx, vy, vz = wx, wy, wz
            ox = oy = oz = 0.0
        c = idx_q[k]
        # camera frame: Rᵀ of the base-frame twist at the camera origin
        for r in range(3):
            jac[r, c] = pose[0, r] * vx + pose[1, r] * vy + pose[2, r] * vz
            jac[3 + r, c] = pose[0, r] * ox + pose[1, r] * oy + pose[2, r] * oz


def fk_jacobian(chain: Chain, q: FloatArray, nq: int) -> tuple[FloatArray, FloatArray]:
    """``base_from_camera(q)`` (4, 4) and the camera-frame Jacobian (6, nq) from the kernel."""
    omi = np.empty((chain.parents.shape[0], 4, 4))
    pose = np.empty((4, 4))
    jac = np.empty((6, nq))
    _fk_jac(
        np.ascontiguousarray(q, dtype=np.float64),
        chain.parents,
        chain.placements,
        chain.axes,
        chain.kinds,
        chain.idx_q,
        chain.support,
        chain.cam_joint,
        chain.cam_placement,
        omi,
        pose,
        jac,
    )
    return pose, jac


@njit(cache=True)
def _loop(  # pragma: no cover - compiled; tested through joint_loop
    q: FloatArray,
    qd: FloatArray,
    twist: FloatArray,
    dt: float,
    substeps: int,
    blend: float,
    mu2: float,
    bounds: FloatArray,
    parents: NDArray[np.int64],
    placements: FloatArray,
    axes: FloatArray,
    kinds: NDArray[np.int64],
    idx_q: NDArray[np.int64],
    support: NDArray[np.int64],
    cam_joint: int,
    cam_placement: FloatArray,
    poses: FloatArray,
    flags: NDArray[np.int64],
) -> None:
    """One vision period of the joint loop in place on ``q``, ``qd`` (nq,); ``poses``
    (substeps + 1, 4, 4) receives the camera poses; ``flags`` (3,): contact, clipped, and the
    substep + 1 at which J Jᵀ + μ² I was not positive definite (0 = never; the caller then
    runs the reference loop from the period's start)."""
    nq = q.shape[0]
    lower, upper, speed, inv_speed = bounds[0], bounds[1], bounds[2], bounds[3]
    # the position-limit test is skipped for a period in which no joint can reach a limit
    # (|q̇_j| <= max(|q̇_j(0)|, q̇max_j) throughout, since the lag blends towards a command within
    # the speed limits), as in the reference loop
    check = False
    span = substeps * dt
    for c in range(nq):
        reach = span * max(abs(qd[c]), speed[c]) * (1.0 + 1e-9) + 1e-12
        if q[c] - reach <= lower[c] or q[c] + reach >= upper[c]:
            check = True
    omi = np.empty((parents.shape[0], 4, 4))
    jac = np.empty((6, nq))
    gram = np.empty((6, 6))
    low = np.empty((6, 6))
    sol = np.empty(6)
    cmd = np.empty(nq)
    flags[0] = flags[1] = flags[2] = 0
    for step in range(substeps):
        pose = poses[step]
        _fk_jac(q, parents, placements, axes, kinds, idx_q, support, cam_joint, cam_placement, omi, pose, jac)
        for i in range(6):
            for j in range(i + 1):
                acc = 0.0
                for c in range(nq):
                    acc += jac[i, c] * jac[j, c]
                gram[i, j] = acc
            gram[i, i] += mu2
        # Cholesky J Jᵀ + μ² I = L Lᵀ, then L Lᵀ x = twist
        for j in range(6):
            acc = gram[j, j]
            for c in range(j):
                acc -= low[j, c] * low[j, c]
            if not acc > 0.0:
                flags[2] = step + 1
                return
            d = np.sqrt(acc)
            low[j, j] = d
            for i in range(j + 1, 6):
                acc = gram[i, j]
                for c in range(j):
                    acc -= low[i, c] * low[j, c]
                low[i, j] = acc / d
        for i in range(6):
            acc = twist[i]
            for c in range(i):
                acc -= low[i, c] * sol[c]
            sol[i] = acc / low[i, i]
        for i in range(5, -1, -1):
            acc = sol[i]
            for c in range(i + 1, 6):
                acc -= low[c, i] * sol[c]
            sol[i] = acc / low[i, i]
        ratio = 0.0
        for c in range(nq):
            acc = 0.0
            for r in range(6):
                acc += jac[r, c] * sol[r]
            cmd[c] = acc
            a = abs(acc) * inv_speed[c]
            if a > ratio:
                ratio = a
        if ratio > 1.0:
            flags[1] = 1
            for c in range(nq):
                cmd[c] /= ratio
        out = False
        for c in range(nq):
            qd[c] += blend * (cmd[c] - qd[c])
            q[c] = q[c] + qd[c] * dt
            if check and (q[c] < lower[c] or q[c] > upper[c]):
                out = True
        if out:
            flags[0] = 1
            for c in range(nq):
                if q[c] < lower[c]:
                    qd[c] = 0.0
                    q[c] = lower[c]
                elif q[c] > upper[c]:
                    qd[c] = 0.0
                    q[c] = upper[c]
    pose = poses[substeps]
    _fk_jac(q, parents, placements, axes, kinds, idx_q, support, cam_joint, cam_placement, omi, pose, jac)


def bounds_of(lower: FloatArray, upper: FloatArray, speed: FloatArray) -> FloatArray:
    """The ``bounds`` (4, nq) of :func:`joint_loop`: lower, upper, speed, 1 / speed."""
    return np.ascontiguousarray(np.stack([lower, upper, speed, 1.0 / speed]), dtype=np.float64)


def joint_loop(
    chain: Chain,
    q: FloatArray,
    qd: FloatArray,
    twist: FloatArray,
    dt: float,
    substeps: int,
    blend: float,
    mu2: float,
    bounds: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray, bool, bool, bool]:
    """Run :func:`_loop` on copies of ``q``, ``qd``: poses (substeps + 1, 4, 4), q, q̇, contact,
    clipped, and whether it completed (False: J Jᵀ + μ² I was not positive definite).
    ``bounds`` (4, nq): lower and upper position limits (rad), speed limits (rad/s) and their
    inverses (:func:`bounds_of`)."""
    q = np.array(q, dtype=np.float64)
    qd = np.array(qd, dtype=np.float64)
    poses = np.empty((substeps + 1, 4, 4))
    flags = np.zeros(3, dtype=np.int64)
    _loop(
        q,
        qd,
        np.ascontiguousarray(twist, dtype=np.float64),
        dt,
        substeps,
        blend,
        mu2,
        bounds,
        chain.parents,
        chain.placements,
        chain.axes,
        chain.kinds,
        chain.idx_q,
        chain.support,
        chain.cam_joint,
        chain.cam_placement,
        poses,
        flags,
    )
    return poses, q, qd, bool(flags[0]), bool(flags[1]), bool(flags[2] == 0)


@njit(cache=True)
def _limits(  # pragma: no cover - compiled; tested through camera_limits
    q: FloatArray,
    parents: NDArray[np.int64],
    placements: FloatArray,
    axes: FloatArray,
    kinds: NDArray[np.int64],
    idx_q: NDArray[np.int64],
    support: NDArray[np.int64],
    cam_joint: int,
    cam_placement: FloatArray,
    params: FloatArray,
    budget: FloatArray,
    out: FloatArray,
) -> None:
    """Camera limits at ``q`` into ``out`` (5,): v_max, ω_max, μ², σ_min, ok (1.0, or 0.0 when
    J Jᵀ + μ² I is not positive definite). ``params`` (3,): damping, damping threshold, linear
    share; ``budget`` (nq,): speed fraction times the joint speed limits.

    σ_min² is the smallest eigenvalue of J Jᵀ by cyclic Jacobi rotations (relative accuracy
    ~eps cond(J)², ~1e-14 at this arm's σ_min of 0.05–0.2), and the DLS inverse
    ``Jᵀ (J Jᵀ + μ² I)⁻¹`` (= ``V Σ (Σ² + μ²)⁻¹ Uᵀ`` of the SVD) by a 6x6 Cholesky solve."""
    nq = q.shape[0]
    omi = np.empty((parents.shape[0], 4, 4))
    pose = np.empty((4, 4))
    jac = np.empty((6, nq))
    _fk_jac(q, parents, placements, axes, kinds, idx_q, support, cam_joint, cam_placement, omi, pose, jac)
    gram = np.empty((6, 6))
    for i in range(6):
        for j in range(i + 1):
            acc = 0.0
            for c in range(nq):
                acc += jac[i, c] * jac[j, c]
            gram[i, j] = acc
            gram[j, i] = acc
    a = gram.copy()
    scale = 0.0
    for i in range(6):
        scale += a[i, i] * a[i, i]
    for _ in range(60):
        off = 0.0
        for i in range(6):
            for j in range(i + 1, 6):
                off += a[i, j] * a[i, j]
        if off <= 1e-36 * scale:
            break
        for p in range(5):
            for r in range(p + 1, 6):
                apr = a[p, r]
                if apr == 0.0:
                    continue
                theta = (a[r, r] - a[p, p]) / (2.0 * apr)
                if abs(theta) > 1e150:
                    t = 0.5 / theta
                else:
                    t = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0))
                    if theta < 0.0:
                        t = -t
                c = 1.0 / np.sqrt(t * t + 1.0)
                s = t * c
                for k in range(6):
                    akp, akr = a[k, p], a[k, r]
                    a[k, p] = c * akp - s * akr
                    a[k, r] = s * akp + c * akr
                for k in range(6):
                    apk, ark = a[p, k], a[r, k]
                    a[p, k] = c * apk - s * ark
                    a[r, k] = s * apk + c * ark
    lam = a[0, 0]
    for i in range(1, 6):
        if a[i, i] < lam:
            lam = a[i, i]
    sigma_min = np.sqrt(lam) if lam > 0.0 else 0.0
    damping, threshold, share = params[0], params[1], params[2]
    mu2 = 0.0
    if sigma_min < threshold:
        ratio = sigma_min / threshold
        mu2 = (1.0 - ratio * ratio) * damping * damping
    out[2] = mu2
    out[3] = sigma_min
    out[4] = 0.0
    # Cholesky of J Jᵀ + μ² I, then X = (J Jᵀ + μ² I)⁻¹ J: row j of the DLS inverse is X[:, j]
    low = np.zeros((6, 6))
    for j in range(6):
        acc = gram[j, j] + mu2
        for c in range(j):
            acc -= low[j, c] * low[j, c]
        if not acc > 0.0:
            return
        d = np.sqrt(acc)
        low[j, j] = d
        for i in range(j + 1, 6):
            acc = gram[i, j]
            for c in range(j):
                acc -= low[i, c] * low[j, c]
            low[i, j] = acc / d
    v_max = np.inf
    w_max = np.inf
    x = np.empty(6)
    for col in range(nq):
        for i in range(6):
            acc = jac[i, col]
            for c in range(i):
                acc -= low[i, c] * x[c]
            x[i] = acc / low[i, i]
        for i in range(5, -1, -1):
            acc = x[i]
            for c in range(i + 1, 6):
                acc -= low[c, i] * x[c]
            x[i] = acc / low[i, i]
        lin = np.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
        ang = np.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5])
        if lin > 0.0:
            v = share * budget[col] / lin
            if v < v_max:
                v_max = v
        if ang > 0.0:
            w = (1.0 - share) * budget[col] / ang
            if w < w_max:
                w_max = w
    out[0] = v_max
    out[1] = w_max
    out[4] = 1.0


def camera_limits(
    chain: Chain, q: FloatArray, damping: float, threshold: float, linear_share: float, budget: FloatArray
) -> tuple[float, float, float, float] | None:
    """(v_max, ω_max, μ², σ_min) of :meth:`vscli.robot.RobotModel.camera_limits_damping_sigma`
    from :func:`_limits`, or None when the damped Gram matrix is not positive definite."""
    out = np.empty(5)
    _limits(
        np.ascontiguousarray(q, dtype=np.float64),
        chain.parents,
        chain.placements,
        chain.axes,
        chain.kinds,
        chain.idx_q,
        chain.support,
        chain.cam_joint,
        chain.cam_placement,
        np.array([damping, threshold, linear_share]),
        budget,
        out,
    )
    if out[4] != 1.0:
        return None
    return float(out[0]), float(out[1]), float(out[2]), float(out[3])
