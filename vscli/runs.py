"""Run folders and atomic writes.

Every command that produces results writes a *run folder*: ``config.resolved.yaml``, ``meta.json``
(versions, seed, command line, SHA-256 of the inputs, the folder's ``kind`` and the list of
``files`` vscli wrote), its tables and ``summary.json``. The folder is staged beside its final
place and renamed into place only when the run succeeds, so an interrupted or failed run leaves
nothing half-written under ``--out``.

``--out`` is guarded (:func:`check_out`): it may not be, contain or lie inside one of the run's
inputs, and an existing non-empty folder is replaced only when it is an earlier run folder of the
same kind holding nothing but the files vscli wrote there. See ``docs/reliability.md``.
"""

from __future__ import annotations

import contextlib
import contextvars
import errno
import glob
import hashlib
import json
import os
import platform
import shutil
import socket
import sys
import tempfile
import threading
import time
import uuid
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import yaml

from vscli.errors import VscliError
from vscli.table import ColumnTable

__all__ = [
    "RunFolder",
    "atomic_write_bytes",
    "atomic_write_text",
    "check_out",
    "declared_inputs",
    "library_versions",
    "remove_stale_stages",
    "run_folder",
    "run_kind_of",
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
    "pin",
    "pydantic",
    "matplotlib",
)

# Errors of the file system that are the user's to fix (full disk, read-only or forbidden place).
_WRITE_ERRORS = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EFBIG}
_PLACE_ERRORS = _WRITE_ERRORS | {errno.EACCES, errno.EPERM}
# A staging or trash folder whose owner cannot be checked (another host, older name) is removed
# only when it has not changed for this long (s).
_STALE_AGE_S = 600.0
_HOST = hashlib.sha1(socket.gethostname().encode()).hexdigest()[:6]

# Kinds of run folder that may be written inside a sweep folder they read (`report DIR --out DIR/report`).
_NESTABLE = frozenset({"report"})

_DECLARED: contextvars.ContextVar[tuple[Path, ...]] = contextvars.ContextVar("vscli_inputs", default=())


def _umask() -> int:
    try:
        with open("/proc/self/status", encoding="ascii") as handle:
            for line in handle:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder, then rename.

    The file gets the mode an ordinary ``open`` would give it (0666 minus the user's umask).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())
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
    """Write a pandas DataFrame or a :class:`~vscli.table.ColumnTable` as CSV with a header, no
    index, atomically (the same text for the same float table)."""
    if isinstance(table, ColumnTable):
        text = table.to_csv_text(float_format)
    else:
        text = table.to_csv(index=False, float_format=float_format, lineterminator="\n")
    atomic_write_text(path, text)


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


class _InputHashes:
    """SHA-256 of a run's inputs (:func:`sha256_path`), computed on a thread while the run works.

    Hashing a recording reads all of it (0.6 s of the default 10 s sequence's 254 MB here), and
    both the file reads and hashlib's updates release the GIL, so on a second core it costs the run
    nothing. The digests are taken from the files as they were while the run read them, as before;
    :meth:`result` waits for them and re-raises the thread's error. A daemon thread: a failed or
    interrupted run does not wait for it."""

    def __init__(self, paths: list[Path]) -> None:
        self._digests: dict[str, str] = {}
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, args=(paths,), name="vscli-hash", daemon=True)
        self._thread.start()

    def _run(self, paths: list[Path]) -> None:
        try:
            for p in paths:
                self._digests[str(p)] = sha256_path(p)
        except BaseException as err:  # re-raised on the run's thread by result()
            self._error = err

    def result(self) -> dict[str, str]:
        self._thread.join()
        if self._error is not None:
            raise self._error
        return self._digests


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


# -- guarding --out ------------------------------------------------------------------------------


@contextlib.contextmanager
def declared_inputs(paths: Iterable[Path | str | None]) -> Iterator[None]:
    """Within the block, every :func:`run_folder` also treats ``paths`` as inputs of its run.

    The CLI declares the files and folders a command was given (config files, sequences, run
    folders) so that no ``--out`` can replace or sit inside one of them, whichever library call
    writes the run folder.
    """
    extra = tuple(Path(p) for p in paths if p is not None and str(p) != "")
    token = _DECLARED.set(_DECLARED.get() + extra)
    try:
        yield
    finally:
        _DECLARED.reset(token)


def run_kind_of(folder: Path) -> str | None:
    """The kind of the vscli run folder at ``folder`` (its ``meta.json`` ``kind``), else None."""
    meta = _read_meta(Path(folder))
    kind = meta.get("kind") if meta is not None else None
    return kind if isinstance(kind, str) else None


