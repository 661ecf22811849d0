"""fpctl: multi-objective force–position control of a robot arm.

A 2-DOF planar arm from URDF in Pinocchio, a wall with the paper's contact law,
the task as a Gymnasium environment (``fpctl/ForcePosition-v0``), and controllers
compared on it behind one interface.

The package in layers, bottom first; a module imports only from its own layer
or lower ones (``tests/test_architecture.py``):

1. ``errors``, ``resources``, ``_io`` — the base error, shipped files, atomic writes;
2. ``config`` — the task, and the settings machinery of every component;
3. ``model``, ``contact`` — the arm (Pinocchio, CasADi twin), the wall's laws;
4. ``physics`` — integrating the plant;
5. ``env`` — the Gymnasium task, its wrappers, its frame;
6. ``learn`` — SAC: settings, networks, policy files, replay buffer, algorithm;
7. ``controllers`` — one interface, a registry, the control laws;
8. ``metrics``, ``rollout`` — measuring and recording episodes;
9. ``plots`` — figures from plain data;
10. ``compare``, ``tune``, ``train``, ``sweep``, ``bounds`` — the experiments;
11. ``cli`` — the command line.
"""

from importlib.metadata import PackageNotFoundError, version

import gymnasium as _gym

try:
    __version__ = version("fpctl")
except PackageNotFoundError:  # pragma: no cover - running from a checkout without install
    __version__ = "0.0.0+unknown"

ENV_ID = "fpctl/ForcePosition-v0"


def _register() -> None:
    # No max_episode_steps: the environment truncates itself after its config's task.duration (500 steps by
    # default), so that gymnasium.make(ENV_ID, config=...) honours a changed duration; a caller's own
    # max_episode_steps= still adds gymnasium's TimeLimit.
    if ENV_ID not in _gym.registry:
        _gym.register(id=ENV_ID, entry_point="fpctl.env:ForcePositionEnv")


_register()

__all__ = ["ENV_ID", "__version__"]
