"""Reproducible tuning of the classical controllers (``fpctl tune NAME``).

Two kinds of numbers, kept apart in the written ``baselines/<name>.toml``:

*designed*
    From the linearised model with python-control. The ``y`` position loop is a
    double integrator once the model's dynamics are cancelled; its gains come
    from LQR (:func:`control.lqr`). The force loop of the hybrid controller is the
    end effector's operational-space mass on the wall's spring–damper, with the
    force integral as a third state; its gains come from pole placement
    (:func:`fpctl.controllers.hybrid.force_loop_gains`) at the nominal contact pose
    ``(x_wall, y*)``. The impedance's ``x`` damping is chosen for a damping ratio
    with the wall in series.
*searched*
    The approach profile (top speed, impact speed, braking, speed-loop gain) by
    differential evolution (:func:`scipy.optimize.differential_evolution`, fixed
    seed) on *training* starts, reset seeds ``0 … n-1``, disjoint from the
    evaluation seeds ``1000 …`` of task §7.

The PID is not improved: the paper gives no gains, so its gains are searched on
a grid for the behaviour the paper reports (position error 0.447 m, contact
ratio 0.0031) on the same training starts.

An arm that has not been tuned gets, without a search, settings designed from
its model to keep the paper's arm's closed loops (each settings class's
:meth:`~fpctl.config.Settings.design`, taken by :func:`fpctl.config.load_settings`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from fpctl._io import write_atomic
from fpctl.compare import PAPER, evaluate, overridden
from fpctl.config import Config, ConfigError, in_range, range_text
from fpctl.controllers import ControllerError, get_spec
from fpctl.controllers._taskspace import contact_inertia, design_y_loop
from fpctl.controllers.hybrid import design_force_loop
from fpctl.model import arm_name
from fpctl.resources import shipped, source_commit

__all__ = ["design_force_loop", "design_y_loop", "nominal_Lambda", "tune"]

TRAIN_SEEDS = 8  # training starts used by the search
#: Generations of the differential evolution.
MAXITER = 6


def nominal_Lambda(config: Config) -> np.ndarray:
    """Operational-space inertia (kg) at the nominal contact pose ``(x_wall, y*)``, at rest
    (:func:`fpctl.controllers._taskspace.contact_inertia`)."""
    return contact_inertia(config)


def objective(metrics: dict[str, float]) -> float:
    """Scalar cost of a set of mean metrics: each normalised by the project's target for it."""
    return (metrics["pos_error"] / 0.02 + metrics["force_error"] / 0.2 + (1.0 - metrics["contact_ratio"]) / 0.05
            + 5.0 * metrics["safety_steps"] + metrics["ss_y_error"] / 0.002)


#: The metrics ``--require`` may bound, and the scale of each in :func:`objective`.
REQUIRABLE = {"pos_error": 0.02, "force_error": 0.2, "contact_ratio": 0.05, "safety_steps": 0.2, "ss_y_error": 0.002}

#: Weight of a requirement's violation (in units of its scale) against the objective.
REQUIRE_WEIGHT = 100.0


def penalty(metrics: dict[str, float], require: dict[str, tuple[str, float]] | None) -> float:
    """How far ``metrics`` miss ``require`` (``{metric: (">=" or "<=", bound)}``): each miss in units of the
    metric's :data:`REQUIRABLE` scale, times :data:`REQUIRE_WEIGHT`; 0 when all are met."""
    total = 0.0
    for key, (op, bound) in (require or {}).items():
        miss = bound - metrics[key] if op == ">=" else metrics[key] - bound
        total += REQUIRE_WEIGHT * max(miss, 0.0) / REQUIRABLE[key]
    return total


