"""
Tuning a baseline
=================

``fpctl tune hybrid`` derives the hybrid controller's gains in two parts. The
*designed* part comes from the linearised model with python-control: LQR for the
position loop along the wall, pole placement for the force loop on the wall's
spring–damper. The *searched* part is the approach profile, by differential
evolution on training starts (seeds 0–7, disjoint from the evaluation seeds).
Here we show the designed part and how the force loop's poles shape the
response; the search takes about 90 s and is left to the command line.
"""

import control
import matplotlib.pyplot as plt
import numpy as np

from fpctl.config import Config
from fpctl.tune import design_force_loop, design_y_loop

kp, kd = design_y_loop()
print(f"y loop (LQR, Q = diag(1e4, 0), R = 1): kp = {kp:.1f} 1/s², kd = {kd:.2f} 1/s")
cfg = Config()
for omega in (15.0, 30.0, 60.0):
    f = design_force_loop(cfg, omega)
    print(f"force loop, poles of radius {omega:4.0f} rad/s: k_fp = {f['k_fp']:.3f}, k_fi = {f['k_fi']:.1f} 1/s, "
          f"k_fd = {f['k_fd']:.1f} N s/m (Λ_xx = {f['Lambda_xx']:.3f} kg)")

# %%
# The closed force loop's step response for the three designs: the wall's
# deviation from the target force after a 1 N disturbance.
m, kc, dc = design_force_loop(cfg)["Lambda_xx"], cfg.wall.stiffness, cfg.wall.damping
for omega in (15.0, 30.0, 60.0):
    g = design_force_loop(cfg, omega)
    A = np.array([[0, 1, 0], [-(1 + g["k_fp"]) * kc / m, -((1 + g["k_fp"]) * dc + g["k_fd"]) / m, g["k_fi"] / m],
                  [-kc, -dc, 0]])
    sys = control.ss(A, [[0], [1 / m], [0]], [[-kc, -dc, 0]], 0)
    t, y = control.step_response(sys, np.linspace(0, 0.4, 400))
    plt.plot(t, y, label=f"{omega:.0f} rad/s")
plt.xlabel("t (s)")
plt.ylabel("force deviation per N of disturbance")
plt.legend(title="pole radius")
plt.grid(alpha=0.3)
plt.show()
