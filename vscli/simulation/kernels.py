"""The closed loop's compiled kernels made ready ahead of a run: numba's first compile after an
install.

The kernels (the arm's joint loop, the tracker's plane fit, the check between samples;
docs/simulation.md "The compiled kernels") are compiled by numba the first time a process uses
them after an install (~8 s on the 2-core VM of docs/performance.md) and kept in numba's cache;
later processes load them in ~0.4 s. :func:`prepare_kernels` does the first part;
:func:`prepare_in_background` runs it in a separate process on another core, so that the demo
(the README's set-up command) leaves the cache ready for the first ``vscli simulate`` without
making the demo itself wait.
"""

from __future__ import annotations

import subprocess
import sys

__all__ = ["prepare_in_background", "prepare_kernels"]


def prepare_kernels() -> dict[str, str | None]:
    """Compile (first time) or load every compiled kernel of the closed loop in this process;
    for each, None when it runs, else why not (numba missing, a compile that fails)."""
    from vscli.control.controller import load_kernels as load_control_kernels
    from vscli.estimation.ekf import load_kernel as load_ekf_kernel
    from vscli.robot.kinematics import RobotModel
    from vscli.simulation.loop import load_rise_kernel
    from vscli.tracking.features import load_plane_kernel

    robot = RobotModel(compiled=True)
    return {
        "joint_loop": None if robot.prepare() else robot.kernel_error or "not used",
        "plane_fit": load_plane_kernel(),
        "hidden_check": load_rise_kernel()[1],
        "ekf_step": load_ekf_kernel()[1],
        "controller_solvers": load_control_kernels()[1],
    }


def prepare_in_background() -> subprocess.Popen[bytes] | None:
    """Start :func:`prepare_kernels` in a new Python process, its output discarded; None when the
    process cannot start. The caller may wait for it (``.wait()``) or leave it to finish."""
    code = "from vscli.simulation.kernels import prepare_kernels; prepare_kernels()"
    try:
        return subprocess.Popen(
            [sys.executable, "-c", code], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
    except OSError:
        return None
