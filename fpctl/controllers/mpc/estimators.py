"""What the MPC learns about the plant while it runs: the wall, the delay, a disturbance, the force offset.

A controller is told the nominal task and model, never the plant (task §1). Each
estimator here turns what the arm observes into one of the problem's parameters
(:class:`~fpctl.controllers.mpc.ParameterLayout`), and is reset per episode:

- :class:`WallObserver`: the wall's surface and stiffness (``x_wall``, ``k_wall``);
- :class:`DelayDetector`: which actuator delay the plan assumes (which problem it solves);
- :class:`DisturbanceObserver`: the joint torque the model misses (``disturbance``);
- :class:`ForceIntegral`: integral action on the measured force (``disturbance`` too).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fpctl.controllers.base import WallEstimate

__all__ = ["DelayDetector", "DisturbanceObserver", "ForceIntegral", "WallObserver"]


class WallObserver:
    """The wall the model plans against: its surface and stiffness, as the arm observes them.

    The surface is the observed one (:class:`~fpctl.controllers.WallEstimate`:
    the distance to the wall before contact). In contact the penetration
    ``x - surface`` and the measured force give the wall's secant stiffness,
    ``(|F_x| - d_c max(ẋ, 0)) / (x - surface)`` (the nominal law's damping
    taken out), measured while the normal speed is below ``observer_speed``,
    which the model's stiffness approaches at the rate ``stiffness_observer``
    per step. At the target force the model then predicts the force measured,
    on any wall stiffness or law: offset-free. On the nominal wall the estimate
    is the nominal stiffness.

    Parameters
    ----------
    wall : fpctl.config.Wall
        The nominal wall the controller was told of.
    settings : MPCSettings
        ``stiffness_observer``, ``min_penetration``, ``observer_speed``.
    """

    def __init__(self, wall: Any, settings: Any) -> None:
        self.wall, self.settings = wall, settings
        self.reset()

    def reset(self) -> None:
        self.surface = WallEstimate(self.wall.x)
        self.stiffness = self.wall.stiffness
        self._first = True

    def update(self, s: Any, x: float, vx: float) -> tuple[float, float]:
        """The surface and stiffness after observing ``s`` (:meth:`~fpctl.controllers.Controller.state`)
        with the end effector at ``x`` moving at ``vx`` along the wall's normal."""
        surface = self.surface.update(x, s.d_wall)
        g, w = self.settings, self.wall
        pen = x - surface
        if s.contact and g.stiffness_observer > 0.0 and pen > g.min_penetration and abs(vx) < g.observer_speed:
            k_meas = max(abs(s.F_x) - w.damping * max(vx, 0.0), 0.0) / pen
            k_meas = min(max(k_meas, 0.05 * w.stiffness), 50.0 * w.stiffness)
            rate = 1.0 if self._first else g.stiffness_observer  # the first measurement replaces the prior
            self.stiffness += rate * (k_meas - self.stiffness)
            self._first = False
        return surface, self.stiffness


class DelayDetector:
    """Which actuator delay explains the motion, from the steps before contact.

    Each hypothesis (0..``max_delay`` steps) predicts the last control period from
    the command it says was acting, and their squared velocity errors are summed
    over the free-space steps. The plan moves from the delay it assumes to the
    shortest one whose error is within 10 % of the smallest, once that error is
    ``delay_evidence`` times smaller than the assumed one's (longer delays explain
    the same steps whenever the command was steady). Detection stops when the
    observed distance to the wall reaches zero (the wall model would blur it); the
    contact flag alone does not stop it, since a biased force sensor may raise it
    in free space.

    Parameters
    ----------
    step : casadi.Function
        The prediction with the nominal wall, ``(x, u) -> (x_next, F_x)``.
    n : int
        The arm's joints.
    settings : MPCSettings
        ``max_delay``, ``delay_evidence``.
    """

    def __init__(self, step: Any, n: int, settings: Any) -> None:
        self.step, self.n, self.settings = step, n, settings
        self.reset()

    def reset(self) -> None:
        D = self.settings.max_delay
        self.error = np.zeros(D + 1)  # squared prediction error of each delay hypothesis
        self.samples = 0
        self.detecting = D > 0

    def update(self, x_last: np.ndarray | None, x0: np.ndarray, commands: list[np.ndarray], d_wall: float,
               assumed: int) -> int | None:
        """Score the hypotheses on the last period (``x_last`` to ``x0`` under ``commands``, newest first);
        the delay to switch to from ``assumed``, or None to keep it."""
        if d_wall <= 0.0:
            self.detecting = False
            return None
        if x_last is None:
            return None
        n = self.n
        for i, u in enumerate(commands):
            x_pred = np.asarray(self.step(x_last, u)[0]).ravel()
            self.error[i] += float(np.sum((x_pred[n:] - x0[n:]) ** 2))
        self.samples += 1
        err = self.error
        shortest = int(np.flatnonzero(err <= 1.1 * err.min())[0])
        if self.samples >= 3 and err[assumed] > self.settings.delay_evidence * err[shortest]:
            return shortest
        return None


class DisturbanceObserver:
    """The joint torque the model misses (an unmodelled load, other masses, another wall).

    From the last control period's prediction error,
    ``d ← d + rate · M(q) (v - v̂) / dt`` (offset-free MPC), ``rate`` the
    ``disturbance_observer`` setting.
    """

    def __init__(self, n: int, rate: float, dt: float) -> None:
        self.n, self.rate, self.dt = n, rate, dt
        self.reset()

    def reset(self) -> None:
        self.value = np.zeros(self.n)

    def update(self, step: Any, M: np.ndarray, x_last: np.ndarray, u: np.ndarray, wall: tuple[float, float],
               known: np.ndarray, x0: np.ndarray) -> None:
        """Correct the estimate by the error of ``step`` (:func:`~fpctl.controllers.mpc.prediction_model`'s)
        from ``x_last`` under the command ``u``, against ``wall``, with ``known`` the disturbance the
        prediction was told (this estimate plus the force integral's torque); ``M`` the mass matrix at ``x0``."""
        n = self.n
        x_pred = np.asarray(step(x_last, u, *wall, known)[0]).ravel()
        err = M @ (x0[n:] - x_pred[n:]) / self.dt
        self.value = self.value + self.rate * err


class ForceIntegral:
    """Integral action on the measured force.

    The model is told of a force ``f_int`` resisting the push (along -x, joint
    torque ``J^T (-f_int, 0)``) that grows while the arm presses too little, so
    the plan pushes harder until the measured force is the target, whatever the
    model's masses. Each step integrates at most ``force_integral_clip`` of error,
    and ``f_int`` stays within ``force_integral_max`` (anti-windup).
    """

    def __init__(self, n: int, target_force: float, dt: float, settings: Any) -> None:
        self.n, self.target_force, self.dt, self.settings = n, target_force, dt, settings
        self.reset()

    def reset(self) -> None:
        self.force = 0.0  # the integrated force error (N)
        self.tau = np.zeros(self.n)  # its joint torque

    def update(self, F_x: float, J: np.ndarray) -> None:
        """Integrate the measured wall force ``F_x`` of one step; ``J`` the end effector's Jacobian."""
        g = self.settings
        # F_x and its target are the wall's force on the arm (negative): e > 0 while pressing too little.
        e = float(np.clip(F_x - self.target_force, -g.force_integral_clip, g.force_integral_clip))
        self.force = float(np.clip(self.force + g.force_integral * e * self.dt,
                                   -g.force_integral_max, g.force_integral_max))
        self.tau = J.T @ np.array([-self.force, 0.0])