def parse_require(text: str) -> dict[str, tuple[str, float]]:
    """``contact_ratio>=0.955,force_error<=0.09`` as ``{"contact_ratio": (">=", 0.955), ...}``."""
    out: dict[str, tuple[str, float]] = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        for op in (">=", "<="):
            key, found, value = part.partition(op)
            if found:
                break
        key = key.strip()
        if not found or key not in REQUIRABLE:
            raise ControllerError(f"--require: {part!r} must be METRIC>=VALUE or METRIC<=VALUE with METRIC one of "
                                  f"{', '.join(REQUIRABLE)}")
        try:
            bound = float(value)
        except ValueError:
            raise ControllerError(f"--require: {part!r}: {value.strip()!r} is not a number") from None
        if not math.isfinite(bound):
            raise ControllerError(f"--require: {part!r}: the bound must be finite")
        out[key] = (op, bound)
    if not out:
        raise ControllerError("--require: give at least one METRIC>=VALUE or METRIC<=VALUE")
    return out


def _mean_metrics(name: str, config: Config, settings: Any, n: int) -> dict[str, float]:
    res = evaluate(name, config, episodes=n, seed=0, settings=settings)
    return {m: a.mean for m, a in res.aggregates.items()}


def tune(name: str, config: Config | None = None, n_train: int = TRAIN_SEEDS, maxiter: int = MAXITER,
         out: Path | None = None,
         search: dict[str, tuple[float, float]] | None = None,
         command: str | None = None,
         require: dict[str, tuple[str, float]] | None = None,
         overrides: Mapping[str, Any] | None = None,
         on_start: Callable[[int], None] | None = None,
         on_done: Callable[[int], None] | None = None) -> tuple[Any, dict[str, Any]]:
    """Tune ``name`` (``pid``, ``impedance``, ``hybrid`` or ``mpc``) and write ``baselines/<name>.toml``
    (``baselines/<arm>/<name>.toml`` for an arm other than the paper's, :func:`fpctl.model.arm_name`).

    Parameters
    ----------
    search : dict, optional
        ``{field: (low, high)}``: bounds that replace or extend the searched ones (:func:`search_space`);
        not for ``pid``, whose gains are a fixed grid.
    command : str, optional
        The command that redoes this, for the provenance (``fpctl tune`` gives its own command line);
        default: ``fpctl tune NAME`` with the arm and the search bounds.
    require : dict, optional
        ``{metric: (">=" or "<=", bound)}`` (:func:`parse_require`): targets on the training metrics, added to
        the objective as a steep penalty (:func:`penalty`), so the search prefers settings that meet them;
        not for ``pid``.
    overrides : dict, optional
        ``{field: value}`` (``--ctrl-set NAME.FIELD=VALUE``): settings held at these values while the others
        are designed and searched (checked as :func:`fpctl.compare.settings_with` does); not the fields the
        tuning sets itself. The provenance records them.

    Returns
    -------
    (settings, provenance)
    """
    cfg = config or Config()
    cls = get_spec(name).load()
    base = overridden(name, cls.Settings(), overrides) if overrides else cls.Settings()
    space = search_space(name, search)
    if require and name == "pid":
        raise ControllerError("--require: pid is tuned to the paper's reported behaviour on a fixed grid")
    if name == "pid":
        _check_held(name, overrides, _PID_GRID)
        settings, prov = _tune_pid(cfg, n_train, on_start, on_done)
    else:
        if not space:
            raise ControllerError(f"fpctl tune: {name} declares no settings to search (its class's "
                                  "search_space() is empty; impedance, hybrid and mpc declare theirs, pid is "
                                  "tuned on a grid)")
        designed, how = cls.designed(cfg)
        _check_held(name, overrides, set(space) | set(designed))
        settings, prov = _search(name, cfg, replace(base, **designed), space, n_train, maxiter, require,
                                 on_start, on_done)
        if designed:
            prov["designed"] = designed | {"method": how}
        if cls.search_method:
            prov["method"] = cls.search_method
    if command:
        prov["command"] = command
    else:
        if search:
            prov["command"] += " --search " + ",".join(f"{k}={lo:g}:{hi:g}" for k, (lo, hi) in search.items())
        if require:
            prov["command"] += " --require " + ",".join(f"{k}{op}{v:g}" for k, (op, v) in require.items())
        for k in overrides or {}:
            prov["command"] += f" --ctrl-set {name}.{k}={_toml_value(getattr(settings, k))}"
    if overrides:
        prov["ctrl_set"] = {k: getattr(settings, k) for k in overrides}
    from fpctl import __version__

    prov["fpctl_version"], prov["fpctl_commit"] = __version__, source_commit()
    arm = arm_name(cfg)  # each arm its own settings: baselines/<arm>/<name>.toml (the paper's arm: baselines/)
    path = out or (shipped("baselines", arm, f"{name}.toml") if arm else shipped("baselines", f"{name}.toml"))
    write_settings(path, settings, prov)
    return settings, prov


