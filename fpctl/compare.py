"""The evaluation protocol (task §7): every controller, the same starts, the same metrics.

:func:`evaluate` runs the protocol (episode ``i`` reset with seed ``seed + i``,
curriculum off, each episode recorded by :func:`fpctl.rollout.run_episode`) for
one controller;
:func:`compare` does it for several and writes the results:

- ``episodes.csv`` — per-episode metrics of every controller;
- ``summary.json`` — aggregates, the resolved config, the seeds, the controllers' settings (and the
  ``--ctrl-set`` overrides of them), the package's version and git commit;
- ``table1.md`` — the comparison table, beside the paper's values where the run is the paper's protocol
  (:func:`paper_rows_absent`);
- ``fig8.png`` — box plots of position error, force error, contact ratio, return.

Files are written atomically (to a temporary name, then renamed).

A controller's settings can be changed for one run, field by field, checked as
the task config's ``--set`` is (:func:`settings_with`):

>>> settings, provenance = settings_with("impedance", Config(), {"k_x": 800})
>>> settings.k_x, provenance["ctrl_set"]
(800.0, {'k_x': 800.0})
>>> settings_with("impedance", Config(), {"k_x": -1})
Traceback (most recent call last):
...
fpctl.config.ConfigError: --ctrl-set impedance.k_x: must be > 0 (N/m), got -1
"""

from __future__ import annotations

import csv
import functools
import io
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from fpctl import executors
from fpctl._io import check_output, output_lock, whole_folder, write_atomic
from fpctl.config import Config, ConfigError, Settings, check_keys, load_settings
from fpctl.controllers import Controller, ControllerError, fingerprint, get_spec, make
from fpctl.env import ForcePositionEnv, task_arm
from fpctl.metrics import CATALOGUE, Aggregate, EpisodeMetrics, aggregate, aggregate_seeds, episode_metrics
from fpctl.model import arm_name
from fpctl.plots import fig8
from fpctl.resources import source_commit
from fpctl.rollout import run_episode
from fpctl.scenario import Scenario, generator

__all__ = ["PAPER", "ControllerResult", "bound_notes", "build", "checked_ctrl_set", "compare", "designed_lines",
           "evaluate", "is_bound", "markdown_table", "md_table", "optimising_first", "overridden", "paper_rows_absent",
           "recorded_absent", "row_name", "settings_fingerprint", "settings_with", "solve_time_lines"]

#: The paper's reported greedy results (task §9).
PAPER = {
    "sac": {"pos_error": 0.0494, "force_error": 0.4689, "contact_ratio": 0.9657, "ret": 3845.1},
    "pid": {"pos_error": 0.4473, "force_error": 17.3194, "contact_ratio": 0.0031, "ret": -7218.7},
}

#: The protocol of the paper's values (task §7): so many episodes, the first reset with this seed, on the
#: nominal plant of the paper's task. Table 1 shows them beside a run of that protocol only.
PAPER_EPISODES = 30
PAPER_SEED = 1000

TABLE_METRICS = ("pos_error", "force_error", "contact_ratio", "ret", "first_contact_time", "peak_force",
                 "safety_steps", "ss_y_error", "ss_force_rms", "mean_torque")


@dataclass
class ControllerResult:
    """One controller's evaluation: per-episode metrics and their aggregates."""

    name: str
    episodes: list[EpisodeMetrics]
    seeds: list[int]
    aggregates: dict[str, Aggregate] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)
    plants: list[dict[str, Any]] = field(default_factory=list)  # each episode's drawn plant (with a scenario)

    def __post_init__(self) -> None:
        if not self.aggregates:
            self.aggregates = aggregate(self.episodes)


