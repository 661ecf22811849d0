"""Atomic file writes (results are never left half-written), and finding a job's earlier result."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["finished_result", "write_atomic"]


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
