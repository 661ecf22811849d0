"""Environment steps per second: fpctl's two physics backends against MuJoCo's Reacher-v5.

One process, one environment, random actions pre-sampled from the seeded action
space (so sampling is not timed), through ``gymnasium.make`` with its default
wrappers (time limit, order enforcing, passive checker), resetting whenever an
episode ends (the resets are timed too). Each measurement is repeated and the
best and median rates are reported; the ratio is against Reacher-v5 measured
in the same run, when ``mujoco`` is importable.

Usage::

    python benchmarks/env_step.py [--steps 20000] [--repeats 5] [--seed 0]
"""

from __future__ import annotations

import argparse
import importlib.util
import platform
import statistics
import time
from typing import Any

import gymnasium as gym
import numpy as np

import fpctl  # registers fpctl/ForcePosition-v0

REACHER = "Reacher-v5"


def measure(env_id: str, kwargs: dict[str, Any], steps: int, repeats: int, seed: int,
            warmup: int = 500) -> tuple[list[float], float | None]:
    """Steps per second of ``repeats`` runs of ``steps`` random-action steps each.

    Parameters
    ----------
    env_id : str
        A registered Gymnasium id.
    kwargs : dict
        Keyword arguments for ``gymnasium.make``.
    steps, repeats : int
        Steps per run and number of runs.
    seed : int
        Seeds the action space (the actions) and the first reset.
    warmup : int
        Untimed steps first (library loading, caches).

    Returns
    -------
    rates : list of float
        One rate (steps/s) per run.
    dt : float or None
        Simulated time per environment step (s), where the environment says.
    """
    env = gym.make(env_id, **kwargs)
    env.action_space.seed(seed)
    actions = np.array([env.action_space.sample() for _ in range(steps)])
    env.reset(seed=seed)
    for a in actions[:warmup]:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    rates = []
    for _ in range(repeats):
        env.reset()
        step, reset = env.step, env.reset
        t0 = time.perf_counter()
        for a in actions:
            _, _, term, trunc, _ = step(a)
            if term or trunc:
                reset()
        rates.append(steps / (time.perf_counter() - t0))
    inner = env.unwrapped
    dt = getattr(inner, "dt", None)
    if dt is None and hasattr(inner, "config"):
        dt = inner.config.task.dt
    env.close()
    return rates, dt


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=20_000, help="steps per repeat (default 20000)")
    parser.add_argument("--repeats", type=int, default=5, help="repeats of each measurement (default 5)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the actions and of the first reset")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.repeats < 1:
        parser.error("--steps and --repeats must be positive")

    from rich.console import Console
    from rich.table import Table

    from fpctl.cpu import describe

    cases: list[tuple[str, str, dict[str, Any]]] = [
        ("fpctl, compiled", fpctl.ENV_ID, {"backend": "compiled"}),
        ("fpctl, pinocchio", fpctl.ENV_ID, {"backend": "pinocchio"}),
    ]
    console = Console()
    missing = [m for m in ("mujoco", "imageio") if importlib.util.find_spec(m) is None]  # gymnasium's MuJoCo envs
    if missing:
        console.print(f"[yellow]{REACHER} skipped: {', '.join(missing)} not installed (pip install -e '.[dev]')")
    else:
        cases.append((REACHER, REACHER, {}))

    console.print(
        f"[bold]env steps/s[/bold]: {args.repeats} x {args.steps} steps, one process, random actions, "
        f"Python {platform.python_version()}, gymnasium {gym.__version__}, fpctl {fpctl.__version__}"
    )
    console.print(describe(), markup=False)
    results, dts = {}, {}
    for label, env_id, kwargs in cases:
        with console.status(f"measuring {label} ..."):
            results[label], dts[label] = measure(env_id, kwargs, args.steps, args.repeats, args.seed)

    ref = results.get(REACHER)
    table = Table(title=f"{fpctl.ENV_ID} vs {REACHER}: env steps per second")
    table.add_column("environment")
    table.add_column("dt (s)", justify="right")
    table.add_column("best", justify="right")
    table.add_column("median", justify="right")
    table.add_column("best/Reacher", justify="right")
    table.add_column("median/Reacher", justify="right")
    for label, rates in results.items():
        best, med = max(rates), statistics.median(rates)
        dt = "?" if dts[label] is None else f"{dts[label]:g}"
        if ref is None:
            r_best = r_med = "n/a"
        else:
            r_best = f"{best / max(ref):.2f}x"
            r_med = f"{med / statistics.median(ref):.2f}x"
        table.add_row(label, dt, f"{best:,.0f}", f"{med:,.0f}", r_best, r_med)
    console.print(table)


if __name__ == "__main__":
    main()
