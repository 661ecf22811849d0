"""How each controller degrades as the plant departs from the task it is told.

``fpctl robustness`` sweeps one perturbation *family* at a time
(:data:`fpctl.scenario.FAMILIES`: the wall's position and stiffness, a payload,
force-sensor noise, an actuator delay, the contact law) over its magnitudes,
plus whole scenarios (default: ``randomized``). Every point is task §7's
protocol on that plant: ``episodes`` resets from ``seed``, the same starts for
every controller, each controller told the nominal task only.

Points are independent jobs run by :mod:`fpctl.executors` (local processes or
Ray). Each writes ``OUT/points/<controller>/<plant>.json`` atomically; a sweep
run again with the same folder reuses the points made by the same job (same
task, episodes, seeds, controller settings and their ``--ctrl-set`` overrides, policy
files and code) and runs the rest.
The magnitude at which a family's plant is the nominal task is one point,
shared by every family.

:func:`write_report` then writes ``robustness.json`` (every row),
``robustness.csv``, ``robustness.md`` and one figure per metric,
``robustness_<metric>.png`` (the metric against each family's magnitude, a line
per controller with its 95 % bootstrap band, the nominal marked).

>>> from fpctl.config import Config
>>> plan = make_plan(["pid"], Config(), {"payload": (0.0, 0.5)}, [], "/tmp/rb", episodes=2)
>>> [p.slug for p in plan.points], [(r.family, r.magnitude, plan.points[r.point].slug) for r in plan.rows]
(['nominal', 'arm.payload=0.5'], [('payload', 0.0, 'nominal'), ('payload', 0.5, 'arm.payload=0.5')])
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from fpctl import executors
from fpctl._io import finished_result, write_atomic, write_result
from fpctl.compare import (
    bound_notes,
    checked_ctrl_set,
    evaluate,
    md_table,
    optimising_first,
    row_name,
    settings_fingerprint,
)
from fpctl.config import Config, ConfigError
from fpctl.controllers import get_spec
from fpctl.metrics import CATALOGUE, mean_interval
from fpctl.plots import robustness_figures
from fpctl.resources import source_commit
from fpctl.scenario import FAMILIES, Scenario

__all__ = ["METRICS", "Plan", "Point", "Row", "collect", "fmt", "make_plan", "markdown", "parse_families",
           "run_plan", "run_point", "write_report"]

#: The metrics a point records, in the order of the tables (mean and 95 % bootstrap interval of each).
METRICS = ("force_error", "contact_ratio", "pos_error", "safety_steps", "ret")
LABELS = {m: CATALOGUE[m].title for m in METRICS}
#: A row's family for a whole scenario (its magnitude is the scenario's name).
SCENARIO = "scenario"


@dataclass(frozen=True)
class Point:
    """One job: a controller's evaluation on one plant (plain data, sent to worker processes).

    ``plant`` is the plant's scenario as :meth:`fpctl.scenario.Scenario.to_plain`
    (no fields: the nominal task); ``fingerprint`` identifies the controller's
    settings and data files (:func:`fpctl.compare.settings_fingerprint`), with
    ``ctrl_set``, the ``--ctrl-set`` overrides of its settings.
    """

    controller: str
    slug: str
    plant: dict[str, Any]
    out: str
    config: dict[str, Any]
    episodes: int
    seed: int
    fingerprint: str
    ctrl_set: dict[str, Any] = field(default_factory=dict)

    @property
    def path(self) -> Path:
        return Path(self.out) / "points" / self.controller / f"{self.slug}.json"

    def key(self) -> dict[str, Any]:
        """What a finished result must match to be reused (``ctrl_set`` where there are overrides: a point
        without is the one made before overrides existed)."""
        d = asdict(self)
        d.pop("out")
        if not d["ctrl_set"]:
            d.pop("ctrl_set")
        return d


@dataclass(frozen=True)
class Row:
    """A line of the report: ``family`` at ``magnitude`` for ``controller``, evaluated by ``points[point]``."""

    controller: str
    family: str
    magnitude: Any
    point: int


@dataclass
class Plan:
    """The distinct jobs of a sweep and the rows of its report."""

    points: list[Point]
    rows: list[Row]
    config: Config
    families: dict[str, tuple[Any, ...]]
    scenarios: list[Scenario] = field(default_factory=list)
    episodes: int = 30
    seed: int = 1000
    base: Scenario | None = None
    ctrl_set: dict[str, dict[str, Any]] = field(default_factory=dict)


def parse_families(names: str, values: Sequence[str] = ()) -> dict[str, tuple[Any, ...]]:
    """Families from ``"wall_shift,delay"`` (or ``"all"``; ``"none"``: only the whole scenarios), with
    ``--values FAMILY=a,b,c`` overriding magnitudes.

    Raises
    ------
    ConfigError
        An unknown family (listing the known ones) or bad magnitudes.
    """
    if names.strip() == "none":
        chosen: list[str] = []
    else:
        chosen = list(FAMILIES) if names.strip() in ("all", "") else [n.strip() for n in names.split(",") if n.strip()]
    for n in chosen:
        if n not in FAMILIES:
            raise ConfigError(f"--families: unknown family {n!r}; known: {', '.join(FAMILIES)} (or all, or none)")
    out = {n: FAMILIES[n].values for n in chosen}
    for item in values:
        name, sep, text = str(item).partition("=")
        name = name.strip()
        if not sep or name not in FAMILIES:
            raise ConfigError(f"--values: expected FAMILY=a,b,c with FAMILY one of {', '.join(FAMILIES)}, got {item!r}")
        if name not in out:
            raise ConfigError(f"--values {name}: the family is not in --families")
        out[name] = FAMILIES[name].parse(text)
    return out


def _slug(scenario: Scenario, config: Config, whole: bool) -> str:
    """A plant's file name: ``nominal``, ``wall.x=0.69`` or (a ``whole`` scenario) ``scenario=randomized``."""
    if whole:
        return "scenario=" + re.sub(r"[^A-Za-z0-9_.+-]", "_", scenario.name)
    differs = {k: v for k, v in scenario.fields.items() if config.with_overrides({k: v}) != config}
    if not differs:
        return "nominal"
    return ",".join(f"{k}={round(v, 10) if isinstance(v, float) else v}" for k, v in sorted(differs.items()))


