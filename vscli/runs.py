"""Run folders and atomic writes.

Every command that produces results writes a *run folder*: ``config.resolved.yaml``, ``meta.json``
(versions, seed, command line, SHA-256 of the inputs), its tables and ``summary.json``. The folder is
staged beside its final place and renamed into place only when the run succeeds, so an interrupted
or failed run leaves nothing half-written under ``--out``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import platform
import shutil
import sys
import tempfile
import time
import uuid
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import yaml

from vscli.errors import VscliError

__all__ = [
    "RunFolder",
    "atomic_write_bytes",
    "atomic_write_text",
    "library_versions",
    "run_folder",
    "sha256_path",
    "write_csv",
    "write_json",
    "write_yaml",
]

_LIBRARIES = (
    "vscli",
    "numpy",
    "scipy",
    "pandas",
    "opencv-python-headless",
    "rosbags",
    "mcap",
    "mcap-ros2-support",
    "filterpy",
    "pin",
    "pydantic",
    "matplotlib",
)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder, then rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    """Write UTF-8 ``text`` atomically (see :func:`atomic_write_bytes`)."""
    atomic_write_bytes(path, text.encode("utf-8"))


def _json_default(obj: Any) -> Any:
    # numpy scalars and arrays, Paths: the values tables and summaries carry.
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot serialise {type(obj).__name__} to JSON")


def write_json(path: Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON, atomically. NaN is written as ``null``."""
    text = json.dumps(_nan_to_none(obj), indent=2, default=_json_default, allow_nan=False)
    atomic_write_text(path, text + "\n")


def _nan_to_none(obj: Any) -> Any:
    if isinstance(obj, float) and obj != obj:  # NaN
        return None
    if isinstance(obj, float) and obj in (float("inf"), float("-inf")):
        return None
    if isinstance(obj, Mapping):
        return {str(k): _nan_to_none(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_nan_to_none(v) for v in obj]
    if hasattr(obj, "tolist") and not isinstance(obj, (str, bytes)):
        return _nan_to_none(obj.tolist())
    return obj


def write_yaml(path: Path, obj: Any) -> None:
    """Write plain data as YAML, atomically, keys in the given order."""
    atomic_write_text(path, yaml.safe_dump(obj, sort_keys=False, allow_unicode=True))


def write_csv(path: Path, table: Any, *, float_format: str = "%.9g") -> None:
    """Write a pandas DataFrame as CSV with a header, no index, atomically."""
    atomic_write_text(path, table.to_csv(index=False, float_format=float_format, lineterminator="\n"))


def sha256_path(path: Path) -> str:
    """SHA-256 of a file, or of a folder (its files' relative paths and contents, sorted)."""
    path = Path(path)
    digest = hashlib.sha256()
    if path.is_dir():
        for child in sorted(p for p in path.rglob("*") if p.is_file()):
            digest.update(child.relative_to(path).as_posix().encode())
            digest.update(b"\0")
            digest.update(_file_digest(child))
        return digest.hexdigest()
    return _file_digest(path).hex()


def _file_digest(path: Path) -> bytes:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.digest()


def library_versions() -> dict[str, str]:
    """Installed versions of vscli and the libraries its results depend on."""
    out = {"python": platform.python_version()}
    for name in _LIBRARIES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "not installed"
    return out


@dataclass
class RunFolder:
    """A run folder being written: ``path`` is the staging folder, ``final`` where it will land."""

    path: Path
    final: Path
    meta: dict[str, Any] = field(default_factory=dict)

    def file(self, name: str) -> Path:
        """Path of a file inside the (staging) run folder."""
        return self.path / name


def _check_out(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise VscliError(f"{out}: --out: expected a folder, found a file")
    if out.is_dir() and any(out.iterdir()) and not (out / "meta.json").exists():
        raise VscliError(
            f"{out}: --out: expected an empty folder or an earlier vscli run folder, "
            "found other files; choose another --out"
        )


@contextlib.contextmanager
def run_folder(
    out: Path,
    *,
    command: str,
    config: Any,
    inputs: Iterable[Path] = (),
    seed: int | None = None,
) -> Iterator[RunFolder]:
    """Stage a run folder for ``out`` and move it into place when the block succeeds.

    ``config`` is a pydantic model (or plain data) written as ``config.resolved.yaml``; ``inputs``
    are hashed into ``meta.json``. An existing earlier run folder at ``out`` is replaced only on
    success; on failure the staging folder is removed and ``out`` is left as it was.
    """
    out = Path(out)
    _check_out(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = out.parent / f".{out.name}.partial-{uuid.uuid4().hex[:8]}"
    stage.mkdir()
    started = time.time()
    meta: dict[str, Any] = {
        "command": command,
        "argv": list(sys.argv),
        "seed": seed,
        "versions": library_versions(),
        "platform": platform.platform(),
        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(started)),
        "inputs": {str(p): sha256_path(Path(p)) for p in inputs if Path(p).exists()},
    }
    run = RunFolder(path=stage, final=out, meta=meta)
    try:
        data = config.model_dump(mode="json") if hasattr(config, "model_dump") else config
        write_yaml(stage / "config.resolved.yaml", data)
        yield run
        meta["elapsed_s"] = round(time.time() - started, 3)
        write_json(stage / "meta.json", meta)
        if out.exists():
            trash = out.parent / f".{out.name}.old-{uuid.uuid4().hex[:8]}"
            os.replace(out, trash)
            os.replace(stage, out)
            shutil.rmtree(trash, ignore_errors=True)
        else:
            os.replace(stage, out)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
