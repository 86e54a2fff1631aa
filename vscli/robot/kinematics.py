"""Kinematics of the eye-in-hand robot through pinocchio (PyPI package ``pin``).

The robot is read from a URDF (by default the shipped KUKA LBR iiwa 7 R800, ``iiwa7.urdf``,
written from its standard DH parameters). A ``camera`` frame is attached to the flange with the
hand-eye transform ``flange_from_camera``. Poses are ``base_from_<frame>`` (4, 4), joint
positions (n,) in rad, joint velocities (n,) in rad/s, camera twists ``[v; ω]`` (6,) in m/s and
rad/s, in the camera frame (the body twist, pinocchio's ``LOCAL`` reference frame).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from vscli._lapack import dposv as _dposv  # scipy.linalg.lapack's, without scipy.linalg's import
from vscli.errors import RobotError

__all__ = [
    "DEFAULT_URDF",
    "CameraLimits",
    "JointLimits",
    "RobotModel",
    "check_hand_eye",
]

FloatArray = NDArray[np.float64]

DEFAULT_URDF = Path(__file__).with_name("iiwa7.urdf")


@dataclass(frozen=True)
class JointLimits:
    """Joint limits read from the URDF: positions ``lower``/``upper`` (n,) rad, speeds
    ``velocity`` (n,) rad/s (all > 0)."""

    lower: FloatArray
    upper: FloatArray
    velocity: FloatArray


@dataclass(frozen=True)
class CameraLimits:
    """Camera twist limits at one configuration: ``v_max`` (m/s) bounds ``‖v‖`` and ``w_max``
    (rad/s) bounds ``‖ω‖`` (the paper's ``v_M``, ``ω_M`` in (31c))."""

    v_max: float
    w_max: float


def check_hand_eye(matrix: ArrayLike, origin: str = "robot.hand_eye", atol: float = 1e-6) -> FloatArray:
    """Return ``flange_from_camera`` as (4, 4), or raise :class:`RobotError` if it is not rigid."""
    try:
        arr = np.asarray(matrix, dtype=float)
    except (TypeError, ValueError) as err:
        raise RobotError(f"{origin}: expected a 4x4 matrix of numbers") from err
    if arr.shape != (4, 4):
        raise RobotError(f"{origin}: expected a 4x4 rigid transform, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise RobotError(f"{origin}: expected finite numbers in the 4x4 transform")
    rot = arr[:3, :3]
    ortho = float(np.max(np.abs(rot.T @ rot - np.eye(3))))
    if ortho > atol or np.linalg.det(rot) < 0:
        raise RobotError(
            f"{origin}: expected a rigid transform (orthonormal rotation, det +1), "
            f"got ‖RᵀR − I‖max = {ortho:.3g}, det = {np.linalg.det(rot):.3g}"
        )
    if not np.allclose(arr[3], [0.0, 0.0, 0.0, 1.0], atol=atol):
        raise RobotError(f"{origin}: expected a last row [0, 0, 0, 1], got {arr[3].tolist()}")
    return arr


class RobotModel:
    """A serial robot with an eye-in-hand camera.

    ``urdf``: the robot description; ``flange_from_camera`` (4, 4): the hand-eye transform;
    ``flange_frame``: the URDF link the camera is mounted on (default: the last frame of the
    model). ``damping`` and ``damping_threshold`` set the damped least squares of :meth:`dls`;
    ``compiled``: run the joint loop through the compiled kernel when numba is available.
    """

    def __init__(
        self,
        urdf: Path = DEFAULT_URDF,
        flange_from_camera: ArrayLike | None = None,
        *,
        flange_frame: str | None = None,
        damping: float = 0.05,
        damping_threshold: float = 0.05,
        compiled: bool = True,
    ) -> None:
        urdf = Path(urdf)
        if not urdf.is_file():
            raise RobotError(f"{urdf}: robot.urdf: file not found")
        try:
            model = pin.buildModelFromUrdf(str(urdf))
        except Exception as err:  # pinocchio raises ValueError/RuntimeError with a long text
            first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise RobotError(
                f"{urdf}: robot.urdf: expected a URDF that pinocchio loads, got: {first}"
            ) from err
        if model.nq == 0 or model.nq != model.nv:
            raise RobotError(
                f"{urdf}: robot.urdf: expected a chain of revolute/prismatic joints, "
                f"got nq={model.nq}, nv={model.nv}"
            )
        hand_eye = check_hand_eye(np.eye(4) if flange_from_camera is None else flange_from_camera)
        if flange_frame is None:
            flange_id = len(model.frames) - 1
        else:
            if not model.existFrame(flange_frame):
                raise RobotError(f"{urdf}: robot.flange_frame: no frame named {flange_frame!r} in the URDF")
            flange_id = model.getFrameId(flange_frame)
        flange = model.frames[flange_id]
        placement = flange.placement * pin.SE3(hand_eye[:3, :3].copy(), hand_eye[:3, 3].copy())
        self._camera_id = model.addFrame(
            pin.Frame("vscli_camera", flange.parentJoint, flange_id, placement, pin.FrameType.OP_FRAME)
        )
        self._flange_id = flange_id
        self._model = model
        self._data = model.createData()
        lower = np.array(model.lowerPositionLimit, dtype=float)
        upper = np.array(model.upperPositionLimit, dtype=float)
        speed = np.array(model.velocityLimit, dtype=float)
        if not (np.all(np.isfinite(speed)) and np.all(speed > 0)):
            raise RobotError(f"{urdf}: robot.urdf: expected a joint velocity limit > 0 on every joint")
        if not np.all(lower < upper):
            raise RobotError(f"{urdf}: robot.urdf: expected joint limits with lower < upper on every joint")
        self.limits = JointLimits(lower=lower, upper=upper, velocity=speed)
        self.urdf = urdf
        self.flange_from_camera = hand_eye
        self.damping = float(damping)
        self.damping_threshold = float(damping_threshold)
        self.joint_names: tuple[str, ...] = tuple(model.names[1:])
        self._eye6 = np.eye(6)
        self.compiled = bool(compiled)
        self._kernel_state: tuple[Any, ...] | None = None  # (module, chain, bounds); (None,): not used
        self.kernel_error = ""  # why the compiled loop is not used, when it was asked for

    @property
    def n_joints(self) -> int:
        """Number of joints n."""
        return int(self._model.nq)

    def check_configuration(self, q: ArrayLike, origin: str = "robot.q0") -> FloatArray:
        """``q`` as (n,) rad, or :class:`RobotError` if its size is wrong or it is outside the limits."""
        arr = np.asarray(q, dtype=float).reshape(-1)
        if arr.shape != (self.n_joints,):
            raise RobotError(f"{origin}: expected {self.n_joints} joint positions (rad), got {arr.size}")
        bad = np.flatnonzero((arr < self.limits.lower) | (arr > self.limits.upper))
        if bad.size:
            j = int(bad[0])
            raise RobotError(
                f"{origin}: joint {j + 1} = {arr[j]:.4g} rad is outside its limits "
                f"[{self.limits.lower[j]:.4g}, {self.limits.upper[j]:.4g}]"
            )
        return arr

    def base_from_flange(self, q: ArrayLike) -> FloatArray:
        """Forward kinematics of the flange: (4, 4) pose in the base frame."""
        pin.framesForwardKinematics(self._model, self._data, np.asarray(q, dtype=float))
        return np.array(self._data.oMf[self._flange_id].homogeneous)

    def base_from_camera(self, q: ArrayLike) -> FloatArray:
        """Forward kinematics of the camera: ``base_from_flange(q) · flange_from_camera`` (4, 4)."""
        pin.framesForwardKinematics(self._model, self._data, np.asarray(q, dtype=float))
        return np.array(self._data.oMf[self._camera_id].homogeneous)

    def camera_jacobian(self, q: ArrayLike) -> FloatArray:
        """Camera-frame Jacobian (6, n): ``[v; ω] = J q̇`` with the body twist in the camera frame."""
        return np.array(
            pin.computeFrameJacobian(
                self._model, self._data, np.asarray(q, dtype=float), self._camera_id, pin.LOCAL
            )
        )

    def pose_and_jacobian(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``base_from_camera(q)`` (4, 4) and ``camera_jacobian(q)`` (6, n) in one pass, for a
        float (n,) array ``q``."""
        # runs at the low-level rate: eigenpy already returns fresh arrays, no copies needed
        pin.computeJointJacobians(self._model, self._data, q)
        pose = pin.updateFramePlacement(self._model, self._data, self._camera_id).homogeneous
        return pose, pin.getFrameJacobian(self._model, self._data, self._camera_id, pin.LOCAL)

    def damping_factor(self, jac: FloatArray) -> float:
        """Damping ``μ²`` of the least squares: 0 away from singularities, rising to
        ``damping²`` as the smallest singular value of ``J`` falls below ``damping_threshold``."""
        sigma_min = float(np.linalg.svd(jac, compute_uv=False)[-1])
        if sigma_min >= self.damping_threshold:
            return 0.0
        return (1.0 - (sigma_min / self.damping_threshold) ** 2) * self.damping**2

    def dls(self, jac: FloatArray, twist: ArrayLike, mu2: float | None = None) -> FloatArray:
        """Joint velocities (n,) rad/s ``q̇ = Jᵀ (J Jᵀ + μ² I)⁻¹ [v; ω]`` (damped least squares)."""
        if mu2 is None:
            mu2 = self.damping_factor(jac)
        gram = jac @ jac.T
        if mu2 > 0.0:
            gram += mu2 * self._eye6
        # LAPACK's Cholesky solve directly: numpy.linalg.solve costs ~7 us more per call, and this
        # runs at the low-level rate
        _, sol, info = _dposv(gram, twist)
        if info != 0:
            sol = np.linalg.lstsq(gram, np.asarray(twist, dtype=float), rcond=None)[0]
        return jac.T @ sol

    def pseudo_inverse(self, jac: FloatArray) -> FloatArray:
        """The damped least-squares inverse (n, 6) of ``J`` used by :meth:`dls`."""
        mu2 = self.damping_factor(jac)
        gram = jac @ jac.T + mu2 * np.eye(jac.shape[0])
        return np.asarray(jac.T @ np.linalg.inv(gram), dtype=float)

    def camera_limits(
        self, q: ArrayLike, *, speed_fraction: float = 1.0, linear_share: float = 0.5
    ) -> CameraLimits:
        """Camera twist limits ``v_M``, ``ω_M`` implied by the joint speed limits at ``q``.

        With ``q̇ = A v + B ω`` (the DLS inverse split in its linear and angular columns), every
        twist with ``‖v‖ ≤ v_M`` and ``‖ω‖ ≤ ω_M`` keeps ``|q̇_j| ≤ ‖A_j‖ v_M + ‖B_j‖ ω_M`` within
        ``speed_fraction · q̇max_j``: ``linear_share`` of that budget goes to ``v``, the rest to ``ω``.
        """
        return self.camera_limits_and_damping(q, speed_fraction=speed_fraction, linear_share=linear_share)[0]

    def camera_limits_and_damping(
        self, q: ArrayLike, *, speed_fraction: float = 1.0, linear_share: float = 0.5
    ) -> tuple[CameraLimits, float]:
        """:meth:`camera_limits` and the DLS damping ``μ²`` at ``q`` (:meth:`damping_factor`), from
        one Jacobian and one SVD ``J = U Σ Vᵀ``: the DLS inverse is ``V Σ (Σ² + μ²)⁻¹ Uᵀ``
        (equal to :meth:`pseudo_inverse` up to round-off)."""
        lim, mu2, _ = self.camera_limits_damping_sigma(
            q, speed_fraction=speed_fraction, linear_share=linear_share
        )
        return lim, mu2

    def camera_limits_damping_sigma_fast(
        self, q: FloatArray, *, speed_fraction: float = 1.0, linear_share: float = 0.5
    ) -> tuple[CameraLimits, float, float]:
        """:meth:`camera_limits_damping_sigma` through the compiled kernel when it is in use (σ_min
        from the eigenvalues of J Jᵀ, the DLS inverse by a Cholesky solve: equal to the SVD's
        figures to ~1e-12 relative, tests/robot/test_joint_kernel.py), else that method."""
        kernel = self._kernel_state
        if kernel is None or len(kernel) != 3:
            kernel = self._kernel()
        if kernel is not None:
            module, chain, _ = kernel
            budget = speed_fraction * self.limits.velocity
            got = module.camera_limits(chain, q, self.damping, self.damping_threshold, linear_share, budget)
            if got is not None:
                v_max, w_max, mu2, sigma_min = got
                return CameraLimits(v_max=v_max, w_max=w_max), mu2, sigma_min
        return self.camera_limits_damping_sigma(q, speed_fraction=speed_fraction, linear_share=linear_share)

    def camera_limits_damping_sigma(
        self, q: ArrayLike, *, speed_fraction: float = 1.0, linear_share: float = 0.5
    ) -> tuple[CameraLimits, float, float]:
        """:meth:`camera_limits_and_damping` and the smallest singular value ``σ_min`` of the
        camera Jacobian it was computed from (the manipulability the closed loop logs)."""
        jac = self.camera_jacobian(q)
        u, sig, vt = np.linalg.svd(jac, full_matrices=False)
        sigma_min = float(sig[-1])
        if sigma_min >= self.damping_threshold:
            mu2 = 0.0
        else:
            mu2 = (1.0 - (sigma_min / self.damping_threshold) ** 2) * self.damping**2
        if sigma_min > 0.0:  # the usual case: no zero singular value, nothing to guard
            gain = sig / (sig * sig + mu2)
        else:
            with np.errstate(divide="ignore", invalid="ignore"):
                gain = np.where(sig > 0.0, sig / (sig * sig + mu2), 0.0)
        inv = (vt.T * gain) @ u.T  # (n, 6)
        budget = speed_fraction * self.limits.velocity
        sq = inv * inv
        lin = np.sqrt(sq[:, :3].sum(axis=1))
        ang = np.sqrt(sq[:, 3:].sum(axis=1))
        if lin.min() > 0.0 and ang.min() > 0.0:  # every joint moves the camera both ways
            v_max = float((linear_share * budget / lin).min())
            w_max = float(((1.0 - linear_share) * budget / ang).min())
        else:
            with np.errstate(divide="ignore"):
                v_max = float(np.min(np.where(lin > 0, linear_share * budget / lin, np.inf)))
                w_max = float(np.min(np.where(ang > 0, (1.0 - linear_share) * budget / ang, np.inf)))
        return CameraLimits(v_max=v_max, w_max=w_max), mu2, sigma_min

    def joint_velocity_loop(
        self,
        q: FloatArray,
        qd: FloatArray,
        twist: FloatArray,
        dt: float,
        substeps: int,
        blend: float,
        mu2: float,
    ) -> tuple[FloatArray, FloatArray, FloatArray, bool, bool]:
        """The low-level joint-velocity loop over one vision period (``substeps`` steps of ``dt`` s).

        Per step: ``q̇_cmd = dls(J(q), twist, mu2)`` scaled down (whole vector) to the joint speed
        limits; ``q̇ += blend (q̇_cmd - q̇)`` (first-order lag, exact discretisation); ``q += q̇ dt``;
        joints beyond a position limit are clipped and stopped. ``q``, ``qd`` (n,) are not
        modified. Returns the camera poses ``base_from_camera`` (substeps + 1, 4, 4) at the steps
        (the last at the final q), the final ``q``, ``q̇``, whether a joint hit a limit and whether
        speeds were clipped.

        Runs the compiled kernel (:mod:`vscli.robot._joint_kernel`, numba) when ``compiled`` was
        asked for, numba imports and every joint is a 1-DoF revolute or prismatic joint: the same
        arithmetic to round-off (forward kinematics and Jacobian written out, a 6x6 Cholesky solve),
        ~30x faster; otherwise, or when ``J Jᵀ + μ² I`` is not positive definite (the reference
        then falls back to least squares), :meth:`joint_velocity_loop_reference`.
        """
        kernel = self._kernel_state
        if kernel is None or len(kernel) != 3:
            kernel = self._kernel()
        if kernel is not None:
            module, chain, bounds = kernel
            poses, q_end, qd_end, contact, clipped, done = module.joint_loop(
                chain, q, qd, twist, dt, substeps, blend, mu2, bounds
            )
            if done:
                # the last pose through pinocchio, as the reference loop has it: the pose the plant
                # reports between periods is then base_from_camera(q) bit for bit
                poses[substeps] = self.base_from_camera(q_end)
                return poses, q_end, qd_end, contact, clipped
        return self.joint_velocity_loop_reference(q, qd, twist, dt, substeps, blend, mu2)

    def prepare(self) -> bool:
        """Load the compiled joint loop now, if it is used (numba's import and its cached machine
        code, ~0.7 s of CPU once per process; compiling it the first time after an install takes
        ~9 s), so that the first vision period does not pay for it. Returns whether the compiled
        loop will run."""
        return self._kernel() is not None

    def _kernel(self) -> tuple[Any, Any, FloatArray] | None:
        """(the kernel module, the chain arrays, the joint bounds) when the compiled loop is used,
        else None. Loaded and run once on a zero-length period here: numba missing, a cache it
        cannot write, or a compile that fails leave pinocchio's loop in use (``kernel_error``
        says why)."""
        if self._kernel_state is None:
            self._kernel_state = (None,)
            if not self.compiled:
                return None
            try:
                from vscli.robot import _joint_kernel as module

                chain = module.chain_of(self._model, self._camera_id)
                if chain is None:
                    self.kernel_error = "a joint is not a 1-DoF revolute or prismatic joint"
                    return None
                lim = self.limits
                bounds = module.bounds_of(lim.lower, lim.upper, lim.velocity)
                q = np.clip(np.zeros(self.n_joints), lim.lower, lim.upper)
                module.joint_loop(chain, q, q, np.zeros(6), 1e-3, 0, 1.0, 0.0, bounds)
                module.camera_limits(chain, q, self.damping, self.damping_threshold, 0.5, lim.velocity)
            except Exception as err:  # ImportError, numba's RuntimeError/TypingError: keep pinocchio's
                self.kernel_error = f"{type(err).__name__}: {err}".splitlines()[0]
                return None
            self._kernel_state = (module, chain, bounds)
        return self._kernel_state if len(self._kernel_state) == 3 else None

    def joint_velocity_loop_reference(
        self,
        q: FloatArray,
        qd: FloatArray,
        twist: FloatArray,
        dt: float,
        substeps: int,
        blend: float,
        mu2: float,
    ) -> tuple[FloatArray, FloatArray, FloatArray, bool, bool]:
        """:meth:`joint_velocity_loop` through pinocchio and LAPACK, one substep at a time.

        The same arithmetic as :meth:`pose_and_jacobian` + :meth:`dls` per step, with the
        pinocchio calls inlined; the position-limit test is skipped for a period in which no joint
        can reach a limit (``|q̇_j| <= max(|q̇_j(0)|, q̇max_j)`` throughout, since the lag blends
        towards a command within the speed limits).
        """
        model, data, cid = self._model, self._data, self._camera_id
        compute, place, frame_jac, local = (
            pin.computeJointJacobians,
            pin.updateFramePlacement,
            pin.getFrameJacobian,
            pin.LOCAL,
        )
        lower, upper = self.limits.lower, self.limits.upper
        speed = self.limits.velocity
        inv_speed = 1.0 / speed
        damp = mu2 * self._eye6 if mu2 > 0.0 else None
        poses = np.zeros((substeps + 1, 4, 4))
        q = q.copy()
        qd = qd.copy()
        reach = (substeps * dt) * np.maximum(np.abs(qd), speed) * (1.0 + 1e-9) + 1e-12
        check = bool(np.any(q - reach <= lower) or np.any(q + reach >= upper))
        contact = clipped = False
        # np.dot and in-place ufuncs instead of ``@`` and fresh arrays: the same products (equal
        # bits over whole periods as measured, docs/performance.md) with less call overhead; this
        # body runs 1000 times per simulated second
        dot, absolute, multiply = np.dot, np.abs, np.multiply
        scaled = np.empty_like(qd)
        for j in range(substeps):
            compute(model, data, q)
            poses[j] = place(model, data, cid).homogeneous
            jac = frame_jac(model, data, cid, local)
            gram = dot(jac, jac.T)
            if damp is not None:
                gram += damp
            _, sol, info = _dposv(gram, twist)
            if info != 0:
                sol = np.linalg.lstsq(gram, twist, rcond=None)[0]
            cmd = dot(sol, jac)
            ratio = multiply(absolute(cmd, out=scaled), inv_speed, out=scaled).max()
            if ratio > 1.0:
                cmd /= ratio
                clipped = True
            qd += blend * (cmd - qd)
            q = q + qd * dt
            if check and ((q < lower).any() or (q > upper).any()):
                contact = True
                qd[(q < lower) | (q > upper)] = 0.0
                q = np.clip(q, lower, upper)
        poses[substeps] = self.base_from_camera(q)
        return poses, q, qd, contact, clipped