def _read_meta(folder: Path) -> dict[str, Any] | None:
    path = folder / "meta.json"
    try:
        if not path.is_file() or path.stat().st_size > 64 << 20:
            return None
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _within(inner: Path, outer: Path) -> bool:
    return inner == outer or outer in inner.parents


def _stage_name(name: str, what: str) -> str:
    return f".{name}.{what}-{os.getpid()}@{_HOST}-{uuid.uuid4().hex[:8]}"


def _real(out: Path) -> Path:
    if out.is_symlink() and not out.exists():
        target = os.readlink(out)
        raise VscliError(
            f"{out}: --out: is a symbolic link to {target}, which does not exist; "
            "create that folder or choose another --out"
        )
    return out.resolve()


def check_out(
    out: Path,
    *,
    kind: str,
    inputs: Iterable[Path | str] = (),
    error: type[VscliError] = VscliError,
    contents: bool = True,
) -> Path:
    """Check that a run of ``kind`` may write the folder ``out``; return its real path.

    Refused (:class:`VscliError`, one line): ``out`` is a file or a dangling symbolic link; ``out``
    is, contains or lies inside one of ``inputs`` (or of the inputs the CLI declared, see
    :func:`declared_inputs`); ``out`` is a non-empty folder that is not a vscli run folder of the
    same ``kind`` (its ``meta.json`` ``kind``), or that holds files vscli did not write there. A
    symbolic link to a folder is followed: the real path is returned and written. ``error`` is
    the :class:`VscliError` subclass raised; ``contents=False`` skips the check of what the folder
    holds (for callers that keep an existing folder and check their own entries).
    """
    try:
        return _check_out(Path(out), kind, inputs, contents)
    except VscliError as err:
        raise error(str(err)) from None


def _check_out(out: Path, kind: str, inputs: Iterable[Path | str], contents: bool) -> Path:
    real = _real(out)
    if real.exists() and not real.is_dir():
        raise VscliError(f"{out}: --out: expected a folder, found a file")
    for given in (*inputs, *_DECLARED.get()):
        source = Path(given)
        if not source.exists() and not source.is_symlink():
            continue
        resolved = source.resolve()
        if resolved == real:
            raise VscliError(f"{out}: --out: is the input {source}; choose another --out")
        if _within(real, resolved) and not (kind in _NESTABLE and run_kind_of(resolved) == "batch"):
            raise VscliError(f"{out}: --out: lies inside the input {source}; choose another --out")
        if _within(resolved, real):
            raise VscliError(f"{out}: --out: contains the input {source}; choose another --out")
    if not real.is_dir() or not contents:
        return real
    entries = [p for p in real.iterdir() if not _is_stage_of(p.name)]
    if not entries:
        return real
    meta = _read_meta(real)
    earlier = meta.get("kind") if meta is not None else None
    if not isinstance(earlier, str):
        raise VscliError(
            f"{out}: --out: expected an empty folder or an earlier {kind} folder, found other files "
            "(no meta.json with the run kind vscli writes); choose another --out"
        )
    if earlier != kind:
        raise VscliError(f"{out}: --out: holds a vscli {earlier} run, not a {kind} run; choose another --out")
    listed = meta.get("files") if meta is not None else None
    if isinstance(listed, list):
        known = {str(name) for name in listed}
        for path in sorted(real.rglob("*")):
            rel = path.relative_to(real).as_posix()
            if (path.is_file() or path.is_symlink()) and rel not in known and not _is_stage_of(path.name):
                raise VscliError(
                    f"{out}: --out: holds {rel}, which vscli did not write there; move it away or "
                    "choose another --out"
                )
    return real


def _is_stage_of(name: str) -> bool:
    return name.startswith(".") and (".partial-" in name or ".old-" in name)


def _owner_gone(path: Path) -> bool:
    # ".<name>.partial-<pid>@<host>-<hex>": the staging folder of a process that no longer exists.
    marker = ".partial-" if ".partial-" in path.name else ".old-"
    tail = path.name.rsplit(marker, 1)[-1]
    pid_text, _, rest = tail.partition("@")
    host = rest.partition("-")[0]
    if pid_text.isdigit() and host == _HOST:
        return not _alive(int(pid_text))
    try:
        return time.time() - path.lstat().st_mtime > _STALE_AGE_S
    except OSError:
        return False


