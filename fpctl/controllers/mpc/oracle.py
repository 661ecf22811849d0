"""A reference row, not a controller a robot could run: the MPC told each episode's simulated plant.

:class:`MPCOracle` is :class:`~fpctl.controllers.mpc.MPC` planning with what the
other controllers must estimate or do without: the drawn wall (its position, law
and stiffness), the arm's payload and mass and damping scales, and the actuator
delay (:meth:`~fpctl.controllers.Controller.tell_plant`, before each episode). It
plans with the plant's contact law, a smooth version of Hunt–Crossley's where the
plant has it. The sensors' noise and bias and the torque noise it is not told.
Its row is a floor for the model-based controllers on a plant that is not their
model: how much of their error comes from not knowing the plant. Tables mark it
as a bound (``oracle = True``).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from fpctl.config import Config
from fpctl.controllers.base import ControllerError
from fpctl.controllers.mpc.controller import MPC
from fpctl.model import arm_from_config

__all__ = ["MPCOracle"]


class _ToldWall:
    """The wall the oracle plans against: the plant's, as told (no estimate)."""

    def __init__(self, x: float, stiffness: float) -> None:
        self.x, self.stiffness = x, stiffness

    def reset(self) -> None:
        """Nothing to forget."""

    def update(self, s: Any, x: float, vx: float) -> tuple[float, float]:
        return self.x, self.stiffness


class MPCOracle(MPC):
    """The MPC told each episode's plant: a bound for the model-based controllers, not one of them."""

    name = "mpc_oracle"
    settings_name = "mpc"
    oracle = True
    plans_plant_law = True

    @classmethod
    def search_space(cls) -> dict[str, tuple[float, float]]:
        """None: the oracle is the MPC's tuning, told the plant (``fpctl tune mpc`` tunes both)."""
        return {}

    @classmethod
    def settings_for_weight(cls, settings: Any, w_p: float) -> Any:
        """None: no front of its own."""
        return None

    def _setup(self) -> None:
        # Each plant is another problem: planned in CasADi's virtual machine (compiling each to C costs more
        # than the episode), with the stiffness told rather than measured.
        self.settings = replace(self.settings, codegen=False, stiffness_observer=0.0)
        self._told_delay = 0
        self._told = self._plant_key(self.config)
        self.model_config = self.config
        super()._setup()
        self.wall_observer = _told_wall(self.config)

    @staticmethod
    def _plant_key(plant: Config) -> tuple[Any, ...]:
        a = plant.arm
        return (plant.wall, a.payload, a.mass_scale, a.damping_scale)

    def tell_plant(self, plant: Config) -> None:
        """Plan for ``plant`` (the simulated plant's config) from the next reset on: its wall (position, law,
        stiffness), its arm (payload, mass and damping scales) and its actuator delay."""
        self._told_delay = int(plant.actuator.delay)
        key = self._plant_key(plant)
        if key != self._told:
            self._told = key
            a = plant.arm
            self.model_config = replace(self.config, wall=plant.wall)
            told_arm = replace(self.config.arm, payload=a.payload, mass_scale=a.mass_scale,
                               damping_scale=a.damping_scale)
            self.__dict__["arm"] = arm_from_config(replace(self.config, arm=told_arm))
            self._build()
        self.wall_observer = _told_wall(plant)

    def _reset(self) -> None:
        super()._reset()
        if self.settings.max_delay < self._told_delay:
            raise ControllerError(f"mpc_oracle: told a delay of {self._told_delay} steps, its problems go to "
                             f"mpc.max_delay = {self.settings.max_delay}")
        self.delay = self._told_delay
        self._solvers = self._problem(self.delay)
        self.delay_detector.detecting = False


def _told_wall(plant: Config) -> _ToldWall:
    w = plant.wall
    return _ToldWall(w.x, w.hc_stiffness if w.model == "hunt_crossley" else w.stiffness)
