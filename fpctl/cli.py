"""The ``fpctl`` command line.

``fpctl model`` prints the arm's dynamics at a state; ``fpctl episode`` runs one
episode of the environment. Every command takes ``--config FILE.toml`` and
``--set section.field=value`` where it uses the task configuration; bad input is
reported in one line naming the field, with exit status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from fpctl.config import Config, ConfigError
from fpctl.controllers.base import ControllerError
from fpctl.model import ModelError

__all__ = ["main"]

_PAPER_START = (0.42, 0.64)  # the start of the paper's figures (SPEC §6), solved elbow up


class CLIError(Exception):
    """A user error: printed as one line, exit status 2."""


def _floats(text: str, n: int, name: str) -> np.ndarray:
    try:
        vals = [float(t) for t in text.replace(",", " ").split()]
    except ValueError:
        raise CLIError(f"{name}: expected {n} numbers separated by commas, got {text!r}") from None
    if len(vals) != n or not np.all(np.isfinite(vals)):
        raise CLIError(f"{name}: expected {n} finite numbers, got {text!r}")
    return np.array(vals)


def _config(args: argparse.Namespace) -> Config:
    cfg = Config.from_toml(args.config) if getattr(args, "config", None) else Config()
    if getattr(args, "set", None):
        cfg = cfg.with_overrides(args.set)
    return cfg


def _add_config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE", help="task configuration (TOML); default: SPEC's defaults")
    p.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE", default=[],
                   help="override one config field, e.g. --set wall.stiffness=5000 (repeatable)")


# -- fpctl model -------------------------------------------------------------------


def model_report(cfg: Config, q: np.ndarray | None, v: np.ndarray | None, tau: np.ndarray | None,
                 f_ext: np.ndarray | None) -> dict[str, Any]:
    """The dynamics at a state, as plain numbers (what ``fpctl model --json`` prints)."""
    from fpctl.contact import ContactLaw
    from fpctl.env import arm_from_config

    arm = arm_from_config(cfg)
    q = arm.ik(*_PAPER_START, cfg.init.elbow) if q is None else q
    v = np.zeros(arm.nq) if v is None else v
    tau = np.zeros(arm.nq) if tau is None else tau
    p, pdot = arm.fk(q), arm.ee_velocity(q, v)
    if f_ext is None:
        f_ext = np.array(ContactLaw(cfg.wall).force(p[0], p[1], pdot[0], pdot[1]))
    return {
        "urdf": arm.source,
        "q": q.tolist(),
        "v": v.tolist(),
        "tau": tau.tolist(),
        "f_ext": f_ext.tolist(),
        "M": arm.M(q).tolist(),
        "C": arm.C(q, v).tolist(),
        "G": arm.G(q).tolist(),
        "J": arm.J(q).tolist(),
        "ee_position": p.tolist(),
        "ee_velocity": pdot.tolist(),
        "qdd": arm.forward_dynamics(q, v, tau, f_ext).tolist(),
        "effort_limit": arm.effort_limit.tolist(),
        "damping": arm.damping.tolist(),
        "link_lengths": arm.link_lengths.tolist(),
    }


def _cmd_model(args: argparse.Namespace) -> int:
    cfg = _config(args)
    q = _floats(args.q, 2, "--q") if args.q else None
    v = _floats(args.v, 2, "--v") if args.v else None
    tau = _floats(args.tau, 2, "--tau") if args.tau else None
    f = _floats(args.f_ext, 2, "--f-ext") if args.f_ext else None
    try:
        rep = model_report(cfg, q, v, tau, f)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    if args.json:
        print(json.dumps(rep, indent=2))
        return 0
    from rich.console import Console
    from rich.table import Table

    con = Console()
    con.print(f"[bold]Arm[/bold] {rep['urdf']}")
    con.print(f"links {rep['link_lengths']} m, effort limits {rep['effort_limit']} N m, "
              f"damping {rep['damping']} N m s/rad")
    state = Table(title="State", show_header=True)
    for col in ("", "value", "unit"):
        state.add_column(col)
    for key, unit in (("q", "rad"), ("v", "rad/s"), ("tau", "N m"), ("f_ext", "N (on the EE)"),
                      ("ee_position", "m"), ("ee_velocity", "m/s")):
        state.add_row(key, _fmt(rep[key]), unit)
    con.print(state)
    dyn = Table(title="Dynamics (Eq. 2: M qdd + C + G = tau + tau_d + J^T F)", show_header=True)
    for col in ("term", "value", "unit"):
        dyn.add_column(col)
    dyn.add_row("M(q)", _fmt(rep["M"]), "kg m^2")
    dyn.add_row("C(q, v)", _fmt(rep["C"]), "N m")
    dyn.add_row("G(q)", _fmt(rep["G"]), "N m")
    dyn.add_row("J(q)", _fmt(rep["J"]), "m/rad")
    dyn.add_row("qdd", _fmt(rep["qdd"]), "rad/s^2")
    con.print(dyn)
    return 0


def _fmt(x: Any) -> str:
    a = np.asarray(x, dtype=float)
    if a.ndim == 2:
        return "\n".join("[" + "  ".join(f"{v: .6f}" for v in row) + "]" for row in a)
    return "[" + "  ".join(f"{v: .6f}" for v in a) + "]"


# -- fpctl episode -----------------------------------------------------------------


def _cmd_episode(args: argparse.Namespace) -> int:
    import gymnasium as gym

    import fpctl
    from fpctl.metrics import Rollout, episode_metrics

    cfg = _config(args)
    env = gym.make(fpctl.ENV_ID, config=cfg)
    obs, info = env.reset(seed=args.seed)
    env.action_space.seed(args.seed)
    rec: dict[str, list] = {k: [] for k in ("x", "y", "F_x", "reward", "tau")}
    done = False
    while not done:
        action = env.action_space.sample() if args.policy == "random" else np.zeros(2, dtype=np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        for k in ("x", "y", "F_x", "tau"):
            rec[k].append(info[k])
        rec["reward"].append(reward)
        done = terminated or truncated
    ro = Rollout(**{k: np.array(v) for k, v in rec.items()}, dt=cfg.task.dt)
    m = episode_metrics(ro, cfg, target_y=info["target_y"])
    print(f"one episode, seed {args.seed}, {args.policy} actions, {len(ro.x)} steps:")
    for k, val in m.as_dict().items():
        print(f"  {k:20s} {val: .6g}")
    return 0


# -- fpctl controllers / compare / rollout / tune --------------------------------------


def _names(text: str) -> list[str]:
    from fpctl.controllers import get_spec

    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise CLIError("--controllers: give at least one name")
    for n in names:
        get_spec(n)
    return names


def _cmd_controllers(args: argparse.Namespace) -> int:
    from fpctl.controllers import get_spec, names

    for n in names():
        print(f"{n:12s} {get_spec(n).description}")
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    from pathlib import Path

    from rich.console import Console
    from rich.table import Table

    from fpctl.compare import HEADERS, compare, solve_time_lines, table_rows

    cfg = _config(args)
    names = _names(args.controllers)
    if args.episodes < 1:
        raise CLIError(f"--episodes must be >= 1, got {args.episodes}")
    out = Path(args.out) if args.out else Path("results") / ("compare__" + "_".join(names) + f"__seed{args.seed}")
    sac_seeds = None
    if args.sac_seeds:
        try:
            sac_seeds = [int(t) for t in args.sac_seeds.split(",") if t.strip()]
        except ValueError:
            raise CLIError(f"--sac-seeds: expected comma-separated integers, got {args.sac_seeds!r}") from None
    results = compare(names, cfg, episodes=args.episodes, seed=args.seed, out=out, show_progress=not args.quiet,
                      sac_seeds=sac_seeds)
    table = Table(title=f"{args.episodes} episodes, seeds {args.seed}..{args.seed + args.episodes - 1} "
                        "(mean ± std; the paper's values in their own rows)")
    for h in HEADERS:
        table.add_column(h, justify="right")
    for row in table_rows(results):
        table.add_row(*row, style="dim" if row[0].endswith("(paper)") else None)
    con = Console()
    if not con.is_terminal:
        con = Console(width=180)  # a pipe or a log: do not squeeze the table into 80 columns
    con.print(table)
    for line in solve_time_lines(results):
        con.print(line)
    if "sac" in results and "over_seeds" in results["sac"].info:
        over = results["sac"].info["over_seeds"]
        con.print("sac over training seeds " + ",".join(map(str, results["sac"].info["train_seeds"]))
                  + " (mean of per-seed means, 95 % bootstrap interval): "
                  + "; ".join(f"{m} {over[m]['mean']:.4g} [{over[m]['low']:.4g}, {over[m]['high']:.4g}]"
                              for m in ("pos_error", "force_error", "contact_ratio", "ret")))
    for n, r in results.items():
        for key, val in r.info.items():
            if key.startswith("count_"):
                con.print(f"{n}: {key[6:]} = {val}")
    con.print(f"results in {out}/ (episodes.csv, summary.json, table1.md, fig8.png)")
    return 0


def _cmd_rollout(args: argparse.Namespace) -> int:
    from pathlib import Path

    from fpctl.compare import run_episode
    from fpctl.controllers import make
    from fpctl.env import ForcePositionEnv
    from fpctl.metrics import episode_metrics
    from fpctl.plots import fig6, fig7, gif

    cfg = _config(args)
    (name,) = _names(args.controller)
    env = ForcePositionEnv(cfg)
    ctrl = make(name, cfg)
    ro = run_episode(env, ctrl, args.seed)
    m = episode_metrics(ro, cfg, target_y=ro.extra["target_y"])
    out = Path(args.out) if args.out else Path("results") / f"rollout__{name}__seed{args.seed}"
    title = f"{name}, seed {args.seed}: pos err {m.pos_error:.4f} m, force err {m.force_error:.3f} N, " \
            f"contact {m.contact_ratio:.3f}"
    fig6(env.arm, ro, cfg, out / "fig6.png", title)
    fig7(ro, cfg, out / "fig7.png", title)
    files = ["fig6.png", "fig7.png"]
    if args.gif:
        gif(env.arm, ro, cfg, out / "rollout.gif")
        files.append("rollout.gif")
    print(title)
    print(f"written to {out}/: {', '.join(files)}")
    return 0


def _cmd_tune(args: argparse.Namespace) -> int:
    from pathlib import Path

    from fpctl.tune import tune

    cfg = _config(args)
    settings, prov = tune(args.name, cfg, n_train=args.train_episodes, maxiter=args.maxiter,
                          out=Path(args.out) if args.out else None)
    print(settings)
    print(json.dumps(prov.get("training_metrics", {}), indent=2))
    return 0


def _sac_settings(args: argparse.Namespace) -> Any:
    """SAC settings from ``--sac-settings`` and ``--sac-set`` (validated)."""
    from dataclasses import asdict

    from fpctl.config import _split_override
    from fpctl.sac import load_sac_settings

    settings = load_sac_settings(args.sac_settings)
    conditioned = getattr(args, "conditioned", None) is True  # `fpctl train --conditioned`
    if args.sac_set or conditioned:
        data = asdict(settings)
        for item in args.sac_set:
            key, value = _split_override(item)
            data[key] = value
        if conditioned:
            data["conditioned"] = True
        settings = load_sac_settings(data)
    return settings


def _cmd_train(args: argparse.Namespace) -> int:
    from pathlib import Path

    from fpctl.train import train

    cfg = _config(args)
    settings = _sac_settings(args)
    if args.steps is not None and args.steps < 1:
        raise CLIError(f"--steps must be >= 1, got {args.steps}")
    out = Path(args.out) if args.out else Path("runs") / f"sac_seed{args.seed}"
    try:
        meta = train(out, seed=args.seed, steps=args.steps, config=cfg, settings=settings, resume=args.resume,
                     progress=not args.quiet, tensorboard=args.tensorboard)
    except (FileNotFoundError, ValueError) as exc:
        raise CLIError(str(exc)) from None
    print(f"trained {meta['steps']} steps ({meta['steps_per_second']:.1f} steps/s); "
          f"{meta['metrics_protocol']}: {json.dumps(meta['metrics'])}")
    print(f"policy: {out / 'policy.safetensors'} + policy.json; logs: {out}/episodes.csv, evals.csv")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from pathlib import Path

    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from fpctl import sweep

    cfg = _config(args)
    try:
        sweep.check_config(cfg)
        weights = sweep.parse_weights(args.weights)
        seeds = sweep.parse_seeds(args.seeds)
        if args.conditioned and args.controller:
            raise CLIError("--conditioned and --controller: give one of them (or neither, to train one SAC "
                           "per weight)")
        if args.workers is not None and args.workers < 1:
            raise CLIError(f"--workers: must be >= 1, got {args.workers}")
        out = Path(args.out) if args.out else Path("runs") / "pareto"
        if args.conditioned:
            jobs = sweep.make_jobs("conditioned", weights, out, policy=args.conditioned, config=cfg,
                                   episodes=args.episodes)
        elif args.controller:
            if args.controller != "mpc":
                raise CLIError(f"--controller: only mpc has a weighted front so far, got {args.controller!r}")
            jobs = sweep.make_jobs("mpc", weights, out, config=cfg, episodes=args.episodes)
        else:
            from dataclasses import asdict

            settings = _sac_settings(args)
            steps = args.steps if args.steps is not None else settings.steps
            jobs = sweep.make_jobs("sac", weights, out, seeds=seeds, steps=steps, config=cfg,
                                   settings=asdict(settings), episodes=args.episodes)
    except sweep.SweepError as exc:
        raise CLIError(str(exc)) from None
    console = Console(stderr=True)
    with Progress(TextColumn(f"pareto {jobs[0].family}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=console, disable=args.quiet) as bar:
        task = bar.add_task("jobs", total=len(jobs))

        def done(job: Any, r: dict[str, Any]) -> None:
            m = r["metrics"]
            bar.console.print(f"w_p={job.w_p:g} seed={job.seed}: pos {m['pos_error']:.4f} m, "
                              f"force {m['force_error']:.3f} N, contact {m['contact_ratio']:.4f}, "
                              f"return {m['ret']:.1f}")
            bar.advance(task)

        try:
            sweep.run_jobs(jobs, args.executor, workers=args.workers, address=args.address, on_done=done)
        except sweep.SweepError as exc:
            raise CLIError(str(exc)) from None
    sweep.write_report(out)
    print((out / "pareto.md").read_text())
    print(f"wrote {out / 'pareto.md'}, {out / 'pareto.json'}, {out / 'fig9.png'}")
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from fpctl.train import export_checkpoint

    try:
        meta = export_checkpoint(args.run, args.out, args.episodes)
    except FileNotFoundError as exc:
        raise CLIError(str(exc)) from None
    print(f"exported step {meta['steps']} of seed {meta['seed']} to {args.out}.safetensors/.json; "
          f"{meta['metrics_protocol']}: {json.dumps(meta['metrics'])}")
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    from pathlib import Path

    from fpctl.plots import training_figures

    runs = [Path(r) for r in args.runs]
    for r in runs:
        for f in ("episodes.csv", "evals.csv"):
            if not (r / f).is_file():
                raise CLIError(f"{r}: no {f} (is it a run folder of fpctl train, or rl/logs/seedN?)")
    out = Path(args.out) if args.out else Path("results") / "training"
    for p in training_figures(runs, out):
        print(p)
    return 0


# -- entry point -------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (also used to generate the CLI reference)."""
    from fpctl import __version__

    parser = argparse.ArgumentParser(prog="fpctl", description="Force–position control of a 2-DOF arm: "
                                     "the model, the environment and controllers compared on it.")
    parser.add_argument("--version", action="version", version=f"fpctl {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("model", help="print M, C, G, J, the EE pose and the forward dynamics at a state",
                       description="Print the arm's dynamics at a state (default: the paper's start pose "
                                   "EE (0.42, 0.64) m, elbow up, at rest).")
    p.add_argument("--q", help="joint angles q1,q2 (rad)")
    p.add_argument("--v", help="joint velocities (rad/s); default 0")
    p.add_argument("--tau", help="applied torque (N m); default 0")
    p.add_argument("--f-ext", help="force on the EE Fx,Fy (N); default: the wall's force at the state")
    p.add_argument("--json", action="store_true", help="print JSON instead of tables")
    _add_config_args(p)
    p.set_defaults(func=_cmd_model)

    p = sub.add_parser("episode", help="run one episode of the environment and print its metrics")
    p.add_argument("--seed", type=int, default=1000, help="reset seed (default 1000, the first evaluation start)")
    p.add_argument("--policy", choices=("random", "zero"), default="random", help="actions (default random)")
    _add_config_args(p)
    p.set_defaults(func=_cmd_episode)

    from fpctl.controllers import names

    known = ", ".join(names())
    p = sub.add_parser("controllers", help="list the registered controllers")
    p.set_defaults(func=_cmd_controllers)

    p = sub.add_parser("compare", help="run the evaluation protocol (SPEC §7) for several controllers",
                       description="Every controller on the same starts; prints Table 1 and writes per-episode "
                                   "CSV, summary JSON, table1.md and Fig. 8 to --out.")
    p.add_argument("--controllers", default=",".join(names()),
                   help=f"comma-separated, from: {known} (default: all of them)")
    p.add_argument("--episodes", type=int, default=30, help="episodes (default 30)")
    p.add_argument("--seed", type=int, default=1000, help="seed of episode 0; episode i uses seed+i (default 1000)")
    p.add_argument("--out", help="output folder (default results/compare__NAMES__seedS)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--sac-seeds", help="evaluate the shipped SAC policy of each of these training seeds "
                                       "(e.g. 42,43,44) and aggregate over seeds; default: seed 42 only")
    _add_config_args(p)
    p.set_defaults(func=_cmd_compare)

    p = sub.add_parser("rollout", help="run one episode of a controller and draw Figs. 6 and 7")
    p.add_argument("--controller", required=True, help=f"one of: {known}")
    p.add_argument("--seed", type=int, default=1000, help="reset seed (default 1000)")
    p.add_argument("--out", help="output folder (default results/rollout__NAME__seedS)")
    p.add_argument("--gif", action="store_true", help="also write an animation of the arm")
    _add_config_args(p)
    p.set_defaults(func=_cmd_rollout)

    p = sub.add_parser("tune", help="derive a classical controller's gains and write baselines/NAME.toml")
    p.add_argument("name", help="pid, impedance, hybrid or mpc")
    p.add_argument("--train-episodes", type=int, default=8, help="training starts (seeds 0..n-1) per evaluation")
    p.add_argument("--maxiter", type=int, default=6, help="generations of the differential evolution")
    p.add_argument("--out", help="where to write the TOML (default baselines/NAME.toml)")
    _add_config_args(p)
    p.set_defaults(func=_cmd_tune)

    p = sub.add_parser("train", help="train the paper's SAC (checkpoints, resume, logs, exported policy)")
    p.add_argument("--seed", type=int, default=42, help="training seed (default 42)")
    p.add_argument("--steps", type=int, help="environment steps (default rl/sac.toml's, the paper's 300000)")
    p.add_argument("--out", help="run folder (default runs/sac_seedS)")
    p.add_argument("--resume", action="store_true", help="continue from the run folder's checkpoint")
    p.add_argument("--sac-settings", metavar="FILE", help="SAC hyperparameters (TOML; default rl/sac.toml)")
    p.add_argument("--sac-set", action="append", default=[], metavar="FIELD=VALUE",
                   help="override one SAC hyperparameter, e.g. --sac-set batch_size=128")
    p.add_argument("--tensorboard", action="store_true", help="also log to TensorBoard (needs tensorboard)")
    p.add_argument("--conditioned", action="store_true",
                   help="weight-conditioned: w_p appended to the observation, drawn per episode from "
                        "[w_p_low, w_p_high] (same as --sac-set conditioned=true); add --sac-set relabel=1 to "
                        "replay every transition under new weights")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_config_args(p)
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser("sweep", help="`fpctl sweep pareto`: the position-force front (Fig. 9)",
                       description="Evaluate a family at several position weights w_p (w_F = 1 - w_p): by default "
                                   "train one SAC per weight and seed; --conditioned POLICY evaluates one "
                                   "weight-conditioned policy at every weight; --controller mpc rescales the "
                                   "MPC's cost weights. Finished points are kept and skipped when run again. "
                                   "Writes pareto.md, pareto.json and fig9.png (every family found in --out).")
    p.add_argument("what", choices=("pareto",), help="pareto: the position-force front")
    p.add_argument("--weights", default="0.1:0.9:0.1", help="start:stop:step or w1,w2,... in [0, 1] "
                                                           "(default 0.1:0.9:0.1)")
    p.add_argument("--seeds", default="42", help="training seeds, comma-separated (default 42)")
    p.add_argument("--steps", type=int, help="training steps per point (default rl/sac.toml's, 300000)")
    p.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="local: parallel processes on this machine; ray: a Ray cluster (pip install 'fpctl[ray]')")
    p.add_argument("--workers", type=int, help="local: parallel processes (default: CPU cores); ray without "
                                               "--address: CPUs of the local instance")
    p.add_argument("--address", help="ray: cluster address (default: start a local Ray instance)")
    p.add_argument("--conditioned", metavar="POLICY", help="evaluate this weight-conditioned policy (no training)")
    p.add_argument("--controller", help="evaluate a classical controller's front instead (mpc)")
    p.add_argument("--episodes", type=int, default=30, help="evaluation episodes per point (default 30)")
    p.add_argument("--out", help="sweep folder (default runs/pareto)")
    p.add_argument("--sac-settings", metavar="FILE", help="SAC hyperparameters (TOML; default rl/sac.toml)")
    p.add_argument("--sac-set", action="append", default=[], metavar="FIELD=VALUE",
                   help="override one SAC hyperparameter")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_config_args(p)
    p.set_defaults(func=_cmd_sweep)

    p = sub.add_parser("export", help="export the policy of a training run's latest checkpoint")
    p.add_argument("run", help="run folder of fpctl train")
    p.add_argument("--out", required=True, help="policy path without suffix, e.g. rl/policies/sac_seed42")
    p.add_argument("--episodes", type=int, help="greedy evaluation episodes recorded in the JSON")
    p.set_defaults(func=_cmd_export)

    p = sub.add_parser("plot", help="figures from logs: `fpctl plot training RUN [RUN ...]` draws Figs. 1-5")
    p.add_argument("what", choices=("training",), help="training: Figs. 1-5 from training logs")
    p.add_argument("runs", nargs="+", help="run folders (episodes.csv and evals.csv)")
    p.add_argument("--out", help="output folder (default results/training)")
    p.set_defaults(func=_cmd_plot)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (CLIError, ConfigError, ModelError, ControllerError) as exc:
        print(f"fpctl {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
