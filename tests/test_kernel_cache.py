"""Compiled kernels whose cache is older than the code they compile in: numba checks a cached
kernel against its own file only, so after an edit of a file whose functions a kernel compiles
(``vscli/_compile.py``) the cache holds the old code. The loaders check every kernel against the
NumPy path, compile afresh a kernel that disagrees, and refuse one that still does."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import vscli
from vscli.control import controller
from vscli.estimation import ekf

pytest.importorskip("numba")
pytestmark = pytest.mark.slow  # each case compiles kernels afresh (seconds)

_PROBE = """
import json
from vscli.control.controller import load_kernels, _kernels_disagreement
from vscli.estimation.ekf import load_kernel, _kernel_disagreement
solvers, note = load_kernels()
step, step_note = load_kernel()
print(json.dumps([note, _kernels_disagreement(*solvers), step_note, _kernel_disagreement(step)]))
"""


def _probe(root: Path) -> list[object]:
    import json

    out = subprocess.run(
        [sys.executable, "-c", _PROBE], env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"},
        capture_output=True, text=True, check=True, cwd=root,
    )  # fmt: skip
    return list(json.loads(out.stdout.strip().splitlines()[-1]))


def test_an_edit_of_the_compiled_in_code_is_compiled_afresh(tmp_path: Path) -> None:
    """A copy of vscli, its kernels cached; then the NumPy model and solver edited (their files
    only, as a `git pull` may): the next process's kernels agree with the edited NumPy path."""
    root = tmp_path / "tree"
    shutil.copytree(Path(vscli.__file__).parent, root / "vscli", ignore=shutil.ignore_patterns("__pycache__"))
    assert _probe(root)[0::2] == [None, None]
    gain, model = root / "vscli" / "control" / "gain.py", root / "vscli" / "estimation" / "ekf.py"
    for path, old, new in (
        (gain, "        m1 * w2 - m2 * w1 - e0,", "        2.0 * (m1 * w2 - m2 * w1 - e0),"),
        (
            model,
            "    mu1 = a - c * T - n2 * (a * a - c * b)",
            "    mu1 = 1.001 * (a - c * T - n2 * (a * a - c * b))",
        ),
    ):
        text = path.read_text(encoding="utf-8")
        assert old in text
        path.write_text(text.replace(old, new), encoding="utf-8")
    note, solvers_off, step_note, step_off = _probe(root)
    assert note is None and step_note is None
    assert solvers_off <= 1e-12 and step_off <= 1e-11  # the edited code, not the cached


def test_a_kernel_that_disagrees_with_the_numpy_path_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    """Kernels that still disagree after a fresh compile (here: the NumPy path changed under them
    in this process) are refused with a note, and the NumPy path runs."""
    real = controller._error_terms_fast

    def changed(err: np.ndarray, pts: np.ndarray, noise: float) -> object:
        terms = real(err, pts, noise)
        terms.lpinv_e[:] *= 2.0
        return terms

    monkeypatch.setattr(controller, "_error_terms_fast", changed)
    solvers, note = controller.load_kernels()
    assert solvers is None and note is not None and "disagree with the NumPy ones" in note

    real_propagate = ekf._propagate_exact

    def moved(x: np.ndarray, v_c: np.ndarray, T: float, jac: object) -> object:
        x_next, F = real_propagate(x, v_c, T, jac)  # type: ignore[arg-type]
        return x_next * 1.001, F

    monkeypatch.setattr(ekf, "_propagate_exact", moved)
    step, step_note = ekf.load_kernel()
    assert step is None and step_note is not None and "disagrees with the NumPy filter" in step_note
