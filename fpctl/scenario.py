"""Scenarios: how the simulated plant differs from the task the controllers are told.

The config a user gives (``--config``, ``--set``) is the *nominal* task: what
every controller knows. A scenario changes only the plant, the arm and wall that
the environment simulates, and its sensors and actuators. Each of its fields is
a value or a distribution drawn at every reset:

.. code-block:: toml

    description = "The wall up to 3 cm nearer or farther than the controllers are told."

    [wall]
    x = {uniform = [0.69, 0.75]}            # m
    stiffness = {log_uniform = [500, 20000]}
    model = {choice = ["paper", "hunt_crossley"]}

The draws of episode ``i`` come from a generator seeded by that episode's reset
seed alone, so in episode ``i`` every controller meets the same plant (common
random numbers), and the start state (drawn from the environment's own
generator) is the one it would be without the scenario.

Shipped scenarios live in ``fpctl/scenarios/*.toml`` (``fpctl scenarios`` lists
them); any other TOML file of the same form can be given by path.

>>> from fpctl.config import Config
>>> from fpctl.scenario import load_scenario
>>> s = load_scenario("wall_shift")
>>> plant, drawn = s.draw(Config(), seed=1000)
>>> 0.69 <= plant.wall.x <= 0.75, list(drawn)
(True, ['wall.x'])
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib.resources import files
from pathlib import Path
from typing import Any

import numpy as np

from fpctl.config import (
    Config,
    ConfigError,
    check_field,
    check_keys,
    field_type,
    load_toml,
    plant_fields,
    shown,
    shown_name,
    split_override,
)

__all__ = ["FAMILIES", "MAX_CHOICES", "PLANT_FIELDS", "Distribution", "Family", "Scenario", "generator",
           "load_scenario", "plant_overrides", "scenario_names"]

#: The config fields a scenario (or ``--plant-set``) may change: the plant, not the task (the fields declared
#: ``plant=True``, :func:`fpctl.config.plant_fields`).
PLANT_FIELDS: dict[str, tuple[str, ...]] = plant_fields()

_KINDS = ("uniform", "log_uniform", "choice")
#: The most values a ``choice`` may list (each distinct one is checked once, in time linear in their number).
MAX_CHOICES = 1000
#: Salt of the scenario's generator: its draws never reuse the environment's own stream.
_SALT = 0x5CE7A


def generator(seed: int | None) -> np.random.Generator:
    """The generator of a scenario's draws for an episode reset with ``seed`` (its own stream)."""
    return np.random.default_rng(None if seed is None else [int(seed), _SALT])


@dataclass(frozen=True)
class Distribution:
    """A field's distribution: ``uniform``, ``log_uniform`` (both ends included) or ``choice``.

    An integer field drawn ``uniform`` takes whole values in ``[low, high]``.
    """

    kind: str
    args: tuple[Any, ...]
    integer: bool = False

    def draw(self, rng: np.random.Generator) -> Any:
        """One value."""
        if self.kind == "choice":
            return self.args[int(rng.integers(len(self.args)))]
        lo, hi = self.args
        if self.integer:
            return int(rng.integers(int(lo), int(hi) + 1))
        if self.kind == "uniform":
            return float(rng.uniform(lo, hi))
        return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))

    def support(self) -> list[Any]:
        """The values that bound what it draws (both ends, or every choice): each must be valid."""
        return list(self.args)

    def to_plain(self) -> dict[str, list[Any]]:
        return {self.kind: list(self.args)}


