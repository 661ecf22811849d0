"""
Reproducing the paper: Table 1 and Figs. 1–8
============================================

The full protocol on every controller: 30 episodes (seeds 1000–1029), the
shipped SAC policies of seeds 42, 43 and 44 aggregated over seeds, the paper's
values beside ours. Then the training curves of the shipped policies (Figs. 1–5)
and the rollout figures (Figs. 6–7). The commands that regenerate each are on
:doc:`/reproduction`.
"""

import tempfile
from pathlib import Path

import matplotlib.pyplot as plt

from fpctl.compare import compare, markdown_table
from fpctl.config import Config
from fpctl.plots import fig8

results = compare(["sac", "pid", "impedance", "hybrid", "mpc"], Config(), episodes=30,
                  sac_seeds=[42, 43, 44])
print(markdown_table(results))
out = Path(tempfile.mkdtemp())  # the figures are written here, not into the source tree
over = results["sac"].info["over_seeds"]
print("SAC over seeds 42-44 (mean of per-seed means [95 % bootstrap interval]):")
for m in ("pos_error", "force_error", "contact_ratio", "ret"):
    print(f"  {m:14s} {over[m]['mean']:.4g} [{over[m]['low']:.4g}, {over[m]['high']:.4g}]")

# %%
# Fig. 8: the controllers side by side over the 30 episodes (SAC: 90, three seeds).
fig8(results, out / "fig8.png")
plt.figure(figsize=(12, 3.5))
plt.imshow(plt.imread(out / "fig8.png"))
plt.axis("off")
plt.show()

# %%
# Figs. 1–5: training curves of the shipped policies (``rl/logs``).
from fpctl.plots import training_figures

root = Path(__import__("fpctl").__file__).resolve().parent.parent / "rl" / "logs"
for path in training_figures([root / f"seed{s}" for s in (42, 43, 44)], out / "training"):
    plt.figure(figsize=(8, 4) if "fig5" not in path.name else (14, 4))
    plt.imshow(plt.imread(path))
    plt.axis("off")
    plt.show()

# %%
# Figs. 6–7: one greedy rollout of the seed-42 policy.
from fpctl.controllers import make
from fpctl.env import ForcePositionEnv
from fpctl.plots import fig6, fig7
from fpctl.rollout import run_episode

env = ForcePositionEnv()
ro = run_episode(env, make("sac"), 1000)
fig6(env.arm, ro, env.config, out / "fig6.png", "SAC seed 42, start seed 1000")
fig7(ro, env.config, out / "fig7.png", "SAC seed 42, start seed 1000")
for f in (out / "fig6.png", out / "fig7.png"):
    plt.figure(figsize=(10, 5))
    plt.imshow(plt.imread(f))
    plt.axis("off")
    plt.show()
