"""Every controller on random planar arms with the settings designed from their models, no tuning (issue 29).

Draws ``--arms`` arms (:func:`fpctl.testing.random_planar_arm`, seeds
``--first-seed`` on: 2 to 5 links, within the task's reach), builds each
controller with no settings of its own for them (so each designs its settings,
:meth:`fpctl.config.Settings.design`) and runs ``--episodes`` episodes of the task
§7 protocol (starts 1000 on). It prints the CPU, each arm, a table per arm and
controller (contact ratio, force error, the MPC's QPs no solver solved), and per
controller the arms meeting issue 29's targets: contact >= 0.9 and force error <=
1 N (impedance, hybrid); no failed QP and contact >= 0.9 (MPC). The metrics are
the same on every CPU up to rounding (the MPC counts its work per step, no clock); the times are
this CPU's. The MPC compiles its linearisation per arm up to four links (up to a minute on a
loaded 2-core machine; cached on disk after); five-link arms' runs in CasADi's virtual machine.

``--tune N`` also runs ``fpctl tune impedance`` (``--tune-budget`` training
starts and generations) on the first N arms and reports the designed and the
tuned settings' metrics on the evaluation starts; the tuned TOML goes to a
temporary folder, not ``baselines/``.

Usage::

    python benchmarks/random_arms.py [--arms 20] [--first-seed 0 | --seeds 1,6,9] [--episodes 1]
                                     [--controllers impedance,hybrid,mpc] [--tune 0] [--tune-budget 2,1]
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np

from fpctl.compare import evaluate, md_table
from fpctl.config import Config
from fpctl.cpu import describe
from fpctl.testing import random_planar_arm

#: Issue 29's targets per controller: contact ratio at least, force error at most (N), failed QPs at most.
TARGETS = {"impedance": (0.9, 1.0, None), "hybrid": (0.9, 1.0, None), "mpc": (0.9, None, 0)}


def meets(name: str, contact: float, force: float, qp_failures: int) -> bool | None:
    """Whether one arm's figures meet the controller's target (None: the controller has none)."""
    if name not in TARGETS:
        return None
    c, f, q = TARGETS[name]
    return contact >= c and (f is None or force <= f) and (q is None or qp_failures <= q)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arms", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=0, help="the arms' seeds are this and the next ones")
    ap.add_argument("--seeds", default="", help="the arms' seeds, comma-separated, instead of --arms/--first-seed")
    ap.add_argument("--episodes", type=int, default=1, help="episodes per arm and controller (starts 1000..)")
    ap.add_argument("--controllers", default="impedance,hybrid,mpc")
    ap.add_argument("--tune", type=int, default=0, metavar="N", help="fpctl tune impedance on the first N arms")
    ap.add_argument("--tune-budget", default="2,1", metavar="TRAIN,GENERATIONS",
                    help="fpctl tune's --train-episodes and --maxiter")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                    help="a task config field for every arm (e.g. task.duration=2.0)")
    args = ap.parse_args()
    names = args.controllers.split(",")
    seeds = ([int(s) for s in args.seeds.split(",")] if args.seeds
             else list(range(args.first_seed, args.first_seed + args.arms)))
    print(describe())
    print(f"arms: fpctl.testing.random_planar_arm(seed), seeds {','.join(map(str, seeds))}; episodes per arm "
          f"{args.episodes} (starts 1000..); settings designed, not tuned" + (f"; --set {' '.join(args.set)}"
                                                                             if args.set else ""))
    base = Config().with_overrides(args.set)
    rows, table = {n: [] for n in names}, []
    with tempfile.TemporaryDirectory() as tmp:
        arms = [random_planar_arm(s, config=base) for s in seeds]
        for arm in arms:
            print(arm.summary())
        for arm in arms:
            cfg = arm.config(tmp, base)
            for n in names:
                t0 = time.perf_counter()
                r = evaluate(n, cfg, episodes=args.episodes, seed=1000)
                wall = time.perf_counter() - t0
                c, f = r.aggregates["contact_ratio"].mean, r.aggregates["force_error"].mean
                q = int(r.info.get("count_qp_failures", 0))
                ok = meets(n, c, f, q)
                rows[n].append((c, f, q, ok))
                table.append([arm.name, arm.links, n, f"{c:.3f}", f"{f:.3f}",
                              q if "count_qp_failures" in r.info else "", {True: "yes", False: "NO", None: ""}[ok],
                              f"{wall:.1f}"])
                print(f"  {arm.name} {n}: contact {c:.3f}, force error {f:.3f} N, failed QPs {q}, {wall:.1f} s",
                      flush=True)
        print()
        print("\n".join(md_table(["arm", "links", "controller", "contact", "force err (N)", "failed QPs",
                                  "target met", "wall (s)"], table)))
        print()
        summary = []
        for n, rs in rows.items():
            c, f, q, ok = zip(*rs)
            met = sum(bool(o) for o in ok)
            summary.append([n, f"{np.median(c):.3f}", f"{min(c):.3f}", f"{np.median(f):.3f}", f"{max(f):.3f}",
                            sum(q), f"{met}/{len(rs)}" if n in TARGETS else "",
                            ", ".join(arms[i].name for i, o in enumerate(ok) if o is False)])
        print("\n".join(md_table(["controller", "contact (median)", "contact (min)", "force err (median, N)",
                                  "force err (max, N)", "failed QPs (all)", "arms meeting the target", "missed"],
                                 summary)))
        if args.tune:
            _tune(arms[: args.tune], tmp, base, args)


def _tune(arms: list, tmp: str, base: Config, args: argparse.Namespace) -> None:
    """``fpctl tune impedance`` on each arm, with a small budget; the designed and the tuned settings' metrics."""
    from fpctl.tune import tune

    n_train, maxiter = (int(x) for x in args.tune_budget.split(","))
    print()
    rows = []
    for arm in arms:
        cfg = arm.config(tmp, base)
        designed = evaluate("impedance", cfg, episodes=args.episodes, seed=1000)
        t0 = time.perf_counter()
        settings, _ = tune("impedance", cfg, n_train=n_train, maxiter=maxiter, out=f"{tmp}/{arm.name}_impedance.toml")
        wall = time.perf_counter() - t0
        tuned = evaluate("impedance", cfg, episodes=args.episodes, seed=1000, settings=settings)
        rows.append([arm.name] + [f"{r.aggregates[m].mean:.3f}" for r in (designed, tuned)
                                  for m in ("contact_ratio", "force_error")] + [f"{wall:.0f}"])
    print(f"fpctl tune impedance --train-episodes {n_train} --maxiter {maxiter} (evaluation starts 1000..):")
    print("\n".join(md_table(["arm", "designed contact", "designed force err (N)", "tuned contact",
                              "tuned force err (N)", "tune wall (s)"], rows)))


if __name__ == "__main__":
    main()
