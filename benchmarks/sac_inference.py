"""SAC inference in one process: torch's own thread setting against one thread per action, in one run.

Runs ``fpctl compare --controllers sac --sac-seeds 42,43,44 --workers 1`` (in this
process's interpreter, one fresh process per run) in three modes, interleaved:

- ``torch``: the behaviour before :data:`fpctl.learn.nets.INFERENCE_THREADS`
  (set to ``None`` here): each action on torch's default, one thread per core;
- ``per-action`` (fpctl's default): each action on one thread, the process's
  setting put back after it (:func:`fpctl.learn.nets.torch_threads`);
- ``process``: ``torch.set_num_threads(1)`` once for the whole process, the
  alternative that changes the setting of everything else in it.

For each it reports the time in the episodes (``fpctl.compare.evaluate``: the
policies' loading and their episodes), the compare's wall time (the command's
work, without the interpreter's start and imports: the episodes, then the
aggregates, files and Fig. 8) and the whole process's, with the ratio of the
``torch`` mode's to each. The CPU, its cores and the load average (before and
after) are printed first: the gain depends on how busy the cores are (on idle
cores one thread per core costs little; on busy ones each action waits for a
thread that is not running).

Usage::

    python benchmarks/sac_inference.py [--episodes 3] [--repeat 3] [--sac-seeds 42,43,44]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fpctl.cpu import describe

MODES = ("torch", "per-action", "process")
#: Control steps of an episode of the default task (5 s at 0.01 s).
STEPS = 500

#: What a fresh process runs: the mode's setup, then the command, timed.
_CHILD = """
import json, sys, time
t0 = time.perf_counter()
import torch
import fpctl.compare
import fpctl.learn.nets as nets
from fpctl.cli import main
spent = [0.0]
evaluate = fpctl.compare.evaluate
def timed(*args, **kwargs):
    t = time.perf_counter()
    try:
        return evaluate(*args, **kwargs)
    finally:
        spent[0] += time.perf_counter() - t
fpctl.compare.evaluate = timed
mode, result, argv = sys.argv[1], sys.argv[2], sys.argv[3:]
if mode == "torch":
    nets.INFERENCE_THREADS = None
elif mode == "process":
    torch.set_num_threads(1)
threads = torch.get_num_threads()
t1 = time.perf_counter()
rc = main(argv)
t2 = time.perf_counter()
with open(result, "w") as f:
    json.dump({"rc": rc, "compare_s": t2 - t1, "episodes_s": spent[0], "startup_s": t1 - t0, "torch_threads": threads}, f)
"""


def run_once(mode: str, episodes: int, seeds: str, tmp: Path) -> dict:
    """One fresh process of ``fpctl compare`` in ``mode``: its times (s) and torch's thread count."""
    result = tmp / f"{mode}.json"
    argv = ["compare", "--controllers", "sac", "--sac-seeds", seeds, "--workers", "1", "--episodes",
            str(episodes), "--quiet", "--out", str(tmp / f"out_{mode}")]
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", _CHILD, mode, str(result), *argv], check=True,
                   stdout=subprocess.DEVNULL)
    out = json.loads(result.read_text())
    out["process_s"] = time.perf_counter() - t0
    if out["rc"] != 0:
        raise SystemExit(f"fpctl compare exited {out['rc']} in mode {mode}")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=3, help="episodes per policy (the protocol's is 30)")
    ap.add_argument("--repeat", type=int, default=3, help="runs per mode, interleaved; the median is reported")
    ap.add_argument("--sac-seeds", default="42,43,44")
    ap.add_argument("--modes", default=",".join(MODES), help=f"which of {', '.join(MODES)}; ratios are to the first")
    args = ap.parse_args()
    modes = [m.strip() for m in args.modes.split(",")]
    if not modes or set(modes) - set(MODES):
        ap.error(f"--modes: from {', '.join(MODES)}, got {args.modes!r}")
    print(describe())
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())} "
          f"(1, 5, 15 min) on {os.cpu_count()} logical CPUs")
    cmd = (f"fpctl compare --controllers sac --sac-seeds {args.sac_seeds} --workers 1 --episodes {args.episodes}")
    print(f"command: {cmd}; {args.repeat} fresh process(es) per mode, interleaved")
    runs: dict[str, list[dict]] = {m: [] for m in modes}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.repeat):
            for mode in modes:
                runs[mode].append(run_once(mode, args.episodes, args.sac_seeds, Path(tmp)))
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    n_eps = args.episodes * len(args.sac_seeds.split(","))
    keys = ("episodes_s", "compare_s", "process_s")
    med = {m: {k: statistics.median(r[k] for r in runs[m]) for k in keys} for m in modes}
    print(f"medians, s (ratio: the {modes[0]} mode's time over this mode's)")
    print("| mode | torch threads outside act | episodes | ms per step | compare | process |")
    print("|---|---|---|---|---|---|")
    for mode in modes:
        e, c, p = (med[mode][k] for k in keys)
        b = med[modes[0]]
        print(f"| {mode} | {runs[mode][0]['torch_threads']} | {e:.2f} ({b['episodes_s'] / e:.1f}x) | "
              f"{e / (n_eps * STEPS) * 1e3:.3f} | {c:.2f} ({b['compare_s'] / c:.1f}x) | "
              f"{p:.2f} ({b['process_s'] / p:.1f}x) |")
    print("every run (episodes s): " + "; ".join(
        m + ": " + ", ".join(f"{r['episodes_s']:.2f}" for r in runs[m]) for m in modes))


if __name__ == "__main__":
    main()
