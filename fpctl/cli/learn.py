"""Commands that learn: ``fpctl train``, ``fpctl sweep``, ``fpctl export``, ``fpctl plot``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any, Self

from fpctl.cli._common import (
    CLIError,
    add_config_args,
    add_ctrl_args,
    add_executor_args,
    add_plant_args,
    config_from,
    ctrl_set_from,
    progress_bar,
    sac_settings,
    scenario_from,
    seeds_from,
    weights_from,
)

__all__ = ["add_parsers"]


def _cmd_train(args: argparse.Namespace) -> int:
    from fpctl.train import train

    cfg = config_from(args)
    settings = sac_settings(args)
    if args.steps is not None and args.steps < 1:
        raise CLIError(f"--steps must be >= 1, got {args.steps}")
    if args.resume and args.overwrite:
        raise CLIError("--resume and --overwrite: give one of them (continue the run, or start it again)")
    if args.seeds is not None:
        return _train_seeds(args, cfg, settings)
    if args.workers is not None:
        raise CLIError("--workers: only with --seeds (one seed trains in one process)")
    args.seed = 42 if args.seed is None else args.seed
    out = Path(args.out) if args.out else Path("runs") / f"sac_seed{args.seed}"
    total = args.steps if args.steps is not None else settings.steps
    with _TrainingBars(args.quiet, total) as bars:
        meta = train(out, seed=args.seed, steps=args.steps, config=cfg, settings=settings, resume=args.resume,
                     tensorboard=args.tensorboard, scenario=scenario_from(args), overwrite=args.overwrite,
                     on_step=lambda step, ep, ev: bars.update(args.seed, step, ep, ev))
    print(f"trained {meta['steps']} steps ({meta['steps_per_second']:.1f} steps/s); "
          f"{meta['metrics_protocol']}: {json.dumps(meta['metrics'])}")
    print(f"policy: {out / 'policy.safetensors'} + policy.json; logs: {out}/episodes.csv, evals.csv")
    return 0


class _TrainingBars:
    """``fpctl train``'s display: a bar per seed, its last episode and greedy evaluation on a line below."""

    def __init__(self, quiet: bool, total: int) -> None:
        self.bar = progress_bar("{task.description}", quiet, remaining=True, details=True)
        self.total, self.tasks = total, {}

    def __enter__(self) -> Self:
        self.bar.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        self.bar.__exit__(*exc)

    def update(self, seed: int, step: int, episode: dict[str, float], evaluation: dict[str, float]) -> None:
        if seed not in self.tasks:  # the first step: nothing is drawn before the run has started
            self.tasks[seed] = self.bar.add_task(f"seed {seed}", total=self.total, info="")
        if not episode:
            self.bar.update(self.tasks[seed], completed=step)
            return
        info = f"return {episode['return']:8.1f}  contact {episode['contact']:.3f}"
        if evaluation:
            info += f"  | eval pos {evaluation['pos_error']:.4f} m contact {evaluation['contact_ratio']:.3f}"
        self.bar.update(self.tasks[seed], completed=step, info=info)


def _train_seeds(args: argparse.Namespace, cfg: Any, settings: Any) -> int:
    from fpctl.train import train_seeds

    if args.seed is not None:
        raise CLIError("--seed and --seeds: give one of them")
    seeds = seeds_from(args.seeds)
    out = Path(args.out) if args.out else Path("runs") / ("sac_seeds" + "_".join(map(str, seeds)))
    total = args.steps if args.steps is not None else settings.steps
    with _TrainingBars(args.quiet, total) as bars:
        metas = train_seeds(out, list(seeds), steps=args.steps, config=cfg, settings=settings, resume=args.resume,
                            scenario=scenario_from(args), overwrite=args.overwrite, workers=args.workers,
                            tensorboard=args.tensorboard, on_step=bars.update)
        for seed in seeds:  # each bar full: a seed's last episode ends at its last step
            bars.update(seed, metas[seed]["steps"], {}, {})
    for seed, meta in metas.items():
        print(f"seed {seed}: trained {meta['steps']} steps ({meta['steps_per_second']:.1f} steps/s); "
              f"{meta['metrics_protocol']}: {json.dumps(meta['metrics'])}")
    print(f"policies: {out}/seed<N>/policy.safetensors + policy.json; logs: {out}/seed<N>/episodes.csv, evals.csv")
    return 0


