"""Controllers behind one interface, and the registry the CLI lists them from.

Every controller sees the environment's 9-number observation (task §4) and
returns an action in ``[-1, 1]²`` (torque over the URDF's effort limits):

>>> import numpy as np
>>> from fpctl.controllers import make, names
>>> {"pid", "impedance", "hybrid", "mpc"} <= set(names())
True
>>> ctrl = make("pid")
>>> ctrl.reset()
>>> a = ctrl.act(np.zeros(9))
>>> a.shape
(2,)

A new controller subclasses :class:`Controller`, writes ``_act`` (and ``_reset``
if it keeps state), and is found in one of three ways, each imported only when
used: registered in the same process with :func:`register`; named on the
command line as ``module:Class`` (``fpctl compare --controllers
mypkg.ctl:JointPD``; the current folder is searched too); or installed by a
package that declares an entry point in the group ``fpctl.controllers``
(:data:`ENTRY_POINT_GROUP`), which makes its name known to every ``fpctl``
command. See the worked example in the documentation.
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fpctl.config import Config
from fpctl.controllers.base import Controller, ControllerError, ForceTare, WallEstimate

__all__ = ["ENTRY_POINT_GROUP", "Controller", "ControllerError", "ControllerSpec", "ForceTare", "WallEstimate",
           "fingerprint", "get_spec", "make", "names", "register"]

#: The entry-point group through which an installed package adds controllers (name = "module:Class").
ENTRY_POINT_GROUP = "fpctl.controllers"


@dataclass(frozen=True)
class ControllerSpec:
    """A registry entry: where the class lives, imported only when used."""

    name: str
    entry_point: str
    description: str

    def load(self) -> type[Controller]:
        """The class (imported now); :class:`ControllerError` when it cannot be, or is not a :class:`Controller`."""
        module, _, attr = self.entry_point.partition(":")
        try:
            obj = importlib.import_module(module)
        except ImportError as exc:
            raise ControllerError(f"controller {self.name!r}: cannot import {module!r} ({exc})") from None
        for part in attr.split("."):
            if not hasattr(obj, part):
                raise ControllerError(f"controller {self.name!r}: {module!r} has no {attr!r}")
            obj = getattr(obj, part)
        if not (isinstance(obj, type) and issubclass(obj, Controller)):
            raise ControllerError(f"controller {self.name!r}: {self.entry_point} is not a subclass of "
                                  "fpctl.controllers.Controller")
        return obj


_REGISTRY: dict[str, ControllerSpec] = {}


def register(name: str, entry_point: str | Callable[..., Controller], description: str = "") -> None:
    """Register a controller under ``name``.

    Parameters
    ----------
    name : str
        The name users type (``fpctl compare --controllers NAME``).
    entry_point : str or type
        ``"module:Class"`` (imported lazily: heavy dependencies stay out until used)
        or the class itself.
    description : str
        One line for ``fpctl controllers``.

    Raises
    ------
    ControllerError
        If the name is taken.
    """
    if name in _REGISTRY:
        raise ControllerError(f"controller {name!r} is already registered")
    if not isinstance(entry_point, str):
        cls = entry_point
        entry_point = f"{cls.__module__}:{cls.__qualname__}"
    _REGISTRY[name] = ControllerSpec(name, entry_point, description)


def _installed() -> dict[str, ControllerSpec]:
    """The controllers that installed packages declare in :data:`ENTRY_POINT_GROUP` (none imported)."""
    from importlib.metadata import entry_points

    found = {}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name not in _REGISTRY and ep.name not in found:
            dist = getattr(ep, "dist", None)
            found[ep.name] = ControllerSpec(ep.name, ep.value, f"from the installed package {dist.name}" if dist
                                            else "from an installed package")
    return found


def names() -> list[str]:
    """Known controller names, sorted: the registered ones and those of installed packages' entry points."""
    return sorted(set(_REGISTRY) | set(_installed()))


def get_spec(name: str) -> ControllerSpec:
    """The entry of ``name``: registered, an installed entry point, or ``"module:Class"``.

    An unknown name lists the known ones.
    """
    if name in _REGISTRY:
        return _REGISTRY[name]
    installed = _installed()
    if name in installed:
        return installed[name]
    module, sep, attr = name.partition(":")
    if sep and module and attr:
        if os.getcwd() not in sys.path:  # as `python -m` does: a module in the current folder is found
            sys.path.append(os.getcwd())
        spec = ControllerSpec(name, name, "")
        spec.load()  # a wrong module or class is told now, before any work
        return spec
    raise ControllerError(f"unknown controller {name!r}; known: {', '.join(names())} (or give module:Class, or "
                          f"install a package with a {ENTRY_POINT_GROUP!r} entry point)")


def make(name: str, config: Any = None, settings: Any = None, **kwargs: Any) -> Controller:
    """Build the controller ``name`` for the task ``config`` (default: the task's defaults).

    Parameters
    ----------
    settings : str, path, dict or None
        The controller's own settings: a TOML path, a dict, or None for the shipped
        ``baselines/<arm>/<name>.toml``; on an arm without one, the settings designed
        for it from its model where the controller has a design
        (:meth:`fpctl.config.Settings.design`), else the paper's arm's
        ``baselines/<name>.toml`` (or built-in defaults).
    """
    return get_spec(name).load()(config or Config(), settings=settings, **kwargs)


