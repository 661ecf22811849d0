"""SAC training throughput: fpctl's PaperSAC against plain stable-baselines3, in one run.

All train on ``fpctl/ForcePosition-v0`` (curriculum on) with one gradient step per
environment step, batch 256 and the same layer sizes (256, 256, 128); plain SB3's
``SAC("MlpPolicy")`` has no LayerNorm and one learning rate, PaperSAC has the
paper's networks and two. PaperSAC runs with its eager gradient step and with the
compiled one (``fast_update``, the default; :mod:`fpctl.learn.fast`), each in
float32 and with bfloat16 matrix products. After ``--warmup`` steps (random
actions, then first updates, which compile the compiled step), ``--steps`` further
steps are timed, ``--repeats`` times each, alternating the agents. The last row is
``fpctl train --seeds``: ``--seeds`` seeds stacked in one process
(:class:`fpctl.train.SeedStack`), its rate the environment steps of all seeds.

Usage::

    python benchmarks/sac_train.py [--steps 1000] [--repeats 3] [--threads 1] [--seeds 3]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import torch as th
from rich.console import Console
from rich.table import Table
from stable_baselines3 import SAC

from fpctl.env import ForcePositionEnv
from fpctl.learn.sac import PaperSAC
from fpctl.learn.settings import SACSettings
from fpctl.train import SeedStack


class _Learner:
    """``advance(n)``: train ``n`` more environment steps (per seed); ``seeds``: how many seeds it trains."""

    def __init__(self, model=None, stack=None):  # noqa: ANN001
        self.model, self.stack, self.seeds = model, stack, 1 if stack is None else len(stack.seeds)

    def advance(self, n: int) -> None:
        if self.stack is None:
            self.model.learn(n, reset_num_timesteps=False)
        else:
            self.stack.run(self.stack.step + n)


def build(kind: str, warmup: int, bf16: bool = False, fast: bool = True, seeds: int = 1,
          tmp: Path | None = None) -> _Learner:
    env = ForcePositionEnv(curriculum=True)
    if kind == "sb3":
        model = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [256, 256, 128]}, learning_starts=warmup // 2,
                    batch_size=256, buffer_size=300_000, seed=0, device="cpu")
    elif kind == "stack":  # fpctl train --seeds: no evaluations or checkpoints inside the timed steps
        s = SACSettings(learning_starts=warmup // 2, bf16=bf16, eval_every=10**8, checkpoint_every=10**8)
        stack = SeedStack(tmp / f"stack{seeds}", list(range(seeds)), 10**8, settings=s).__enter__()
        stack.run(warmup)
        return _Learner(stack=stack)
    else:
        model = PaperSAC(env, SACSettings(learning_starts=warmup // 2, bf16=bf16, fast_update=fast), seed=0)
    model.learn(warmup)
    return _Learner(model)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--warmup", type=int, default=600)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seeds", type=int, default=3, help="seeds of the stacked run (fpctl train --seeds)")
    args = ap.parse_args()
    th.set_num_threads(args.threads)
    kinds = {"stable-baselines3 SAC(MlpPolicy)": ("sb3", False, False, 1),
             "fpctl PaperSAC, eager step (fast_update=false)": ("ours", False, False, 1),
             "fpctl PaperSAC, eager step, bf16": ("ours", True, False, 1),
             "fpctl PaperSAC, compiled step (fast_update)": ("ours", False, True, 1),
             "fpctl PaperSAC, compiled step, bf16 (fpctl train's default)": ("ours", True, True, 1),
             f"fpctl train --seeds, {args.seeds} seeds stacked, bf16 (steps/s in all)": ("stack", True, True,
                                                                                    args.seeds)}
    with tempfile.TemporaryDirectory() as tmp:
        learners = {name: build(k, args.warmup, bf, fast, n, Path(tmp)) for name, (k, bf, fast, n) in kinds.items()}
        rates: dict[str, list[float]] = {name: [] for name in kinds}
        for _ in range(args.repeats):
            for name, learner in learners.items():
                t0 = time.perf_counter()
                learner.advance(args.steps)
                rates[name].append(learner.seeds * args.steps / (time.perf_counter() - t0))
        for learner in learners.values():
            if learner.stack is not None:
                learner.stack.__exit__(None, None, None)
    base = statistics.median(rates["stable-baselines3 SAC(MlpPolicy)"])
    table = Table(title=f"SAC training, {args.threads} torch thread(s), {args.steps} steps x {args.repeats}")
    for col in ("agent", "median steps/s", "best steps/s", "ratio (median)"):
        table.add_column(col, justify="right")
    for name, r in rates.items():
        table.add_row(name, f"{statistics.median(r):.1f}", f"{max(r):.1f}", f"{statistics.median(r) / base:.2f}x")
    Console(width=120).print(table)


if __name__ == "__main__":
    main()
