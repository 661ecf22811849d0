"""Recording episodes: the one loop "reset, act, step, record" of the package.

:func:`record` plays one episode of any policy (``obs -> action``) on the
environment and returns a :class:`~fpctl.metrics.Rollout`; :func:`run_episode`
does it for a :class:`~fpctl.controllers.Controller` (reset per episode, solve
times kept); :class:`Recorder` collects a rollout one step at a time, for loops
that are not ours (stable-baselines3's training loop).

>>> from fpctl.controllers import make
>>> from fpctl.env import ForcePositionEnv
>>> from fpctl.rollout import run_episode
>>> ro = run_episode(ForcePositionEnv(), make("pid"), seed=1000)
>>> len(ro.x), ro.extra["seed"]
(500, 1000)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from fpctl.metrics import Rollout
from fpctl.observation import Layout

__all__ = ["Recorder", "record", "run_episode"]


class Recorder:
    """A rollout collected one control step at a time, from each step's ``info``.

    Parameters
    ----------
    dt : float
        The control period (s).
    velocity_scale : float, optional
        The observation's velocity scale (rad/s). With it, :meth:`add` also keeps
        the joint state from each observation (``q``, ``v`` of the rollout).
    joints : int
        The arm's number of joints (the observation's layout, :class:`fpctl.observation.Layout`).
    """

    def __init__(self, dt: float, velocity_scale: float | None = None, joints: int = 2) -> None:
        self.dt, self.velocity_scale = dt, velocity_scale
        self.layout = Layout(joints)  # the observation's first 2 n numbers are q and q̇ (a w_p may follow)
        self.clear()

    def clear(self) -> None:
        """Forget the steps recorded so far (a new episode)."""
        self.x: list[float] = []
        self.y: list[float] = []
        self.F_x: list[float] = []
        self.reward: list[float] = []
        self.tau: list[np.ndarray] = []
        self.q: list[np.ndarray] = []
        self.v: list[np.ndarray] = []

    def __len__(self) -> int:
        return len(self.x)

    def add(self, reward: float, info: dict[str, Any], obs: np.ndarray | None = None) -> None:
        """Record one step: its reward, its ``info`` (``x``, ``y``, ``F_x``, ``tau``) and its observation."""
        self.x.append(info["x"])
        self.y.append(info["y"])
        self.F_x.append(info["F_x"])
        self.tau.append(info["tau"])
        self.reward.append(reward)
        if obs is not None and self.velocity_scale is not None:
            lay = self.layout
            self.q.append(obs[lay.q])
            self.v.append(obs[lay.v] * self.velocity_scale)

    def rollout(self, solve_time: np.ndarray | None = None) -> Rollout:
        """The steps recorded so far as a :class:`~fpctl.metrics.Rollout`."""
        joints = bool(self.q) and len(self.q) == len(self.x)
        return Rollout(x=np.asarray(self.x, dtype=np.float64), y=np.asarray(self.y, dtype=np.float64),
                       F_x=np.asarray(self.F_x, dtype=np.float64),
                       reward=np.asarray(self.reward, dtype=np.float64),
                       tau=np.asarray(self.tau, dtype=np.float64), dt=self.dt, solve_time=solve_time,
                       q=np.asarray(self.q) if joints else None, v=np.asarray(self.v) if joints else None)


def record(env: Any, policy: Callable[[np.ndarray], Any], seed: int | None = None,
           options: dict | None = None) -> Rollout:
    """Play one episode of ``policy`` (``obs -> action``) on ``env`` and record it.

    ``env`` is a :class:`~fpctl.env.ForcePositionEnv`, possibly inside wrappers.
    The episode is reset with ``seed`` and ``options`` and runs until it ends
    (at most the configured number of control steps). ``extra`` holds the
    episode's ``target_y`` and ``seed``, its ``plant`` (the simulated plant's
    :class:`~fpctl.config.Config`) and ``drawn`` (what its scenario drew).
    """
    task = env.unwrapped.config.task
    rec = Recorder(task.dt, task.velocity_scale, env.unwrapped.arm.nq)
    obs, info = env.reset(seed=seed, options=options)
    for _ in range(task.n_steps):
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        rec.add(reward, info, obs)
        if terminated or truncated:
            break
    ro = rec.rollout()
    ro.extra["target_y"] = info["target_y"]
    ro.extra["seed"] = seed
    ro.extra["plant"] = env.unwrapped.plant
    ro.extra["drawn"] = dict(env.unwrapped.drawn)
    return ro


def run_episode(env: Any, controller: Any, seed: int, options: dict | None = None) -> Rollout:
    """One episode of a :class:`~fpctl.controllers.Controller` on ``env`` (:func:`record`).

    The controller is reset first; one that optimises also reports its solve time
    per step (``solve_time``, s).
    """
    controller.reset()
    ro = record(env, controller.act, seed=seed, options=options)
    if controller.optimises:
        ro.solve_time = np.array(controller.solve_times)
    return ro