def evaluate(name: str, config: Config, episodes: int = 30, seed: int = 1000,
             settings: Any = None, controller: Controller | None = None,
             progress: Callable[[], None] | None = None, scenario: Scenario | None = None,
             overrides: Mapping[str, Any] | None = None) -> ControllerResult:
    """The task §7 protocol for one controller: ``episodes`` resets with seeds ``seed + i``.

    The controller is built for the nominal task ``config``; the simulated plant is
    ``config`` with ``scenario``'s draws for each episode (:mod:`fpctl.scenario`),
    and the metrics are measured against that plant (its wall, its forces).
    ``controller``, when given, is evaluated instead of a new ``make(name, config, settings)``;
    ``overrides`` (``{field: value}``, ``--ctrl-set``) change fields of ``settings``
    (:func:`settings_with`), and the result's provenance names them.
    """
    env = ForcePositionEnv(config, curriculum=False, scenario=scenario)
    ctrl = controller if controller is not None else build(name, config, settings, overrides)
    seeds = [seed + i for i in range(episodes)]
    eps, plants = [], []
    for s in seeds:
        told = None
        if ctrl.oracle:  # told the plant this episode will draw (the environment's own draw for its seed)
            told = scenario.draw(env.config, generator(s))[0] if scenario is not None else env.config
            ctrl.tell_plant(told)
        ro = run_episode(env, ctrl, s)
        if told is not None and told != ro.extra["plant"]:
            raise RuntimeError(f"{name}: told another plant than episode {s} simulated")  # never, by construction
        eps.append(episode_metrics(ro, ro.extra["plant"], target_y=ro.extra["target_y"]))
        plants.append(ro.extra["drawn"])
        if progress is not None:
            progress()
    info = {"settings": _plain(ctrl.settings), "provenance": ctrl.provenance}
    info |= ctrl.report()
    return ControllerResult(name, eps, seeds, info=info, plants=plants if scenario is not None else [])


def build(name: str, config: Config, settings: Any = None, overrides: Mapping[str, Any] | None = None
          ) -> Controller:
    """Controller ``name`` for the task ``config``, from ``settings`` (what :func:`fpctl.controllers.make`
    takes) with ``overrides`` on top (:func:`settings_with`); its ``provenance`` names the overrides."""
    if not overrides:
        return make(name, config, settings=settings)
    settings, provenance = settings_with(name, config, overrides, settings)
    ctrl = make(name, config, settings=settings)
    ctrl.provenance = provenance
    return ctrl


def settings_with(name: str, config: Config, overrides: Mapping[str, Any] | None, source: Any = None
                  ) -> tuple[Settings, dict[str, Any]]:
    """The settings controller ``name`` is built with for ``config``, with ``overrides`` on top; and their provenance.

    ``source`` is what :func:`fpctl.controllers.make` takes (``None``: the shipped
    settings for the task's arm). Each override is checked as its settings field
    (type, range, the class's own checks across fields), as ``--set`` checks the
    task config's; the provenance has them, as taken, under ``ctrl_set``.

    Raises
    ------
    ConfigError
        ``--ctrl-set NAME.FIELD: ...``: an unknown field (listing the known ones), a value of the wrong type or
        out of range, or a controller without settings.
    """
    cls = get_spec(name).load()
    base, provenance = load_settings(cls.Settings, source, cls.settings_key(), arm=arm_name(config),
                                     config=config)
    if not overrides:
        return base, provenance
    settings = overridden(name, base, overrides)
    return settings, provenance | {"ctrl_set": {k: getattr(settings, k) for k in overrides}}


def overridden(name: str, base: Settings, overrides: Mapping[str, Any]) -> Settings:
    """``base`` (settings of controller ``name``) with ``overrides``' fields, checked as :func:`settings_with` says."""
    known = [f.name for f in fields(base)]
    if not known:
        raise ConfigError(f"--ctrl-set {name}.{next(iter(overrides))}: {name} has no settings to override (its "
                          "class declares no Settings fields)")
    prefix = f"{type(base)._name}."
    try:
        check_keys(name, overrides, known, what="setting")
        return replace(base, **overrides)
    except ConfigError as exc:
        message = str(exc)
        if message.startswith(prefix):  # the settings class's own prefix, as the command line names it
            message = f"{name}.{message[len(prefix):]}"
        raise ConfigError(f"--ctrl-set {message}") from None


