"""SAC training throughput: fpctl's PaperSAC against plain stable-baselines3, float32 and bfloat16, in one run.

All train on ``fpctl/ForcePosition-v0`` (curriculum on) with one gradient step per
environment step, batch 256 and the same layer sizes (256, 256, 128); plain SB3's
``SAC("MlpPolicy")`` has no LayerNorm and one learning rate, PaperSAC has the
paper's networks and two. PaperSAC runs with stable-baselines3's own gradient
step (``fast_update = false``, float32 only) and with
:class:`fpctl.learn.fast.FastUpdate`'s step uncompiled (what ``compile = "auto"``
runs in a short run) and compiled, each in float32 and with bfloat16 products side
by side; and CrossQ (``fpctl train --algo crossq``: ``rl/crossq.toml``'s networks,
sb3-contrib's step, float32). ``fpctl train --seeds`` trains each seed in a process of
its own, so its rate in all is one seed's times the seeds trained at a time.

The CPU comes first (:func:`fpctl.cpu.describe`): these rates hold for it only.
After ``--warmup`` steps (random actions for the first half, then updates) the
agents' ``--steps`` further steps are timed, ``--repeats`` times each, the agents
taking turns, so that a machine whose speed drifts (other work on its cores)
slows all alike; the rate is the median, and the spread of SB3's stretches shows
how steady the machine was. The compile is timed apart, in
fresh processes: the first update of a compiled step less one steady step, with
an empty compile cache (a new folder, as a first run on a machine has) and again
from the cache that compile left (as every later run with the same shapes has).

``--process STEPS`` instead trains plain SB3 alone for ``STEPS`` steps, as a
whole process, with ``rl/sac.toml``'s ``learning_starts`` (so as many gradient
steps as ``fpctl train --steps STEPS``), and prints its time: the baseline of
whole-process comparisons, e.g.::

    python benchmarks/sac_train.py --process 3000
    fpctl train --steps 3000 --out /tmp/run --quiet --overwrite   # --overwrite: run it again into /tmp/run

Usage::

    python benchmarks/sac_train.py [--steps 200] [--repeats 10] [--threads 1] [--formats float32]
    python benchmarks/sac_train.py --process STEPS [--threads 1]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace

import torch as th
from rich.console import Console
from rich.table import Table
from stable_baselines3 import SAC

from fpctl.cpu import describe
from fpctl.env import ForcePositionEnv
from fpctl.learn.fast import private_compile_cache
from fpctl.learn.sac import PaperSAC
from fpctl.learn.settings import COMPILE_PAYBACK, SACSettings, load_sac_settings

SB3 = "stable-baselines3 SAC(MlpPolicy)"
FORMATS = ("float32", "bfloat16")


def sb3_model(learning_starts: int) -> SAC:
    """Plain stable-baselines3 SAC with fpctl's layer sizes, batch and buffer."""
    return SAC("MlpPolicy", ForcePositionEnv(curriculum=True), policy_kwargs={"net_arch": [256, 256, 128]},
               learning_starts=learning_starts, batch_size=256, buffer_size=300_000, seed=0, device="cpu")


class _Learner:
    """One agent: ``advance(n)`` trains ``n`` more environment steps."""

    def __init__(self, kind: str, bf16: bool, warmup: int) -> None:
        starts = warmup // 2
        if kind.startswith("crossq"):  # rl/crossq.toml's networks (or sb3-contrib's wide critics), its step
            from fpctl.learn.crossq import PaperCrossQ
            from fpctl.learn.settings import load_agent_settings

            cq = replace(load_agent_settings("crossq"), learning_starts=starts, eval_every=10**8,
                         checkpoint_every=10**8, critic_width=1024 if kind == "crossq1024" else 0)
            self.model = PaperCrossQ(ForcePositionEnv(curriculum=True), cq, seed=0)
        else:
            s = SACSettings(learning_starts=starts, bf16=bf16, fast_update=kind != "sb3_step",
                            compile=kind == "compiled", eval_every=10**8, checkpoint_every=10**8)
            self.model = sb3_model(starts) if kind == "sb3" else PaperSAC(ForcePositionEnv(curriculum=True), s, seed=0)
        self.advance(starts)  # random actions, no update

    def advance(self, n: int) -> float:
        """Train ``n`` more steps; their seconds."""
        t0 = time.perf_counter()
        self.model.learn(n, reset_num_timesteps=False)
        return time.perf_counter() - t0


def first_update(args: argparse.Namespace) -> None:
    """Print the seconds of a fresh agent's first update (``--first-update KIND FORMAT``): its compile."""
    kind, fmt = args.first_update
    print(_Learner(kind, fmt == "bfloat16", args.warmup).advance(1))


def compile_times(kind: str, fmt: str, args: argparse.Namespace) -> tuple[float, float]:
    """The first update's seconds in two fresh processes sharing a new compile cache: empty, then filled."""
    with tempfile.TemporaryDirectory(prefix="fpctl-bench-inductor-") as cache:
        cmd = [sys.executable, __file__, "--first-update", kind, fmt, "--warmup", str(args.warmup), "--threads",
               str(args.threads)]
        env = os.environ | {"TORCHINDUCTOR_CACHE_DIR": cache}
        runs = [subprocess.run(cmd, env=env, check=True, capture_output=True, text=True) for _ in range(2)]
    return float(runs[0].stdout.split()[-1]), float(runs[1].stdout.split()[-1])


