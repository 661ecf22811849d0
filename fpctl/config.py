"""The task's configuration, and the settings machinery every component uses.

One typed, validated, frozen object describes the task.

Every number of of the task specification (the docs' *The task* page) is a field here, with its unit, default and allowed
range. The arm's own parameters (lengths, masses, inertias, damping, effort
limits) are *not*: they live in the URDF, whose path is ``arm.urdf``.

A :class:`Config` is built once, at the edge (TOML file, command line), and
checked there:

>>> from fpctl.config import Config
>>> cfg = Config()                                   # the task's defaults
>>> cfg.wall.stiffness
2000.0
>>> cfg = cfg.with_overrides(["wall.stiffness=5000", "reward.w_p=0.7"])
>>> cfg.wall.stiffness, cfg.reward.w_p, round(cfg.reward.w_F, 3)
(5000.0, 0.7, 0.3)
>>> Config.from_dict({"wall": {"stifness": 1}})
Traceback (most recent call last):
...
fpctl.config.ConfigError: wall.stifness: unknown key; wall has: model, x, stiffness, damping, f_max, hc_stiffness, hc_exponent, hc_alpha, friction

Unknown keys, wrong types and out-of-range values raise :class:`ConfigError`
naming the field, its unit and the allowed range.

The same machinery serves every component's own settings (a controller's
gains, SAC's hyperparameters): a frozen dataclass deriving from
:class:`Settings` whose fields are declared with :func:`param`, read from TOML
or a dict by :func:`load_settings`.

Every file and string read here is bounded before it is parsed (docs/decisions.rst,
"Parsers that cannot be made to crash or hang"): only a regular file of at most
:data:`MAX_TOML_BYTES`, nested at most :data:`MAX_DEPTH` levels deep, and
overrides of at most :data:`MAX_OVERRIDE_CHARS` characters. Whatever is wrong
with one is a :class:`ConfigError` of one line.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import re
import reprlib
import stat
import sys
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, get_type_hints

if sys.version_info >= (3, 11):
    import tomllib
else:  # Python 3.10: the same parser, as the tomli package (a dependency there)
    import tomli as tomllib

from fpctl.errors import FpctlError
from fpctl.resources import shipped

__all__ = [
    "MAX_DEPTH",
    "MAX_INT",
    "MAX_OVERRIDE_CHARS",
    "MAX_TOML_BYTES",
    "ActuatorConfig",
    "ArmConfig",
    "Config",
    "ConfigError",
    "InitConfig",
    "RewardConfig",
    "Section",
    "SensorConfig",
    "Settings",
    "TaskConfig",
    "WallConfig",
    "check_depth",
    "check_field",
    "check_keys",
    "describe_fields",
    "load_settings",
    "load_toml",
    "param",
    "plant_fields",
    "range_text",
    "read_bounded",
    "shown",
    "shown_name",
    "split_override",
]

#: The largest TOML file fpctl reads (a config, a scenario, settings), in bytes: 1 MiB, some 350 times the
#: largest shipped one (3 kB), and parsed in about a second.
MAX_TOML_BYTES = 1 << 20
#: The deepest nesting of arrays and tables (dotted keys included) in a TOML file or override: the shipped
#: files nest at most 7 levels; Python's parser recurses (and fails) some 400 levels down.
MAX_DEPTH = 32
#: The longest ``section.field=value`` override (``--set``, ``--plant-set``, ``--sac-set``), in characters.
MAX_OVERRIDE_CHARS = 4096
#: The largest magnitude of an integer field: what a signed 64-bit integer holds, as numpy and torch take it.
MAX_INT = 2**63 - 1


class ConfigError(FpctlError, ValueError):
    """A configuration value is unknown, of the wrong type or out of range."""


class _Shown(reprlib.Repr):
    """``repr`` cut short: a few levels, a few items, integers too long for ``int`` to print told by size."""

    def __init__(self) -> None:
        super().__init__()
        self.maxlevel, self.maxlist, self.maxtuple, self.maxdict, self.maxstring, self.maxother = 3, 6, 6, 4, 60, 60

    def repr_int(self, x: int, level: int) -> str:
        if x.bit_length() <= 64:
            return repr(x)
        return f"{'-' if x < 0 else ''}<an integer of about {int(x.bit_length() * math.log10(2)) + 1} digits>"


_SHOWN = _Shown()


def shown(value: Any, limit: int = 120) -> str:
    """``value`` as an error message shows it: its ``repr``, on one line and at most about ``limit`` characters.

    Nested containers show a few levels and items, long strings their start, and
    integers too long to print their size, so that no value a file can hold makes
    a message long, multi-line, or fail to be made.

    Examples
    --------
    >>> shown([[[[1]]]]), shown(10**400), shown("a\\nb")
    ('[[[[...]]]]', '<an integer of about 401 digits>', "'a\\\\nb'")
    """
    try:
        text = _SHOWN.repr(value)
    except Exception:  # noqa: BLE001 - any value's repr may fail (it is user data); its type still tells
        text = f"<a {type(value).__name__}>"
    return text if len(text) <= limit else text[:limit - 3] + "..."


def shown_name(name: Any) -> str:
    """A key or path as a message names it: as is when short and printable, else :func:`shown` (quoted, escaped).

    >>> shown_name("wall.x"), shown_name("a\\nb")
    ('wall.x', "'a\\\\nb'")
    """
    text = str(name)
    return text if len(text) <= 200 and text.isprintable() else shown(text)


def param(
    default: Any,
    unit: str,
    doc: str,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
    choices: tuple[str, ...] | None = None,
    spec: str = "",
    plant: bool = False,
) -> Any:
    """A config field with its unit, documentation and allowed range.

    The field's type annotation says what it takes: ``bool``, ``int`` and ``float``
    (within ``lo``/``hi``), ``str`` (one of ``choices``, if given), a pair
    ``tuple[float, float]``, a list of numbers ``tuple[float, ...]`` (each within
    ``lo``/``hi``), or ``bool | str``: a switch that also takes the
    words of ``choices`` (``true``, ``false`` or ``"auto"``, resolved where the
    field is used).

    ``plant=True`` marks a field of the simulated plant that the controllers are
    not told of when it differs from the task: what a scenario or ``--plant-set``
    may change (:func:`plant_fields`).
    """
    meta = {
        "plant": plant,
        "unit": unit,
        "doc": doc,
        "lo": lo,
        "hi": hi,
        "lo_open": lo_open,
        "hi_open": hi_open,
        "choices": choices,
        "spec": spec,
    }
    return field(default=default, metadata=meta)


def range_text(meta: dataclasses.Field.metadata, kind: Any = float) -> str:  # type: ignore[name-defined]
    """The allowed values of a :func:`param` field of type ``kind``, in words (``">= 0 and <= 1"``)."""
    if kind == bool | str:
        return "true, false or " + " or ".join(repr(c) for c in meta["choices"] or ())
    if meta["choices"]:
        return "one of " + ", ".join(repr(c) for c in meta["choices"])
    if kind is bool:
        return "true or false"
    if kind is str:
        return "text"
    lo, hi = meta["lo"], meta["hi"]
    parts = []
    if lo is not None:
        parts.append(f"{'>' if meta['lo_open'] else '>='} {lo:g}")
    if hi is not None:
        parts.append(f"{'<' if meta['hi_open'] else '<='} {hi:g}")
    return " and ".join(parts) if parts else "any finite number"


class Section:
    """Validation shared by every section and settings class: types, ranges, choices, pairs.

    Subclasses are frozen dataclasses whose fields are declared with :func:`param`;
    ``_name`` is the prefix of their error messages (``wall`` in ``wall.x: ...``).
    """

    _name: str = ""

    def __post_init__(self) -> None:
        hints = _hints(type(self))
        for f in fields(self):
            value = getattr(self, f.name)
            object.__setattr__(self, f.name, _coerce(self._name, f, hints[f.name], value))
        self._check()

    def _check(self) -> None:
        """Cross-field checks of a section (overridden where needed)."""

    def _fail(self, name: str, message: str) -> None:
        raise ConfigError(f"{self._name}.{name}: {message}")


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    """The type hints of a section or settings class, resolved once (``get_type_hints`` is slow)."""
    return get_type_hints(cls)


def _coerce(section: str, f: dataclasses.Field, hint: Any, value: Any) -> Any:
    meta = f.metadata
    where = f"{section}.{f.name}"
    unit = f" ({meta['unit']})" if meta.get("unit") else ""
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: must be true or false, got {shown(value)}")
        return value
    if hint == bool | str:  # a switch with words of its own: true, false or one of choices
        if not isinstance(value, bool) and value not in (meta["choices"] or ()):
            raise ConfigError(f"{where}: must be {range_text(meta, hint)}, got {shown(value)}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: must be a string, got {shown(value)}")
        if meta["choices"] and value not in meta["choices"]:
            raise ConfigError(f"{where}: must be {range_text(meta)}, got {shown(value)}")
        return value
    if hint is float:
        return _number(where, meta, value, unit)
    if hint == tuple[float, float]:
        if not isinstance(value, (list, tuple)) or len(value) != 2:
            raise ConfigError(f"{where}: must be a pair [low, high]{unit}, got {shown(value)}")
        lo, hi = (_number(where, meta, v, unit) for v in value)
        if not lo < hi:
            raise ConfigError(f"{where}: low must be below high, got [{lo:g}, {hi:g}]{unit}")
        return (lo, hi)
    if hint == tuple[float, ...]:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: must be a list of numbers{unit}, got {shown(value)}")
        return tuple(_number(where, meta, v, unit) for v in value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: must be an integer, got {shown(value)}")
        _in_range(where, meta, value, unit)
        if abs(value) > MAX_INT:  # within a range open at one end, but more than numpy's integers hold
            raise ConfigError(f"{where}: must be within ±{MAX_INT}{unit}, a 64-bit integer, got {_number_text(value)}")
        return value
    raise TypeError(f"unsupported config type {hint!r} for {where}")  # pragma: no cover


def _number(where: str, meta: Any, value: Any, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where}: must be a number{unit}, got {shown(value)}")
    try:
        value = float(value)
    except OverflowError:  # an integer past the largest float (1.8e308)
        raise ConfigError(f"{where}: must be a finite number{unit}, got {_number_text(value)}") from None
    if not math.isfinite(value):
        raise ConfigError(f"{where}: must be finite{unit}, got {value!r}")
    _in_range(where, meta, value, unit)
    return value


def _number_text(value: float) -> str:
    """A number as a message shows it: a float by ``:g``, an integer whole (:func:`shown`: by size when huge)."""
    return shown(value) if isinstance(value, int) else f"{value:g}"


def in_range(meta: Any, value: float) -> bool:
    """Whether ``value`` lies in the allowed range of the :func:`param` field with metadata ``meta``."""
    lo, hi = meta["lo"], meta["hi"]
    return not ((lo is not None and (value < lo or (meta["lo_open"] and value == lo))) or (
        hi is not None and (value > hi or (meta["hi_open"] and value == hi))))


def _in_range(where: str, meta: Any, value: float, unit: str) -> None:
    if not in_range(meta, value):
        raise ConfigError(f"{where}: must be {range_text(meta)}{unit}, got {_number_text(value)}")


@dataclass(frozen=True)
class ArmConfig(Section):
    """The arm: which URDF, which frame, which gravity (task §1), and how the real one differs from it."""

    _name = "arm"
    urdf: str = param("", "", "The arm's URDF: a path, or a shipped arm's name (planar_2dof, planar_3dof); empty: "
                      "the paper's arm, urdf/planar_2dof.urdf.")
    robot: str = param("", "", "Instead of a URDF, an example-robot-data robot (e.g. ur5), whose joints move as "
                       "arm.joints names and whose other joints are held at arm.posture.")
    joints: str = param("", "", "With arm.robot: the joints that move, comma-separated, parallel axes (e.g. "
                        "shoulder_lift_joint,elbow_joint,wrist_1_joint); empty: all of them.")
    posture: str = param("", "rad", "With arm.robot: the held joints' angles, comma-separated name=value (e.g. "
                         "wrist_2_joint=1.5708); a joint not named is held at 0.")
    ee_frame: str = param("ee", "", "Name of the end-effector frame in the URDF (with arm.robot, empty or ee: the "
                          "robot's last frame).")
    gravity: float = param(-9.81, "m/s²", "Gravity along world y (the arm moves in a vertical plane).",
                        lo=-100.0, hi=100.0, spec="§1 (choice: vertical plane)")
    payload: float = param(0.0, "kg", "A point mass at the end-effector frame, added to the URDF's model.",
                           lo=0.0, hi=100.0, spec="extension (robustness)", plant=True)
    mass_scale: float = param(1.0, "", "Every link's mass and inertia times this.", lo=0.0, lo_open=True,
                              hi=10.0, spec="extension (robustness)", plant=True)
    damping_scale: float = param(1.0, "", "Every joint's viscous damping times this.", lo=0.0, hi=100.0,
                                 spec="extension (robustness)", plant=True)


@dataclass(frozen=True)
class WallConfig(Section):
    """The wall at ``x = x_wall`` and its contact law (task §2)."""

    _name = "wall"
    model: str = param("paper", "", "Contact law: the paper's linear spring-damper, or Hunt–Crossley.",
                    choices=("paper", "hunt_crossley"), spec="§2", plant=True)
    x: float = param(0.72, "m", "Position of the wall plane x = x_wall.", lo=0.0, lo_open=True, hi=10.0, spec="§2",
                     plant=True)
    stiffness: float = param(2000.0, "N/m", "Wall stiffness k_c of the paper's law.", lo=0.0, lo_open=True, spec="§2",
                             plant=True)
    damping: float = param(50.0, "N·s/m", "Wall damping d_c of the paper's law (acts only while pressing in).",
                        lo=0.0, spec="§2", plant=True)
    f_max: float = param(60.0, "N", "Clip of the normal force magnitude F_max.", lo=0.0, lo_open=True, spec="§2",
                         plant=True)
    hc_stiffness: float = param(2000.0, "N/m^n", "Hunt–Crossley stiffness k (extension, off by default).",
                             lo=0.0, lo_open=True, spec="§2 (extension)", plant=True)
    hc_exponent: float = param(1.5, "", "Hunt–Crossley exponent n.", lo=1.0, hi=3.0, spec="§2 (extension)",
                               plant=True)
    hc_alpha: float = param(0.2, "s/m", "Hunt–Crossley restitution parameter α in k δ^n (1 + 3/2 α v_n).",
                         lo=0.0, spec="§2 (choice of default)", plant=True)
    friction: float = param(0.0, "", "Coulomb friction coefficient μ along the wall (F_y); 0: frictionless.",
                         lo=0.0, hi=1.0, spec="§2 (extension)", plant=True)


@dataclass(frozen=True)
class TaskConfig(Section):
    """Timing, target and contact threshold (task §2, §3, §6)."""

    _name = "task"
    dt: float = param(0.01, "s", "Control period.", lo=1e-4, hi=1.0, spec="§3")
    substeps: int = param(10, "", "Physics sub-steps per control step (semi-implicit Euler).", lo=1, hi=1000, spec="§3")
    duration: float = param(5.0, "s", "Episode length; then truncated (no early termination).", lo=0.0, lo_open=True,
                         hi=3600.0, spec="§3")
    target_force: float = param(-15.0, "N", "Target normal force F_x* (negative: the wall pushes back).",
                             lo=-1000.0, hi=0.0, hi_open=True, spec="§2")
    contact_threshold: float = param(0.5, "N", "Contact is |F_x| above this.", lo=0.0, spec="§2")
    target_y: float = param(0.26, "m", "Target height y* of the end effector.", lo=-10.0, hi=10.0,
                         spec="§6 (choice: the paper's red star)")
    randomize_target: bool = param(False, "", "Draw y* uniformly from target_y_range at each reset.", spec="§6")
    target_y_range: tuple[float, float] = param((0.15, 0.40), "m", "Range of y* when randomize_target is on.",
                                             lo=-10.0, hi=10.0, spec="§6")
    velocity_scale: float = param(10.0, "rad/s", "Joint velocities are divided by this in the observation.",
                               lo=0.0, lo_open=True, spec="§4 (choice)")

    @property
    def n_steps(self) -> int:
        """Control steps per episode (500 by default)."""
        return int(round(self.duration / self.dt))

    def _check(self) -> None:
        if abs(self.n_steps * self.dt - self.duration) > 1e-9 * max(1.0, self.duration):
            self._fail("duration", f"must be a whole number of control periods (task.dt = {self.dt:g} s), "
                                   f"got {self.duration:g} s")


@dataclass(frozen=True)
class RewardConfig(Section):
    """The staged reward (task §5, paper Eqs. 5–7). ``w_F = 1 - w_p``."""

    _name = "reward"
    w_p: float = param(0.5, "", "Weight of the position term; w_F = 1 - w_p weights the force term.",
                    lo=0.0, hi=1.0, spec="§5")
    distance: float = param(30.0, "1/m²", "Free space: coefficient of -d² (d = distance to the wall).", lo=0.0,
                         spec="§5")
    progress: float = param(80.0, "1/m", "Free space: coefficient of the progress Δx towards the wall.", lo=0.0,
                         spec="§5")
    force: float = param(0.05, "1/N²", "Contact: coefficient of -(F_x - F_x*)².", lo=0.0, spec="§5")
    contact_bonus: float = param(8.0, "", "Contact: bonus per step in contact.", spec="§5")
    height: float = param(15.0, "1/m²", "Always: coefficient of -y_err².", lo=0.0, spec="§5")
    safety_penalty: float = param(10.0, "", "Penalty when |F_x| exceeds safety_fraction · F_max.", lo=0.0, spec="§5")
    safety_fraction: float = param(0.92, "", "Safety limit as a fraction of F_max.", lo=0.0, lo_open=True, hi=1.0,
                                spec="§5")
    smooth: float = param(0.005, "", "Coefficient of -‖a‖² (normalised action).", lo=0.0, spec="§5")

    @property
    def w_F(self) -> float:
        """Weight of the force term, ``1 - w_p``."""
        return 1.0 - self.w_p


@dataclass(frozen=True)
class InitConfig(Section):
    """Initial states and the training curriculum (task §6)."""

    _name = "init"
    x_range: tuple[float, float] = param((0.35, 0.50), "m", "Start EE x, uniform.", lo=-10.0, hi=10.0, spec="§6")
    y_range: tuple[float, float] = param((0.55, 0.70), "m", "Start EE y, uniform.", lo=-10.0, hi=10.0, spec="§6")
    elbow: str = param("up", "", "Elbow of the start pose: 'up' is q2 < 0.", choices=("up", "down"),
                    spec="§6 (choice)")
    posture: tuple[float, ...] = param((), "rad", "Reference posture of the start pose, one angle per joint: of the "
                                       "postures within the joint limits that reach the start, the nearest; empty: "
                                       "the elbow's, a joint with limits narrower than a turn at their middle.",
                                       lo=-10.0, hi=10.0, spec="extension (joint limits)")
    curriculum_prob: float = param(0.4, "", "Training only: probability of a near-wall start.", lo=0.0, hi=1.0,
                                spec="§6")
    near_wall_d_range: tuple[float, float] = param((0.005, 0.03), "m", "Near-wall start: distance to the wall.",
                                                lo=0.0, hi=10.0, spec="§6")
    near_wall_y_range: tuple[float, float] = param((0.20, 0.50), "m", "Near-wall start: EE y.", lo=-10.0, hi=10.0,
                                                spec="§6")


@dataclass(frozen=True)
class SensorConfig(Section):
    """What the arm's sensors add to the observation (the reward and the metrics use the true state).

    Gaussian noise, drawn from the episode's own generator at every step.
    """

    _name = "sensor"
    force_noise: float = param(0.0, "N", "Standard deviation of the noise on the measured F_x and F_y.", lo=0.0,
                               hi=100.0, spec="extension (robustness)", plant=True)
    force_bias: float = param(0.0, "N", "Constant offset of the measured F_x and F_y.", lo=-100.0, hi=100.0,
                              spec="extension (robustness)", plant=True)
    q_noise: float = param(0.0, "rad", "Standard deviation of the noise on the measured joint angles.", lo=0.0,
                           hi=1.0, spec="extension (robustness)", plant=True)
    v_noise: float = param(0.0, "rad/s", "Standard deviation of the noise on the measured joint velocities.",
                           lo=0.0, hi=10.0, spec="extension (robustness)", plant=True)


@dataclass(frozen=True)
class ActuatorConfig(Section):
    """How the applied torque differs from the commanded one."""

    _name = "actuator"
    delay: int = param(0, "steps", "Whole control steps between a command and its torque (zero torque before "
                       "the first command arrives).", lo=0, hi=3, spec="extension (robustness)", plant=True)
    torque_noise: float = param(0.0, "", "Standard deviation of Gaussian torque noise, as a fraction of each "
                                "joint's effort limit.", lo=0.0, hi=1.0, spec="extension (robustness)", plant=True)
    speed_limit: bool = param(False, "", "Drives that hold each joint within its URDF velocity limit, at every "
                              "physics sub-step: the torque along a joint's motion is capped from 90 % of the limit, "
                              "to none at it, and beyond it the drive brakes (the effort limit at 110 %).",
                              spec="extension (n-joint arms)")


_SECTIONS: dict[str, type[Section]] = {
    "arm": ArmConfig,
    "wall": WallConfig,
    "task": TaskConfig,
    "reward": RewardConfig,
    "init": InitConfig,
    "sensor": SensorConfig,
    "actuator": ActuatorConfig,
}


@dataclass(frozen=True)
class Config:
    """The whole task configuration: arm, wall, task, reward, initial states, sensors and actuators.

    Build it with :meth:`from_dict`, :meth:`from_toml` and :meth:`with_overrides`;
    every value is checked once, here.
    """

    arm: ArmConfig = field(default_factory=ArmConfig)
    wall: WallConfig = field(default_factory=WallConfig)
    task: TaskConfig = field(default_factory=TaskConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    init: InitConfig = field(default_factory=InitConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    actuator: ActuatorConfig = field(default_factory=ActuatorConfig)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Config:
        """Build from nested dicts ``{section: {field: value}}``; missing fields keep defaults."""
        if not isinstance(data, dict):
            raise ConfigError(f"config must be a table of sections, got {type(data).__name__}")
        kwargs = {}
        for name, values in data.items():
            if name not in _SECTIONS:
                raise ConfigError(f"{shown_name(name)}: unknown section; sections are: {', '.join(_SECTIONS)}")
            if not isinstance(values, dict):
                raise ConfigError(f"{name}: must be a table of fields, got {shown(values)}")
            section = _SECTIONS[name]
            check_keys(name, values, [f.name for f in fields(section)])
            kwargs[name] = section(**values)
        return cls(**kwargs)

    @classmethod
    def from_toml(cls, path: str | Path) -> Config:
        """Load a TOML file of sections; see :meth:`from_dict`.

        Raises
        ------
        ConfigError
            A file that cannot be read (:func:`load_toml`), or a bad value: naming
            the file and the field.
        """
        data = load_toml(path)
        try:
            return cls.from_dict(data)
        except ConfigError as exc:
            raise ConfigError(f"{shown_name(path)}: {exc}") from None
        except (RecursionError, OverflowError, MemoryError) as exc:  # a backstop: nothing should raise these
            raise ConfigError(f"{shown_name(path)}: cannot be checked ({type(exc).__name__})") from None

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Plain nested dict (tuples as lists), suitable for TOML or JSON."""
        out: dict[str, dict[str, Any]] = {}
        for name in _SECTIONS:
            sec = getattr(self, name)
            out[name] = {f.name: list(v) if isinstance(v := getattr(sec, f.name), tuple) else v for f in fields(sec)}
        return out

    def with_overrides(self, overrides: list[str] | dict[str, Any]) -> Config:
        """A copy with ``section.field=value`` overrides applied.

        Values are parsed as TOML (``5000``, ``true``, ``[0.1, 0.2]``, ``"paper"``);
        a bare word that is not TOML is taken as a string.
        """
        items = overrides.items() if isinstance(overrides, dict) else (split_override(o) for o in overrides)
        data = self.to_dict()
        for key, value in items:
            section, _, name = str(key).partition(".")
            if not name or section not in data:
                raise ConfigError(
                    f"{shown_name(key)}: overrides are section.field=value with section one of {', '.join(_SECTIONS)}"
                )
            check_keys(section, [name], list(data[section]))
            data[section][name] = value
        return Config.from_dict(data)

    def as_overrides(self) -> list[str]:
        """The ``section.field=value`` overrides that make this config from the task's defaults (``--set``
        items that :meth:`with_overrides` reads back), in the order of the fields.

        >>> Config().with_overrides(["wall.x=0.7", "arm.urdf=my_arm.urdf"]).as_overrides()
        ['arm.urdf=my_arm.urdf', 'wall.x=0.7']
        """
        default = Config().to_dict()
        return [f"{section}.{name}={_override_text(value)}" for section, values in self.to_dict().items()
                for name, value in values.items() if value != default[section][name]]