def checked_ctrl_set(ctrl_set: Mapping[str, Mapping[str, Any]] | None, names: Sequence[str], config: Config,
                     option: str = "--controllers") -> dict[str, dict[str, Any]]:
    """``--ctrl-set`` overrides ``{controller: {field: value}}``, checked (:func:`settings_with`) and as taken.

    Every controller must be one of ``names``, the run's (``option`` names where they were given).

    Raises
    ------
    ConfigError
        A controller not in ``names``; a field or value its settings refuse.
    """
    out: dict[str, dict[str, Any]] = {}
    for name, items in (ctrl_set or {}).items():
        if not items:
            continue
        if name not in names:
            raise ConfigError(f"--ctrl-set {name}.{next(iter(items))}: {name} is not in {option} "
                              f"({', '.join(names)})")
        out[name] = settings_with(name, config, items)[1]["ctrl_set"]
    return out


def settings_fingerprint(name: str, config: Config, overrides: Mapping[str, Any] | None = None) -> str:
    """:func:`fpctl.controllers.fingerprint` of controller ``name`` built with ``overrides`` (``--ctrl-set``):
    the overridden values and the files they load (a policy they name) are hashed; what keys a kept result.

    Without overrides it is the controller's fingerprint itself (results kept before overrides existed match).
    """
    if not overrides:
        return fingerprint(name, config)
    return fingerprint(name, config, settings_with(name, config, overrides)[0])


def _plain(settings: Any) -> Any:
    if settings is None:
        return None
    from dataclasses import asdict, is_dataclass

    return asdict(settings) if is_dataclass(settings) else dict(settings)


def compare(names: Sequence[str], config: Config, episodes: int = 30, seed: int = 1000,
            out: Path | None = None, sac_seeds: Sequence[int] | None = None, scenario: Scenario | None = None,
            workers: int | None = 1, executor: str = "local", address: str | None = None,
            ctrl_set: Mapping[str, Mapping[str, Any]] | None = None,
            on_start: Callable[[dict[str, int]], None] | None = None,
            on_done: Callable[[str, int], None] | None = None) -> dict[str, ControllerResult]:
    """Evaluate each controller and (with ``out``) write CSV, JSON, Markdown and Fig. 8.

    Every controller is told the nominal task ``config``; with ``scenario`` the
    simulated plant differs from it, episode ``i`` meeting the same drawn plant for
    every controller. ``episodes.csv`` and ``summary.json`` record each episode's plant.

    With ``sac_seeds``, each trained controller (``sac``, ``sac_dr``) is evaluated
    once per training seed's policy; its
    episodes are pooled for the table and figure, and ``info["over_seeds"]`` holds
    task §7's aggregate over seeds: the mean of per-seed means with a 95 % bootstrap
    interval.

    ``workers`` (default 1: in this process) and ``executor`` (``local`` or
    ``ray``, :mod:`fpctl.executors`) spread the episodes over processes, in
    chunks of consecutive seeds; each chunk builds its own controller and resets
    it per episode, so the results are the serial run's.

    ``ctrl_set`` (``{controller: {field: value}}``, ``--ctrl-set``) changes fields of
    the named controllers' settings (:func:`settings_with`); ``summary.json`` records it.

    ``out`` has one writer: the run holds its :func:`~fpctl._io.output_lock` from
    start to end, so a second run into the same folder stops at once
    (:class:`~fpctl._io.FolderInUse`).

    Every controller is built before the first episode, so a controller that
    cannot be built fails before any work. Then ``on_start`` is called once with
    each controller's number of episodes (the training seeds' together), and
    ``on_done(name, k)`` each time ``k`` more of ``name``'s are finished (progress
    display: ``fpctl compare`` draws its bars from them).
    """
    for n in names:
        get_spec(n)  # unknown names fail before any work
    task_arm(config)  # so does an arm that cannot be loaded or cannot do the task (before the progress bar)
    overrides = checked_ctrl_set(ctrl_set, names, config)  # so do overrides the settings refuse
    for n, items in overrides.items():
        chosen = sorted({"seed", "policy"} & set(items))
        if sac_seeds and chosen and get_spec(n).load().trained:
            raise ConfigError(f"--ctrl-set {n}.{chosen[0]}: --sac-seeds chooses {n}'s policies; give one or the "
                              "other")
    run = functools.partial(_compare, names, config, episodes, seed, out, sac_seeds, scenario,
                            workers, executor, address, overrides, on_start, on_done)
    if out is None:
        return run()
    check_output(out)  # so does an output folder that cannot be written
    with output_lock(out):
        return run()


