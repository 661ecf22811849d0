"""
The MPC and its solve times
===========================

The ``mpc`` controller plans through the contact with the CasADi twin of the
model and a smooth wall law, solving one Gauss–Newton real-time iteration per
control step. We run one episode and look at the plan's effect and the solve
time of every step.
"""

import matplotlib.pyplot as plt
import numpy as np

from fpctl.controllers import make
from fpctl.env import ForcePositionEnv
from fpctl.metrics import episode_metrics
from fpctl.rollout import run_episode

env = ForcePositionEnv()
mpc = make("mpc")
ro = run_episode(env, mpc, 1000)
m = episode_metrics(ro)
print(f"pos err {m.pos_error:.4f} m, force err {m.force_error:.3f} N, contact {m.contact_ratio:.3f}, "
      f"first contact {m.first_contact_time:.2f} s, peak |F| {m.peak_force:.1f} N")
st = np.array(ro.solve_time) * 1e3
print(f"solve time per step: median {np.median(st):.3f} ms, p99 {np.percentile(st, 99):.3f} ms, "
      f"max {st.max():.2f} ms (the first, cold solve iterates to convergence)")

fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
ax1.plot(ro.t, ro.F_x)
ax1.axhline(-15, color="r", ls="--")
ax1.set_ylabel("F_x (N)")
ax1.grid(alpha=0.3)
ax2.semilogy(ro.t, st)
ax2.axhline(10, color="k", ls=":", label="control period")
ax2.set_ylabel("solve time (ms)")
ax2.set_xlabel("t (s)")
ax2.legend()
ax2.grid(alpha=0.3)
plt.show()