def plant_fields() -> dict[str, tuple[str, ...]]:
    """The plant's fields (:func:`param` with ``plant=True``) by section, in the config's order: what a
    scenario or ``--plant-set`` may change, and what the environment draws per episode.

    >>> plant_fields()["actuator"]
    ('delay', 'torque_noise')
    """
    out: dict[str, tuple[str, ...]] = {}
    for section in fields(Config):
        names = tuple(f.name for f in fields(section.default_factory) if f.metadata.get("plant"))
        if names:
            out[section.name] = names
    return out


def _override_text(value: Any) -> str:
    """A config value as an override's text that :func:`split_override` reads back as the same value."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list):
        return "[" + ", ".join(_override_text(v) for v in value) + "]"
    if isinstance(value, str):
        bare = value.isprintable() and value.strip() == value != "" and split_override(f"k={value}")[1] == value
        return value if bare else json.dumps(value)  # a TOML basic string: JSON's escapes are TOML's
    return repr(value)


def split_override(text: str) -> tuple[str, Any]:
    """``"key=value"`` as ``(key, value)``, the value parsed as TOML (a bare word as a string).

    Raises
    ------
    ConfigError
        No ``=`` or no key; more than :data:`MAX_OVERRIDE_CHARS` characters, or
        more than one line; a value nested deeper than :data:`MAX_DEPTH`.

    Examples
    --------
    >>> split_override("wall.x=0.7"), split_override("wall.model=hunt_crossley")
    (('wall.x', 0.7), ('wall.model', 'hunt_crossley'))
    """
    if not isinstance(text, str):
        raise ConfigError(f"override {shown(text)}: expected section.field=value")
    if len(text) > MAX_OVERRIDE_CHARS:
        raise ConfigError(f"override {shown(text, 60)}: longer than {MAX_OVERRIDE_CHARS} characters")
    if "\n" in text or "\r" in text:
        raise ConfigError(f"override {shown(text, 60)}: must be one line")
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"override {shown(text)}: expected section.field=value")
    where = f"override {shown_name(key.strip())}"
    raw = raw.strip()
    check_depth(raw, where)
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    except (ValueError, RecursionError, OverflowError, MemoryError) as exc:  # the parser's own limits
        raise ConfigError(f"{where}: the value cannot be read ({_first_line(exc)})") from None
    check_depth(value, where)
    return key.strip(), value


def check_field(key: str, value: Any) -> Any:
    """``value`` checked as config field ``key`` (``"section.field"``) of the task's defaults; returned as taken.

    The same as ``Config().with_overrides({key: value})`` (a :class:`Config` has
    no checks across sections: each section checks its own fields together), at a
    fraction of the cost: only the field's section is built.

    Raises
    ------
    ConfigError
        An unknown field, a value of the wrong type or out of range.

    Examples
    --------
    >>> check_field("actuator.delay", 2), check_field("wall.x", 1)
    (2, 1.0)
    """
    section, _, name = str(key).partition(".")
    if not name or section not in _SECTIONS:
        raise ConfigError(f"{shown_name(key)}: expected section.field with section one of {', '.join(_SECTIONS)}")
    cls = _SECTIONS[section]
    check_keys(section, [name], [f.name for f in fields(cls)])
    return getattr(cls(**{name: value}), name)


def field_type(key: str) -> Any:
    """The type of config field ``key`` (``"section.field"``), e.g. ``int`` for ``actuator.delay``."""
    section, _, name = key.partition(".")
    return _hints(_SECTIONS[section])[name]


def check_keys(section: str, given: Any, known: list[str], what: str = "key") -> None:
    """Refuse any name of ``given`` that is not in ``known``: one :class:`ConfigError` naming it.

    >>> check_keys("wall", {"x": 1}, ["x", "stiffness"])
    >>> check_keys("wall", ["stifness"], ["x", "stiffness"])
    Traceback (most recent call last):
    ...
    fpctl.config.ConfigError: wall.stifness: unknown key; wall has: x, stiffness
    """
    for key in given:
        if key not in known:
            raise ConfigError(f"{section}.{shown_name(key)}: unknown {what}; {section} has: {', '.join(known)}")


_FILE_KINDS = ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
               (stat.S_ISSOCK, "a socket"))


def _not_regular(mode: int) -> str | None:
    """What a file of ``mode`` is when it is not a regular file (``"a FIFO"``), else None."""
    if stat.S_ISREG(mode):
        return None
    return next((kind for test, kind in _FILE_KINDS if test(mode)), "not a regular file")


def read_bounded(path: str | Path, limit: int = MAX_TOML_BYTES, what: str = "a TOML file") -> bytes:
    """The bytes of the regular file ``path``, refused unread when it is anything else or larger than ``limit``.

    The file is looked at before it is opened (a FIFO would block the open, a
    device like ``/dev/zero`` never ends), opened without blocking, and looked at
    again through the open descriptor (in case it was swapped meanwhile); then at
    most ``limit + 1`` bytes are read.

    Parameters
    ----------
    path : str or Path
        The file.
    limit : int
        The most bytes it may have.
    what : str
        What it should be, for the messages (``"a TOML file"``: "give a TOML file").

    Raises
    ------
    ConfigError
        Naming the path: missing, a folder, not a regular file (a FIFO, a device,
        a socket), unreadable, or larger than ``limit``.
    """
    p = Path(path)
    name = shown_name(p)
    try:
        try:
            st = os.stat(p)
        except FileNotFoundError:
            raise ConfigError(f"config file not found: {name}") from None
        if stat.S_ISDIR(st.st_mode):
            raise ConfigError(f"{name}: is a folder, not {what}")
        if kind := _not_regular(st.st_mode):
            raise ConfigError(f"{name}: not a regular file ({kind}); give {what}")
        flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NOCTTY", 0)
        fd = os.open(p, flags)
        with os.fdopen(fd, "rb") as fh:
            if kind := _not_regular(os.fstat(fd).st_mode):
                raise ConfigError(f"{name}: not a regular file ({kind}); give {what}")
            data = fh.read(limit + 1)
    except ConfigError:
        raise
    except IsADirectoryError:
        raise ConfigError(f"{name}: is a folder, not {what}") from None
    except FileNotFoundError:
        raise ConfigError(f"config file not found: {name}") from None
    except OSError as exc:
        raise ConfigError(f"{name}: cannot be read ({exc.strerror or exc})") from None
    except ValueError as exc:  # a path the system cannot take (a NUL byte)
        raise ConfigError(f"{name}: cannot be read ({_first_line(exc)})") from None
    if len(data) > limit:
        size = max(st.st_size, len(data))
        raise ConfigError(f"{name}: {size:,} bytes{' or more' if size == len(data) else ''}; fpctl reads at most "
                          f"{limit:,} bytes of {what}")
    return data


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file, turning anything wrong with it into one :class:`ConfigError` naming it.

    The file is read by :func:`read_bounded` (a regular file of at most
    :data:`MAX_TOML_BYTES`) and its nesting bounded by :func:`check_depth`, before
    and after it is parsed.

    Raises
    ------
    ConfigError
        A missing, unreadable, too large or non-regular file; not UTF-8; not valid
        TOML; nested deeper than :data:`MAX_DEPTH`.
    """
    p = Path(path)
    name = shown_name(p)
    try:
        text = read_bounded(p).decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError(f"{name}: not a text file (TOML must be UTF-8)") from None
    check_depth(text, name)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{name}: not valid TOML: {_first_line(exc)}") from None
    except ValueError as exc:  # the parser's own limits, e.g. an integer of more than 4300 digits
        raise ConfigError(f"{name}: not valid TOML: {_first_line(exc).split(';')[0]}") from None
    except (RecursionError, OverflowError, MemoryError) as exc:  # a backstop: check_depth stops these first
        raise ConfigError(f"{name}: cannot be parsed ({type(exc).__name__}); "
                          f"nest arrays and tables at most {MAX_DEPTH} deep") from None
    check_depth(data, name)
    return data