def make_plan(controllers: Sequence[str], config: Config, families: Mapping[str, Sequence[Any]],
              scenarios: Sequence[Scenario], out: str | Path, *, episodes: int = 30, seed: int = 1000,
              base: Scenario | None = None, ctrl_set: Mapping[str, Mapping[str, Any]] | None = None) -> Plan:
    """The jobs and rows of a sweep: every controller at every magnitude of every family, and every scenario.

    ``base`` (``--plant-set``) changes the plant of every point: a family's field is
    set on top of it, and it is set on top of a whole scenario's. ``ctrl_set``
    (``{controller: {field: value}}``, ``--ctrl-set``) changes fields of the named
    controllers' settings at every point (:func:`fpctl.compare.settings_with`).

    Raises
    ------
    ConfigError
        Fewer than one episode, a negative seed, an unknown controller, a magnitude outside its field's range,
        an override its controller's settings refuse.
    """
    if episodes < 1:
        raise ConfigError(f"--episodes: must be >= 1, got {episodes}")
    if seed < 0:
        raise ConfigError(f"--seed: must be >= 0, got {seed}")
    if not controllers:
        raise ConfigError("--controllers: give at least one name")
    if not families and not scenarios:
        raise ConfigError("--families / --scenarios: nothing to sweep")
    for ctrl in controllers:
        get_spec(ctrl)  # an unknown name is told before the overrides of a known one
    overrides = checked_ctrl_set(ctrl_set, controllers, config)
    plants: list[tuple[str, Any, Scenario]] = []
    for name, mags in families.items():
        for m in mags:
            sc = FAMILIES[name].scenario(config, m)
            plants.append((name, m, Scenario(sc.name, {**base.fields, **sc.fields}, sc.description) if base else sc))
    plants += [(SCENARIO, s.name, s.with_fields(base) if base else s) for s in scenarios]
    cfg = config.to_dict()
    points: list[Point] = []
    index: dict[tuple[str, str], int] = {}
    rows: list[Row] = []
    for ctrl in controllers:
        own = overrides.get(ctrl, {})
        digest = settings_fingerprint(ctrl, config, own)  # as loaded for the task's arm, with the overrides
        for family, magnitude, scenario in plants:
            slug = _slug(scenario, config, family == SCENARIO)
            if (ctrl, slug) not in index:
                plain = Scenario("nominal").to_plain() if slug == "nominal" else scenario.to_plain()
                index[(ctrl, slug)] = len(points)
                points.append(Point(ctrl, slug, plain, str(out), cfg, int(episodes), int(seed), digest, dict(own)))
            rows.append(Row(ctrl, family, magnitude, index[(ctrl, slug)]))
    return Plan(points, rows, config, {k: tuple(v) for k, v in families.items()}, list(scenarios), episodes, seed,
                base, overrides)


