"""The collector's settings while commands import and work (vscli._heap)."""

from __future__ import annotations

import gc
import os
import subprocess
import sys

from tests.fresh_imports import REPO
from vscli import _heap
from vscli.config import load_config
from vscli.simulation import SimulationConfig, simulate_loop


def test_start_up_defers_collections_until_the_work_settles_the_heap() -> None:
    before = gc.get_threshold()
    saved = _heap._saved
    try:
        _heap._saved = None
        _heap.start_up()
        assert gc.get_threshold()[0] == _heap._START_UP_THRESHOLD
        with _heap.settled_heap():
            assert gc.get_threshold() == before  # the usual thresholds for the work
            assert gc.get_freeze_count() > 0  # the objects alive at the start are not walked
        assert gc.get_freeze_count() == 0  # and walked again afterwards
    finally:
        _heap._saved = saved
        gc.set_threshold(*before)
        gc.unfreeze()


def test_the_closed_loop_runs_on_a_settled_heap_and_releases_it() -> None:
    cfg = load_config(SimulationConfig, None, ["duration_s=0.2", "robot.kind=free_camera"])
    frozen: list[int] = []
    simulate_loop(cfg, progress=lambda done, total: frozen.append(gc.get_freeze_count()))
    assert frozen and min(frozen) > 1000
    assert gc.get_freeze_count() == 0


def test_the_console_entry_point_raises_the_start_up_threshold_first() -> None:
    code = (
        "import gc, sys\n"
        "from vscli.cli.main import main\n"
        "sys.argv = ['vscli', '--version']\n"
        "try:\n    main()\nexcept SystemExit:\n    pass\n"
        "print(gc.get_threshold()[0])\n"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert int(out.stdout.split()[-1]) == _heap._START_UP_THRESHOLD