@dataclass(frozen=True)
class Scenario:
    """A plant: fixed values and distributions of plant fields, drawn at every reset.

    Parameters
    ----------
    name : str
        Its name (the file's stem for a file).
    fields : dict
        ``{"section.field": value or Distribution}``, only :data:`PLANT_FIELDS`.
    description : str
        One line for ``fpctl scenarios``.
    """

    name: str
    fields: dict[str, Any] = field(default_factory=dict)
    description: str = ""

    @property
    def random(self) -> bool:
        """Whether any field is drawn (else every episode meets the same plant)."""
        return any(isinstance(v, Distribution) for v in self.fields.values())

    def draw(self, nominal: Config, seed: int | np.random.Generator | None) -> tuple[Config, dict[str, Any]]:
        """The plant of an episode: ``nominal`` with this scenario's fields, drawn with ``seed``.

        ``seed`` is an episode's reset seed (the draws then depend on it alone, see
        :func:`generator`) or a generator to draw from. Returns the plant's config and
        the values given to each field (sorted by name).
        """
        rng = seed if isinstance(seed, np.random.Generator) else generator(seed)
        drawn = {k: (v.draw(rng) if isinstance(v, Distribution) else v) for k, v in sorted(self.fields.items())}
        return (nominal.with_overrides(drawn) if drawn else nominal), drawn

    def with_fields(self, other: Scenario) -> Scenario:
        """This scenario with ``other``'s fields on top (``--scenario`` then ``--plant-set``)."""
        return Scenario(f"{self.name}+{other.name}", {**self.fields, **other.fields}, self.description)

    def to_plain(self) -> dict[str, Any]:
        """The scenario as plain data (what ``summary.json`` records)."""
        return {"name": self.name, "description": self.description,
                "fields": {k: v.to_plain() if isinstance(v, Distribution) else v for k, v in self.fields.items()}}

    @classmethod
    def from_dict(cls, data: dict[str, Any], name: str, where: str = "scenario") -> Scenario:
        """Build and check a scenario from ``{"description": ..., section: {field: value or {kind: args}}}``.

        Every bound of every distribution is checked against the config's own
        range, so a scenario cannot draw an invalid plant.

        Raises
        ------
        ConfigError
            Naming the file, the field and what is allowed.
        """
        if not isinstance(data, dict):
            raise ConfigError(f"{where}: must be a table of sections")
        description = data.get("description", "")
        if not isinstance(description, str):
            raise ConfigError(f"{where}: description must be a string, got {shown(description)}")
        fields_: dict[str, Any] = {}
        for section, values in data.items():
            if section == "description":
                continue
            if section not in PLANT_FIELDS:
                raise ConfigError(f"{where}: {shown_name(section)}: not a plant section; a scenario changes "
                                  f"{', '.join(PLANT_FIELDS)} (the task itself comes from --config and --set)")
            if not isinstance(values, dict):
                raise ConfigError(f"{where}: {section}: must be a table of fields, got {shown(values)}")
            try:
                check_keys(section, values, list(PLANT_FIELDS[section]), what="plant field")
            except ConfigError as exc:
                raise ConfigError(f"{where}: {exc}") from None
            for name_, value in values.items():
                key = f"{section}.{name_}"
                fields_[key] = _parse_field(key, value, where)
        return cls(name, fields_, description)

    @classmethod
    def from_plain(cls, data: dict[str, Any]) -> Scenario:
        """The inverse of :meth:`to_plain` (checked like a file)."""
        sections: dict[str, Any] = {"description": data.get("description", "")}
        for key, value in (data.get("fields") or {}).items():
            section, _, name_ = str(key).partition(".")
            sections.setdefault(section, {})[name_] = value
        return cls.from_dict(sections, str(data.get("name", "scenario")))

    @classmethod
    def from_toml(cls, path: str | Path) -> Scenario:
        """Load a scenario file (see the module's documentation for the format).

        Raises
        ------
        ConfigError
            A file that cannot be read (:func:`fpctl.config.load_toml`: not a
            regular file, too large, not TOML, nested too deeply) or a bad field,
            naming the file.
        """
        p = Path(path)
        where = shown_name(p)
        data = load_toml(p)
        try:
            return cls.from_dict(data, p.stem, where=where)
        except (RecursionError, OverflowError, MemoryError) as exc:  # a backstop: nothing should raise these
            raise ConfigError(f"{where}: cannot be checked ({type(exc).__name__})") from None


def _whole(a: float) -> bool:
    """Whether the number ``a`` is a whole number (an int of any size, or a float without a fraction)."""
    return isinstance(a, int) or float(a).is_integer()


def _parse_field(key: str, value: Any, where: str) -> Any:
    integer = field_type(key) is int
    if isinstance(value, dict):
        if len(value) != 1 or next(iter(value)) not in _KINDS:
            raise ConfigError(f"{where}: {key}: a distribution is one of {{uniform = [low, high]}}, "
                              f"{{log_uniform = [low, high]}} or {{choice = [...]}}, got {shown(value)}")
        kind, args = next(iter(value.items()))
        if not isinstance(args, list) or not args:
            raise ConfigError(f"{where}: {key}: {kind} needs a non-empty list, got {shown(args)}")
        if kind in ("uniform", "log_uniform"):
            numeric = all(isinstance(a, (int, float)) and not isinstance(a, bool) for a in args)
            if len(args) != 2 or not numeric or not args[0] <= args[1]:
                raise ConfigError(f"{where}: {key}: {kind} needs [low, high] with low <= high, got {shown(args)}")
            if kind == "log_uniform" and (args[0] <= 0 or integer):
                raise ConfigError(f"{where}: {key}: log_uniform needs low > 0 and a real-valued field, "
                                  f"got {shown(args)}")
            if integer and not all(_whole(a) for a in args):
                raise ConfigError(f"{where}: {key}: an integer field's uniform needs whole ends, got {shown(args)}")
        elif len(args) > MAX_CHOICES:
            raise ConfigError(f"{where}: {key}: choice lists at most {MAX_CHOICES} values, got {len(args)}")
        dist = Distribution(kind, tuple(args), integer=integer and kind == "uniform")
        _check_values(key, dist.support(), where)
        return dist
    _check_values(key, [value], where)
    return value


def _check_values(key: str, values: list[Any], where: str) -> None:
    """Check each distinct value of ``values`` once as config field ``key`` (:func:`fpctl.config.check_field`)."""
    seen: set[tuple[type, Any]] = set()
    for value in values:
        try:
            token = (type(value), value)
            if token in seen:
                continue
            seen.add(token)
        except TypeError:  # unhashable (a list, a table): checked, and refused, each time
            pass
        try:
            check_field(key, value)
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None


