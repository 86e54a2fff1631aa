"""Shared pieces of the reliability tests: hashes of inputs, one-line error checks, tiny inputs."""

from __future__ import annotations

import hashlib
from pathlib import Path

from typer.testing import CliRunner

from vscli.cli.main import app


def tree_hash(path: Path) -> str:
    """SHA-256 over every entry under ``path`` (names, kinds, modes, contents), or of one file."""
    digest = hashlib.sha256()
    path = Path(path)
    if not path.exists():
        return "absent"
    entries = [path] if not path.is_dir() else sorted(path.rglob("*"))
    for entry in entries:
        digest.update(entry.relative_to(path.parent).as_posix().encode() + b"\0")
        if entry.is_symlink():
            digest.update(b"L" + str(entry.readlink()).encode())
        elif entry.is_file():
            digest.update(b"F" + entry.read_bytes())
        else:
            digest.update(b"D")
    return digest.hexdigest()


def invoke(*args: str | Path) -> tuple[int, str, str]:
    """Run ``vscli ARGS`` in this process: (exit code, stdout, stderr)."""
    result = CliRunner().invoke(app, [str(a) for a in args])
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return result.exit_code, result.stdout, result.stderr


def assert_one_error(code: int, stderr: str, *needles: str) -> str:
    """Exit 1 with exactly one stderr line ``error: ...`` containing every needle; returns it."""
    lines = stderr.strip().splitlines()
    assert code == 1, f"exit {code}, stderr {stderr!r}"
    assert len(lines) == 1 and lines[0].startswith("error: "), stderr
    assert "Traceback" not in stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


TINY_SCENE = {
    "duration_s": 0.2,
    "fps": 10,
    "camera": {"width": 160, "height": 120, "fx": 150.0, "fy": 150.0, "cx": 80.0, "cy": 60.0},
}
