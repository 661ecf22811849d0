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
"""

from __future__ import annotations

import dataclasses
import math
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
    "check_keys",
    "describe_fields",
    "load_settings",
    "load_toml",
    "param",
    "range_text",
    "split_override",
]


class ConfigError(FpctlError, ValueError):
    """A configuration value is unknown, of the wrong type or out of range."""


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
) -> Any:
    """A config field with its unit, documentation and allowed range.

    The field's type annotation says what it takes: ``bool``, ``int`` and ``float``
    (within ``lo``/``hi``), ``str`` (one of ``choices``, if given), a pair
    ``tuple[float, float]``, or ``bool | str``: a switch that also takes the
    words of ``choices`` (``true``, ``false`` or ``"auto"``, resolved where the
    field is used).
    """
    meta = {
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
        hints = get_type_hints(type(self))
        for f in fields(self):
            value = getattr(self, f.name)
            object.__setattr__(self, f.name, _coerce(self._name, f, hints[f.name], value))
        self._check()

    def _check(self) -> None:
        """Cross-field checks of a section (overridden where needed)."""

    def _fail(self, name: str, message: str) -> None:
        raise ConfigError(f"{self._name}.{name}: {message}")


def _coerce(section: str, f: dataclasses.Field, hint: Any, value: Any) -> Any:
    meta = f.metadata
    where = f"{section}.{f.name}"
    unit = f" ({meta['unit']})" if meta.get("unit") else ""
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: must be true or false, got {value!r}")
        return value
    if hint == bool | str:  # a switch with words of its own: true, false or one of choices
        if not isinstance(value, bool) and value not in (meta["choices"] or ()):
            raise ConfigError(f"{where}: must be {range_text(meta, hint)}, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: must be a string, got {value!r}")
        if meta["choices"] and value not in meta["choices"]:
            raise ConfigError(f"{where}: must be {range_text(meta)}, got {value!r}")
        return value
    if hint is float:
        return _number(where, meta, value, unit)
    if hint == tuple[float, float]:
        if not isinstance(value, (list, tuple)) or len(value) != 2:
            raise ConfigError(f"{where}: must be a pair [low, high]{unit}, got {value!r}")
        lo, hi = (_number(where, meta, v, unit) for v in value)
        if not lo < hi:
            raise ConfigError(f"{where}: low must be below high, got [{lo:g}, {hi:g}]{unit}")
        return (lo, hi)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: must be an integer, got {value!r}")
        _in_range(where, meta, value, unit)
        return value
    raise TypeError(f"unsupported config type {hint!r} for {where}")  # pragma: no cover


def _number(where: str, meta: Any, value: Any, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where}: must be a number{unit}, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(f"{where}: must be finite{unit}, got {value!r}")
    _in_range(where, meta, value, unit)
    return value


def in_range(meta: Any, value: float) -> bool:
    """Whether ``value`` lies in the allowed range of the :func:`param` field with metadata ``meta``."""
    lo, hi = meta["lo"], meta["hi"]
    return not ((lo is not None and (value < lo or (meta["lo_open"] and value == lo))) or (
        hi is not None and (value > hi or (meta["hi_open"] and value == hi))))


def _in_range(where: str, meta: Any, value: float, unit: str) -> None:
    if not in_range(meta, value):
        raise ConfigError(f"{where}: must be {range_text(meta)}{unit}, got {value:g}")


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
                           lo=0.0, hi=100.0, spec="extension (robustness)")
    mass_scale: float = param(1.0, "", "Every link's mass and inertia times this.", lo=0.0, lo_open=True,
                              hi=10.0, spec="extension (robustness)")
    damping_scale: float = param(1.0, "", "Every joint's viscous damping times this.", lo=0.0, hi=100.0,
                                 spec="extension (robustness)")


@dataclass(frozen=True)
class WallConfig(Section):
    """The wall at ``x = x_wall`` and its contact law (task §2)."""

    _name = "wall"
    model: str = param("paper", "", "Contact law: the paper's linear spring-damper, or Hunt–Crossley.",
                    choices=("paper", "hunt_crossley"), spec="§2")
    x: float = param(0.72, "m", "Position of the wall plane x = x_wall.", lo=0.0, lo_open=True, hi=10.0, spec="§2")
    stiffness: float = param(2000.0, "N/m", "Wall stiffness k_c of the paper's law.", lo=0.0, lo_open=True, spec="§2")
    damping: float = param(50.0, "N·s/m", "Wall damping d_c of the paper's law (acts only while pressing in).",
                        lo=0.0, spec="§2")
    f_max: float = param(60.0, "N", "Clip of the normal force magnitude F_max.", lo=0.0, lo_open=True, spec="§2")
    hc_stiffness: float = param(2000.0, "N/m^n", "Hunt–Crossley stiffness k (extension, off by default).",
                             lo=0.0, lo_open=True, spec="§2 (extension)")
    hc_exponent: float = param(1.5, "", "Hunt–Crossley exponent n.", lo=1.0, hi=3.0, spec="§2 (extension)")
    hc_alpha: float = param(0.2, "s/m", "Hunt–Crossley restitution parameter α in k δ^n (1 + 3/2 α v_n).",
                         lo=0.0, spec="§2 (choice of default)")
    friction: float = param(0.0, "", "Coulomb friction coefficient μ along the wall (F_y); 0: frictionless.",
                         lo=0.0, hi=1.0, spec="§2 (extension)")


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
                               hi=100.0, spec="extension (robustness)")
    force_bias: float = param(0.0, "N", "Constant offset of the measured F_x and F_y.", lo=-100.0, hi=100.0,
                              spec="extension (robustness)")
    q_noise: float = param(0.0, "rad", "Standard deviation of the noise on the measured joint angles.", lo=0.0,
                           hi=1.0, spec="extension (robustness)")
    v_noise: float = param(0.0, "rad/s", "Standard deviation of the noise on the measured joint velocities.",
                           lo=0.0, hi=10.0, spec="extension (robustness)")


@dataclass(frozen=True)
class ActuatorConfig(Section):
    """How the applied torque differs from the commanded one."""

    _name = "actuator"
    delay: int = param(0, "steps", "Whole control steps between a command and its torque (zero torque before "
                       "the first command arrives).", lo=0, hi=3, spec="extension (robustness)")
    torque_noise: float = param(0.0, "", "Standard deviation of Gaussian torque noise, as a fraction of each "
                                "joint's effort limit.", lo=0.0, hi=1.0, spec="extension (robustness)")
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
                raise ConfigError(f"{name}: unknown section; sections are: {', '.join(_SECTIONS)}")
            if not isinstance(values, dict):
                raise ConfigError(f"{name}: must be a table of fields, got {values!r}")
            section = _SECTIONS[name]
            check_keys(name, values, [f.name for f in fields(section)])
            kwargs[name] = section(**values)
        return cls(**kwargs)

    @classmethod
    def from_toml(cls, path: str | Path) -> Config:
        """Load a TOML file of sections; see :meth:`from_dict`."""
        return cls.from_dict(load_toml(path))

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
            section, _, name = key.partition(".")
            if not name or section not in data:
                raise ConfigError(
                    f"{key}: overrides are section.field=value with section one of {', '.join(_SECTIONS)}"
                )
            check_keys(section, [name], list(data[section]))
            data[section][name] = value
        return Config.from_dict(data)


def split_override(text: str) -> tuple[str, Any]:
    """``"key=value"`` as ``(key, value)``, the value parsed as TOML (a bare word as a string)."""
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"override {text!r}: expected section.field=value")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key.strip(), value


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
            raise ConfigError(f"{section}.{key}: unknown {what}; {section} has: {', '.join(known)}")


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file, turning a missing file or a syntax error into :class:`ConfigError`."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"config file not found: {p}") from None
    except IsADirectoryError:
        raise ConfigError(f"{p}: is a folder, not a TOML file") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{p}: not a text file (TOML must be UTF-8)") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot be read ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None


def describe_fields() -> list[dict[str, Any]]:
    """Every field of :class:`Config` with section, name, type, default, unit, range and doc.

    Used to generate the documentation's parameter tables, so they cannot drift.
    """
    rows = []
    for name, section in _SECTIONS.items():
        hints = get_type_hints(section)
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

    A controller without settings of its own uses this (no fields).
    """


