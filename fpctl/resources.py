"""Where the shipped files are: inside the installed package, else in the source checkout.

A wheel carries the checkout's ``urdf/``, ``baselines/`` and ``rl/`` folders
inside the package (as ``fpctl/_urdf``, ``fpctl/_baselines`` and ``fpctl/_rl``,
see ``pyproject.toml``); an editable install or a checkout on ``sys.path`` reads
them where they are.

>>> from fpctl.resources import shipped
>>> shipped("urdf", "planar_2dof.urdf").name
'planar_2dof.urdf'

:func:`source_commit` names the git commit of that checkout, which every result
file records beside the package's version.
"""

from __future__ import annotations

import functools
import os
import re
import subprocess
from importlib.resources import files
from pathlib import Path

__all__ = ["NOT_A_CHECKOUT", "commit_of", "shipped", "source_commit"]

#: What :func:`source_commit` says where fpctl does not run from a git checkout (an installed wheel).
NOT_A_CHECKOUT = "not a checkout"
#: Seconds the one ``git`` call of :func:`source_commit` may take.
GIT_TIMEOUT = 2.0
_HASH = re.compile(r"[0-9a-f]{40}([0-9a-f]{24})?")

#: A checkout's top-level folder -> its name inside the installed package.
_PACKAGED = {"urdf": "_urdf", "baselines": "_baselines", "rl": "_rl"}


def shipped(folder: str, *parts: str) -> Path:
    """The path of a shipped file or folder, ``folder/parts...``.

    Parameters
    ----------
    folder : {"urdf", "baselines", "rl"}
        The top-level folder of the checkout it comes from.
    *parts : str
        The path inside that folder.

    Returns
    -------
    pathlib.Path
        The package's copy when it exists, else the checkout's. The path may not
        exist (a file that was never shipped); callers that need it check.
    """
    if folder not in _PACKAGED:
        raise KeyError(f"no shipped folder {folder!r}; shipped folders: {', '.join(_PACKAGED)}")
    packaged = Path(str(files("fpctl").joinpath(_PACKAGED[folder], *parts)))
    if packaged.exists():
        return packaged
    return Path(__file__).resolve().parent.parent.joinpath(folder, *parts)


@functools.cache
def source_commit() -> str:
    """The git commit of the checkout this ``fpctl`` runs from (:func:`commit_of` the folder above the
    package's), found once per process; what result files record beside the version."""
    return commit_of(Path(__file__).resolve().parent.parent)


def commit_of(root: Path) -> str:
    """The git commit checked out at ``root``, and whether tracked files differ from it; never fails.

    ``root`` counts as a checkout only when it holds its own ``.git`` (a package
    installed inside someone's repository is not a checkout of fpctl). One ``git
    status`` (at most :data:`GIT_TIMEOUT` seconds, taking no lock) reads both;
    without ``git``, the commit is read from the ``.git`` files, and whether it is
    dirty is not told.

    Returns
    -------
    str
        The commit's full hash, with ``+dirty`` appended when tracked files have
        uncommitted changes; :data:`NOT_A_CHECKOUT` where there is no checkout or
        no commit can be read.
    """
    dot_git = Path(root) / ".git"
    if not dot_git.exists():
        return NOT_A_CHECKOUT
    env = dict(os.environ, GIT_OPTIONAL_LOCKS="0", LC_ALL="C")
    for name in ("GIT_DIR", "GIT_WORK_TREE", "GIT_INDEX_FILE"):  # the checkout's own, not a caller's
        env.pop(name, None)
    try:
        proc = subprocess.run(["git", "status", "--porcelain=v2", "--branch", "--untracked-files=no"], cwd=root,
                              env=env, capture_output=True, text=True, timeout=GIT_TIMEOUT, check=False)
    except (OSError, subprocess.SubprocessError, ValueError):  # no git, or too slow: the files say the commit
        return _head_from_files(dot_git) or NOT_A_CHECKOUT
    lines = proc.stdout.splitlines() if proc.returncode == 0 else []
    oid = next((line.split()[2] for line in lines if line.startswith("# branch.oid ") and len(line.split()) > 2), "")
    if not _HASH.fullmatch(oid):
        return _head_from_files(dot_git) or NOT_A_CHECKOUT
    dirty = any(not line.startswith("#") for line in lines)
    return oid + ("+dirty" if dirty else "")


def _head_from_files(dot_git: Path) -> str:
    """The commit ``HEAD`` names, read from a ``.git`` folder (or the ``gitdir:`` file of a worktree); empty
    when it cannot be read."""
    try:
        git_dir = dot_git
        if dot_git.is_file():  # a worktree or submodule: "gitdir: <path>"
            text = dot_git.read_text().strip()
            if not text.startswith("gitdir:"):
                return ""
            git_dir = (dot_git.parent / text.removeprefix("gitdir:").strip()).resolve()
        head = (git_dir / "HEAD").read_text().strip()
        if not head.startswith("ref:"):
            return head if _HASH.fullmatch(head) else ""  # a detached HEAD
        ref = head.removeprefix("ref:").strip()
        common = git_dir
        if (git_dir / "commondir").is_file():  # a worktree's branches live in the main repository
            common = (git_dir / (git_dir / "commondir").read_text().strip()).resolve()
        for folder in (git_dir, common):
            if (folder / ref).is_file():
                value = (folder / ref).read_text().strip()
                return value if _HASH.fullmatch(value) else ""
        packed = common / "packed-refs"
        if packed.is_file():
            for line in packed.read_text().splitlines():
                value, _, name = line.partition(" ")
                if name.strip() == ref and _HASH.fullmatch(value):
                    return value
    except (OSError, UnicodeDecodeError, ValueError):
        pass
    return ""