def run_point(point: Point) -> dict[str, Any]:
    """Evaluate one point (or return its result when this very job made one) and write it."""
    old = finished_result(point.path, point.key())
    if old is not None:
        return old
    t0 = time.perf_counter()
    scenario = Scenario.from_plain(point.plant)
    res = evaluate(point.controller, Config.from_dict(point.config), episodes=point.episodes, seed=point.seed,
                   scenario=scenario if scenario.fields else None, overrides=point.ctrl_set or None)
    metrics = {}
    for m in METRICS:
        values = [getattr(e, m) for e in res.episodes]
        mean, low, high = mean_interval(values)
        finite = [v for v in values if math.isfinite(v)]
        metrics[m] = {"mean": _finite(mean), "low": _finite(low), "high": _finite(high), "n": len(finite)}
    from fpctl import __version__

    result = {"job": point.key(), "controller": point.controller, "plant": point.slug, "metrics": metrics,
              "seconds": time.perf_counter() - t0, "fpctl_version": __version__, "fpctl_commit": source_commit()}
    report = {k: v for k, v in res.info.items() if k.startswith("count_")}
    if report:
        result["report"] = report
    write_result(point.path, result)
    return result


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


def run_points(points: list[Point]) -> list[dict[str, Any]]:
    """:func:`run_point` of each (a unit of :func:`fpctl.executors.run_cached`)."""
    return [run_point(p) for p in points]


def _optimising_first(points: list[Point]) -> list[list[int]]:
    """Each point alone, the optimising controllers' first (the longest jobs start first)."""
    return [[i] for i in optimising_first([p.controller for p in points])]