def load_settings(cls: type[Settings], source: Any, name: str, arm: str = "") -> tuple[Settings, dict[str, Any]]:
    """Validated settings of type ``cls`` and their provenance.

    Parameters
    ----------
    cls : type
        A :class:`Settings` subclass.
    source : None, str, path, dict or Settings
        ``None``: the shipped ``baselines/<arm>/<name>.toml`` when ``arm`` has one,
        else ``baselines/<name>.toml`` (the paper's arm) when it exists, else the
        defaults. A path: a TOML file with a ``[settings]`` table (and optionally
        ``[provenance]``). A dict: the settings fields.
    name : str
        The component's name, the prefix of error messages.
    arm : str
        The task's arm (:func:`fpctl.model.arm_name`); empty: the paper's.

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
        if not path.is_file():
            return cls(), {"method": "built-in defaults"}
        source = path
        if arm and path != own:
            provenance["arm"] = f"tuned for the paper's arm: no baselines/{arm}/{name}.toml (fpctl tune {name})"
    if isinstance(source, (str, Path)):
        data = load_toml(source)
        unknown = set(data) - {"settings", "provenance"}
        if unknown:
            raise ConfigError(f"{source}: unknown table(s) {sorted(unknown)}; expected [settings] and [provenance]")
        provenance = dict(data.get("provenance", {})) | provenance
        provenance.setdefault("file", str(source))
        source = data.get("settings", {})
    if not isinstance(source, dict):
        raise ConfigError(f"{name} settings must be a table, got {type(source).__name__}")
    check_keys(name, source, [f.name for f in fields(cls)], what="setting")
    return cls(**source), provenance