def _first_line(exc: BaseException) -> str:
    """The first line of an exception's message (its type's name when it has none), fit for one of ours."""
    lines = str(exc).splitlines()
    return shown_name(lines[0]) if lines else type(exc).__name__


#: What can nest in TOML text: the strings and comments in which brackets do not count, and the brackets. Every
#: alternative of a string matches to its end or, unterminated, to the end of its line or of the text, so that the
#: scan reads each character once whatever the text.
_NESTING = re.compile(
    r'"""(?:[^"\\]|\\[\s\S]|"(?!""))*(?:"{3,5}|\Z)'  # a multi-line basic string
    r"|'''(?:[^']|'(?!''))*(?:'{3,5}|\Z)"  # a multi-line literal string
    r'|"(?:[^"\\\n]|\\.)*"?'  # a basic string
    r"|'[^'\n]*'?"  # a literal string
    r"|#[^\n]*"  # a comment
    r"|(?P<open>[\[{])|(?P<close>[\]}])"
    r"|[^\"'#\[\]{}]+"
)


def check_depth(data: Any, where: str, limit: int = MAX_DEPTH) -> None:
    """Refuse TOML text, or the data parsed from it, nested more than ``limit`` levels deep.

    In text, the brackets of arrays and inline tables (and of table headers)
    count, outside strings and comments; in data, the keys and indices that lead
    to a list or dict (its level; the whole document's is 0), so dotted keys
    (``a.b.c = 1``) count too. Neither walk recurses.

    Raises
    ------
    ConfigError
        Naming ``where``, and the line or the keys of the nesting.

    Examples
    --------
    >>> check_depth("x = [[1]]  # [[[[", "f.toml", limit=2)
    >>> check_depth({"a": {"b": [1]}}, "f.toml", limit=2)
    >>> check_depth({"a": {"b": [[1]]}}, "f.toml", limit=2)
    Traceback (most recent call last):
    ...
    fpctl.config.ConfigError: f.toml: a.b[0]: nested deeper than 2 levels
    """
    if isinstance(data, str):
        depth = 0
        for m in _NESTING.finditer(data):
            if m.lastgroup == "open":
                depth += 1
                if depth > limit:
                    line = data.count("\n", 0, m.start()) + 1
                    raise ConfigError(f"{where}: line {line}: arrays and tables nested deeper than {limit} levels")
            elif m.lastgroup == "close":
                depth = max(0, depth - 1)
        return
    stack: list[tuple[Any, int, tuple[Any, ...]]] = [(data, 0, ())]
    while stack:
        node, depth, keys = stack.pop()
        if not isinstance(node, (dict, list)):
            continue
        if depth > limit:
            path = "".join(f"[{k}]" if isinstance(k, int) else f"{'.' if i else ''}{shown_name(k)}"
                           for i, k in enumerate(keys[:4]))
            raise ConfigError(f"{where}: {path}{'...' if len(keys) > 4 else ''}: nested deeper than {limit} levels")
        children = node.items() if isinstance(node, dict) else enumerate(node)
        stack.extend((v, depth + 1, keys + (k,)) for k, v in children if isinstance(v, (dict, list)))


