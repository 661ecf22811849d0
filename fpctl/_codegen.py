"""C code generated from CasADi functions, compiled once and cached on disk, checked before it is loaded.

The physics' compiled step (:mod:`fpctl.physics`), the MPC's linearisation
(:mod:`fpctl.controllers.mpc`) and PyTorch's compile cache
(:func:`fpctl.learn.fast.private_compile_cache`) all keep their files under
:func:`cache_dir`. A library's cache key hashes the generated source, the
compiler and :data:`CFLAGS`; its SHA-256 is recorded when it is built and
checked before it is returned, so a corrupt or foreign file is rebuilt, never
loaded.
"""

from __future__ import annotations

import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from fpctl._io import write_atomic

__all__ = ["CFLAGS", "cache_dir", "compile_function", "load_compiled"]


def cache_dir() -> Path:
    """Where compiled code is cached: ``$FPCTL_CACHE``, else ``~/.cache/fpctl``."""
    root = os.environ.get("FPCTL_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "fpctl"


def _compiler() -> str | None:
    return os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")


#: How every artefact is compiled (part of its cache key).
CFLAGS = ("-O2", "-fPIC", "-shared")


@functools.lru_cache(maxsize=4)
def _compiler_identity(cc: str) -> str:
    """The compiler's path and its ``--version`` banner (a new compiler builds anew)."""
    try:
        proc = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30, check=False)
        banner = proc.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        banner = ""
    return f"{shutil.which(cc) or cc}\n{banner}"


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _verified(lib: Path) -> bool:
    """Whether ``lib`` is there and its SHA-256 is the one recorded when it was built (``lib.sha256``)."""
    record = lib.with_name(lib.name + ".sha256")
    try:
        return lib.is_file() and record.read_text().strip() == _sha256(lib)
    except OSError:
        return False


def compile_function(fn: Any, name: str, rebuild: bool = False) -> Path:
    """Generate C for a ``casadi.Function``, compile it to a shared library, cache it.

    The cache key is a hash of the generated source, the compiler (its path and
    version banner) and :data:`CFLAGS`, so a changed model, law, step size or
    compiler builds anew and an unchanged one loads at once. Each library's
    SHA-256 is recorded beside it (``NAME_KEY.so.sha256``) when it is built and
    checked before it is returned: a corrupt or foreign file is rebuilt, never
    returned. ``rebuild=True`` builds even a verified one again (see
    :func:`load_compiled`).

    Returns
    -------
    pathlib.Path
        Path of the shared library.
    """
    import casadi as ca

    with tempfile.TemporaryDirectory() as tmp:
        gen = ca.CodeGenerator(f"{name}.c", {"with_header": False, "casadi_real": "double", "casadi_int": "long long"})
        gen.add(fn)
        gen.generate(tmp + os.sep)
        src = Path(tmp, f"{name}.c").read_text()
    cc = _compiler()
    if cc is None:
        raise RuntimeError("no C compiler found (set CC)")
    key = hashlib.sha256("\0".join((src, _compiler_identity(cc), " ".join(CFLAGS))).encode()).hexdigest()[:16]
    out_dir = cache_dir()
    lib = out_dir / f"{name}_{key}.so"
    if not rebuild and _verified(lib):
        return lib
    out_dir.mkdir(parents=True, exist_ok=True, mode=0o700)
    with tempfile.TemporaryDirectory(dir=out_dir) as tmp:
        c_path = Path(tmp, f"{name}.c")
        c_path.write_text(src)
        tmp_lib = Path(tmp, lib.name)
        cmd = [cc, *CFLAGS, "-o", str(tmp_lib), str(c_path), "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            raise RuntimeError(f"compiling {name} failed: {proc.stderr.strip()[:2000]}")
        digest = _sha256(tmp_lib)
        os.replace(tmp_lib, lib)  # atomic: concurrent builders never see half a file
        write_atomic(lib.with_name(lib.name + ".sha256"), digest + "\n")  # after the library: no record, no use
    return lib


def load_compiled(fn: Any, name: str, load: Callable[[Path], Any]) -> Any:
    """``load`` the compiled library of ``fn`` (:func:`compile_function`); one that fails to load is rebuilt once."""
    path = compile_function(fn, name)  # a failed build raises here, and is not retried
    try:
        return load(path)
    except (OSError, RuntimeError):  # ctypes' and CasADi's errors for a library that does not load
        return load(compile_function(fn, name, rebuild=True))
