"""What stands between the controller and the simulated arm: its actuators and its sensors.

Each is built from its section of the plant's config (``actuator``, ``sensor``),
reset per episode and applied in place every step; one whose fields are all at
their defaults is inactive, and the environment skips it. Random draws come from
the generator the environment passes (its own ``np_random``), so an episode's
noise is its seed's.

>>> import numpy as np
>>> from fpctl.config import ActuatorConfig
>>> act = Actuator(ActuatorConfig(delay=1), tau_max=np.array([10.0, 10.0]))
>>> act.reset()
>>> tau = np.array([1.0, 2.0]); act.apply(tau, None); tau.tolist()
[0.0, 0.0]
>>> tau = np.array([3.0, 4.0]); act.apply(tau, None); tau.tolist()
[1.0, 2.0]
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from fpctl.config import ActuatorConfig, SensorConfig, plant_fields

__all__ = ["Actuator", "Sensor"]


class Actuator:
    """The applied torque from the commanded one: delayed, noisy and saturated at the effort limits.

    ``actuator.delay`` whole control steps pass between a command and its torque
    (zero torque before the first command arrives); ``actuator.torque_noise`` adds
    Gaussian noise of that fraction of each joint's effort limit. The drives of
    ``actuator.speed_limit`` act in the physics, at every sub-step.

    Parameters
    ----------
    config : ActuatorConfig
        The plant's actuators.
    tau_max : numpy.ndarray
        Each joint's effort limit (N m).
    """

    def __init__(self, config: ActuatorConfig, tau_max: np.ndarray) -> None:
        self.config, self.tau_max = config, tau_max
        n, d = len(tau_max), config.delay
        self.queue: deque[np.ndarray] | None = deque([np.zeros(n)] * d, maxlen=d) if d else None
        self.noise = config.torque_noise * tau_max if config.torque_noise else None

    @property
    def active(self) -> bool:
        """Whether it changes the torque at all."""
        return self.queue is not None or self.noise is not None

    def reset(self, rng: Any = None) -> None:
        """A new episode: no command is on its way."""
        if self.queue is not None:
            self.queue.extend([np.zeros(len(self.tau_max))] * self.queue.maxlen)

    def apply(self, tau: np.ndarray, rng: Any) -> None:
        """Turn the commanded torque ``tau`` (N m) into the applied one, in place."""
        if self.queue is not None:
            commanded = tau.copy()
            tau[:] = self.queue[0]
            self.queue.append(commanded)
        if self.noise is not None:
            tau += self.noise * rng.standard_normal(len(tau))
            np.clip(tau, -self.tau_max, self.tau_max, out=tau)

    def state(self) -> list[np.ndarray] | None:
        """The commands on their way, oldest first (for pickling); ``None`` without a delay."""
        return None if self.queue is None else list(self.queue)

    def restore(self, commands: list[np.ndarray] | None) -> None:
        """Put back the commands of :meth:`state`."""
        if commands is not None and self.queue is not None:
            self.queue.extend(commands)


class Sensor:
    """What the sensors report instead of the true state: noise and bias on the observation only.

    The force gets ``sensor.force_bias`` and ``sensor.force_noise``, the joint angles
    and velocities their noise; the end-effector quantities (height error, distance
    to the wall) follow from the measured angles through the arm's model, and the
    contact flag from the measured force.

    Parameters
    ----------
    config : SensorConfig
        The plant's sensors.
    arm : fpctl.model.ArmModel
        The model the measured angles are read through.
    layout : fpctl.observation.Layout
        Where each quantity sits in the observation.
    """

    def __init__(self, config: SensorConfig, arm: Any, layout: Any) -> None:
        self.config, self.arm, self.layout = config, arm, layout
        self.active = any(getattr(config, name) for name in plant_fields()["sensor"])

    def reset(self, rng: Any = None) -> None:
        """A new episode (the sensors keep nothing between steps)."""

    def apply(self, obs: np.ndarray, constants: Any, target_y: float, rng: Any) -> None:
        """Replace the true values in the observation ``obs`` by the measured ones, in place.

        ``constants`` are the environment's per-plant numbers (``f_max``,
        ``f_contact``, ``x_wall``, ``inv_velocity_scale``); ``target_y`` the episode's
        target height.
        """
        s, o, c, lay = self.config, obs, constants, self.layout
        f = np.array([o[lay.fx], o[lay.fy]]) * c.f_max + s.force_bias
        if s.force_noise:
            f += s.force_noise * rng.standard_normal(2)
        o[lay.fx], o[lay.fy] = np.clip(f / c.f_max, -1.0, 1.0)
        o[lay.contact] = 1.0 if abs(f[0]) > c.f_contact else 0.0
        if s.q_noise:
            o[lay.q] += s.q_noise * rng.standard_normal(self.arm.nq)
            x, y = self.arm.fk(o[lay.q])
            o[lay.y_err] = float(np.clip(target_y - y, -1.0, 1.0))
            o[lay.d_wall] = float(np.clip(c.x_wall - x, 0.0, 1.0))
        if s.v_noise:
            o[lay.v] += s.v_noise * c.inv_velocity_scale * rng.standard_normal(self.arm.nq)