def describe_fields() -> list[dict[str, Any]]:
    """Every field of :class:`Config` with section, name, type, default, unit, range and doc.

    Used to generate the documentation's parameter tables, so they cannot drift.
    """
    rows = []
    for name, section in _SECTIONS.items():
        hints = _hints(section)
        for f in fields(section):
            rows.append({
                "section": name,
                "name": f.name,
                "type": getattr(hints[f.name], "__name__", str(hints[f.name])),
                "default": f.default,
                "unit": f.metadata["unit"],
                "range": range_text(f.metadata, hints[f.name]),
                "doc": f.metadata["doc"],
                "spec": f.metadata["spec"],
            })
    return rows


@dataclass(frozen=True)
class Settings(Section):
    """Base of every component's own settings (a controller's, SAC's): validated like the task config.

    A controller without settings of its own uses this (no fields). A subclass
    may design itself for an arm without tuned settings of its own
    (:meth:`design`); one that does not gives such an arm the paper's arm's.
    """

    @classmethod
    def design(cls, config: Any, paper: Settings) -> tuple[Settings, dict[str, Any]] | None:
        """Settings designed from the model of the task's arm, for an arm with no ``baselines/<arm>/<name>.toml``.

        :func:`load_settings` asks for them in place of the paper's arm's. A design
        takes seconds at most: it is the part of ``fpctl tune`` that needs no search.

        Parameters
        ----------
        config : Config
            The task, its arm among it.
        paper : Settings
            The paper's arm's settings (``baselines/<name>.toml``, else the defaults): the reference the
            design keeps the closed loop of.

        Returns
        -------
        (Settings, dict) or None
            The designed settings and the numbers they were designed from (the provenance's ``designed``);
            None (this base class): no design, the arm gets ``paper``.
        """
        return None