def _shipped_dir() -> Path:
    return Path(str(files("fpctl").joinpath("scenarios")))


def scenario_names() -> list[str]:
    """The shipped scenarios, sorted."""
    return sorted(p.stem for p in _shipped_dir().glob("*.toml"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A shipped scenario by name, or a scenario file by path.

    Raises
    ------
    ConfigError
        An unknown name (listing the shipped ones) or a bad file.
    """
    text = str(name_or_path)
    if "/" not in text and not text.endswith(".toml"):
        shipped = _shipped_dir() / f"{text}.toml"
        try:
            known = shipped.is_file()
        except OSError:  # a name the system cannot take (too long)
            known = False
        if known:
            return Scenario.from_toml(shipped)
        raise ConfigError(f"--scenario: unknown scenario {shown(text)}; shipped: {', '.join(scenario_names())} "
                          "(or give the path of a TOML file)")
    return Scenario.from_toml(text)


def plant_overrides(items: list[str], name: str = "plant-set") -> Scenario:
    """``--plant-set section.field=value`` items as a scenario of fixed values (plant fields only)."""
    data: dict[str, dict[str, Any]] = {}
    for item in items:
        key, value = split_override(item)
        section, _, field_ = key.partition(".")
        if section not in PLANT_FIELDS or not field_:
            raise ConfigError(f"--plant-set {shown_name(key)}: not a plant field; plant fields are "
                              + ", ".join(f"{s}.{f}" for s, fs in PLANT_FIELDS.items() for f in fs))
        data.setdefault(section, {})[field_] = value
    return Scenario.from_dict(data, name, where="--plant-set")


@dataclass(frozen=True)
class Family:
    """A one-at-a-time perturbation of the plant: one field, swept over magnitudes.

    Parameters
    ----------
    name : str
        What ``fpctl robustness --families`` calls it.
    field : str
        The plant field it changes (one of :data:`PLANT_FIELDS`).
    values : tuple
        The default magnitudes.
    label : str
        The magnitude's axis label, with its unit.
    offset : bool
        The magnitude is added to the nominal value (a shift) instead of replacing it.
    log : bool
        Magnitudes spread over decades: draw them on a logarithmic axis.
    """

    name: str
    field: str
    values: tuple[Any, ...]
    label: str
    offset: bool = False
    log: bool = False

    def nominal(self, config: Config) -> Any:
        """The magnitude at which the plant is the nominal task."""
        return 0.0 if self.offset else _get(config, self.field)

    def value(self, config: Config, magnitude: Any) -> Any:
        """The plant field's value at ``magnitude``."""
        return _get(config, self.field) + magnitude if self.offset else magnitude

    def scenario(self, config: Config, magnitude: Any) -> Scenario:
        """The plant at ``magnitude`` as a scenario of one fixed field (checked against its range)."""
        value = self.value(config, magnitude)
        section, _, name_ = self.field.partition(".")
        where = f"--values {self.name}"
        return Scenario.from_dict({"description": f"{self.label} = {magnitude}", section: {name_: value}},
                                  f"{self.name}={magnitude}", where=where)

    def parse(self, text: str) -> tuple[Any, ...]:
        """Magnitudes from ``"a,b,c"``, of the field's type (each checked by :meth:`scenario`)."""
        hint = field_type(self.field)
        out: list[Any] = []
        for item in (t.strip() for t in str(text).split(",")):
            if not item:
                continue
            try:
                out.append(hint(item) if hint in (int, float) else item)
            except ValueError:
                raise ConfigError(f"--values {self.name}: {item!r} is not {'an integer' if hint is int else 'a number'}"
                                  ) from None
        if not out:
            raise ConfigError(f"--values {self.name}: give at least one magnitude")
        if len(set(out)) != len(out):
            raise ConfigError(f"--values {self.name}: duplicate magnitudes in {text!r}")
        return tuple(out)


def _get(config: Config, key: str) -> Any:
    section, _, name = key.partition(".")
    return getattr(getattr(config, section), name)


#: The perturbation families of ``fpctl robustness``: a new one is one entry here.
FAMILIES: dict[str, Family] = {f.name: f for f in (
    Family("wall_shift", "wall.x", (-0.03, -0.015, 0.0, 0.015, 0.03), "wall shift from the told position (m)",
           offset=True),
    Family("stiffness", "wall.stiffness", (500.0, 1000.0, 2000.0, 5000.0, 10000.0, 20000.0),
           "wall stiffness k (N/m)", log=True),
    Family("payload", "arm.payload", (0.0, 0.25, 0.5, 0.75, 1.0), "payload (kg)"),
    Family("force_noise", "sensor.force_noise", (0.0, 0.25, 0.5, 1.0), "force sensor noise σ (N)"),
    Family("delay", "actuator.delay", (0, 1, 2, 3), "actuator delay (control steps of 10 ms)"),
    Family("contact_law", "wall.model", ("paper", "hunt_crossley"), "contact law"),
)}
