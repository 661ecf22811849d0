"""NMPC solve times and closed-loop metrics, per solver, in one run.

For each solver of :class:`fpctl.controllers.mpc.MPCSettings` (the shipped
``baselines/mpc.toml`` settings otherwise), runs the task §7 protocol and reports
the median and 99th percentile of the solve time per control step (wall clock,
``time.perf_counter`` around each ``act``) beside the closed-loop metrics and the
controller's counters. The CPU is printed first: the times are that CPU's; the
metrics are the same on every CPU unless ``--realtime`` is given.

``--realtime`` turns on the MPC's real-time mode (its CPU-time budgets act), and
``--slow-clock F`` runs every clock of Python's ``time`` module F times fast, so
that this machine looks F times slower to the controller (and to the reported
times, which are then divided by F again).

Usage::

    python benchmarks/mpc_solve.py [--episodes 30] [--solvers rti_qrqp,rti_osqp,ipopt] [--realtime]
                                   [--slow-clock 10]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import asdict, replace

import numpy as np
from rich.console import Console
from rich.table import Table

from fpctl.compare import evaluate
from fpctl.config import Config
from fpctl.controllers import make
from fpctl.controllers.mpc import SOLVERS, MPCSettings
from fpctl.cpu import describe, slow_clocks


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--solvers", default=",".join(SOLVERS))
    ap.add_argument("--ipopt-episodes", type=int, default=5, help="episodes for ipopt (about 3 s each)")
    ap.add_argument("--realtime", action="store_true", help="the MPC's real-time mode (CPU-time budgets act)")
    ap.add_argument("--slow-clock", type=float, default=1.0, metavar="F",
                    help="every clock runs F times fast: a machine F times slower, simulated")
    args = ap.parse_args()
    print(describe())
    cfg = Config()
    base = make("mpc", cfg).settings
    with slow_clocks(args.slow_clock):
        _run(args, cfg, base)


def _run(args: argparse.Namespace, cfg: Config, base: MPCSettings) -> None:
    mode = "real-time mode" if args.realtime else "iteration counts only"
    clock = f", clocks {args.slow_clock:g}x fast" if args.slow_clock != 1.0 else ""
    table = Table(title=f"NMPC, horizon {base.horizon}, seeds 1000.., {mode}{clock}")
    for col in ("solver", "iterations/step", "median solve (ms)", "p99 solve (ms)", "pos err (m)", "force err (N)",
                "contact", "safety steps", "failed steps", "failed QPs", "backups", "budget hits", "wall (s)"):
        table.add_column(col, justify="right")
    scale = 1e3 / args.slow_clock  # reported in this machine's milliseconds
    for solver in args.solvers.split(","):
        settings = replace(base, solver=solver, realtime=args.realtime)
        if solver == "ipopt":
            settings = replace(settings, max_iter=max(settings.max_iter, 50))
        n = args.ipopt_episodes if solver == "ipopt" else args.episodes
        t0 = time.perf_counter()
        res = evaluate("mpc", cfg, episodes=n, settings=asdict(settings))
        wall = (time.perf_counter() - t0) / args.slow_clock
        a, info = res.aggregates, res.info
        table.add_row(f"{solver} ({n} ep.)", str(settings.max_iter), f"{a['solve_time_median'].mean * scale:.3f}",
                      f"{np.max([e.solve_time_p99 for e in res.episodes]) * scale:.3f}",
                      f"{a['pos_error'].mean:.4f}", f"{a['force_error'].mean:.4f}", f"{a['contact_ratio'].mean:.4f}",
                      f"{a['safety_steps'].mean:.2f}", str(info["count_solver_failures"]),
                      str(info.get("count_qp_failures", "-")), str(info.get("count_qp_backups", "-")),
                      str(info["count_budget_hits"]), f"{wall:.1f}")
    Console(width=200).print(table)
    print("median: mean over episodes of each episode's median; p99: the worst episode's 99th percentile")


if __name__ == "__main__":
    main()
