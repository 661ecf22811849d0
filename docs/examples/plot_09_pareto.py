"""
The position–force front (Fig. 9)
=================================

The reward weighs position against force with ``w_p`` (and ``w_F = 1 - w_p``).
``fpctl sweep pareto`` evaluates a family of controllers at several weights and
draws Fig. 9. The paper trains one SAC per weight; ``fpctl train --conditioned``
trains one policy with ``w_p`` as an extra input, which covers the front with no
retraining. Here we evaluate the shipped conditioned policy and the MPC (its cost
weights rescaled) at three weights, on a few episodes so that the page builds
quickly; the full sweep is in ``rl/pareto/``.
"""

import tempfile
from pathlib import Path

from fpctl import sweep
from fpctl.controllers.sac import shipped_policy

out = Path(tempfile.mkdtemp())
weights = (0.1, 0.5, 0.9)
policy = shipped_policy(42, conditioned=True)
jobs = sweep.make_jobs("conditioned", weights, out, policy=policy, episodes=5)
jobs += sweep.make_jobs("mpc", weights, out, episodes=3)
for job, result in zip(jobs, sweep.run_jobs(jobs, workers=1)):
    m = result["metrics"]
    print(f"{job.family:12s} w_p={job.w_p:.1f}: pos err {m['pos_error']:.4f} m, force err {m['force_error']:.3f} N")

# %%
# ``write_report`` gathers every family found in the folder into a table and
# Fig. 9 (both axes logarithmic; the paper's reported range is the red box).
fronts = sweep.write_report(out)
print((out / "pareto.md").read_text())

import matplotlib.image as mpimg
import matplotlib.pyplot as plt

plt.figure(figsize=(8, 5.5))
plt.imshow(mpimg.imread(out / "fig9.png"))
plt.axis("off")
plt.show()