def fingerprint(controller: str, config: Config | None = None, settings: Any = None) -> str:
    """A digest of a controller as it is loaded for the task ``config``'s arm.

    It covers what :meth:`Controller.__init__` reads for that arm
    (:func:`fpctl.model.arm_name`): the values of its settings and the bytes of
    the file they come from (``baselines/<arm>/<name>.toml`` when the arm has one,
    else the paper's ``baselines/<name>.toml``, as is or designed for the arm
    from it: :meth:`fpctl.config.Settings.design`), the files those settings load
    (:meth:`Controller.data_files`: a policy, the arm's own where one is shipped),
    the arm's description (the URDF's bytes; a robot's name and the version of
    ``example-robot-data``) and the source of the modules of its class and the
    classes it derives from (and of every module of its entry point's package,
    for a controller written as one, such as :mod:`fpctl.controllers.mpc`).

    Experiments that keep results (``fpctl robustness``, ``fpctl sweep``) store it with each, and evaluate
    again when it changes.

    Parameters
    ----------
    controller : str
        A name :func:`get_spec` knows.
    config : Config, optional
        The task the controller is built for; ``None``: the task's defaults (the paper's arm).
    settings : Settings, optional
        The settings it is built with, where they are not the ones it loads (``--ctrl-set`` overrides):
        their values and the files they load are hashed instead; the loaded file's bytes still are.

    Returns
    -------
    str
        16 hexadecimal digits.
    """
    import hashlib
    import inspect
    import json
    import sys
    from dataclasses import asdict

    from fpctl import resources
    from fpctl.config import load_settings
    from fpctl.model import arm_name

    cfg = config if config is not None else Config()
    arm = arm_name(cfg)
    cls = get_spec(controller).load()
    loaded, provenance = load_settings(cls.Settings, None, cls.settings_key(), arm=arm, config=cfg)
    settings = loaded if settings is None else settings
    h = hashlib.sha256(json.dumps(asdict(settings), sort_keys=True, default=str).encode())
    if "file" in provenance:  # which shipped file (the arm's own or the paper's), and its bytes
        path = Path(provenance["file"])
        h.update(_relative(path, resources.shipped("baselines")).encode() + b"\0" + path.read_bytes())
    for path in _data_files(cls, settings, arm):
        h.update(path.read_bytes() if path.is_file() else b"missing:" + str(path).encode())
    h.update(_arm_description(cfg))
    modules = dict.fromkeys(k.__module__ for k in cls.__mro__ if k.__module__ != "builtins")
    package = sys.modules.get(get_spec(controller).entry_point.partition(":")[0])
    if package is not None and hasattr(package, "__path__"):  # a controller written as a package: all of it
        import pkgutil

        for info in sorted(pkgutil.walk_packages(package.__path__, package.__name__ + "."), key=lambda m: m.name):
            modules.setdefault(importlib.import_module(info.name).__name__)
    for name in modules:
        try:
            h.update(inspect.getsource(sys.modules[name]).encode())
        except (OSError, TypeError, KeyError):
            h.update(name.encode())  # no source to read (a frozen or interactive module): its name only
    return h.hexdigest()[:16]


def _relative(path: Path, folder: Path) -> str:
    """``path`` inside ``folder`` (POSIX), else the whole path."""
    try:
        return path.resolve().relative_to(folder.resolve()).as_posix()
    except ValueError:
        return str(path)


def _data_files(cls: type[Controller], settings: Any, arm: str) -> list[Path]:
    """The files beyond its settings that ``cls`` loads with ``settings`` on ``arm``.

    A :meth:`Controller.data_files` that takes ``arm`` names them itself. One that
    does not names the paper's arm's; then the arm's copy of each shipped one,
    ``<folder>/<arm>/<file>`` beside ``<folder>/<file>`` (the layout of the shipped
    per-arm policies and settings), is added where it exists: the files it may
    load, both.
    """
    import inspect

    from fpctl import resources

    try:
        takes_arm = "arm" in inspect.signature(cls.data_files).parameters
    except (TypeError, ValueError):  # no signature to read
        takes_arm = False
    if takes_arm:
        return list(cls.data_files(settings, arm=arm))
    files = list(cls.data_files(settings))
    if not arm:
        return files
    shipped = [resources.shipped(folder).resolve() for folder in ("rl", "baselines")]
    own = []
    for path in files:
        copy = path.parent / arm / path.name
        if copy.is_file() and any(path.resolve().is_relative_to(top) for top in shipped):
            own.append(copy)
    return files + own


def _arm_description(config: Config) -> bytes:
    """What the arm of ``config`` is read from: its URDF's bytes, or a robot's name and the version of
    ``example-robot-data`` that describes it."""
    from fpctl.model import resolve_urdf

    if config.arm.robot:
        from importlib.metadata import PackageNotFoundError, version

        try:
            where = version("example-robot-data")
        except PackageNotFoundError:
            where = "unknown"
        return f"robot:{config.arm.robot}:example-robot-data {where}".encode()
    return resolve_urdf(config.arm.urdf).read_bytes()


register("pid", "fpctl.controllers.pid:PID", "the paper's Cartesian PID baseline (no force feedback)")
register("impedance", "fpctl.controllers.impedance:Impedance",
         "Cartesian impedance with model compensation and force tracking")
register("hybrid", "fpctl.controllers.hybrid:Hybrid", "Raibert-Craig hybrid force/position in operational space")
register("mpc", "fpctl.controllers.mpc:MPC", "CasADi multiple-shooting NMPC through a smooth contact model")
register("mpc_oracle", "fpctl.controllers.mpc:MPCOracle",
         "reference, not a controller: the MPC told each episode's plant (a bound on a plant not the model)")
register("sac", "fpctl.controllers.sac:SACController", "the paper's SAC agent, an exported policy (rl/policies)")
register("sac_dr", "fpctl.controllers.sac:SACDRController",
         "the paper's SAC trained on drawn plants (fpctl train --scenario randomized; rl/policies/sac_dr_seed*)")
