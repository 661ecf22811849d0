"""Where the shipped files are: inside the installed package, else in the source checkout.

A wheel carries the checkout's ``urdf/``, ``baselines/`` and ``rl/`` folders
inside the package (as ``fpctl/_urdf``, ``fpctl/_baselines`` and ``fpctl/_rl``,
see ``pyproject.toml``); an editable install or a checkout on ``sys.path`` reads
them where they are.

>>> from fpctl.resources import shipped
>>> shipped("urdf", "planar_2dof.urdf").name
'planar_2dof.urdf'
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

__all__ = ["shipped"]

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
