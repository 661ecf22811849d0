"""NMPC solve times and closed-loop metrics, per solver, in one run.

For each solver of :class:`fpctl.controllers.mpc.MPCSettings` (the shipped
``baselines/mpc.toml`` settings otherwise), runs the task §7 protocol and reports
the median and 99th percentile of the solve time per control step (wall clock,
``time.perf_counter`` around each ``act``) beside the closed-loop metrics.

Usage::

    python benchmarks/mpc_solve.py [--episodes 30] [--solvers rti_qrqp,rti_osqp,ipopt]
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
from fpctl.controllers.mpc import SOLVERS


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--solvers", default=",".join(SOLVERS))
    ap.add_argument("--ipopt-episodes", type=int, default=5, help="episodes for ipopt (about 3 s each)")
    args = ap.parse_args()
    cfg = Config()
    base = make("mpc", cfg).settings
    table = Table(title=f"NMPC, horizon {base.horizon}, seeds 1000..")
    for col in ("solver", "iterations/step", "median solve (ms)", "p99 solve (ms)", "pos err (m)", "force err (N)",
                "contact", "safety steps", "failures", "wall (s)"):
        table.add_column(col, justify="right")
    for solver in args.solvers.split(","):
        settings = replace(base, solver=solver)
        if solver == "ipopt":
            settings = replace(settings, max_iter=max(settings.max_iter, 50))
        n = args.ipopt_episodes if solver == "ipopt" else args.episodes
        t0 = time.perf_counter()
        res = evaluate("mpc", cfg, episodes=n, settings=asdict(settings))
        wall = time.perf_counter() - t0
        a = res.aggregates
        table.add_row(f"{solver} ({n} ep.)", str(settings.max_iter), f"{a['solve_time_median'].mean * 1e3:.3f}",
                      f"{np.max([e.solve_time_p99 for e in res.episodes]) * 1e3:.3f}",
                      f"{a['pos_error'].mean:.4f}", f"{a['force_error'].mean:.4f}", f"{a['contact_ratio'].mean:.4f}",
                      f"{a['safety_steps'].mean:.2f}", str(res.info["count_solver_failures"]), f"{wall:.1f}")
    Console(width=160).print(table)
    print("median: mean over episodes of each episode's median; p99: the worst episode's 99th percentile")


if __name__ == "__main__":
    main()
