"""fpctl: multi-objective force–position control of a robot arm.

A 2-DOF planar arm from URDF in Pinocchio, a wall with the paper's contact law,
the task as a Gymnasium environment (``fpctl/ForcePosition-v0``), and controllers
compared on it behind one interface.
"""

from importlib.metadata import PackageNotFoundError, version

import gymnasium as _gym

try:
    __version__ = version("fpctl")
except PackageNotFoundError:  # pragma: no cover - running from a checkout without install
    __version__ = "0.0.0+unknown"

ENV_ID = "fpctl/ForcePosition-v0"


def _register() -> None:
    if ENV_ID not in _gym.registry:
        _gym.register(id=ENV_ID, entry_point="fpctl.env:ForcePositionEnv", max_episode_steps=500)


_register()

__all__ = ["ENV_ID", "__version__"]
