"""Atomic file writes (results are never left half-written), finding a job's earlier result, and one
writer per run folder."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from fpctl.errors import FpctlError

__all__ = ["FolderInUse", "finished_result", "folder_lock", "write_atomic"]


def write_atomic(path: Path, data: bytes | str) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same folder and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    raw = data.encode() if isinstance(data, str) else data
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; results are ordinary files
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(raw)
        os.replace(tmp, path)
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
