"""SAC training throughput: fpctl's PaperSAC against plain stable-baselines3, in one run.

Both train on ``fpctl/ForcePosition-v0`` (curriculum on) with one gradient step per
environment step, batch 256 and the same layer sizes (256, 256, 128); plain SB3's
``SAC("MlpPolicy")`` has no LayerNorm and one learning rate, PaperSAC has the
paper's networks and two. After ``--warmup`` steps (random actions, then first
updates), ``--steps`` further steps are timed, ``--repeats`` times each,
alternating the two.

Usage::

    python benchmarks/sac_train.py [--steps 1000] [--repeats 3] [--threads 1]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch as th
from rich.console import Console
from rich.table import Table
from stable_baselines3 import SAC

from fpctl.env import ForcePositionEnv
from fpctl.learn.sac import PaperSAC
from fpctl.learn.settings import SACSettings


def build(kind: str, warmup: int, bf16: bool = False):  # noqa: ANN201
    env = ForcePositionEnv(curriculum=True)
    if kind == "sb3":
        model = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [256, 256, 128]}, learning_starts=warmup // 2,
                    batch_size=256, buffer_size=300_000, seed=0, device="cpu")
    else:
        model = PaperSAC(env, SACSettings(learning_starts=warmup // 2, bf16=bf16), seed=0)
    model.learn(warmup)
    return model


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--warmup", type=int, default=600)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    th.set_num_threads(args.threads)
    kinds = {"stable-baselines3 SAC(MlpPolicy)": ("sb3", False), "fpctl PaperSAC": ("ours", False),
             "fpctl PaperSAC, bf16": ("ours", True)}
    models = {name: build(k, args.warmup, bf) for name, (k, bf) in kinds.items()}
    rates: dict[str, list[float]] = {name: [] for name in kinds}
    for _ in range(args.repeats):
        for name, model in models.items():
            t0 = time.perf_counter()
            model.learn(args.steps, reset_num_timesteps=False)
            rates[name].append(args.steps / (time.perf_counter() - t0))
    base = statistics.median(rates["stable-baselines3 SAC(MlpPolicy)"])
    table = Table(title=f"SAC training, {args.threads} torch thread(s), {args.steps} steps x {args.repeats}")
    for col in ("agent", "median steps/s", "best steps/s", "ratio (median)"):
        table.add_column(col, justify="right")
    for name, r in rates.items():
        table.add_row(name, f"{statistics.median(r):.1f}", f"{max(r):.1f}", f"{statistics.median(r) / base:.2f}x")
    Console(width=120).print(table)


if __name__ == "__main__":
    main()
