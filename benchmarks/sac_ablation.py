"""Controlled remedies for the paper's SAC: variants × seeds, each trained by ``fpctl train`` and evaluated by
the task's protocol, with the fraction of seeds stuck at a height offset and Table 1's metrics over seeds.

Each variant is a set of ``--sac-set`` / ``--set`` overrides of the shipped training (``rl/sac.toml`` and
the task), named in ``rl/ablation/variants.toml``. Every variant trains the same seeds from the same starts.
Runs are ordinary run folders (``OUT/<variant>/seed<N>``, checkpointed and resumed: run the command again
after an interruption); a finished run is evaluated once (30 greedy episodes, seeds 1000..1029), its
``eval.json`` kept beside it (and, for a variant whose policy is an averaged actor, ``sac.actor_average``,
the actor as trained in ``eval_actor.json``, reported as its own row). ``report`` writes ``summary.json``
and ``table.md``.

Usage::

    python benchmarks/sac_ablation.py run --variants baseline,near_wall_low --seeds 42,43,44,45,46 \\
        --steps 100000 --parallel 2 --out runs/ablation
    python benchmarks/sac_ablation.py report --out runs/ablation --write rl/ablation
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import tomllib

ROOT = Path(__file__).resolve().parents[1]
VARIANTS = ROOT / "rl" / "ablation" / "variants.toml"
#: A seed is stuck when its mean steady-state height error (last 2 s, over the evaluation's episodes) exceeds it.
STUCK = 0.03
METRICS = ("pos_error", "force_error", "contact_ratio", "ret", "ss_y_error")


def variants() -> dict[str, dict[str, Any]]:
    return tomllib.loads(VARIANTS.read_text())["variant"]


def _fpctl() -> list[str]:
    exe = Path(sys.executable).with_name("fpctl")
    return [str(exe)] if exe.is_file() else [sys.executable, "-m", "fpctl.cli"]


def _command(variant: dict[str, Any], seed: int, steps: int, folder: Path) -> list[str]:
    cmd = [*_fpctl(), "train", "--seed", str(seed), "--steps", str(steps), "--out", str(folder), "--quiet"]
    for k, v in variant.get("sac", {}).items():
        cmd += ["--sac-set", f"{k}={json.dumps(v)}"]
    for k, v in variant.get("task", {}).items():
        cmd += ["--set", f"{k}={json.dumps(v)}"]
    if (folder / "checkpoint" / "state.json").is_file():
        cmd.append("--resume")
    elif folder.exists():
        cmd.append("--overwrite")  # logs of a start that never reached its first checkpoint
    return cmd


def _in_use(folder: Path) -> bool:
    """Whether another process holds the run folder's lock (a run of an earlier invocation still going)."""
    import fcntl

    try:
        fd = os.open(folder / ".lock", os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
    return False


def _finished(folder: Path, steps: int) -> bool:
    try:
        return json.loads((folder / "policy.json").read_text())["steps"] == steps
    except (OSError, ValueError, KeyError):
        return False


def run(names: list[str], seeds: list[int], steps: int, out: Path, parallel: int) -> None:
    table = variants()
    # Seed by seed across the variants: stopped at any point, every variant has as many seeds as the others.
    todo = [(n, s) for s in seeds for n in names if not _finished(out / n / f"seed{s}", steps)]
    print(f"{len(todo)} runs to train ({steps} steps each), {parallel} at a time; CPU: {_cpu()}", flush=True)
    live: list[tuple[subprocess.Popen, str, int, float, Any]] = []
    while todo or live:
        busy = [(n, s) for n, s in todo if _in_use(out / n / f"seed{s}")]  # trained by another process now
        while len(todo) > len(busy) and len(live) + len(busy) < parallel:
            n, s = next(t for t in todo if t not in busy)
            todo.remove((n, s))
            folder = out / n / f"seed{s}"
            if _finished(folder, steps):  # finished meanwhile by another invocation
                continue
            folder.parent.mkdir(parents=True, exist_ok=True)
            log = open(out / n / f"seed{s}.log", "a")  # noqa: SIM115 (closed when its process ends, below)
            cmd = _command(table[n], s, steps, folder)
            log.write(" ".join(cmd) + "\n")
            log.flush()
            live.append((subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT), n, s, time.time(), log))
        time.sleep(2)
        for item in list(live):
            proc, n, s, t0, log = item
            if proc.poll() is not None:
                live.remove(item)
                log.close()
                print(f"{n} seed {s}: exit {proc.returncode} after {time.time() - t0:.0f} s", flush=True)
        _evaluate_finished(names, seeds, steps, out)  # as each run ends, its own or another invocation's
    _evaluate_finished(names, seeds, steps, out)


