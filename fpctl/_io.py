"""Atomic file writes and result folders written as a whole (results are never left half-written),
output folders checked before any work, finding a job's earlier result, and one writer per run folder."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from fpctl.errors import FpctlError

__all__ = ["FolderInUse", "OutputError", "check_output", "finished_result", "folder_lock", "whole_folder",
           "write_atomic"]


class OutputError(FpctlError, OSError):
    """An output path that cannot be written (a file where a folder must go, no permission, ...)."""


def check_output(path: str | Path, what: str = "--out", *, folder: bool = True) -> Path:
    """Check, before any work, that the output ``path`` can be written; return it.

    ``folder=True``: ``path`` is a folder (written as a whole beside itself, or
    into): it must be a folder if it exists. Else ``path`` is a file (or a file
    name prefix) and must not be a folder. Either way its parent is created and a
    file is created and removed there, which is the only check that means what
    it says (permissions, read-only file systems, a file where a folder must be).

    Raises
    ------
    OutputError
        Naming ``what`` (the option), the path and why.
    """
    p = Path(path)
    if folder and p.exists() and not p.is_dir():
        raise OutputError(f"{what}: {p} exists and is not a folder")
    if not folder and p.is_dir():
        raise OutputError(f"{what}: {p} is a folder; give a file name")
    for above in p.parents:
        if above.exists():
            if not above.is_dir():
                raise OutputError(f"{what}: {above} is a file, so {p} cannot be made")
            break
    probe_in = [p.parent] + ([p] if folder and p.is_dir() else [])
    for d in probe_in:
        try:
            d.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=d, prefix=".fpctl-probe-")
            os.close(fd)
            os.unlink(tmp)
        except OSError as exc:
            raise OutputError(f"{what}: cannot write into {d} ({exc.strerror or exc})") from None
    return p


@contextlib.contextmanager
def whole_folder(out: str | Path) -> Iterator[Path]:
    """Write a result folder as a whole: the block writes into a new sibling folder, which then replaces ``out``.

    A reader sees the old folder or the new one, never a mix (an interrupted
    write leaves ``out`` as it was and a hidden ``.<name>.*.tmp`` sibling, which
    the next write removes); the files are flushed to disk before the swap.
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    for stale in out.parent.glob(f".{out.name}.*.tmp"):
        shutil.rmtree(stale, ignore_errors=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp"))
    try:
        yield tmp
        for f in tmp.rglob("*"):
            if f.is_file():
                with f.open("rb") as fh:
                    os.fsync(fh.fileno())
        os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes 0700; results are ordinary folders
        old = None
        if out.exists():
            old = out.parent / f".{out.name}.{os.getpid()}.old.tmp"
            os.replace(out, old)
        os.replace(tmp, out)
        _fsync_dir(out.parent)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def _fsync_dir(folder: Path) -> None:
    """Make a rename in ``folder`` durable (where the platform allows opening a folder)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_atomic(path: Path, data: bytes | str) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same folder, flushed to disk, and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    raw = data.encode() if isinstance(data, str) else data
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; results are ordinary files
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(raw)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        _fsync_dir(path.parent)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def finished_result(path: Path, key: dict[str, Any],
                    normalise: Callable[[dict[str, Any]], dict[str, Any]] = dict) -> dict[str, Any] | None:
    """The JSON result at ``path`` when it exists and its ``"job"`` is ``key``, else ``None``.

    ``normalise`` is applied to both keys first (to fill in the defaults of fields
    added since a result was written). A missing, unreadable or foreign file is ``None``:
    the job runs again.
    """
    try:
        old = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    if not isinstance(old, dict) or not isinstance(old.get("job"), dict):
        return None
    return old if normalise(old["job"]) == normalise(key) else None


class FolderInUse(FpctlError, RuntimeError):
    """Another process is writing into the same run folder."""


LOCK_NAME = ".lock"


@contextlib.contextmanager
def folder_lock(folder: Path) -> Iterator[None]:
    """Hold ``folder``'s lock for the block: one writer per run folder.

    An exclusive ``flock`` on ``folder/.lock``, which also records the holder's
    pid. A second process stops at once with :class:`FolderInUse` naming the
    folder and the pid. The operating system drops the lock when its holder
    exits, killed or not, so a stale lock file never blocks.
    """
    import fcntl

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            raise FolderInUse(f"{folder} is in use by another fpctl process (pid {holder}); wait for it to "
                              f"finish or give another --out") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)  # releases the lock
