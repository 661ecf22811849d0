r"""Hybrid force/position control (Raibert & Craig) in operational space.

A selection matrix splits the task space: force along the wall normal ``x``,
position along the wall ``y``. With the model's :math:`\Lambda(q)` (Khatib's
operational-space formulation),

.. math::

    f = \Lambda\,(\Omega\, a^*_p - \dot J \dot q) + \bar\Omega\, f^*_F, \qquad
    \Omega = \mathrm{diag}(0, 1),\ \bar\Omega = I - \Omega,

    a^*_{p,y} = k_p (y^* - y) - k_d \dot y, \qquad
    f^*_{F} = -F_x^* + k_{fp} e_F + k_{fi} \int e_F\,dt - k_{fd} \dot x,
    \qquad e_F = F_x - F_x^*,

and :math:`\tau = J^\top f + C + G + D\dot q`. Before the first contact the
``x`` axis is position-controlled too, along a braking profile that meets the
wall at ``v_impact``; the switch to force control happens on contact (the
observation's contact flag) and is kept for the rest of the episode unless the
end effector leaves the wall by more than ``release_distance``. The wall's
position is the observed one (:class:`~fpctl.controllers.WallEstimate`),
not the nominal task's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fpctl.config import param
from fpctl.controllers._taskspace import PostureSettings, TaskSpaceController
from fpctl.controllers.base import WallEstimate


@dataclass(frozen=True)
class HybridSettings(PostureSettings):
    """Gains of the hybrid controller (see ``baselines/hybrid.toml`` for how they were obtained)."""

    _name = "hybrid"
    v_max: float = param(2.0, "m/s", "Approach: top speed towards the wall.", lo=0.0, lo_open=True, hi=10.0)
    v_impact: float = param(0.3, "m/s", "Approach: speed at which the wall is met.", lo=0.0, hi=1.1)
    a_brake: float = param(8.0, "m/s²", "Approach: braking deceleration of the profile.", lo=0.0, lo_open=True)
    k_v: float = param(40.0, "1/s", "Approach: gain of the speed loop along x.", lo=0.0)
    kp_y: float = param(100.0, "1/s²", "Position loop along y: stiffness per unit mass.", lo=0.0)
    kd_y: float = param(20.0, "1/s", "Position loop along y: damping per unit mass.", lo=0.0)
    v_y_max: float = param(1.5, "m/s", "Speed limit of the y motion.", lo=0.0, lo_open=True)
    k_fp: float = param(0.5, "", "Force loop: proportional gain on the force error.", lo=0.0)
    k_fi: float = param(20.0, "1/s", "Force loop: integral gain on the force error.", lo=0.0)
    k_fd: float = param(60.0, "N s/m", "Force loop: active damping along x.", lo=0.0)
    release_distance: float = param(0.01, "m", "Back to approach if the EE is this far from the wall.", lo=0.0)


class Hybrid(TaskSpaceController):
    """Raibert–Craig hybrid force/position controller with a free-space approach phase."""

    name = "hybrid"
    Settings = HybridSettings
    tares_force = True

    def _reset(self) -> None:
        self._in_contact = False
        self._integral = 0.0
        self._wall = WallEstimate(self.config.wall.x)

    def _act(self, obs: np.ndarray) -> np.ndarray:
        g, cfg = self.settings, self.config
        s = self.state(obs)
        k = self.kinematics(s)
        y_star = k.p[1] + s.y_err
        d = self._wall.update(k.p[0], s.d_wall) - k.p[0]  # the observed distance, negative when pressing in
        if s.contact:
            self._in_contact = True
        elif d > g.release_distance:
            self._in_contact = False
        # Position along y, speed-limited.
        vy_des = float(np.clip(g.kp_y / max(g.kd_y, 1e-9) * (y_star - k.p[1]), -g.v_y_max, g.v_y_max))
        a_y = g.kd_y * (vy_des - k.pdot[1])
        if not self._in_contact:
            v_des = self.approach_speed(d, g.v_max, g.v_impact, g.a_brake)
            a = np.array([g.k_v * (v_des - k.pdot[0]), a_y])
            return self.torque(k, a, np.zeros(2))
        e = s.F_x - cfg.task.target_force
        self._integral += e * cfg.task.dt
        f_x = -cfg.task.target_force + g.k_fp * e + g.k_fi * self._integral - g.k_fd * k.pdot[0]
        # Omega a*: acceleration only along y; the force along x. Lambda (a - Jdot v) keeps x decoupled.
        return self.torque(k, np.array([0.0, a_y]), np.array([f_x, 0.0]))
