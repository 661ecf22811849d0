"""
The wall law and a contact transient
====================================

The paper's wall is a spring–damper whose damper acts only while the end
effector presses in, clipped at 60 N (:mod:`fpctl.contact`). We draw the law,
then push the arm into the wall with 15 N and watch the force settle.
"""

import matplotlib.pyplot as plt
import numpy as np

from fpctl.config import WallConfig
from fpctl.contact import ContactLaw
from fpctl.env import ForcePositionEnv

paper, hc = ContactLaw(), ContactLaw(WallConfig(model="hunt_crossley"))
delta = np.linspace(-0.005, 0.04, 400)
fig, ax = plt.subplots(figsize=(7, 4), layout="constrained")
for vn in (0.0, 0.3):
    ax.plot(delta * 1e3, [-paper.force(0.72 + d, 0, vn, 0)[0] for d in delta], label=f"paper, v_n = {vn} m/s")
    ax.plot(delta * 1e3, [-hc.force(0.72 + d, 0, vn, 0)[0] for d in delta], "--", label=f"Hunt–Crossley, v_n = {vn}")
ax.set_xlabel("penetration δ (mm)")
ax.set_ylabel("|F_x| (N)")
ax.legend()
ax.grid(alpha=0.3)
plt.show()

# %%
# A contact transient: start 1 mm short of the wall, at rest, and push along
# ``x`` with 15 N through the Jacobian, ``τ = G(q) + Jᵀ f``, with a light spring
# and damper holding the height (``f_y``). The wall stops the end effector and
# its force settles at the 15 N pushed: the spring compresses by 7.5 mm.
env = ForcePositionEnv()
arm = env.arm
obs, info = env.reset(options={"ee": [0.719, 0.4]})
y0 = info["y"]
t, fx, depth = [], [], []
for _ in range(150):
    q, v = obs[0:2], obs[2:4] * env.config.task.velocity_scale
    ydot = (arm.J(q) @ v)[1]
    f = np.array([15.0, 200.0 * (y0 - arm.fk(q)[1]) - 20.0 * ydot])
    tau = arm.G(q) + arm.J(q).T @ f - 1.0 * v
    obs, r, *_, info = env.step(tau / env.tau_max)
    t.append(info["t"])
    fx.append(info["F_x"])
    depth.append(info["x"] - env.config.wall.x)
fig, ax = plt.subplots(figsize=(7, 3.5), layout="constrained")
ax.plot(t, fx, label="F_x (N)")
ax.axhline(env.config.task.target_force, color="k", ls=":", lw=1, label="−15 N")
ax.set_xlabel("t (s)")
ax.set_ylabel("F_x (N)")
ax.set_title("Pushing 15 N into the wall")
ax.legend()
ax.grid(alpha=0.3)
plt.show()
print(f"final force {fx[-1]:.2f} N, penetration {depth[-1] * 1e3:.2f} mm, "
      f"steps in contact {sum(abs(f) > 0.5 for f in fx)} of {len(fx)}")