#: The PID's gains, taken from its grid (:func:`_tune_pid`): a ``--ctrl-set`` of any of them would be overwritten.
_PID_GRID = ("kp_x", "kp_y", "kd_x", "kd_y", "ki_x", "ki_y")


def _check_held(name: str, overrides: Mapping[str, Any] | None, tuned: Iterable[str]) -> None:
    """Refuse an override of a setting that the tuning of ``name`` sets itself (``tuned``)."""
    taken = [k for k in overrides or {} if k in set(tuned)]
    if taken:
        raise ConfigError(f"--ctrl-set {name}.{taken[0]}: fpctl tune {name} sets it (designs or searches it); "
                          f"hold only settings it does not set (it sets {', '.join(sorted(set(tuned)))})")


def _toml_value(value: Any) -> str:
    """A setting's value as ``--ctrl-set`` reads it back (TOML: ``true``, ``0.01``, ``"daqp"``)."""
    import tomli_w

    return tomli_w.dumps({"v": value}).partition("=")[2].strip()


def search_space(name: str, extra: dict[str, tuple[float, float]] | None = None) -> dict[str, tuple[float, float]]:
    """The fields ``fpctl tune name`` searches, with their bounds; ``extra`` replaces or adds bounds.

    Each added field must be a number of the controller's settings, with ``low < high`` inside its
    allowed range.
    """
    cls = get_spec(name).load()
    space = dict(cls.search_space())
    if not extra:
        return space
    if not space:
        raise ControllerError(f"--search: {name} has no searched space (its class's search_space() is empty"
                              f"{'; it is tuned on a fixed grid' if name == 'pid' else ''})")
    known = {f.name: f for f in fields(cls.Settings) if f.type in (float, "float")}
    for key, (lo, hi) in extra.items():
        if key not in known:
            raise ControllerError(f"--search: {key} is not a number of the {name} settings; "
                                  f"they are: {', '.join(known)}")
        meta = known[key].metadata
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ControllerError(f"--search: {key}={lo:g}:{hi:g} must be two finite numbers with low < high")
        if not (in_range(meta, lo) and in_range(meta, hi)):
            raise ControllerError(f"--search: {key}={lo:g}:{hi:g} leaves the allowed range of {key} "
                                  f"({range_text(meta)} {meta['unit']})")
        space[key] = (float(lo), float(hi))
    return space


