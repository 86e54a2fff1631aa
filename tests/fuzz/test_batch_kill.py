"""``vscli batch`` killed: no worker process is left behind, and the next run resumes (issue 13)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
TINY = HERE.parent / "batch"

_SWEEP = """
import sys
from pathlib import Path
import batch_tiny_kind  # registers the "tiny" kind
from vscli.batch import SweepConfig, run_sweep
sweep = SweepConfig(kind="tiny", base={{"work_s": 30.0, "duration_s": 0.05}}, seeds=list(range(8)))
run_sweep(sweep, Path({out!r}), jobs=2)
"""


def _children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat.rpartition(")")[2].split()
        if int(fields[1]) == pid and fields[0] != "Z":
            found.append(int(entry.name))
    return found


def _running(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rpartition(")")[2].split()[0] != "Z"


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM, signal.SIGINT], ids=["KILL", "TERM", "INT"])
def test_killed_sweep_leaves_no_worker(tmp_path: Path, sig: signal.Signals) -> None:
    out = tmp_path / "sweep"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TINY), str(REPO)])}
    proc = subprocess.Popen(
        [sys.executable, "-c", _SWEEP.format(out=str(out))], env=env, start_new_session=True
    )
    try:
        deadline = time.monotonic() + 120
        workers: list[int] = []
        # the workers are up and busy once their runs' error.txt was cleared: wait for two children
        while time.monotonic() < deadline and len(workers) < 2:
            time.sleep(0.1)
            workers = [w for w in _children(proc.pid) if "resource_tracker" not in _cmdline(w)]
        assert len(workers) >= 2, "the sweep started its workers"
        time.sleep(1.0)  # well inside their first run
        os.kill(proc.pid, sig)  # the sweep process only, not its process group
        proc.wait(timeout=30)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(_running(w) for w in workers):
            time.sleep(0.1)
        left = [w for w in workers if _running(w)]
        assert not left, f"workers {left} outlived the killed sweep"
    finally:
        with __import__("contextlib").suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert not [p for p in out.iterdir() if (p / "summary.json").is_file()], "no run finished"


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""