def _alive(pid: int) -> bool:
    """Whether process ``pid`` runs (a zombie, killed but not yet reaped, does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True
    try:
        stat = Path(f"/proc/{pid}/stat").read_text(encoding="ascii", errors="replace")
    except OSError:
        return True
    return stat.rpartition(")")[2].split()[:1] != ["Z"]


def remove_stale_stages(parent: Path, name: str | None = None) -> list[Path]:
    """Remove the staging (``.NAME.partial-*``) and trash (``.NAME.old-*``) folders of killed runs.

    Only folders whose process is gone (same host) or, when that cannot be told, untouched for
    10 minutes are removed; ``name`` limits it to one ``--out``. Returns what was removed.
    """
    parent = Path(parent)
    stem = f".{glob.escape(name)}" if name is not None else ".*"
    removed: list[Path] = []
    if not parent.is_dir():
        return removed
    for pattern in (f"{stem}.partial-*", f"{stem}.old-*"):
        for stale in parent.glob(pattern):
            if stale.is_dir() and not stale.is_symlink() and _owner_gone(stale):
                if ".old-" in stale.name and name is not None and not (parent / name).exists():
                    continue  # the earlier run itself, left by a swap that was cut short
                shutil.rmtree(stale, ignore_errors=True)
                removed.append(stale)
    return removed


def _user_os_error(out: Path, err: OSError, codes: set[int] = _WRITE_ERRORS) -> VscliError | None:
    if err.errno not in codes:
        return None
    reason = os.strerror(err.errno) if err.errno is not None else str(err)
    return VscliError(f"{out}: --out: cannot write the run folder: {reason.lower()}")


def _files(stage: Path) -> list[str]:
    return sorted(p.relative_to(stage).as_posix() for p in stage.rglob("*") if p.is_file() or p.is_symlink())


@contextlib.contextmanager
def run_folder(
    out: Path,
    *,
    command: str,
    config: Any,
    inputs: Iterable[Path] = (),
    seed: int | None = None,
    kind: str | None = None,
) -> Iterator[RunFolder]:
    """Stage a run folder for ``out`` and move it into place when the block succeeds.

    ``config`` is a pydantic model (or plain data) written as ``config.resolved.yaml``; ``inputs``
    are hashed into ``meta.json`` and guarded by :func:`check_out`; ``kind`` (default: ``command``)
    is recorded in ``meta.json`` and an existing folder at ``out`` is replaced only when it is a
    run folder of that kind. It is replaced only on success; on failure the staging folder is
    removed and ``out`` is left as it was. Staging folders of killed runs on the same ``out`` are
    removed first. A full disk or a forbidden place raises :class:`VscliError` naming ``out``.
    """
    given = Path(out)
    inputs = [Path(p) for p in inputs]
    kind = kind or command
    real = check_out(given, kind=kind, inputs=inputs)
    try:
        real.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_stages(real.parent, real.name)
        stage = real.parent / _stage_name(real.name, "partial")
        stage.mkdir()
    except OSError as err:
        mapped = _user_os_error(given, err, _PLACE_ERRORS)
        if mapped is None:
            raise
        raise mapped from err
    started = time.time()
    meta: dict[str, Any] = {
        "command": command,
        "kind": kind,
        "argv": list(sys.argv),
        "seed": seed,
        "versions": library_versions(),
        "platform": platform.platform(),
        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(started)),
        "inputs": {},  # filled in by the hashing thread before meta.json is written
    }
    hashing = _InputHashes([p for p in inputs if p.exists()])
    run = RunFolder(path=stage, final=given, meta=meta)
    try:
        data = config.model_dump(mode="json") if hasattr(config, "model_dump") else config
        write_yaml(stage / "config.resolved.yaml", data)
        yield run
        meta["inputs"] = hashing.result()
        meta["elapsed_s"] = round(time.time() - started, 3)
        meta["files"] = sorted({*_files(stage), "meta.json"})
        write_json(stage / "meta.json", meta)
        if real.exists():
            check_out(given, kind=kind)  # nothing foreign appeared there while the run went on
            trash = real.parent / _stage_name(real.name, "old")
            os.replace(real, trash)
            try:
                os.replace(stage, real)
            except BaseException:
                os.replace(trash, real)
                raise
            shutil.rmtree(trash, ignore_errors=True)
        else:
            os.replace(stage, real)
    except OSError as err:
        shutil.rmtree(stage, ignore_errors=True)
        mapped = _user_os_error(given, err)
        if mapped is None:
            raise
        raise mapped from err
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
