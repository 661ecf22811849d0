"""
Inspecting the dynamics
=======================

:class:`fpctl.model.ArmModel` loads the arm from its URDF into Pinocchio and
answers the terms of the paper's Eq. 2, :math:`M\\ddot q + C + G = \\tau +
\\tau_d + J^\\top F`. Here we evaluate them at the paper's start pose and check
them against the textbook closed form of a two-link arm with uniform rods.
"""

import numpy as np

from fpctl.model import ArmModel

arm = ArmModel()
q = arm.ik(0.42, 0.64)  # the start of the paper's figures, elbow up
v = np.array([0.5, -1.0])
print("q =", q)
print("M(q) =\n", arm.M(q))
print("C(q, v) =", arm.C(q, v))
print("G(q) =", arm.G(q))
print("J(q) =\n", arm.J(q))

# %%
# The closed form (Spong et al.), with the link parameters of the URDF:
# uniform rods, centres of mass at mid-length, inertia :math:`m l^2 / 12`.
l1, l2, m1, m2, g = 0.5, 0.4, 2.0, 1.5, 9.81
lc1, lc2, I1, I2 = l1 / 2, l2 / 2, m1 * l1**2 / 12, m2 * l2**2 / 12
c2, s2 = np.cos(q[1]), np.sin(q[1])
M = np.array([
    [m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * c2) + I1 + I2, m2 * (lc2**2 + l1 * lc2 * c2) + I2],
    [m2 * (lc2**2 + l1 * lc2 * c2) + I2, m2 * lc2**2 + I2],
])
h = -m2 * l1 * lc2 * s2
C = np.array([h * (2 * v[0] * v[1] + v[1] ** 2), -h * v[0] ** 2])
G = np.array([(m1 * lc1 + m2 * l1) * g * np.cos(q[0]) + m2 * lc2 * g * np.cos(q[0] + q[1]),
              m2 * lc2 * g * np.cos(q[0] + q[1])])
print("max |M - closed form| =", np.abs(arm.M(q) - M).max())
print("max |C - closed form| =", np.abs(arm.C(q, v) - C).max())
print("max |G - closed form| =", np.abs(arm.G(q) - G).max())

# %%
# The CasADi twin gives the same numbers as symbolic functions, which the MPC
# differentiates:
sym = arm.casadi()
print("max |M_casadi - M_pinocchio| =", np.abs(np.array(sym.M(q)) - arm.M(q)).max())

# %%
# The effective (operational-space) mass of the end effector along x, the
# direction of the wall, changes along the workspace:
import matplotlib.pyplot as plt

ys = np.linspace(0.0, 0.5, 60)  # reachable heights at the wall: sqrt(0.9² - 0.72²) = 0.54 m
lam = []
for y in ys:
    qq = arm.ik(0.72, y)
    J, Mq = arm.J(qq), arm.M(qq)
    lam.append(np.linalg.inv(J @ np.linalg.solve(Mq, J.T))[0, 0])
plt.plot(ys, lam)
plt.xlabel("EE height y at the wall (m)")
plt.ylabel("Λ_xx (kg)")
plt.title("Operational-space mass along the wall normal")
plt.grid(alpha=0.3)
plt.show()
