r"""Cartesian impedance control with model compensation and force tracking.

The end effector is made to behave like a spring–damper around a moving
reference point :math:`p_r`:

.. math::

    f = \Lambda\,(\ddot p_r - \dot J\dot q) + K (p_r - p) + D (\dot p_r - \dot p),
    \qquad \tau = J^\top f + C + G + D_q \dot q,

with gravity, Coriolis and joint damping compensated from the model. The
reference approaches the wall along a braking profile that meets it at
``v_impact`` and then goes on to a set-point *behind* the wall surface,
:math:`x_r = x_{wall} + \Delta`. In static contact the impedance spring and the
wall share the force, so :math:`\Delta = |F^*|/K_x + |F^*|/k_{wall}`; the
controller starts from a nominal wall stiffness and corrects :math:`\Delta`
with an integral of the force error, :math:`\dot\Delta = k_a (F_x - F_x^*)`, so it
settles at the target force on a wall whose stiffness it does not know exactly.
Along ``y`` the reference moves to :math:`y^*` at a limited speed. The wall's
position is the observed one (:class:`~fpctl.controllers.WallEstimate`),
not the nominal task's.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from fpctl.config import Config, param
from fpctl.controllers._taskspace import (
    APPROACH_SEARCH,
    PostureSettings,
    TaskSpaceController,
    contact_inertia,
    design_y_loop,
    inertia_ratios,
)
from fpctl.controllers.base import WallEstimate

#: The largest ``v_impact`` the settings allow (m/s), the most :meth:`ImpedanceSettings.design` gives.
V_IMPACT_MAX = 1.1


@dataclass(frozen=True)
class ImpedanceSettings(PostureSettings):
    """Gains of the impedance controller (see ``baselines/impedance.toml``)."""

    _name = "impedance"
    k_x: float = param(1500.0, "N/m", "Impedance stiffness along x.", lo=0.0, lo_open=True)
    d_x: float = param(110.0, "N s/m", "Impedance damping along x.", lo=0.0)
    k_y: float = param(400.0, "N/m", "Impedance stiffness along y.", lo=0.0, lo_open=True)
    d_y: float = param(60.0, "N s/m", "Impedance damping along y.", lo=0.0)
    v_max: float = param(2.0, "m/s", "Reference: top speed towards the wall.", lo=0.0, lo_open=True, hi=10.0)
    v_impact: float = param(0.3, "m/s", "Reference: speed at which it meets the wall.", lo=0.0,
                            hi=V_IMPACT_MAX)
    a_brake: float = param(8.0, "m/s²", "Reference: braking deceleration.", lo=0.0, lo_open=True)
    v_y_max: float = param(1.5, "m/s", "Reference: speed limit along y.", lo=0.0, lo_open=True)
    k_wall_nominal: float = param(2500.0, "N/m", "Assumed wall stiffness for the initial set-point.", lo=0.0,
                               lo_open=True)
    k_a: float = param(0.002, "m/(N s)", "Force-tracking adaptation rate of the set-point.", lo=0.0)

    @classmethod
    def design(cls, config: Config, paper: ImpedanceSettings) -> tuple[ImpedanceSettings, dict[str, Any]]:
        r"""The paper's arm's settings with the gains that keep its closed loop on this arm's :math:`\Lambda`.

        Off the wall the end effector is :math:`\Lambda \ddot e + D \dot e + K e = 0`
        (:math:`e = p - p_r`): the stiffness and damping along each axis times
        :math:`\Lambda_{ii}` over the paper's arm's (at the contact pose,
        :func:`~fpctl.controllers._taskspace.contact_inertia`) keep the natural
        frequency :math:`\sqrt{K/\Lambda}` and the damping ratio
        :math:`D / (2\sqrt{K\Lambda})`. The force adaptation ``k_a`` (m/(N s)), the
        reference speeds and the posture task (an acceleration) are kept. On the
        paper's arm and task this gives the paper's gains.

        The reference's speed into the wall ``v_impact`` is scaled so that the set-point
        takes the paper's time from the wall to its depth behind it,
        :math:`\delta = |F^*| / K_x + |F^*| / k_{wall}` (``k_wall_nominal``):
        ``v_impact`` times :math:`\delta` over the paper's arm's, at most the field's 1.1 m/s.
        A softer :math:`K_x` puts the set-point deeper; at the paper's speed the force then
        built up over a second after the impact, and the adaptation's overshoot made the mean
        force error 1.1 to 1.7 N on random arms with light end effectors (docs/decisions.rst,
        "Random arms").

        ``k_a`` is kept although the set-point's loop bandwidth, :math:`k_a K_s` with
        the impedance spring in series with the wall, :math:`K_s = K_x k_c / (K_x + k_c)`,
        then falls with :math:`K_x` (docs/decisions.rst, "Settings designed for an
        untuned arm"): raised to keep it, on a light end effector the force
        oscillated at half the control rate.
        """
        r_x, r_y, record = inertia_ratios(config)
        k_x = paper.k_x * r_x
        depth = (1.0 / k_x + 1.0 / paper.k_wall_nominal) / (1.0 / paper.k_x + 1.0 / paper.k_wall_nominal)
        settings = replace(paper, k_x=k_x, d_x=paper.d_x * r_x, k_y=paper.k_y * r_y, d_y=paper.d_y * r_y,
                           v_impact=min(paper.v_impact * depth, V_IMPACT_MAX))
        designed = {"rule": "k_x, d_x times Lambda_xx / paper_Lambda_xx and k_y, d_y times Lambda_yy / "
                            "paper_Lambda_yy (the same natural frequency and damping ratio); v_impact times the "
                            "set-point's depth behind the wall (1/k_x + 1/k_wall_nominal) over the paper arm's, at "
                            "most 1.1 m/s (the same time to reach it); the force adaptation k_a, the other "
                            "reference speeds and the posture task the paper arm's"} | record
        return settings, designed


class Impedance(TaskSpaceController):
    """Cartesian impedance with force tracking (adaptive set-point behind the wall)."""

    name = "impedance"
    Settings = ImpedanceSettings
    tares_force = True

    @classmethod
    def search_space(cls) -> dict[str, tuple[float, float]]:
        """The approach profile, the ``x`` damping and the set-point's adaptation rate."""
        return APPROACH_SEARCH | {"d_x": (40.0, 250.0), "k_a": (0.0, 0.01)}

    @classmethod
    def designed(cls, config: Config) -> tuple[dict[str, float], str]:
        """The ``y`` impedance: the LQR loop's natural frequency at the nominal contact pose's ``Lambda_yy``."""
        # A faster y loop than the hybrid's: the impedance's y spring also carries the sliding contact.
        kp, kd = design_y_loop(q_weight=1e5)
        lam = contact_inertia(config)
        designed = {"k_y": kp * lam[1, 1], "d_y": kd * lam[1, 1]}
        return designed, f"LQR on y (Q = diag(1e5, 0), R = 1) scaled by Lambda_yy = {lam[1, 1]:.4f} kg"

    def _reset(self) -> None:
        self._ref = None  # (x_r, y_r, vx_r, vy_r)
        self._delta = None
        self._wall = WallEstimate(self.config.wall.x)

    def _act(self, obs: np.ndarray) -> np.ndarray:
        g, cfg = self.settings, self.config
        dt = cfg.task.dt
        s = self.state(obs)
        k = self.kinematics(s)
        f_star = abs(cfg.task.target_force)
        if self._ref is None:
            self._ref = np.array([k.p[0], k.p[1], 0.0, 0.0])
            self._delta = f_star / g.k_x + f_star / g.k_wall_nominal
        if s.contact:
            self._delta += g.k_a * (s.F_x - cfg.task.target_force) * dt
        x_r, y_r, vx_old, vy_old = self._ref
        x_wall = self._wall.update(k.p[0], s.d_wall)
        x_goal = x_wall + self._delta
        d_ref = x_wall - x_r
        if d_ref > 0:
            vx = self.approach_speed(d_ref, g.v_max, g.v_impact, g.a_brake)
        else:
            vx = g.v_impact
        vx = min(vx, max(x_goal - x_r, 0.0) / dt)
        if x_r > x_goal:  # the adaptation pulled the set-point back
            vx = max((x_goal - x_r) / dt, -g.v_impact)
        y_star = k.p[1] + s.y_err
        vy = float(np.clip((y_star - y_r) / dt, -g.v_y_max, g.v_y_max))
        x_r += vx * dt
        y_r += vy * dt
        acc = np.array([(vx - vx_old) / dt, (vy - vy_old) / dt])
        self._ref = np.array([x_r, y_r, vx, vy])
        f = np.array([g.k_x * (x_r - k.p[0]) + g.d_x * (vx - k.pdot[0]),
                      g.k_y * (y_r - k.p[1]) + g.d_y * (vy - k.pdot[1])])
        return self.torque(k, acc, f)
