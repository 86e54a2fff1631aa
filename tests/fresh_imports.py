"""Which modules a fresh interpreter loads: the start-up checks (a dependency that must not be
imported on a command's path, docs/performance.md)."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def loaded_by(imports: list[str], watched: list[str]) -> list[str]:
    """The names of ``watched`` that are in ``sys.modules`` after importing ``imports`` in a fresh
    Python process with this checkout first on its path (sorted)."""
    return loaded_after(f"import {', '.join(imports)}", watched)


def loaded_after(code: str, watched: list[str]) -> list[str]:
    """The names of ``watched`` that are in ``sys.modules`` after running ``code`` (statements) in
    a fresh Python process with this checkout first on its path (sorted)."""
    probe = f"print(sorted(m for m in {watched!r} if m in sys.modules))"
    program = f"import sys\n{code}\n{probe}"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    out = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True, env=env, check=True)
    return list(ast.literal_eval(out.stdout.strip().splitlines()[-1]))