def _compare(names: Sequence[str], config: Config, episodes: int, seed: int, out: Path | None,
             sac_seeds: Sequence[int] | None, scenario: Scenario | None,
             workers: int | None, executor: str, address: str | None,
             overrides: dict[str, dict[str, Any]], on_start: Callable[[dict[str, int]], None] | None,
             on_done: Callable[[str, int], None] | None) -> dict[str, ControllerResult]:
    """:func:`compare`'s work, with ``out``'s lock held."""
    seeded = {n for n in names if sac_seeds and get_spec(n).load().trained}
    units = [(n, s) for n in names for s in (list(sac_seeds) if n in seeded else [None])]
    # Built here, in this process, before any episode: a controller that cannot be built fails now (in a pool the
    # workers build their own, this one's warms the caches they load: compiled code, policies).
    built = {(n, s): build(n, config, None if s is None else {"seed": s}, overrides.get(n)) for n, s in units}
    if on_start:
        on_start({n: episodes * sum(1 for m, _ in units if m == n) for n in names})

    def advance(name: str, k: int = 1) -> None:
        if on_done:
            on_done(name, k)

    if workers == 1 and executor == "local":
        per_unit = {(n, s): evaluate(n, config, episodes, seed, controller=built[(n, s)],
                                     progress=lambda n=n: advance(n), scenario=scenario)
                    for n, s in units}
    else:
        per_unit = _evaluate_in_chunks(units, config, episodes, seed, scenario, workers, executor, address,
                                       advance, overrides)
    results: dict[str, ControllerResult] = {}
    for n in names:
        if n in seeded:
            results[n] = _over_seeds(n, {s: per_unit[(n, s)] for s in sac_seeds})
        else:
            results[n] = per_unit[(n, None)]
    if out is not None:
        with whole_folder(out) as tmp:  # the old result or the new one, never a mix
            write_results(results, config, tmp, seed, scenario, overrides)
    return results


@dataclass(frozen=True)
class _Chunk:
    """Consecutive episodes of one controller: a job for a worker process (plain, picklable data)."""

    name: str
    config: Config
    settings: Any
    first_seed: int
    episodes: int
    scenario: Scenario | None
    overrides: dict[str, Any] | None = None


def _run_chunk(chunk: _Chunk) -> ControllerResult:
    return evaluate(chunk.name, chunk.config, chunk.episodes, chunk.first_seed, settings=chunk.settings,
                    scenario=chunk.scenario, overrides=chunk.overrides)


