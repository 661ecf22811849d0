"""What every command shares: user errors, the task config and controller settings from the command line,
name lists."""

from __future__ import annotations

import argparse
import math
from typing import Any

import numpy as np

from fpctl.config import Config, ConfigError, shown, shown_name, split_override
from fpctl.errors import FpctlError

__all__ = [
    "CLIError",
    "add_config_args",
    "add_ctrl_args",
    "add_executor_args",
    "add_plant_args",
    "check_shared_options",
    "config_from",
    "controller_names",
    "ctrl_set_from",
    "floats",
    "progress_bar",
    "sac_settings",
    "scenario_from",
    "seeds_from",
    "weights_from",
]


class CLIError(FpctlError):
    """A user error in the command line itself: printed as one line, exit status 2."""


def floats(text: str, n: int, name: str, what: str = "") -> np.ndarray:
    """``n`` finite numbers from ``"a,b"`` (or space-separated).

    The option's ``name``, and ``what`` the numbers are (e.g. "one per joint of the 3-joint arm")
    where given, are in the error.
    """
    what = f" ({what})" if what else ""
    try:
        vals = [float(t) for t in text.replace(",", " ").split()]
    except ValueError:
        raise CLIError(f"{name}: expected {n} numbers separated by commas{what}, got {text!r}") from None
    if len(vals) != n or not np.all(np.isfinite(vals)):
        raise CLIError(f"{name}: expected {n} finite numbers{what}, got {text!r}")
    return np.array(vals)


def progress_bar(label: str, quiet: bool = False, console: Any = None, *, remaining: bool = False,
                 details: bool = False) -> Any:
    """The commands' progress display (a :class:`rich.progress.Progress`, used as a context): the label (a
    format of the task, e.g. ``"{task.description:>12}"``), a bar, done of total and the time elapsed
    (``remaining``: and the time left). ``quiet`` (``--quiet``) shows nothing. It draws nothing until its
    first task is added, so a command that stops before its work starts prints its one line of error alone.
    ``details``: each task's ``info`` field on a line of its own below the bars (a terminal of 80 columns
    shows every bar's count and times whole, and cuts only these lines)."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )
    from rich.text import Text

    class _Lazy(Progress):
        def __enter__(self) -> Any:
            return self

        def __exit__(self, *exc: object) -> None:
            if self.live.is_started:
                self.stop()

        def add_task(self, *args: Any, **kwargs: Any) -> Any:
            if not self.live.is_started:
                self.start()
            return super().add_task(*args, **kwargs)

        def get_renderables(self) -> Any:
            yield self.make_tasks_table(self.tasks)
            for task in self.tasks if details else ():
                if task.fields.get("info"):
                    yield Text(f"  {task.description}: {task.fields['info']}", no_wrap=True, overflow="ellipsis")

    columns = [TextColumn(label), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn()]
    return _Lazy(*columns, *([TimeRemainingColumn()] if remaining else []), console=console, disable=quiet,
                 transient=False)


def config_from(args: argparse.Namespace) -> Config:
    """The task config of ``--config`` and ``--set`` (the task's defaults without them)."""
    cfg = Config.from_toml(args.config) if getattr(args, "config", None) else Config()
    if getattr(args, "set", None):
        cfg = cfg.with_overrides(args.set)
    return cfg


def add_config_args(p: argparse.ArgumentParser) -> None:
    """The options ``--config FILE`` and ``--set SECTION.FIELD=VALUE`` of every command that runs the task."""
    p.add_argument("--config", metavar="FILE", help="task configuration (TOML); default: the task's defaults")
    p.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE", default=[],
                   help="override one config field, e.g. --set wall.stiffness=5000 (repeatable)")


def add_ctrl_args(p: argparse.ArgumentParser, names: str = "one of --controllers") -> None:
    """``--ctrl-set NAME.FIELD=VALUE``: one field of a controller's settings (``names`` says which NAME may be)."""
    p.add_argument("--ctrl-set", action="append", metavar="NAME.FIELD=VALUE", default=[],
                   help=f"override one setting of a controller ({names}), checked like --set against its "
                        "settings' fields and ranges, e.g. --ctrl-set mpc.time_budget=0.01 or --ctrl-set "
                        "impedance.k_x=800 (repeatable)")


def ctrl_set_from(args: argparse.Namespace) -> dict[str, dict[str, Any]]:
    """``--ctrl-set NAME.FIELD=VALUE`` items as ``{name: {field: value}}`` (the value parsed as ``--set`` parses it).

    NAME is everything before the last dot (``mypkg.ctl:JointPD.gain`` sets ``gain``
    of ``mypkg.ctl:JointPD``). Whether the controller is in the run, and the field
    and value in its settings, are checked where they are used
    (:func:`fpctl.compare.checked_ctrl_set`).
    """
    out: dict[str, dict[str, Any]] = {}
    for item in getattr(args, "ctrl_set", None) or []:
        key = str(item).partition("=")[0].strip()
        name, _, field = key.rpartition(".")
        if "=" not in str(item) or not name or not field or ":" in field:
            raise CLIError(f"--ctrl-set {shown(item, 60)}: expected NAME.FIELD=VALUE, e.g. mpc.time_budget=0.01")
        try:
            _, value = split_override(item)
        except ConfigError as exc:
            raise CLIError(f"--ctrl-set {shown_name(key)}: {str(exc).partition(': ')[2]}") from None
        out.setdefault(name, {})[field] = value
    return out