def _sweep_jobs(args: argparse.Namespace) -> list[Any]:
    """The jobs of ``fpctl sweep pareto``: one family (per-weight SAC, conditioned policy or MPC) over the weights."""
    from dataclasses import asdict

    from fpctl import sweep

    cfg = config_from(args)
    sweep.check_config(cfg)
    weights = weights_from(args.weights)
    seeds = seeds_from(args.seeds)
    if args.conditioned and args.controller:
        raise CLIError("--conditioned and --controller: give one of them (or neither, to train one SAC "
                       "per weight)")
    out = _sweep_out(args)
    ctrl_set = ctrl_set_from(args)
    if args.conditioned:
        policies = [p.strip() for p in args.conditioned.split(",")]
        return sweep.make_jobs("conditioned", weights, out, policy=policies, config=cfg,
                               episodes=args.episodes, ctrl_set=ctrl_set)
    if args.controller:
        return sweep.make_jobs(args.controller, weights, out, config=cfg, episodes=args.episodes, ctrl_set=ctrl_set)
    settings = sac_settings(args)
    steps = args.steps if args.steps is not None else settings.steps
    return sweep.make_jobs("sac", weights, out, seeds=seeds, steps=steps, config=cfg,
                           settings=asdict(settings), episodes=args.episodes, ctrl_set=ctrl_set)


def _sweep_out(args: argparse.Namespace) -> Path:
    return Path(args.out) if args.out else Path("runs") / "pareto"


def _cmd_sweep(args: argparse.Namespace) -> int:
    from rich.console import Console

    from fpctl import sweep
    from fpctl._io import check_output, folder_lock

    jobs = _sweep_jobs(args)
    out = check_output(_sweep_out(args))
    console = Console(stderr=True)
    with folder_lock(out), progress_bar(f"pareto {jobs[0].family}", args.quiet, console) as bar:
        task = bar.add_task("jobs", total=len(jobs))

        def done(job: Any, r: dict[str, Any]) -> None:
            m = r["metrics"]
            bar.console.print(f"w_p={job.w_p:g} seed={job.seed}: pos {m['pos_error']:.4f} m, "
                              f"force {m['force_error']:.3f} N, contact {m['contact_ratio']:.4f}, "
                              f"return {m['ret']:.1f}")
            bar.advance(task)

        sweep.run_jobs(jobs, args.executor, workers=args.workers, address=args.address, on_done=done)
        sweep.write_report(out)
    print((out / "pareto.md").read_text())
    print(f"wrote {out / 'pareto.md'}, {out / 'pareto.json'}, {out / 'fig9.png'}")
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from fpctl._io import output_lock
    from fpctl.train import export_checkpoint

    with output_lock(args.out):
        meta = export_checkpoint(args.run, args.out, args.episodes)
    print(f"exported step {meta['steps']} of seed {meta['seed']} to {args.out}.safetensors/.json; "
          f"{meta['metrics_protocol']}: {json.dumps(meta['metrics'])}")
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    """``fpctl plot training RUN...`` (Figs. 1-5), ``curves [LABEL=]RUN,RUN... ...``, ``compare FOLDER``
    (Fig. 8), ``robustness FOLDER``."""
    if args.what == "curves":
        paths = [_plot_curves(args.folders, args.out)]
    elif args.what == "training":
        paths = _plot_training([Path(f) for f in args.folders], args.out)
    else:
        paths = _plot_results(args.what, [Path(f) for f in args.folders], args.out)
    for p in paths:
        print(p)
    return 0


def _plot_curves(specs: list[str], out_arg: str | None) -> Path:
    """Learning curves over seeds, a group per ``[LABEL=]RUN,RUN...``, into ``--out`` (default results/training),
    with the paper's Table 1 as the reference line."""
    from fpctl._io import check_output, output_lock
    from fpctl.compare import PAPER
    from fpctl.plots import learning_curves

    groups: dict[str, list[Path]] = {}
    for spec in specs:
        label, eq, runs = spec.partition("=")
        if not eq or "/" in label:  # no label (a path may hold "=")
            label, runs = "", spec
        folders = [Path(r) for r in runs.split(",") if r]
        if not folders:
            raise CLIError(f"curves: {spec!r}: give LABEL=RUN,RUN... or RUN,RUN... (run folders with evals.csv)")
        for r in folders:
            if not (r / "evals.csv").is_file():
                raise CLIError(f"curves: {r}: no evals.csv (is it a run folder of fpctl train, or rl/logs/seedN?)")
        label = label or (folders[0].name if len(folders) == 1 else str(folders[0].parent))
        if label in groups:
            raise CLIError(f"curves: the label {label!r} is given twice (name the groups LABEL=RUN,...)")
        groups[label] = folders
    out = check_output(Path(out_arg) if out_arg else Path("results") / "training")
    with output_lock(out):
        path = out / "learning_curves.png"
        learning_curves(groups, path, reference=PAPER["sac"], reference_label="paper Table 1 (SAC)")
    return path