def _search(name: str, cfg: Config, start: Any, space: dict[str, tuple[float, float]], n_train: int, maxiter: int,
            require: dict[str, tuple[str, float]] | None = None, on_start: Callable[[int], None] | None = None,
            on_done: Callable[[int], None] | None = None) -> tuple[Any, dict]:
    from scipy.optimize import differential_evolution

    keys = list(space)
    final = start
    if hasattr(start, "codegen"):  # every candidate would compile its own C code: search without it
        start = replace(start, codegen=False)
    bounds = [space[k] for k in keys]
    popsize = 5
    # Candidates evaluated: the population (a Sobol' initialisation rounds it up to a power of two, as scipy
    # documents) in the first generation and each of the maxiter after it (polish off).
    total = 2 ** math.ceil(math.log2(popsize * len(keys))) * (maxiter + 1)
    if on_start:
        on_start(total)

    def cost(x: np.ndarray) -> float:
        s = replace(start, **dict(zip(keys, map(float, x))))
        m = _mean_metrics(name, cfg, s, n_train)
        if on_done:
            on_done(1)
        return objective(m) + penalty(m, require)

    res = differential_evolution(cost, bounds, maxiter=maxiter, popsize=popsize, seed=0, polish=False,
                                 tol=0.0, init="sobol")
    best = replace(final, **dict(zip(keys, map(float, res.x))))
    m = _mean_metrics(name, cfg, best, n_train)
    prov = {
        "method": "designed gains from the linearised model (python-control), approach profile searched by "
                  "differential evolution (scipy, seed 0) on training starts",
        "command": f"fpctl tune {name}" + (f" --set arm.urdf={arm_name(cfg)}" if arm_name(cfg) else ""),
        "training_seeds": f"0..{n_train - 1} (evaluation uses 1000..)",
        "searched": {k: float(v) for k, v in zip(keys, res.x)},
        "search_bounds": {k: list(v) for k, v in space.items()},
        "objective": float(res.fun),
        "training_metrics": {k: m[k] for k in ("pos_error", "force_error", "contact_ratio", "ret", "safety_steps")},
    }
    if require:
        prov["required"] = {k: f"{op} {v:g}" for k, (op, v) in require.items()}
        prov["requirements_met"] = penalty(m, require) == 0.0
    return best, prov


def _tune_pid(cfg: Config, n_train: int, on_start: Callable[[int], None] | None = None,
              on_done: Callable[[int], None] | None = None) -> tuple[Any, dict]:
    from fpctl.controllers.pid import PIDSettings

    paper = PAPER["pid"]
    best, best_cost, best_m = None, np.inf, None
    kps, kds, kis = (10.0, 15.0, 20.0, 25.0, 30.0), (2.0, 4.0, 6.0), (0.0, 1.0, 2.0)
    if on_start:
        on_start(len(kps) * len(kds) * len(kis))
    for kp in kps:
        for kd in kds:
            for ki in kis:
                s = PIDSettings(kp_x=kp, kp_y=kp, kd_x=kd, kd_y=kd, ki_x=ki, ki_y=ki)
                m = _mean_metrics("pid", cfg, s, n_train)
                if on_done:
                    on_done(1)
                c = abs(m["pos_error"] - paper["pos_error"]) / paper["pos_error"] + abs(
                    m["contact_ratio"] - paper["contact_ratio"]) / 0.01
                if c < best_cost:
                    best, best_cost, best_m = s, c, m
    prov = {
        "method": "grid search (kp in 10..30 N/m, kd in 2..6 N s/m, ki in 0..2, equal on x and y) for the "
                  "paper's reported PID behaviour (pos_error 0.4473 m, contact_ratio 0.0031); the paper gives "
                  "no gains. Not improved: no gravity compensation, no force feedback.",
        "command": "fpctl tune pid",
        "training_seeds": f"0..{n_train - 1} (evaluation uses 1000..)",
        "objective": float(best_cost),
        "training_metrics": {k: best_m[k] for k in ("pos_error", "force_error", "contact_ratio", "ret")},
    }
    return best, prov


def write_settings(path: Path, settings: Any, provenance: dict[str, Any]) -> None:
    """Write ``[provenance]`` and ``[settings]`` as TOML, atomically."""
    import tomli_w

    doc = {"provenance": provenance, "settings": asdict(settings)}
    header = f"# Settings of the {settings._name} controller, written by `fpctl tune {settings._name}`.\n"
    write_atomic(Path(path), header + tomli_w.dumps(doc))
