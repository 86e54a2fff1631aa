"""The fuzz suite: every case of :mod:`cases` gives exit 1, one ``error:`` line, no traceback, in
bounded time and memory, and leaves every input byte-identical (issue 13)."""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from vscli.cli.main import app

from .cases import CASES, Case
from .helpers import tree_hash

REPO = Path(__file__).resolve().parents[2]
CPU_S = 30
MEMORY_BYTES = 1 << 30


def _inputs_hash(work: Path) -> dict[str, str]:
    return {p.name: tree_hash(p) for p in sorted(work.iterdir()) if p.name not in ("out", "rep")}


def _check(case: Case, code: int, stderr: str) -> None:
    lines = stderr.strip().splitlines()
    assert "Traceback" not in stderr, stderr
    assert code == 1, f"{case.name}: exit {code}: {stderr}"
    assert len(lines) == 1 and lines[0].startswith("error: "), f"{case.name}: {stderr!r}"
    assert case.needle in lines[0], f"{case.name}: {case.needle!r} not in {lines[0]!r}"


@pytest.mark.parametrize("case", [c for c in CASES if not c.bounded], ids=lambda c: c.name)
def test_in_process(case: Case, tmp_path: Path, _tiny_sequence: Path) -> None:
    work = tmp_path / "work"
    work.mkdir()
    argv = case.build(work, _tiny_sequence)
    before = _inputs_hash(work)
    started = time.process_time()
    result = CliRunner().invoke(app, argv)
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    assert time.process_time() - started < CPU_S
    _check(case, result.exit_code, result.stderr)
    assert _inputs_hash(work) == before, f"{case.name}: an input changed"
    assert not (work / "out").exists() and not (work / "rep").exists()


def _limits() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_BYTES, MEMORY_BYTES))
    resource.setrlimit(resource.RLIMIT_CPU, (CPU_S, CPU_S))


@pytest.mark.slow
@pytest.mark.parametrize("case", [c for c in CASES if c.bounded], ids=lambda c: c.name)
def test_bounded_subprocess(case: Case, tmp_path: Path, _tiny_sequence: Path) -> None:
    work = tmp_path / "work"
    work.mkdir()
    argv = case.build(work, _tiny_sequence)
    before = _inputs_hash(work)
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, "-m", "vscli", *argv],
        capture_output=True,
        text=True,
        env=env,
        preexec_fn=_limits,  # resource limits of the child only
        timeout=120,  # wall time on a loaded machine; the CPU limit is the bound
        check=False,
    )
    _check(case, proc.returncode, proc.stderr)
    assert _inputs_hash(work) == before, f"{case.name}: an input changed"