def run_plan(plan: Plan, executor: str = "local", *, workers: int | None = None, address: str | None = None,
             on_done: Callable[[Point, dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Run the points that have no result yet (the optimising controllers first); every point's result, in order
    (:func:`fpctl.executors.run_cached`)."""
    return executors.run_cached(plan.points, run_points, executor, workers=workers, address=address,
                                on_done=on_done, units=_optimising_first)


def collect(plan: Plan, results: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The report's data: the sweep's protocol, its families and one entry per row (plain, JSON-ready)."""
    cfg = plan.config
    families = {}
    for name in plan.families:
        fam = FAMILIES[name]
        families[name] = {"field": fam.field, "label": fam.label, "log": fam.log, "offset": fam.offset,
                          "nominal": fam.nominal(cfg), "magnitudes": list(plan.families[name])}
    rows = []
    for r in plan.rows:
        res = results[r.point]
        value = FAMILIES[r.family].value(cfg, r.magnitude) if r.family in FAMILIES else None
        rows.append({"controller": r.controller, "family": r.family, "magnitude": r.magnitude,
                     "plant_value": value, "plant": plan.points[r.point].slug, "metrics": res["metrics"],
                     **({"report": res["report"]} if "report" in res else {})})
    from fpctl import __version__

    return {"fpctl_version": __version__, "fpctl_commit": source_commit(),
            "protocol": {"episodes": plan.episodes, "first_seed": plan.seed, "curriculum": False},
            "controllers": list(dict.fromkeys(r.controller for r in plan.rows)), "families": families,
            "scenarios": [s.to_plain() for s in plan.scenarios], "config": cfg.to_dict(),
            "plant_set": plan.base.to_plain()["fields"] if plan.base else {}, "ctrl_set": plan.ctrl_set,
            "rows": rows}


def fmt(m: dict[str, Any] | None, metric: str) -> str:
    """A point's mean of ``metric`` as the tables print it (``–`` where it has none)."""
    return CATALOGUE[metric].format(None if m is None else m.get("mean"))


def markdown(report: dict[str, Any]) -> str:
    """The report as Markdown: per family a table of force error and contact ratio, then the scenarios."""
    ctrls = report["controllers"]
    by = {(r["controller"], r["family"], str(r["magnitude"])): r["metrics"] for r in report["rows"]}
    p = report["protocol"]
    lines = [(f"{p['episodes']} episodes a point, seeds {p['first_seed']}..{p['first_seed'] + p['episodes'] - 1}; "
              "every controller told the nominal task. Cells: force error (N) / contact ratio; "
              "**bold**: the nominal plant."), ""]
    changed = [f"{c}.{k}={v}" for c, items in report.get("ctrl_set", {}).items() for k, v in items.items()]
    if changed:
        lines += [f"Controller settings changed (--ctrl-set): {', '.join(changed)}.", ""]
    lines += [line for bound in bound_notes(ctrls) for line in (bound, "")]
    for name, fam in report["families"].items():
        rows = []
        for mag in fam["magnitudes"]:
            label = f"**{mag}**" if mag == fam["nominal"] else f"{mag}"
            cells = []
            for c in ctrls:
                m = by.get((c, name, str(mag))) or {}
                cells.append(f"{fmt(m.get('force_error'), 'force_error')} / "
                             f"{fmt(m.get('contact_ratio'), 'contact_ratio')}")
            rows.append([label, *cells])
        lines += [f"### {name}: {fam['label']}", "", *md_table([fam["label"], *map(row_name, ctrls)], rows), ""]
    for s in report["scenarios"]:
        rows = [[row_name(c), *(fmt(by.get((c, SCENARIO, s["name"]), {}).get(k), k) for k in METRICS)]
                for c in ctrls]
        lines += [f"### scenario {s['name']}: {s['description']}", "",
                  *md_table(["controller", *(LABELS[m] for m in METRICS)], rows), ""]
    return "\n".join(lines)


def write_report(report: dict[str, Any], out: str | Path) -> list[Path]:
    """Write ``robustness.json``, ``robustness.csv``, ``robustness.md`` and a figure per metric; their paths."""
    out = Path(out)
    write_atomic(out / "robustness.json", json.dumps(report, indent=2, allow_nan=False))
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["controller", "family", "magnitude", "plant_value", "plant",
                *(f"{m}_{k}" for m in METRICS for k in ("mean", "low", "high"))])
    for r in report["rows"]:
        w.writerow([r["controller"], r["family"], r["magnitude"], "" if r["plant_value"] is None else r["plant_value"],
                    r["plant"], *("" if r["metrics"][m][k] is None else r["metrics"][m][k]
                                  for m in METRICS for k in ("mean", "low", "high"))])
    write_atomic(out / "robustness.csv", buf.getvalue())
    write_atomic(out / "robustness.md", markdown(report))
    paths = [out / "robustness.json", out / "robustness.csv", out / "robustness.md"]
    return paths + robustness_figures(report, {m: LABELS[m] for m in METRICS}, out)