def _plot_training(runs: list[Path], out_arg: str | None) -> list[Path]:
    """Figs. 1-5 from training run folders, into ``--out`` (default results/training)."""
    from fpctl._io import check_output, output_lock
    from fpctl.plots import training_figures

    for r in runs:
        for f in ("episodes.csv", "evals.csv"):
            if not (r / f).is_file():
                raise CLIError(f"{r}: no {f} (is it a run folder of fpctl train, or rl/logs/seedN?)")
    out = check_output(Path(out_arg) if out_arg else Path("results") / "training")
    with output_lock(out):
        return training_figures(runs, out)


def _plot_results(what: str, folders: list[Path], out_arg: str | None) -> list[Path]:
    """Fig. 8 (``compare``) or the robustness figures from one results folder, into ``--out`` (default: the
    folder itself, under the lock its writer holds)."""
    from fpctl import plots
    from fpctl._io import check_output, output_lock

    if len(folders) != 1:
        raise CLIError(f"{what}: give one results folder, got {len(folders)}")
    folder = folders[0]
    if what == "compare":  # read, and checked, before anything is written
        results = plots.read_compare_folder(folder)
    else:
        from fpctl import robustness

        labels = {m: robustness.LABELS[m] for m in robustness.METRICS}
        report = plots.read_robustness_folder(folder, list(labels))
    out = check_output(Path(out_arg) if out_arg else folder)
    with output_lock(out):
        if what == "compare":
            plots.fig8(results, out / "fig8.png")
            return [out / "fig8.png"]
        return plots.robustness_figures(report, labels, out)


