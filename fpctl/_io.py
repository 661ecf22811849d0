"""Atomic file writes and result folders written as a whole (results are never left half-written),
output folders checked before any work, finding a job's earlier result, one writer per run folder, and what
C libraries write to the process's standard streams, captured."""

from __future__ import annotations

import contextlib
import glob
import io
import json
import os
import shutil
import sys
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from fpctl.errors import FpctlError

__all__ = ["FolderInUse", "OutputError", "captured_fd", "check_output", "deferred_signals", "finished_result",
           "folder_lock", "output_lock", "recover_folder", "swap_in", "whole_folder", "write_atomic"]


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

    A reader sees the old folder or the new one, never a mix; the files are
    flushed to disk before the swap. The block holds ``out``'s
    :func:`output_lock`, so the hidden ``.<name>.*.tmp`` siblings that no
    writer holds are the leftovers of an interrupted write: on entry they are
    removed, except that an old copy put aside just before a crash
    (``.<name>.<pid>.old.tmp`` while ``out`` is missing) is first moved back.
    SIGINT and SIGTERM wait for the two renames of the swap (:func:`deferred_signals`).
    """
    out = Path(out)
    with output_lock(out):
        recover_folder(out)
        tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.{os.getpid()}.", suffix=".tmp"))
        try:
            yield tmp
            for f in tmp.rglob("*"):
                if f.is_file():
                    with f.open("rb") as fh:
                        os.fsync(fh.fileno())
            os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes 0700; results are ordinary folders
            swap_in(tmp, out)
        except BaseException as exc:
            shutil.rmtree(tmp, ignore_errors=True)
            if isinstance(exc, OSError) and isinstance(exc.filename, str) and exc.filename.startswith(str(tmp)):
                exc.filename = str(out) + exc.filename[len(str(tmp)):]  # the user's path, not the staging one
            raise


def swap_in(new: Path, target: Path) -> None:
    """Replace the folder ``target`` (if any) by the complete folder ``new``, by two renames and no copy.

    The old ``target`` is put aside as ``.<name>.<pid>.old.tmp`` and removed once
    ``new`` is in place; a crash between the renames leaves it there, and
    :func:`recover_folder` moves it back. Signals wait for both renames.
    """
    old = target.parent / f".{target.name}.{os.getpid()}.old.tmp"
    with deferred_signals():
        shutil.rmtree(old, ignore_errors=True)
        if target.exists():
            replace(target, old)
        replace(new, target)
        _fsync_dir(target.parent)
    shutil.rmtree(old, ignore_errors=True)


def replace(src: Path, dst: Path) -> None:
    """``os.replace`` (one name, so that tests can interrupt a swap between its two renames)."""
    os.replace(src, dst)


def recover_folder(target: Path, partial: tuple[str, ...] = (),
                   complete: Callable[[Path], bool] | None = None) -> Path | None:
    """Clean up after an interrupted :func:`swap_in` of ``target``; the caller holds the folder's lock.

    When ``target`` is missing, the newest complete copy beside it is moved back:
    first one of the sibling folders named in ``partial`` (a new copy that was
    being written), then the old copies (``.<name>.<pid>.old.tmp``, newest
    first), each only if ``complete(folder)`` (default: always). Then every
    other leftover (``.<name>.*.tmp`` and ``partial``) is removed. Returns the copy moved back, or
    None.
    """
    target = Path(target)
    parent = target.parent
    if not parent.is_dir():
        return None
    restored = None
    if not target.exists():
        candidates = [parent / n for n in partial if (parent / n).is_dir()]
        candidates += sorted(parent.glob(f".{glob.escape(target.name)}.*.old.tmp"), key=_mtime, reverse=True)
        for c in candidates:
            if c.is_dir() and (complete is None or complete(c)):
                os.replace(c, target)
                _fsync_dir(parent)
                restored = c
                break
    for stale in [*parent.glob(f".{glob.escape(target.name)}.*.tmp"), *(parent / n for n in partial)]:
        if stale.is_dir():
            shutil.rmtree(stale, ignore_errors=True)
    return restored


def _mtime(p: Path) -> float:
    try:
        return p.stat().st_mtime
    except OSError:
        return 0.0


@contextlib.contextmanager
def deferred_signals() -> Iterator[None]:
    """SIGINT and SIGTERM that arrive during the block take effect at its end (a swap is never cut in two).

    In a thread other than the main one (where handlers cannot be set) the block runs as it is.
    """
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []
    saved = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        saved[sig] = signal.signal(sig, lambda n, _frame: got.append(n))
    try:
        yield
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)
        for n in got[:1]:
            handler = saved[n]
            if callable(handler):
                handler(n, None)
            elif handler == signal.SIG_DFL:
                signal.raise_signal(n)


@contextlib.contextmanager
def captured_fd(fd: int) -> Iterator[io.StringIO]:
    """What the process writes to file descriptor ``fd`` (1: stdout, 2: stderr) during the block, kept from it.

    The descriptor itself is pointed at a temporary file (``os.dup2``), so the
    writes of C and C++ libraries are caught too (urdfdom's parse errors,
    qpOASES's banner), not only Python's; it is restored in a ``finally``. The
    yielded buffer holds the text once the block has ended, raised or not.
    Process-wide: another thread's writes during the block are caught as well.
    """
    stream = {1: sys.stdout, 2: sys.stderr}.get(fd)
    caught = io.StringIO()
    with tempfile.TemporaryFile() as tmp:
        if stream is not None:
            stream.flush()  # what Python wrote before the block goes where it was going
        saved = os.dup(fd)
        try:
            os.dup2(tmp.fileno(), fd)
            yield caught
        finally:
            if stream is not None:
                with contextlib.suppress(OSError, ValueError):  # a closed stream must not keep fd redirected
                    stream.flush()
            os.dup2(saved, fd)
            os.close(saved)
            tmp.seek(0)
            caught.write(tmp.read().decode(errors="replace"))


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
    except BaseException as exc:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(exc, OSError) and exc.filename is None:
            exc.filename = str(path)  # a failed write() names no file: the one-line error names this one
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


def write_result(path: Path, result: dict[str, Any]) -> None:
    """Write a job's JSON ``result`` to ``path`` atomically (strict JSON: a NaN or infinity is an error);
    :func:`finished_result` reads it back."""
    write_atomic(path, json.dumps(result, indent=2, default=float, allow_nan=False))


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


_HELD: dict[Path, int] = {}


def _holder(fd: int) -> str:
    """The pid a lock file records (its holder writes it just after taking the lock: wait a moment for it)."""
    import time

    for _ in range(20):
        holder = os.pread(fd, 32, 0).decode(errors="replace").strip()
        if holder:
            return holder
        time.sleep(0.005)
    return "unknown"


@contextlib.contextmanager
def output_lock(path: str | Path, what: str = "--out") -> Iterator[None]:
    """Hold the lock of the output ``path`` (a folder written as a whole, or a file) for the block.

    An exclusive ``flock`` on the sibling ``.<name>.lock``, which records the
    holder's pid and is removed on release; a second process stops at once with
    :class:`FolderInUse` naming ``what``, the path and the pid. Re-entrant within
    a process (an experiment that holds it may write through :func:`whole_folder`).
    The operating system drops the lock of a process that dies, so a stale lock
    file never blocks.
    """
    import fcntl

    key = Path(os.path.abspath(path))
    if key in _HELD:
        _HELD[key] += 1
        try:
            yield
        finally:
            _HELD[key] -= 1
        return
    key.parent.mkdir(parents=True, exist_ok=True)
    lock = key.parent / f".{key.name}.lock"
    while True:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            os.close(fd)
            raise FolderInUse(f"{what}: {path} is being written by another fpctl process (pid {holder}); wait "
                              f"for it to finish or give another {what}") from None
        try:  # the file may have been removed by its last holder between our open and our lock: try again
            same = os.fstat(fd).st_ino == os.stat(lock).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        _HELD[key] = 1
        yield
    finally:
        _HELD.pop(key, None)
        try:
            os.unlink(lock)  # while still holding it: a waiting opener sees another inode and retries
        except OSError:
            pass
        os.close(fd)
