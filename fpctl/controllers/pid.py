r"""The paper's PID baseline (task §10), reproduced as such, not improved.

A Cartesian PID on the end-effector position error towards
:math:`p^* = (x_{wall}, y^*)`, mapped to joint torques through :math:`J^\top`:

.. math:: \tau = J(q)^\top \left(K_p e + K_i \int e\,dt - K_d \dot p\right), \qquad e = p^* - p,

with no force feedback, no gravity compensation and no knowledge of the wall
(only of the target point on it). Driving at a target that lies on the wall
surface, it either stalls short of the wall under gravity or hits it and bounces:
it almost never holds contact, the paper's failure mode.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from fpctl.config import Config, Settings, param
from fpctl.controllers._taskspace import inertia_ratios
from fpctl.controllers.base import Controller


@dataclass(frozen=True)
class PIDSettings(Settings):
    """Gains of the Cartesian PID (the paper gives none; see ``baselines/pid.toml``)."""

    _name = "pid"
    kp_x: float = param(60.0, "N/m", "Proportional gain along x.", lo=0.0)
    kp_y: float = param(60.0, "N/m", "Proportional gain along y.", lo=0.0)
    ki_x: float = param(5.0, "N/(m s)", "Integral gain along x.", lo=0.0)
    ki_y: float = param(5.0, "N/(m s)", "Integral gain along y.", lo=0.0)
    kd_x: float = param(8.0, "N s/m", "Derivative gain along x (on the measured velocity).", lo=0.0)
    kd_y: float = param(8.0, "N s/m", "Derivative gain along y (on the measured velocity).", lo=0.0)

    @classmethod
    def design(cls, config: Config, paper: PIDSettings) -> tuple[PIDSettings, dict[str, Any]]:
        r"""The paper's PID on this arm: each axis's gains times :math:`\Lambda_{ii}` over the paper's arm's.

        ``fpctl tune pid`` has no model-based design to reuse: it searches a grid
        for the behaviour the paper reports. Linearised at the contact pose
        (:func:`~fpctl.controllers._taskspace.contact_inertia`) at rest, gravity
        aside, the end effector under this law is
        :math:`\Lambda \ddot e + K_d \dot e + K_p e + K_i \int e = 0`, so gains
        proportional to :math:`\Lambda_{ii}` along each axis keep its poles (the
        gravity the PID does not compensate grows with the arm's masses, as
        :math:`\Lambda` does). On the paper's arm and task this gives the paper's
        gains.
        """
        r_x, r_y, record = inertia_ratios(config)
        settings = replace(paper, kp_x=paper.kp_x * r_x, ki_x=paper.ki_x * r_x, kd_x=paper.kd_x * r_x,
                           kp_y=paper.kp_y * r_y, ki_y=paper.ki_y * r_y, kd_y=paper.kd_y * r_y)
        designed = {"rule": "the gains along x times Lambda_xx / paper_Lambda_xx, along y times Lambda_yy / "
                            "paper_Lambda_yy (the same closed-loop poles)"} | record
        return settings, designed


class PID(Controller):
    """The paper's Cartesian PID (task §10)."""

    name = "pid"
    Settings = PIDSettings

    def _reset(self) -> None:
        self._integral = np.zeros(2)

    def _act(self, obs: np.ndarray) -> np.ndarray:
        s, g = self.state(obs), self.settings
        p = self.arm.fk(s.q)
        J = self.arm.J(s.q)
        target = np.array([self.config.wall.x, p[1] + s.y_err])
        e = target - p
        self._integral += e * self.config.task.dt
        pdot = J @ s.v
        f = (np.array([g.kp_x, g.kp_y]) * e + np.array([g.ki_x, g.ki_y]) * self._integral
             - np.array([g.kd_x, g.kd_y]) * pdot)
        return J.T @ f