def add_parsers(sub: Any) -> None:
    """``train``, ``sweep``, ``export`` and ``plot``."""
    p = sub.add_parser("train", help="train the paper's SAC (checkpoints, resume, logs, exported policy)")
    p.add_argument("--seed", type=int, help="training seed (default 42)")
    p.add_argument("--algo", choices=("sac", "crossq"), default="sac",
                   help="the agent: the paper's SAC (rl/sac.toml), or CrossQ (sb3-contrib's, rl/crossq.toml; the "
                        "same task, reward, curriculum and logs); --sac-settings and --sac-set give its settings")
    p.add_argument("--seeds", metavar="S1,S2,...",
                   help="train these seeds in parallel processes, each the run --seed N gives, in its own run "
                        "folder OUT/seed<N>")
    p.add_argument("--workers", type=int, help="with --seeds: seeds trained at a time (default: one per CPU core; "
                                               "1 trains them one after another in this process)")
    p.add_argument("--steps", type=int, help="environment steps (default rl/sac.toml's, the paper's 300000)")
    p.add_argument("--out", help="run folder (default runs/sac_seedS, or runs/sac_seedsS1_S2_... with --seeds)")
    p.add_argument("--resume", action="store_true", help="continue from the run folder's checkpoint")
    p.add_argument("--overwrite", action="store_true",
                   help="start again in a run folder that holds a run, replacing it (without it, or --resume, "
                        "such a folder is refused)")
    p.add_argument("--sac-settings", metavar="FILE", help="the agent's hyperparameters (TOML; default rl/sac.toml, "
                                                          "with --algo crossq rl/crossq.toml)")
    p.add_argument("--sac-set", action="append", default=[], metavar="FIELD=VALUE",
                   help="override one SAC hyperparameter, e.g. --sac-set batch_size=128")
    p.add_argument("--tensorboard", action="store_true", help="also log to TensorBoard (needs tensorboard)")
    p.add_argument("--residual", metavar="CONTROLLER",
                   help="train a correction of this controller (e.g. hybrid, its shipped settings for the arm): "
                        "the action is the base's plus residual_scale (--sac-set residual_scale=0.3) times the "
                        "agent's, which also reads the base's action (same as --sac-set residual=CONTROLLER)")
    p.add_argument("--conditioned", action="store_true",
                   help="weight-conditioned: w_p appended to the observation, drawn per episode from "
                        "[w_p_low, w_p_high] (same as --sac-set conditioned=true); add --sac-set relabel=1 to "
                        "replay every transition under new weights")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_config_args(p)
    add_plant_args(p)
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser("sweep", help="`fpctl sweep pareto`: the position-force front (Fig. 9)",
                       description="Evaluate a family at several position weights w_p (w_F = 1 - w_p): by default "
                                   "train one SAC per weight and seed (each a worker "
                                   "process of its own); --conditioned POLICY,... evaluates weight-conditioned policies "
                                   "at every weight; --controller mpc rescales the "
                                   "MPC's cost weights (any controller whose class makes its settings for a "
                                   "weight can be named). Finished points are kept and skipped when run again. "
                                   "Writes pareto.md, pareto.json and fig9.png (every family found in --out).")
    p.add_argument("what", choices=("pareto",), help="pareto: the position-force front")
    p.add_argument("--weights", default="0.1:0.9:0.1", help="start:stop:step or w1,w2,... in [0, 1] "
                                                           "(default 0.1:0.9:0.1)")
    p.add_argument("--seeds", default="42", help="training seeds, comma-separated (default 42)")
    p.add_argument("--steps", type=int, help="training steps per point (default rl/sac.toml's, 300000)")
    add_executor_args(p, "the points")
    p.add_argument("--conditioned", metavar="POLICY[,POLICY...]",
                   help="evaluate these weight-conditioned policies (no training; one per training seed, "
                        "e.g. runs/c/seed42/policy,runs/c/seed43/policy)")
    p.add_argument("--controller", help="evaluate a controller's front instead: mpc, or one whose class has "
                                        "settings_for_weight")
    p.add_argument("--episodes", type=int, default=30, help="evaluation episodes per point (default 30)")
    p.add_argument("--out", help="sweep folder (default runs/pareto)")
    p.add_argument("--sac-settings", metavar="FILE", help="SAC hyperparameters (TOML; default rl/sac.toml)")
    p.add_argument("--sac-set", action="append", default=[], metavar="FIELD=VALUE",
                   help="override one SAC hyperparameter")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_config_args(p)
    add_ctrl_args(p, "mpc, with --controller mpc: the tuning the weights rescale")
    p.set_defaults(func=_cmd_sweep)

    p = sub.add_parser("export", help="export the policy of a training run's latest checkpoint")
    p.add_argument("run", help="run folder of fpctl train")
    p.add_argument("--out", required=True, help="policy path without suffix, e.g. rl/policies/sac_seed42")
    p.add_argument("--episodes", type=int, help="greedy evaluation episodes recorded in the JSON")
    p.set_defaults(func=_cmd_export)

    p = sub.add_parser("plot", help="figures from logs and results: `fpctl plot training RUN [RUN ...]` (Figs. "
                                    "1-5), `fpctl plot curves LABEL=RUN,RUN ...`, `fpctl plot compare DIR` (Fig. "
                                    "8), `fpctl plot robustness DIR`",
                       description="Draw figures again from what a command wrote: training, Figs. 1-5 from "
                                   "training logs (into results/training by default); curves, learning curves "
                                   "over seeds, a group per LABEL=RUN,RUN,... (the mean of the runs' greedy "
                                   "evaluations and its 95 % bootstrap band; learning_curves.png, into "
                                   "results/training by default); compare, Fig. 8 from a "
                                   "results folder of fpctl compare --out (its episodes.csv; fig8.png); "
                                   "robustness, the robustness_<metric>.png figures from a results folder of "
                                   "fpctl robustness --out (its robustness.json). Without --out, compare and "
                                   "robustness redraw into the results folder itself.")
    p.add_argument("what", choices=("training", "curves", "compare", "robustness"),
                   help="training: Figs. 1-5 from training logs; curves: learning curves over seeds; compare: "
                        "Fig. 8; robustness: one figure per metric")
    p.add_argument("folders", nargs="+", metavar="FOLDER",
                   help="training: run folders (episodes.csv and evals.csv); curves: groups [LABEL=]RUN,RUN,...; "
                        "compare, robustness: one results folder")
    p.add_argument("--out", help="output folder (default: results/training for training and curves, the results "
                                 "folder itself for compare and robustness)")
    p.set_defaults(func=_cmd_plot)