def load_settings(cls: type[Settings], source: Any, name: str, arm: str = "",
                  config: Config | None = None) -> tuple[Settings, dict[str, Any]]:
    """Validated settings of type ``cls`` and their provenance.

    Parameters
    ----------
    cls : type
        A :class:`Settings` subclass.
    source : None, str, path, dict or Settings
        ``None``: the shipped ``baselines/<arm>/<name>.toml`` when ``arm`` has one;
        else, given ``config``, the settings ``cls`` designs for the arm
        (:meth:`Settings.design`, from the paper's arm's); else
        ``baselines/<name>.toml`` (the paper's arm) when it exists, else the
        defaults. A path: a TOML file with a ``[settings]`` table (and optionally
        ``[provenance]``). A dict: the settings fields.
    name : str
        The component's name, the prefix of error messages.
    arm : str
        The task's arm (:func:`fpctl.model.arm_name`); empty: the paper's.
    config : Config, optional
        The task, for a design on an arm without settings of its own. The
        provenance of designed settings has ``method = "designed"``, the numbers
        under ``designed``, and ``tune``, the ``fpctl tune`` command that tunes them.

    Raises
    ------
    ConfigError
        An unknown table or setting, or a value out of range.
    """
    if isinstance(source, cls):
        return source, {}
    provenance: dict[str, Any] = {}
    if source is None:
        own = shipped("baselines", arm, f"{name}.toml") if arm else None
        path = own if own is not None and own.is_file() else shipped("baselines", f"{name}.toml")
        if arm and path != own and config is not None and (designed := _designed(cls, name, arm, config, path)):
            return designed
        if not path.is_file():
            return cls(), {"method": "built-in defaults"}
        source = path
        if arm and path != own:
            provenance["arm"] = f"tuned for the paper's arm: no baselines/{arm}/{name}.toml (fpctl tune {name})"
    where = ""
    if isinstance(source, (str, Path)):
        data = load_toml(source)
        where = shown_name(source)
        unknown = set(data) - {"settings", "provenance"}
        if unknown:
            raise ConfigError(f"{where}: unknown table(s) {shown(sorted(unknown))}; expected [settings] and "
                              "[provenance]")
        for table in ("settings", "provenance"):
            if not isinstance(data.get(table, {}), dict):
                raise ConfigError(f"{where}: [{table}] must be a table, got {shown(data[table])}")
        provenance = dict(data.get("provenance", {})) | provenance
        provenance.setdefault("file", str(source))
        source = data.get("settings", {})
    if not isinstance(source, dict):
        raise ConfigError(f"{name} settings must be a table, got {type(source).__name__}")
    try:
        check_keys(name, source, [f.name for f in fields(cls)], what="setting")
        return cls(**source), provenance
    except ConfigError as exc:
        if not where:
            raise
        raise ConfigError(f"{where}: {exc}") from None


def _designed(cls: type[Settings], name: str, arm: str, config: Config, paper_file: Path
              ) -> tuple[Settings, dict[str, Any]] | None:
    """What :meth:`Settings.design` of ``cls`` makes for ``arm`` from the paper's arm's settings, with its
    provenance; None when ``cls`` has no design."""
    import shlex

    paper = load_settings(cls, paper_file, name)[0] if paper_file.is_file() else cls()
    result = cls.design(config, paper)
    if result is None:
        return None
    settings, designed = result
    tune = shlex.join(["fpctl", "tune", name] + [w for item in config.as_overrides() for w in ("--set", item)])
    provenance: dict[str, Any] = {
        "method": "designed",
        "arm": f"designed for this arm from its model, not tuned: no baselines/{arm}/{name}.toml ({tune})",
        "designed": designed,
        "tune": tune,
    }
    if paper_file.is_file():
        provenance["file"] = str(paper_file)  # the reference the design starts from (its bytes are in fingerprints)
    return settings, provenance