def _evaluate_in_chunks(units: list, config: Config, episodes: int, seed: int, scenario: Scenario | None,
                        workers: int | None, executor: str, address: str | None,
                        advance: Callable[[str, int], None],
                        overrides: Mapping[str, dict[str, Any]] | None = None) -> dict[Any, ControllerResult]:
    """Every unit's episodes as chunks on the executor; the chunks of a unit merged in seed order."""
    import os

    n_workers = workers or os.cpu_count() or 1
    size = max(1, -(-episodes // max(2, 2 * n_workers)))  # a few chunks per worker, for balance
    jobs, owners = [], []
    for unit in units:
        name, train_seed = unit
        for start in range(0, episodes, size):
            jobs.append(_Chunk(name, config, None if train_seed is None else {"seed": train_seed}, seed + start,
                               min(size, episodes - start), scenario, (overrides or {}).get(name)))
            owners.append(unit)
    order = optimising_first([job.name for job in jobs])
    parts: dict[int, ControllerResult] = {}

    def done(k: int, result: ControllerResult) -> None:
        parts[order[k]] = result
        advance(jobs[order[k]].name, jobs[order[k]].episodes)

    executors.run(_run_chunk, [jobs[i] for i in order], done, executor, workers=workers, address=address)
    merged: dict[Any, ControllerResult] = {}
    for unit in units:
        chunks = [parts[i] for i in range(len(jobs)) if owners[i] == unit]
        info = dict(chunks[0].info)
        for key in info:  # counts add up over the chunks; "most_" entries are maxima
            if key.startswith("count_"):
                info[key] = sum(c.info[key] for c in chunks)
            elif key.startswith("most_"):
                info[key] = max(c.info[key] for c in chunks)
        merged[unit] = ControllerResult(unit[0], [e for c in chunks for e in c.episodes],
                                        [s for c in chunks for s in c.seeds], info=info,
                                        plants=[p for c in chunks for p in c.plants])
    return merged


def optimising_first(names: Sequence[str]) -> list[int]:
    """The indices of ``names`` (controllers' jobs), the optimising controllers' first: they are the long poles
    of a pool, so they start first; otherwise in order."""
    return sorted(range(len(names)), key=lambda i: not get_spec(names[i]).load().optimises)


def _over_seeds(name: str, per_seed: dict[int, ControllerResult]) -> ControllerResult:
    """One controller evaluated with several training seeds: pooled episodes, task §7's aggregate over seeds."""
    from dataclasses import asdict

    over = aggregate_seeds({s: r.episodes for s, r in per_seed.items()})
    pooled = [e for r in per_seed.values() for e in r.episodes]
    seeds = [sd for r in per_seed.values() for sd in r.seeds]
    plants = [p for r in per_seed.values() for p in r.plants]
    info = {"train_seeds": list(per_seed), "over_seeds": {m: asdict(a) for m, a in over.items()},
            "per_seed": {s: {m: a.mean for m, a in r.aggregates.items()} for s, r in per_seed.items()}}
    return ControllerResult(name, pooled, seeds, info=info, plants=plants)


def paper_rows_absent(config: Config, episodes: int, seed: int, scenario: Scenario | None = None) -> str:
    """Why the paper's values do not belong beside a comparison's, in words; ``""`` where they do.

    They do where the comparison is the protocol they were measured with: the
    paper's task (``config`` the defaults), the nominal plant (no scenario, or one
    that changes no field: not ``--plant-set``), :data:`PAPER_EPISODES` episodes from
    seed :data:`PAPER_SEED`.

    >>> paper_rows_absent(Config(), 30, 1000)
    ''
    >>> paper_rows_absent(Config(), 10, 1000)
    "the paper's values are for 30 episodes from seed 1000 on its task's nominal plant; this run: 10 episodes"
    """
    differs = []
    if scenario is not None and scenario.fields:
        differs.append(f"a plant other than the nominal ({scenario.name})")
    if config != Config():
        differs.append("a task other than the paper's (--config, --set)")
    if episodes != PAPER_EPISODES:
        differs.append(f"{episodes} episode{'s' if episodes != 1 else ''}")
    if seed != PAPER_SEED:
        differs.append(f"from seed {seed}")
    if not differs:
        return ""
    return (f"the paper's values are for {PAPER_EPISODES} episodes from seed {PAPER_SEED} on its task's nominal "
            f"plant; this run: {', '.join(differs)}")


def is_bound(name: str) -> bool:
    """Whether controller ``name`` is a reference told the plant (``oracle``), not a controller: tables mark it."""
    try:
        return bool(get_spec(name).load().oracle)
    except ControllerError:  # a name no longer loadable (a report read back): a controller
        return False


def row_name(name: str) -> str:
    """How a table names controller ``name``: a bound (:func:`is_bound`) is marked ``(bound)``."""
    return f"{name} (bound)" if is_bound(name) else name


def bound_notes(names: Sequence[str]) -> list[str]:
    """One line per bound among ``names``, saying what it is."""
    return [f"{n} (bound): told each episode's simulated plant, which no controller is; a floor for the "
            "model-based controllers, not a controller a robot could run." for n in names if is_bound(n)]


def table_rows(results: dict[str, ControllerResult], wide: bool = True, paper: bool = True) -> list[list[str]]:
    """Rows of Table 1: each metric's mean ± std, and (``paper``) the paper's value where it reports one.

    ``wide=False``: the columns of :data:`COMPACT_METRICS` only (``fpctl compare`` without ``--wide``;
    its header is :data:`COMPACT_HEADERS`), in fewer digits. ``paper=False`` (a run that is not the
    paper's protocol, :func:`paper_rows_absent`): no rows of the paper's.
    """
    metrics = TABLE_METRICS if wide else COMPACT_METRICS
    rows = []
    for name, res in results.items():
        rows.append([row_name(name)] + [_pm(res.aggregates[m]) if wide else _short(res.aggregates[m], m)
                                        for m in metrics])
        if paper and name in PAPER:
            rows.append([f"{name} (paper)"] + [_num(PAPER[name].get(m, math.nan)) for m in metrics])
    return rows


def recorded_absent(results: dict[str, ControllerResult]) -> str:
    """:func:`paper_rows_absent` of the protocol that ``results`` record: their episodes and first seed, and a plant
    other than the nominal where an episode's drawn plant changes a field; the task they do not record is taken to
    be the paper's."""
    first = next(iter(results.values()))
    drawn = next((p for r in results.values() for p in r.plants if p), None)
    plant = Scenario("as drawn", dict(drawn)) if drawn else None
    return paper_rows_absent(Config(), len(set(first.seeds)), min(first.seeds), plant)


def paper_note(results: dict[str, ControllerResult], absent: str) -> str:
    """The line under Table 1 that says why the paper's rows are left out (``absent``, :func:`paper_rows_absent`);
    ``""`` where they are not (the protocol is the paper's, or no controller of the paper's is in ``results``)."""
    left_out = [n for n in results if n in PAPER]
    if not absent or not left_out:
        return ""
    rows = " and ".join(f"{n} (paper)" for n in left_out)
    return f"No {rows} row{'s' if len(left_out) > 1 else ''}: {absent}."


def _num(v: float) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    return f"{v:.4g}"


def _pm(a: Aggregate) -> str:
    if a.n == 0:
        return "–"
    return f"{a.mean:.4g} ± {a.std:.2g}"


def _short(a: Aggregate, metric: str) -> str:
    """The compact table's cell: mean and std in the metric's fixed format (:data:`fpctl.metrics.CATALOGUE`)."""
    if a.n == 0:
        return "–"
    fmt = CATALOGUE[metric].fmt
    return f"{a.mean:{fmt}} ±{a.std:{fmt}}"


HEADERS = ["controller", *(CATALOGUE[m].column for m in TABLE_METRICS)]
#: The columns of the terminal table without ``--wide`` (the paper's four, and the safety steps).
COMPACT_METRICS = ("pos_error", "force_error", "contact_ratio", "ret", "safety_steps")
COMPACT_HEADERS = ["controller", *(CATALOGUE[m].compact_column for m in COMPACT_METRICS)]


def solve_time_lines(results: dict[str, ControllerResult]) -> list[str]:
    """One line per controller that optimises: its solve time per step (median, p99)."""
    return [f"{n}: solve time per step median {r.aggregates['solve_time_median'].mean * 1e3:.3f} ms, "
            f"p99 {r.aggregates['solve_time_p99'].mean * 1e3:.3f} ms"
            for n, r in results.items() if r.aggregates["solve_time_median"].n]


def designed_lines(results: dict[str, ControllerResult]) -> list[str]:
    """One line per controller whose settings were designed for the task's arm (:meth:`fpctl.config.Settings.design`),
    not tuned: it says so and how to tune them.

    >>> from types import SimpleNamespace
    >>> r = SimpleNamespace(info={"provenance": {"method": "designed", "tune": "fpctl tune pid"}})
    >>> print(*designed_lines({"pid": r}))
    pid: settings designed for this arm from its model, not tuned; tune them with: fpctl tune pid
    """
    return [f"{n}: settings designed for this arm from its model, not tuned; tune them with: {prov['tune']}"
            for n, r in results.items()
            if (prov := r.info.get("provenance") or {}).get("method") == "designed"]


def md_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> list[str]:
    """The lines of a Markdown (GFM) table: the header, the delimiter row, a line per row.

    A pipe in a cell is escaped (``\\|``) and a line break becomes a space, so that every
    cell stays one cell; every row must have one cell per column.

    >>> md_table(["controller", "peak |F| (N)"], [["pid", 1.5]])
    ['| controller | peak \\\\|F\\\\| (N) |', '|---|---|', '| pid | 1.5 |']

    Raises
    ------
    ValueError
        A row with more or fewer cells than ``headers``.
    """
    def line(cells: Sequence[Any]) -> str:
        return "| " + " | ".join(" ".join(str(c).splitlines()).replace("|", "\\|") for c in cells) + " |"

    for row in rows:
        if len(row) != len(headers):
            raise ValueError(f"a Markdown table row of {len(row)} cells under {len(headers)} columns: {row!r}")
    return [line(headers), "|" + "---|" * len(headers), *(line(r) for r in rows)]


def markdown_table(results: dict[str, ControllerResult], absent: str | None = None) -> str:
    """Table 1 as Markdown, with the solve-time lines below it.

    ``absent`` (:func:`paper_rows_absent`): why the paper's rows are left out, said below the table; ``""``:
    they are in it; ``None``: as far as ``results`` tell (:func:`recorded_absent`).
    """
    if absent is None:
        absent = recorded_absent(results)
    lines = md_table(HEADERS, table_rows(results, paper=not absent))
    note = paper_note(results, absent)
    if note:
        lines += ["", note]
    lines += [line for bound in bound_notes(list(results)) for line in ("", bound)]
    extra = [f"- {line}" for line in solve_time_lines(results)]
    return "\n".join(lines + ([""] + extra if extra else [])) + "\n"


def write_results(results: dict[str, ControllerResult], config: Config, out: Path, seed: int,
                  scenario: Scenario | None = None, ctrl_set: Mapping[str, Mapping[str, Any]] | None = None) -> None:
    """Write episodes.csv, summary.json, table1.md and fig8.png under ``out``.

    With a scenario, ``episodes.csv`` has a ``plant.<field>`` column per drawn field
    and ``summary.json`` the scenario and each episode's plant. ``summary.json`` has
    the ``--ctrl-set`` overrides (``ctrl_set``), the package's version and git commit
    (:func:`fpctl.resources.source_commit`), and whether the paper's rows are shown
    (``paper_rows``: ``shown``, and ``why_not`` where they are not, :func:`paper_rows_absent`).
    """
    from fpctl import __version__

    out = Path(out)
    buf = io.StringIO()
    fields_ = list(EpisodeMetrics.__dataclass_fields__)
    plant_keys = sorted({k for res in results.values() for p in res.plants for k in p})
    w = csv.writer(buf)
    w.writerow(["controller", "seed", *fields_, *(f"plant.{k}" for k in plant_keys)])
    for name, res in results.items():
        plants = res.plants or [{}] * len(res.seeds)
        for s, e, p in zip(res.seeds, res.episodes, plants):
            w.writerow([name, s, *[repr(getattr(e, f)) for f in fields_], *[p.get(k, "") for k in plant_keys]])
    write_atomic(out / "episodes.csv", buf.getvalue())
    episodes = len(next(iter(results.values())).seeds)
    absent = paper_rows_absent(config, episodes, seed, scenario)
    summary = {
        "fpctl_version": __version__,
        "fpctl_commit": source_commit(),
        "protocol": {"episodes": episodes, "seeds": next(iter(results.values())).seeds,
                     "first_seed": seed, "curriculum": False},
        "config": config.to_dict(),
        "ctrl_set": {n: dict(items) for n, items in (ctrl_set or {}).items()},
        "controllers": {
            name: {
                "aggregates": {m: a.__dict__ for m, a in res.aggregates.items()},
                "info": res.info,
            }
            for name, res in results.items()
        },
        "paper": PAPER,
        "paper_rows": {"shown": not absent} | ({"why_not": absent} if absent else {}),
    }
    if scenario is not None:
        first = next(iter(results.values()))
        summary["scenario"] = scenario.to_plain() | {
            "episodes": [{"seed": s, "plant": p} for s, p in zip(first.seeds, first.plants)]}
    write_atomic(out / "summary.json", json.dumps(_no_nan(summary), indent=2, default=_json_default, allow_nan=False))
    write_atomic(out / "table1.md", markdown_table(results, absent))
    fig8(results, out / "fig8.png")


def _no_nan(o: Any) -> Any:
    """NaN (a metric with no value, e.g. no contact) as JSON null."""
    if isinstance(o, dict):
        return {k: _no_nan(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_no_nan(v) for v in o]
    if isinstance(o, float) and math.isnan(o):
        return None
    return o


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
