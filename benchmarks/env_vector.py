"""Environment steps per second of one environment and of ``gymnasium.make_vec``, sync and async.

One ``gymnasium.make(ENV_ID)`` stepped in this process, then
``gymnasium.make_vec(ENV_ID, num_envs=N, vectorization_mode=...)`` for each ``N``:
``"sync"`` steps the ``N`` copies one after the other in this process,
``"async"`` runs each copy in a worker process of its own. Every measurement
makes the same number of environment steps (``--steps``; a vector step counts
``N``), with random actions pre-sampled from the seeded action space (so
sampling is not timed); episodes end and reset as they do in training (the
vector environments reset a finished copy at its next step; the resets are
timed). Each measurement is repeated and the best and median rates are
reported, beside the CPU and the load average: on a machine that is busy with
other work, async workers compete with it for the cores.

Usage::

    python benchmarks/env_vector.py [--steps 20000] [--repeats 3] [--num-envs 1,2,4] [--seed 0]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import gymnasium as gym
import numpy as np
from env_step import measure  # this folder's: run as python benchmarks/env_vector.py

import fpctl  # registers fpctl/ForcePosition-v0

MODES = ("sync", "async")


def measure_one(steps: int, repeats: int, seed: int, warmup: int = 500) -> list[float]:
    """Environment steps per second of one ``gymnasium.make(ENV_ID)``, one rate per repeat of ``steps`` steps
    (``benchmarks/env_step.py``'s measurement)."""
    return measure(fpctl.ENV_ID, {}, steps, repeats, seed, warmup)[0]


def measure_vector(mode: str, num_envs: int, steps: int, repeats: int, seed: int, warmup: int = 100) -> list[float]:
    """Environment steps per second of ``make_vec(ENV_ID, num_envs, mode)``: ``steps // num_envs`` vector steps
    per repeat, each worth ``num_envs`` environment steps."""
    envs = gym.make_vec(fpctl.ENV_ID, num_envs=num_envs, vectorization_mode=mode)
    try:
        envs.action_space.seed(seed)
        n = max(1, steps // num_envs)
        actions = np.array([envs.action_space.sample() for _ in range(n)])
        envs.reset(seed=seed)
        rates = []
        for k in range(repeats + 1):  # the first pass warms up (the workers' first steps) and is not counted
            batch = actions[:warmup] if k == 0 else actions
            step = envs.step
            t0 = time.perf_counter()
            for a in batch:
                step(a)  # a finished copy resets at its next step (gymnasium's default autoreset)
            if k:
                rates.append(len(batch) * num_envs / (time.perf_counter() - t0))
        return rates
    finally:
        envs.close()


def _counts(text: str) -> list[int]:
    try:
        counts = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected whole numbers separated by commas, got {text!r}") from None
    if not counts or min(counts) < 1:
        raise argparse.ArgumentTypeError(f"expected positive numbers, got {text!r}")
    return counts


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=20_000, help="environment steps per repeat (default 20000)")
    parser.add_argument("--repeats", type=int, default=3, help="repeats of each measurement (default 3)")
    parser.add_argument("--num-envs", type=_counts, default=[1, 2, 4], metavar="N1,N2,...",
                        help="copies per vector environment (default 1,2,4)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the actions and of the first reset")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.repeats < 1:
        parser.error("--steps and --repeats must be positive")

    from rich.console import Console
    from rich.table import Table

    from fpctl.cpu import describe

    console = Console()
    console.print(
        f"[bold]env steps/s[/bold]: {args.repeats} x {args.steps} environment steps, random actions, "
        f"Python {platform.python_version()}, gymnasium {gym.__version__}, fpctl {fpctl.__version__}"
    )
    console.print(describe(), markup=False)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    console.print(f"{os.cpu_count()} logical CPUs; load average before measuring (1 min): {load:.2f}", markup=False)
    rows: list[tuple[str, int, list[float]]] = []
    with console.status("measuring one environment ..."):
        rows.append(("one env (gym.make)", 1, measure_one(args.steps, args.repeats, args.seed)))
    for mode in MODES:
        for n in args.num_envs:
            with console.status(f"measuring make_vec {mode}, num_envs={n} ..."):
                rows.append((f"make_vec {mode}", n, measure_vector(mode, n, args.steps, args.repeats, args.seed)))
    ref = statistics.median(rows[0][2])
    table = Table(title=f"{fpctl.ENV_ID}: env steps/s, all copies together")
    for name, justify in (("vectorisation", "left"), ("num_envs", "right"), ("best", "right"),
                          ("median", "right"), ("median / one env", "right")):
        table.add_column(name, justify=justify)  # type: ignore[arg-type]
    for label, n, rates in rows:
        med = statistics.median(rates)
        table.add_row(label, str(n), f"{max(rates):,.0f}", f"{med:,.0f}", f"{med / ref:.2f}x")
    console.print(table)
    after = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    console.print(f"load average after measuring (1 min): {after:.2f}", markup=False)


if __name__ == "__main__":
    main()