def _evaluate_finished(names: list[str], seeds: list[int], steps: int, out: Path) -> None:
    for n in names:
        for s in seeds:
            folder = out / n / f"seed{s}"
            if not _finished(folder, steps) or _in_use(folder):
                continue
            if not (folder / "eval.json").is_file():
                evaluate(folder)
            elif _averaged(folder) and not (folder / "eval_actor.json").is_file():  # evaluated before there was one
                from fpctl.config import Config

                cfg = Config.from_dict(json.loads((folder / "settings.json").read_text())["config"])
                _evaluate_trained_actor(folder, cfg, 30, 1000)


def _averaged(folder: Path) -> bool:
    """Whether the run's policy is an averaged actor (``sac.actor_average`` > 0)."""
    return json.loads((folder / "settings.json").read_text())["sac"].get("actor_average", 0.0) > 0.0


def evaluate(folder: Path, episodes: int = 30, seed: int = 1000) -> dict[str, Any]:
    """The task's protocol on the run's policy (greedy, the nominal task); written to ``eval.json``."""
    from dataclasses import asdict

    from fpctl._io import write_atomic
    from fpctl.compare import evaluate as protocol
    from fpctl.config import Config

    settings = json.loads((folder / "settings.json").read_text())
    cfg = Config.from_dict(settings["config"])
    r = protocol("sac", cfg, episodes, seed, settings={"policy": str(folder / "policy")})
    data = {"episodes": [asdict(e) for e in r.episodes], "seeds": r.seeds, "steps": settings["steps"],
            "seed": settings["seed"], "speed": _speed(folder)}
    write_atomic(folder / "eval.json", json.dumps(data, indent=1, default=float))
    print(f"evaluated {folder}: ss |y err| {np.mean([e.ss_y_error for e in r.episodes]):.4f} m", flush=True)
    if _averaged(folder):  # its policy is the averaged actor: the actor as trained too
        _evaluate_trained_actor(folder, cfg, episodes, seed)
    return data


def _evaluate_trained_actor(folder: Path, cfg: Any, episodes: int, seed: int) -> None:
    """A run with an averaged actor (``sac.actor_average``): its final checkpoint's actor as trained, exported
    to ``actor_policy.*`` and evaluated by the same protocol into ``eval_actor.json``."""
    from dataclasses import asdict

    from fpctl._io import write_atomic
    from fpctl.compare import evaluate as protocol
    from fpctl.env import ForcePositionEnv
    from fpctl.learn import checkpoint
    from fpctl.learn.policy import export_policy
    from fpctl.model import arm_name

    model, state = checkpoint.load(folder / "checkpoint", lambda s: ForcePositionEnv(cfg, curriculum=True))
    meta = {"seed": state["seed"], "steps": state["step"], "actor": "as trained (not averaged)"}
    export_policy(model, folder / "actor_policy", meta, arm=arm_name(cfg), actor=model.actor)
    r = protocol("sac", cfg, episodes, seed, settings={"policy": str(folder / "actor_policy")})
    data = {"episodes": [asdict(e) for e in r.episodes], "seeds": r.seeds, "steps": state["step"],
            "seed": state["seed"], "speed": _speed(folder)}
    write_atomic(folder / "eval_actor.json", json.dumps(data, indent=1, default=float))
    print(f"evaluated {folder}, actor as trained: ss |y err| {np.mean([e.ss_y_error for e in r.episodes]):.4f} m",
          flush=True)


def _speed(folder: Path) -> float | None:
    """The run's training steps/s: its log's first ``fpctl train`` summary with steps trained (a resumed
    run's later segments are shorter), else its policy's record."""
    import re

    try:
        found = re.findall(r"trained \d+ steps \(([\d.]+) steps/s\)", folder.with_suffix(".log").read_text())
        speeds = [float(v) for v in found if float(v) > 0]
        if speeds:
            return speeds[0]
        return json.loads((folder / "policy.json").read_text()).get("steps_per_second")
    except (OSError, ValueError):
        return None


def _cpu() -> str:
    from fpctl.cpu import cpu_model

    return f"{cpu_model()}, {os.cpu_count()} cores"