def add_plant_args(p: argparse.ArgumentParser) -> None:
    """``--scenario NAME|FILE`` and ``--plant-set SECTION.FIELD=VALUE``: the simulated plant, not the task."""
    p.add_argument("--scenario", metavar="NAME|FILE",
                   help="how the simulated plant differs from the task the controllers are told: a shipped "
                        "scenario (fpctl scenarios lists them) or a TOML file; drawn at every reset")
    p.add_argument("--plant-set", action="append", metavar="SECTION.FIELD=VALUE", default=[],
                   help="change one plant field only (arm.payload, wall.x, sensor.force_noise, actuator.delay, "
                        "...), e.g. --plant-set wall.x=0.74; the controllers are not told (repeatable)")


def add_executor_args(p: argparse.ArgumentParser, what: str, default_workers: str = "all CPU cores") -> None:
    """``--executor``, ``--workers`` and ``--address``: where the independent jobs of a command run."""
    p.add_argument("--executor", choices=("local", "ray"), default="local",
                   help=f"where {what} run: local processes, or a Ray cluster (pip install 'fpctl[ray]')")
    p.add_argument("--workers", type=int, help=f"local: parallel processes (default: {default_workers}; 1 runs in "
                                               "this process); ray without --address: CPUs of the local instance")
    p.add_argument("--address", help="ray: cluster address (default: start a local Ray instance)")


def check_shared_options(args: argparse.Namespace) -> None:
    """The options several commands share, checked once: ``--seed`` (a reset or training seed) and ``--workers``."""
    seed = getattr(args, "seed", None)
    if isinstance(seed, int) and seed < 0:
        raise CLIError(f"--seed: must be >= 0, got {seed}")
    workers = getattr(args, "workers", None)
    if workers is not None and workers < 1:
        raise CLIError(f"--workers: must be >= 1, got {workers}")


def scenario_from(args: argparse.Namespace) -> Any:
    """The plant's scenario of ``--scenario`` and ``--plant-set`` (the latter on top), or None."""
    from fpctl.scenario import load_scenario, plant_overrides

    scenario = load_scenario(args.scenario) if args.scenario else None
    if args.plant_set:
        fixed = plant_overrides(args.plant_set)
        scenario = fixed if scenario is None else scenario.with_fields(fixed)
    return scenario


def controller_names(text: str, option: str = "--controllers") -> list[str]:
    """Registered controller names from ``"a,b"``; an unknown one lists the known ones."""
    from fpctl.controllers import get_spec

    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise CLIError(f"{option}: give at least one name")
    for n in names:
        get_spec(n)
    return names



def sac_settings(args: argparse.Namespace) -> Any:
    """The learned agent's settings (``--algo``, default SAC) from ``--sac-settings`` and ``--sac-set``
    (validated; the default file ``rl/<algo>.toml``)."""
    from dataclasses import asdict

    from fpctl.learn.settings import load_agent_settings

    algo = getattr(args, "algo", None) or "sac"
    settings = load_agent_settings(algo, args.sac_settings)
    conditioned = getattr(args, "conditioned", None) is True  # `fpctl train --conditioned`
    residual = getattr(args, "residual", None)  # `fpctl train --residual hybrid`
    if args.sac_set or conditioned or residual:
        data = asdict(settings)
        for item in args.sac_set:
            key, value = split_override(item)
            data[key] = value
        if conditioned:
            data["conditioned"] = True
        if residual:
            data["residual"] = residual
        settings = load_agent_settings(algo, data)
    return settings


def weights_from(text: str) -> tuple[float, ...]:
    """Weights from ``"start:stop:step"`` (both ends included) or ``"w1,w2,..."``.

    Every weight must lie in ``[0, 1]``; duplicates are refused.

    Raises
    ------
    CLIError
        Naming ``--weights`` and what is wrong.

    Examples
    --------
    >>> weights_from("0.1:0.9:0.2")
    (0.1, 0.3, 0.5, 0.7, 0.9)
    >>> weights_from("0.2,0.8")
    (0.2, 0.8)
    """
    text = str(text).strip()
    try:
        if ":" in text:
            parts = [float(p) for p in text.split(":")]
            if len(parts) != 3:
                raise CLIError(f"--weights: a range is start:stop:step, got {text!r}")
            a, b, step = parts
            if step <= 0 or b < a:
                raise CLIError(f"--weights: a range needs step > 0 and stop >= start, got {text!r}")
            n = (b - a) / step
            if abs(n - round(n)) > 1e-6:
                raise CLIError(f"--weights: (stop - start) / step must be a whole number, got {text!r}")
            weights = [round(a + i * step, 10) for i in range(round(n) + 1)]
        else:
            weights = [float(p) for p in text.split(",") if p.strip()]
    except ValueError:
        raise CLIError(f"--weights: not numbers: {text!r} (use start:stop:step or w1,w2,...)") from None
    if not weights:
        raise CLIError("--weights: no weights given")
    for w in weights:
        if not (math.isfinite(w) and 0.0 <= w <= 1.0):
            raise CLIError(f"--weights: every weight must be in [0, 1], got {w:g}")
    if len(set(weights)) != len(weights):
        raise CLIError(f"--weights: duplicate weights in {text!r}")
    return tuple(weights)


def seeds_from(text: str, option: str = "--seeds") -> tuple[int, ...]:
    """Seeds from ``"42,43,44"`` (non-negative integers, no duplicates); ``option`` names the option in the
    error."""
    try:
        seeds = tuple(int(p) for p in str(text).split(",") if p.strip())
    except ValueError:
        raise CLIError(f"{option}: comma-separated non-negative integers, got {text!r}") from None
    if not seeds or any(s < 0 for s in seeds) or len(set(seeds)) != len(seeds):
        raise CLIError(f"{option}: comma-separated distinct non-negative integers, got {text!r}")
    return seeds
