"""Commands that evaluate controllers: ``fpctl compare``, ``fpctl robustness``, ``fpctl rollout``, ``fpctl tune``."""

from __future__ import annotations

import argparse
import contextlib
import json
import shlex
from pathlib import Path
from typing import Any

from fpctl._io import check_output, output_lock, whole_folder
from fpctl.cli._common import (
    CLIError,
    add_config_args,
    add_ctrl_args,
    add_executor_args,
    add_plant_args,
    config_from,
    controller_names,
    ctrl_set_from,
    progress_bar,
    scenario_from,
    seeds_from,
)

__all__ = ["add_parsers"]


def _cmd_compare(args: argparse.Namespace) -> int:
    from fpctl.compare import compare

    cfg = config_from(args)
    names = controller_names(args.controllers)
    if args.episodes < 1:
        raise CLIError(f"--episodes must be >= 1, got {args.episodes}")
    out = Path(args.out) if args.out else Path("results") / ("compare__" + "_".join(names) + f"__seed{args.seed}")
    sac_seeds = list(seeds_from(args.sac_seeds, "--sac-seeds")) if args.sac_seeds else None
    scenario = scenario_from(args)
    with progress_bar("{task.description:>12}", args.quiet) as bar:
        tasks: dict[str, Any] = {}

        def start(totals: dict[str, int]) -> None:
            tasks.update({n: bar.add_task(n, total=total) for n, total in totals.items()})

        results = compare(names, cfg, episodes=args.episodes, seed=args.seed, out=out, sac_seeds=sac_seeds,
                          scenario=scenario, workers=args.workers, executor=args.executor, address=args.address,
                          ctrl_set=ctrl_set_from(args), on_start=start,
                          on_done=lambda n, k: bar.advance(tasks[n], k))
    _print_comparison(results, args, cfg, scenario, out)
    return 0


def _print_comparison(results: dict[str, Any], args: argparse.Namespace, cfg: Any, scenario: Any,
                      out: Path) -> None:
    """``fpctl compare``'s table and the lines below it."""
    from rich.console import Console
    from rich.table import Table

    from fpctl.compare import (
        COMPACT_HEADERS,
        HEADERS,
        bound_notes,
        designed_lines,
        paper_note,
        paper_rows_absent,
        solve_time_lines,
        table_rows,
    )

    absent = paper_rows_absent(cfg, args.episodes, args.seed, scenario)
    paper = "" if absent else "; the paper's values in their own rows"
    table = Table(title=f"{args.episodes} episodes, seeds {args.seed}..{args.seed + args.episodes - 1} "
                        f"(mean ± std{paper})")
    for h in HEADERS if args.wide else COMPACT_HEADERS:
        table.add_column(h, justify="right", no_wrap=True)
    for row in table_rows(results, wide=args.wide, paper=not absent):
        table.add_row(*row, style="dim" if row[0].endswith("(paper)") else None)
    con = Console()
    if not con.is_terminal:
        con = Console(width=180)  # a pipe or a log: do not squeeze the table into 80 columns
    con.print(table)
    if note := paper_note(results, absent):
        con.print(note)
    for line in bound_notes(list(results)):
        con.print(line, markup=False, highlight=False)
    for line in designed_lines(results):
        con.print(line, markup=False, highlight=False)  # a path may hold brackets
    if not args.wide:
        con.print(f"mean ± std over episodes; all columns: --wide; full precision: {out}/episodes.csv, "
                  "summary.json")
    for line in solve_time_lines(results):
        con.print(line)
    for n, r in results.items():
        if "over_seeds" in r.info:
            over = r.info["over_seeds"]
            con.print(f"{n} over training seeds " + ",".join(map(str, r.info["train_seeds"]))
                      + " (mean of per-seed means, 95 % bootstrap interval): "
                      + "; ".join(f"{m} {over[m]['mean']:.4g} [{over[m]['low']:.4g}, {over[m]['high']:.4g}]"
                                  for m in ("pos_error", "force_error", "contact_ratio", "ret")))
    for n, r in results.items():
        for key, val in r.info.items():
            if key.startswith(("count_", "most_")):
                con.print(f"{n}: {key.removeprefix('count_')} = {val}")
    con.print(f"results in {out}/ (episodes.csv, summary.json, table1.md, fig8.png)")


