"""
The wall law and a contact transient
====================================

The paper's wall is a spring–damper whose damper acts only while the end
effector presses in, clipped at 60 N (:mod:`fpctl.contact`). We draw the law,
then press the arm into the wall with a constant torque and watch the force
settle.
"""

import matplotlib.pyplot as plt
import numpy as np

from fpctl.config import WallConfig
from fpctl.contact import ContactLaw
from fpctl.env import ForcePositionEnv

paper, hc = ContactLaw(), ContactLaw(WallConfig(model="hunt_crossley"))
delta = np.linspace(-0.005, 0.04, 400)
fig, ax = plt.subplots(figsize=(7, 4))
for vn in (0.0, 0.3):
    ax.plot(delta * 1e3, [-paper.force(0.72 + d, 0, vn, 0)[0] for d in delta], label=f"paper, v_n = {vn} m/s")
    ax.plot(delta * 1e3, [-hc.force(0.72 + d, 0, vn, 0)[0] for d in delta], "--", label=f"Hunt–Crossley, v_n = {vn}")
ax.set_xlabel("penetration δ (mm)")
ax.set_ylabel("|F_x| (N)")
ax.legend()
ax.grid(alpha=0.3)
plt.show()

# %%
# A contact transient: start 1 mm short of the wall, push with a constant torque.
env = ForcePositionEnv()
obs, info = env.reset(options={"ee": [0.719, 0.4]})
t, fx = [], []
for _ in range(150):
    obs, r, *_, info = env.step([0.25, 0.1])
    t.append(info["t"])
    fx.append(info["F_x"])
plt.figure(figsize=(7, 3.5))
plt.plot(t, fx)
plt.xlabel("t (s)")
plt.ylabel("F_x (N)")
plt.title("Constant torque against the wall")
plt.grid(alpha=0.3)
plt.show()
print(f"final force {fx[-1]:.2f} N, steps in contact {sum(abs(f) > 0.5 for f in fx)} of {len(fx)}")
