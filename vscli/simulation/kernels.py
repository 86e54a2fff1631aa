"""The closed loop's compiled kernels made ready ahead of a run: numba's first compile after an
install.

The kernels (the arm's joint loop, the tracker's plane fit, the check between samples with the
free camera's motion, the EKF's step, the controller's solvers; docs/simulation.md "The compiled
kernels") are compiled by numba the first time a process uses them after an install (~23 s in one
process on the 2-core VM of docs/performance.md) and kept in numba's cache; later processes load
them in ~0.5 s. :func:`prepare_kernels` does the first part; :func:`prepare_in_background` runs it
in two separate processes, half of the kernels each, so that the demo (the README's set-up
command) leaves the cache ready for the first ``vscli simulate``.
"""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Callable, Sequence

__all__ = ["KERNELS", "Preparing", "prepare_in_background", "prepare_kernels"]


def prepare_kernels(names: Sequence[str] | None = None) -> dict[str, str | None]:
    """Compile (first time) or load the closed loop's compiled kernels ``names`` (default: every
    one, :data:`KERNELS`) in this process; for each, None when it runs, else why not (numba
    missing, a compile that fails)."""
    from vscli.control.controller import load_kernels as load_control_kernels
    from vscli.estimation.ekf import load_kernel as load_ekf_kernel
    from vscli.robot.kinematics import RobotModel
    from vscli.simulation.loop import load_rise_kernel
    from vscli.tracking.features import load_plane_kernel

    def joint_loop() -> str | None:
        robot = RobotModel(compiled=True)
        return None if robot.prepare() else robot.kernel_error or "not used"

    loaders: dict[str, Callable[[], str | None]] = {
        "joint_loop": joint_loop,
        "plane_fit": load_plane_kernel,
        "hidden_check": lambda: load_rise_kernel()[1],
        "ekf_step": lambda: load_ekf_kernel()[1],
        "controller_solvers": lambda: load_control_kernels()[1],
    }
    return {name: loaders[name]() for name in (KERNELS if names is None else names)}


KERNELS = ("joint_loop", "plane_fit", "hidden_check", "ekf_step", "controller_solvers")
# two halves of about the same first-compile time (~11 s each on the 2-core VM), one per core
_HALVES = (("joint_loop", "plane_fit", "ekf_step"), ("hidden_check", "controller_solvers"))


class Preparing:
    """The background compile (:func:`prepare_in_background`): its processes, one per half of
    the kernels, waited for or killed together."""

    def __init__(self, processes: list[subprocess.Popen[bytes]]) -> None:
        self.processes = processes

    def wait(self, timeout: float | None = None) -> int:
        """Wait for every process (``subprocess.TimeoutExpired`` past ``timeout`` s in all);
        the largest exit code."""
        deadline = None if timeout is None else time.monotonic() + timeout
        codes = []
        for process in self.processes:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            codes.append(process.wait(timeout=left))
        return max(codes)

    def kill(self) -> None:
        for process in self.processes:
            process.kill()


def prepare_in_background() -> Preparing | None:
    """Start :func:`prepare_kernels` in new Python processes (one per half of the kernels, so that
    the two cores share numba's first compile), their output discarded; None when none can start.
    The caller may wait for them (``.wait()``) or leave them to finish."""
    processes = []
    for half in _HALVES:
        code = f"from vscli.simulation.kernels import prepare_kernels; prepare_kernels({half!r})"
        try:
            processes.append(
                subprocess.Popen(
                    [sys.executable, "-c", code], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
                )
            )
        except OSError:
            continue
    return Preparing(processes) if processes else None