def bench(args: argparse.Namespace) -> None:
    formats = args.formats
    rows = {SB3: {"float32": "sb3"},
            "fpctl PaperSAC, stable-baselines3's step (fast_update=false)": {"float32": "sb3_step"},
            "fpctl PaperSAC, FastUpdate uncompiled (compile=false; auto in short runs)": dict.fromkeys(formats, "fast"),
            "fpctl PaperSAC, FastUpdate compiled (compile=true; auto in long runs)": dict.fromkeys(formats, "compiled"),
            "fpctl PaperCrossQ, sb3-contrib's step (train --algo crossq; the paper's widths)": {"float32": "crossq"},
            "fpctl PaperCrossQ, critics 2 x 1024 (critic_width=1024, sb3-contrib's default)": {"float32": "crossq1024"}}
    kinds = {(name, fmt): kind for name, by_format in rows.items() for fmt, kind in by_format.items()}
    compiled = {key: compile_times(kind, key[1], args) for key, kind in kinds.items() if kind == "compiled"}
    learners = {}
    for key, kind in kinds.items():
        learners[key] = _Learner(kind, key[1] == "bfloat16", args.warmup)
        learners[key].advance(args.warmup - args.warmup // 2)
    rates: dict[tuple[str, str], list[float]] = {key: [] for key in learners}
    for _ in range(args.repeats):
        for key, learner in learners.items():
            rates[key].append(args.steps / learner.advance(args.steps))
    rate = {key: statistics.median(r) for key, r in rates.items()}
    step_s = {key: 1.0 / rate[key] for key in learners}  # one environment step
    compile_s = {key: (cold - step_s[key], warm - step_s[key]) for key, (cold, warm) in compiled.items()}
    base = rate[SB3, "float32"]
    default = load_sac_settings()
    fmt = default.number_format()
    con = Console(width=170)
    con.print(describe())
    con.print(f"fpctl train's defaults here: bf16 = {default.bf16!r} -> {fmt}; compile = {default.compile!r} -> "
              f"compiled past {COMPILE_PAYBACK[fmt]:,} gradient steps in {fmt} (fpctl.learn.settings.COMPILE_PAYBACK)")
    sb3 = rates[SB3, "float32"]
    table = Table(title=f"SAC training, {args.threads} torch thread(s), {args.steps} steps x {args.repeats}: median "
                        f"steps/s (ratio to SB3; SB3's stretches ranged {min(sb3):.0f}-{max(sb3):.0f} steps/s); "
                        "compile s of a fresh process: empty cache / cached")
    table.add_column("agent")
    for f in formats:
        table.add_column(f"{f} steps/s", justify="right")
    for f in formats:
        table.add_column(f"compile s, {f}", justify="right")
    for name in rows:
        cells = [f"{rate[name, f]:.1f} ({rate[name, f] / base:.2f}x)" if (name, f) in rate else "-" for f in formats]
        cells += [f"{compile_s[name, f][0]:.1f} / {compile_s[name, f][1]:.1f}" if (name, f) in compile_s else "-"
                  for f in formats]
        table.add_row(name, *cells)
    con.print(table)


def process(args: argparse.Namespace) -> None:
    """Plain SB3 alone for ``args.process`` steps, ``rl/sac.toml``'s learning_starts; its time."""
    t0 = time.perf_counter()
    model = sb3_model(load_sac_settings().learning_starts)
    model.learn(args.process)
    print(describe())
    print(f"{SB3}: {args.process} steps in {time.perf_counter() - t0:.1f} s after imports "
          f"({args.process / (time.perf_counter() - t0):.1f} steps/s)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200, help="steps of each timed stretch of each agent")
    ap.add_argument("--repeats", type=int, default=10, help="timed stretches of each agent, taken in turns")
    ap.add_argument("--warmup", type=int, default=600)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--process", type=int, metavar="STEPS",
                    help="train plain SB3 alone for STEPS steps (a whole-process baseline)")
    ap.add_argument("--formats", default="",
                    help="comma-separated, from float32, bfloat16 (default: float32, and bfloat16 where the CPU "
                         "multiplies it in hardware, AMX: elsewhere its products run tens of times slower)")
    ap.add_argument("--first-update", nargs=2, metavar=("KIND", "FORMAT"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    from fpctl.cpu import native_bf16

    chosen = [f.strip() for f in args.formats.split(",") if f.strip()] or (
        list(FORMATS) if native_bf16() else ["float32"])
    bad = [f for f in chosen if f not in FORMATS]
    if bad:
        ap.error(f"--formats: {bad[0]!r} is not one of {', '.join(FORMATS)}")
    args.formats = tuple(f for f in FORMATS if f in chosen)
    th.set_num_threads(args.threads)
    private_compile_cache()  # before SB3's optimisers import torch._dynamo
    if args.first_update:
        first_update(args)
    elif args.process:
        process(args)
    else:
        bench(args)


if __name__ == "__main__":
    main()