def _cmd_robustness(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from fpctl import robustness
    from fpctl.compare import bound_notes, row_name
    from fpctl.scenario import load_scenario, plant_overrides

    cfg = config_from(args)
    names = controller_names(args.controllers)
    families = robustness.parse_families(args.families, args.values)
    scenarios = [load_scenario(t.strip()) for t in args.scenarios.split(",") if t.strip() and t.strip() != "none"]
    out = check_output(args.out)
    base = plant_overrides(args.plant_set) if args.plant_set else None
    plan = robustness.make_plan(names, cfg, families, scenarios, out, episodes=args.episodes, seed=args.seed,
                                base=base, ctrl_set=ctrl_set_from(args))
    with output_lock(out), progress_bar("robustness {task.description}", args.quiet) as bar:
        task = bar.add_task("", total=len(plan.points))

        def done(point: Any, result: dict[str, Any]) -> None:
            bar.update(task, advance=1, description=f"{point.controller} {point.slug}")

        results = robustness.run_plan(plan, args.executor, workers=args.workers, address=args.address, on_done=done)
        report = robustness.collect(plan, results)
        paths = robustness.write_report(report, out)
    con = Console()
    if not con.is_terminal:
        con = Console(width=160)
    for s in report["scenarios"]:
        table = Table(title=f"scenario {s['name']}, {args.episodes} episodes (mean; the plant drawn, "
                            "the controllers told the nominal task)")
        for h in ("controller", *(robustness.LABELS[m] for m in robustness.METRICS)):
            table.add_column(h, justify="right")
        for r in report["rows"]:
            if r["family"] == robustness.SCENARIO and r["magnitude"] == s["name"]:
                table.add_row(row_name(r["controller"]),
                              *(robustness.fmt(r["metrics"][m], m) for m in robustness.METRICS))
        con.print(table)
    for line in bound_notes(names):
        con.print(line, markup=False, highlight=False)
    con.print(f"{len(plan.points)} points ({len(plan.rows)} rows); results in {out}/: "
              + ", ".join(p.name for p in paths))
    return 0


def _cmd_rollout(args: argparse.Namespace) -> int:
    from fpctl.compare import checked_ctrl_set, settings_with
    from fpctl.controllers import make
    from fpctl.env import ForcePositionEnv
    from fpctl.metrics import episode_metrics
    from fpctl.plots import fig6, fig7, gif
    from fpctl.rollout import run_episode

    cfg = config_from(args)
    names = controller_names(args.controller, "--controller")
    if len(names) != 1:
        raise CLIError(f"--controller: one controller per rollout, got {len(names)} ({args.controller}); "
                       "fpctl compare runs several")
    name = names[0]
    overrides = checked_ctrl_set(ctrl_set_from(args), names, cfg, "--controller").get(name)
    out = check_output(Path(args.out) if args.out else Path("results") / f"rollout__{name}__seed{args.seed}")
    env = ForcePositionEnv(cfg, scenario=scenario_from(args))
    settings = settings_with(name, cfg, overrides)[0] if overrides else None
    ctrl = make(name, cfg, settings=settings)  # told the nominal task only
    with output_lock(out):
        ro = run_episode(env, ctrl, args.seed)
        plant = ro.extra["plant"]
        m = episode_metrics(ro, plant, target_y=ro.extra["target_y"])
        title = f"{name}, seed {args.seed}: pos err {m.pos_error:.4f} m, force err {m.force_error:.3f} N, " \
                f"contact {m.contact_ratio:.3f}"
        files = ["fig6.png", "fig7.png"] + (["rollout.gif"] if args.gif else [])
        with whole_folder(out) as tmp:
            fig6(env.arm, ro, plant, tmp / "fig6.png", title)
            fig7(ro, plant, tmp / "fig7.png", title)
            if args.gif:
                gif(env.arm, ro, plant, tmp / "rollout.gif")
    print(title)
    print(f"written to {out}/: {', '.join(files)}")
    return 0


def _search_bounds(text: str) -> dict[str, tuple[float, float]]:
    """``k_x=300:5000,k_a=0:0.012`` as ``{"k_x": (300.0, 5000.0), ...}``."""
    out: dict[str, tuple[float, float]] = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        key, eq, rng = part.partition("=")
        lo, colon, hi = rng.partition(":")
        try:
            if not (eq and colon):
                raise ValueError
            out[key.strip()] = (float(lo), float(hi))
        except ValueError:
            raise CLIError(f"--search: {part!r} must be FIELD=LOW:HIGH, e.g. k_x=300:5000") from None
    if not out:
        raise CLIError("--search: give at least one FIELD=LOW:HIGH")
    return out


def _tune_command(args: argparse.Namespace) -> str:
    """The command line that redoes this tuning (for the provenance): its task, budget and search."""
    words = ["fpctl", "tune", args.name]
    if args.config:
        words += ["--config", args.config]
    for s in args.set:
        words += ["--set", s]
    for s in args.ctrl_set:
        words += ["--ctrl-set", s]
    from fpctl.tune import MAXITER, TRAIN_SEEDS

    if args.train_episodes != TRAIN_SEEDS:
        words += ["--train-episodes", str(args.train_episodes)]
    if args.maxiter != MAXITER:
        words += ["--maxiter", str(args.maxiter)]
    if args.search:
        words += ["--search", args.search]
    if args.require:
        words += ["--require", args.require]
    return shlex.join(words)


def _cmd_tune(args: argparse.Namespace) -> int:
    from fpctl.tune import parse_require, tune

    if args.train_episodes < 1:
        raise CLIError(f"--train-episodes: must be >= 1, got {args.train_episodes}")
    if args.maxiter < 1:
        raise CLIError(f"--maxiter: must be >= 1, got {args.maxiter}")
    if args.out:
        check_output(args.out, folder=False)
    search = _search_bounds(args.search) if args.search else None
    require = parse_require(args.require) if args.require else None
    cfg = config_from(args)
    ctrl_set = ctrl_set_from(args)
    for name, items in ctrl_set.items():
        if name != args.name:
            raise CLIError(f"--ctrl-set {name}.{next(iter(items))}: fpctl tune {args.name} tunes {args.name} only")
    with (output_lock(args.out) if args.out else contextlib.nullcontext(),
          progress_bar("tuning {task.description}") as bar):
        tasks: list[Any] = []  # the bar's task, added once the tuning starts (its checks passed)
        settings, prov = tune(args.name, cfg, n_train=args.train_episodes, maxiter=args.maxiter,
                              out=Path(args.out) if args.out else None, search=search,
                              command=_tune_command(args), require=require, overrides=ctrl_set.get(args.name),
                              on_start=lambda total: tasks.append(bar.add_task(args.name, total=total)),
                              on_done=lambda k: bar.advance(tasks[0], k))
    print(settings)
    print(json.dumps(prov.get("training_metrics", {}), indent=2))
    return 0


def add_parsers(sub: Any) -> None:
    """``compare``, ``rollout`` and ``tune``."""
    from fpctl.controllers import names

    known = ", ".join(names())
    p = sub.add_parser("compare", help="run the evaluation protocol (task §7) for several controllers",
                       description="Every controller on the same starts; prints Table 1 and writes per-episode "
                                   "CSV, summary JSON, table1.md and Fig. 8 to --out.")
    p.add_argument("--controllers", default=",".join(names()),
                   help=f"comma-separated, from: {known} (default: all of them)")
    p.add_argument("--episodes", type=int, default=30, help="episodes (default 30)")
    p.add_argument("--seed", type=int, default=1000, help="seed of episode 0; episode i uses seed+i (default 1000)")
    p.add_argument("--out", help="output folder (default results/compare__NAMES__seedS)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--wide", action="store_true",
                   help="all ten columns in the terminal (first contact, peak force, steady-state errors, mean "
                        "torque); without it the five that fit 100 columns")
    p.add_argument("--sac-seeds", help="evaluate the shipped SAC policy of each of these training seeds "
                                       "(e.g. 42,43,44) and aggregate over seeds; default: seed 42 only")
    add_executor_args(p, "the episodes, in chunks of consecutive seeds (results identical to --workers 1)")
    add_config_args(p)
    add_plant_args(p)
    add_ctrl_args(p)
    p.set_defaults(func=_cmd_compare)

    from fpctl.scenario import FAMILIES

    p = sub.add_parser("robustness", help="each controller against one-at-a-time perturbations of the plant",
                       description="For each controller and each perturbation family, the evaluation protocol at "
                                   "every magnitude (the controllers told the nominal task), plus whole scenarios; "
                                   "writes robustness.json, .csv, .md and a figure per metric. Run again with the "
                                   "same --out, it reuses the finished points.")
    p.add_argument("--controllers", default=",".join(names()), help=f"comma-separated, from: {known} (default: all)")
    p.add_argument("--families", default="all",
                   help=f"comma-separated, from: {', '.join(FAMILIES)} (default: all; none: only --scenarios)")
    p.add_argument("--values", action="append", default=[], metavar="FAMILY=a,b,c",
                   help="the magnitudes of one family instead of its defaults, e.g. --values payload=0,0.5,1 "
                        "(repeatable)")
    p.add_argument("--scenarios", default="randomized",
                   help="whole scenarios evaluated too, names or TOML files, comma-separated (default: randomized; "
                        "none: no scenario)")
    p.add_argument("--episodes", type=int, default=30, help="episodes a point (default 30)")
    p.add_argument("--seed", type=int, default=1000, help="seed of episode 0; episode i uses seed+i (default 1000)")
    p.add_argument("--out", default="results/robustness", help="sweep folder (default results/robustness)")
    p.add_argument("--plant-set", action="append", metavar="SECTION.FIELD=VALUE", default=[],
                   help="change one plant field at every point (a family's own field is set on top of it, and "
                        "it on top of a whole scenario's), e.g. --plant-set wall.model=hunt_crossley (repeatable)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_executor_args(p, "the points")
    add_config_args(p)
    add_ctrl_args(p)
    p.set_defaults(func=_cmd_robustness)

    p = sub.add_parser("rollout", help="run one episode of a controller and draw Figs. 6 and 7")
    p.add_argument("--controller", required=True, help=f"one of: {known}")
    p.add_argument("--seed", type=int, default=1000, help="reset seed (default 1000)")
    p.add_argument("--out", help="output folder (default results/rollout__NAME__seedS)")
    p.add_argument("--gif", action="store_true", help="also write an animation of the arm")
    add_config_args(p)
    add_plant_args(p)
    add_ctrl_args(p, "the --controller")
    p.set_defaults(func=_cmd_rollout)

    p = sub.add_parser("tune", help="derive a classical controller's gains and write baselines/NAME.toml")
    p.add_argument("name", help="pid, impedance, hybrid or mpc")
    p.add_argument("--train-episodes", type=int, default=8, help="training starts (seeds 0..n-1) per evaluation")
    p.add_argument("--maxiter", type=int, default=6, help="generations of the differential evolution")
    p.add_argument("--out", help="where to write the TOML (default baselines/NAME.toml)")
    p.add_argument("--search", metavar="FIELD=LOW:HIGH,...",
                   help="search these settings between these bounds too (or instead of the default bounds), "
                        "e.g. k_x=300:5000,k_a=0:0.012; recorded in the provenance's command")
    p.add_argument("--require", metavar="METRIC>=VALUE,...",
                   help="targets on the training metrics that the search penalises steeply when missed, e.g. "
                        "contact_ratio>=0.955,force_error<=0.09 (metrics: pos_error, force_error, contact_ratio, "
                        "safety_steps, ss_y_error); recorded in the provenance")
    add_config_args(p)
    add_ctrl_args(p, "the tuned NAME; held while the rest is tuned, not a setting the tuning designs or searches")
    p.set_defaults(func=_cmd_tune)