def _kept(write: Path | None) -> dict[str, dict[str, Any]]:
    """The seeds an earlier report wrote to ``write/summary.json``, by variant, each with the CPU it trained on.

    A run folder lives on the machine that trained it; the summary keeps every seed's figures, so a report
    on another machine adds its runs to them (a seed evaluated here replaces the kept one).
    """
    path = None if write is None else write / "summary.json"
    if path is None or not path.is_file():
        return {}
    old = json.loads(path.read_text())
    return {n: {s: {"cpu": old.get("cpu", "")} | v for s, v in r["seeds"].items()}
            for n, r in old.get("variants", {}).items()}


def report(out: Path, write: Path | None) -> dict[str, Any]:
    from fpctl.metrics import mean_interval

    table = variants()
    kept = _kept(write)
    summary: dict[str, Any] = {"stuck_threshold_m": STUCK, "variants": {}}
    rows = [(n, n, "eval.json") for n in table]
    rows += [(f"{n} (actor as trained)", n, "eval_actor.json") for n in table
             if table[n].get("sac", {}).get("actor_average", 0.0) > 0.0]
    for name, n, evaluation in rows:
        per_seed = {int(s): v for s, v in kept.get(name, {}).items()}  # runs evaluated on other machines
        for e in sorted((out / n).glob(f"seed*/{evaluation}")):
            d = json.loads(e.read_text())
            per_seed[d["seed"]] = {m: float(np.nanmean([ep[m] for ep in d["episodes"]])) for m in METRICS} | {
                "steps": d["steps"], "steps_per_second": _speed(e.parent), "cpu": _cpu()}
        if not per_seed:
            continue
        per_seed = dict(sorted(per_seed.items()))
        row: dict[str, Any] = {"description": table[n].get("description", "") + (
            "; the actor as trained, not averaged" if name != n else ""), "overrides": {
            k: table[n].get(k, {}) for k in ("sac", "task")}, "seeds": per_seed,
            "stuck": sum(v["ss_y_error"] > STUCK for v in per_seed.values()), "n_seeds": len(per_seed)}
        for m in METRICS:
            mean, lo, hi = mean_interval([v[m] for v in per_seed.values()])
            row[m] = {"mean": mean, "low": lo, "high": hi}
        summary["variants"][name] = row
    header = ("| variant | seeds stuck (ss \\|y err\\| > 30 mm) | position error (m) | force error (N) | contact | "
              "return |")
    lines = [header, "|---|---|---|---|---|---|"]
    for n, r in summary["variants"].items():
        cells = [f"{r[m]['mean']:.4g} [{r[m]['low']:.4g}, {r[m]['high']:.4g}]"
                 for m in ("pos_error", "force_error", "contact_ratio", "ret")]
        lines.append(f"| {n} | {r['stuck']} of {r['n_seeds']} | " + " | ".join(cells) + " |")
    text = "\n".join(lines) + "\n"
    print(text)
    if write is not None:
        write.mkdir(parents=True, exist_ok=True)
        (write / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        (write / "table.md").write_text(text)
        for n in summary["variants"]:  # the learning curves beside the summary
            for log in sorted((out / n).glob("seed*/evals.csv")):
                if not (log.parent / "eval.json").is_file():
                    continue  # not finished: not in the summary either
                dest = write / n / log.parent.name
                dest.mkdir(parents=True, exist_ok=True)
                shutil.copy(log, dest / "evals.csv")
    return summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="what", required=True)
    r = sub.add_parser("run", help="train (or resume) and evaluate the variants' seeds")
    r.add_argument("--variants", required=True, help=f"comma-separated names from {VARIANTS.relative_to(ROOT)}")
    r.add_argument("--seeds", default="42,43,44,45,46")
    r.add_argument("--steps", type=int, default=100_000)
    r.add_argument("--parallel", type=int, default=2, help="training processes at a time (one torch thread each)")
    r.add_argument("--out", default="runs/ablation")
    p = sub.add_parser("report", help="the summary over seeds of every evaluated variant")
    p.add_argument("--out", default="runs/ablation")
    p.add_argument("--write", help="also write summary.json, table.md and the learning curves here")
    args = ap.parse_args()
    if args.what == "run":
        names = [n.strip() for n in args.variants.split(",") if n.strip()]
        unknown = set(names) - set(variants())
        if unknown:
            ap.error(f"--variants: unknown {sorted(unknown)}; known: {', '.join(variants())}")
        run(names, [int(s) for s in args.seeds.split(",")], args.steps, Path(args.out), args.parallel)
    else:
        report(Path(args.out), Path(args.write) if args.write else None)


if __name__ == "__main__":
    main()
