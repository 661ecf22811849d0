"""Wrappers of the task that change what the agent sees."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from fpctl.config import ConfigError

__all__ = ["ForcePenalty", "HeightPenalty", "HeightPotential", "InputScale", "ResidualAction", "RewardScale",
           "WeightConditioned", "residual_action"]


class WeightConditioned(gym.Wrapper):
    """The task with the reward's position weight ``w_p`` as a 10th observation.

    An extension of the paper's 9-number observation (task §4) for one policy
    that covers the whole position–force trade-off: the observation is
    ``[obs, w_p]`` and the reward is the task's with that episode's ``w_p`` (and
    ``w_F = 1 - w_p``).

    Parameters
    ----------
    env : ForcePositionEnv
        The task (possibly inside Gymnasium's wrappers).
    w_p : float or (float, float)
        A fixed weight (evaluation), or a range ``(low, high)`` from which a
        weight is drawn uniformly at every reset (training). The draws come from
        a generator of their own, seeded by the first ``reset(seed=...)``, so
        the start states are the same as without the wrapper.

    Notes
    -----
    ``reset(options={"w_p": w})`` overrides the weight of one episode.
    """

    def __init__(self, env: gym.Env, w_p: float | tuple[float, float] = (0.1, 0.9)) -> None:
        super().__init__(env)
        lo, hi = (float(w_p), float(w_p)) if np.isscalar(w_p) else (float(w_p[0]), float(w_p[1]))
        if not (0.0 <= lo <= hi <= 1.0):
            raise ConfigError(f"w_p: the position weight (or range) must lie in [0, 1] with low <= high, "
                              f"got {w_p!r}")
        self.w_range = (lo, hi)
        base = env.observation_space
        self.observation_space = spaces.Box(np.append(base.low, 0.0), np.append(base.high, 1.0), dtype=np.float64)
        self._w_rng = np.random.default_rng()
        self.w_p = lo

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        if seed is not None:
            self._w_rng = np.random.default_rng([int(seed), 0x5EED])
        options = dict(options or {})
        if "w_p" not in options:
            lo, hi = self.w_range
            options["w_p"] = lo if lo == hi else float(self._w_rng.uniform(lo, hi))
        obs, info = self.env.reset(seed=seed, options=options)
        self.w_p = float(info["w_p"])
        return np.append(obs, self.w_p), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        obs, r, term, trunc, info = self.env.step(action)
        return np.append(obs, self.w_p), r, term, trunc, info


class RewardScale(gym.Wrapper):
    """The task's reward less a constant ``shift``, times a positive ``scale``, for learning from; the task's
    own in ``info["task_reward"]``.

    Neither changes the optimum of a task whose episodes end only by truncation,
    which bootstraps (this one's): a positive scale multiplies every policy's value,
    and a shift moves every value by ``shift / (1 − γ)``, the entropy-regularised
    values alike. In SAC the scale weighs the reward against the entropy bonus; the
    shift centres the values the critics must fit (the contact bonus alone is worth
    ``8 / (1 − γ) = 800`` at γ = 0.99). The reward's derivative with respect to the
    position weight (``info["dR_dw_p"]``, which relabelling uses) is scaled alike;
    the shift, a constant, has none.

    >>> from fpctl.env import ForcePositionEnv
    >>> env = RewardScale(ForcePositionEnv(), 10.0, shift=8.0)
    >>> _ = env.reset(seed=0)
    >>> _, r, _, _, info = env.step([0.0, 0.0])
    >>> bool(abs(r - 10.0 * (info["task_reward"] - 8.0)) < 1e-12)
    True
    """

    def __init__(self, env: gym.Env, scale: float, shift: float = 0.0) -> None:
        super().__init__(env)
        if not (np.isfinite(scale) and scale > 0):
            raise ConfigError(f"reward_scale: must be a finite number > 0, got {scale!r}")
        if not np.isfinite(shift):
            raise ConfigError(f"reward_shift: must be a finite number, got {shift!r}")
        self.scale, self.shift = float(scale), float(shift)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        obs, r, term, trunc, info = self.env.step(action)
        info = {"task_reward": float(r)} | info  # an inner HeightPotential's record of the task's reward stays
        if "dR_dw_p" in info:
            info["dR_dw_p"] = self.scale * info["dR_dw_p"]
        return obs, self.scale * (r - self.shift), term, trunc, info


class HeightPotential(gym.Wrapper):
    """Potential-based shaping of the height term (Ng, Harada and Russell, 1999): the reward to learn from
    is ``R + γ Φ(s') − Φ(s)``, the task's own in ``info["task_reward"]``.

    ``Φ(s) = factor · r_y(s) / (1 − γ)``, with ``r_y = −w_p c y_err²`` the task's height term (``c`` is
    ``reward.height``): at ``factor = 1``, the discounted value of holding the current height for ever, the
    part of the value a critic would otherwise have to learn from a term a fraction of a percent of the
    contact bonus. A potential-based term changes no policy's ranking: every policy's return from a state
    differs from the task's by ``−Φ`` of that state, so the optimal policy is the task's. Episodes end only
    by truncation here, which bootstraps, so no terminal potential is needed.

    The reward's derivative with respect to the position weight (``info["dR_dw_p"]``, which relabelling
    uses) gets the shaping's, which is linear in ``w_p`` too.

    >>> from fpctl.env import ForcePositionEnv
    >>> env = HeightPotential(ForcePositionEnv(), 1.0, gamma=0.99)
    >>> _, info = env.reset(seed=0)
    >>> phi0 = env.potential
    >>> _, r, _, _, info = env.step([0.0, 0.0])
    >>> bool(abs(r - (info["task_reward"] + 0.99 * env.potential - phi0)) < 1e-12)
    True
    """

    def __init__(self, env: gym.Env, factor: float, gamma: float) -> None:
        super().__init__(env)
        if not (np.isfinite(factor) and factor >= 0):
            raise ConfigError(f"height_potential: must be a finite number >= 0, got {factor!r}")
        if not 0.0 <= gamma < 1.0:
            raise ConfigError(f"gamma: height_potential needs a discount below 1, got {gamma!r}")
        self.factor, self.gamma = float(factor), float(gamma)
        self._coef = float(env.unwrapped.config.reward.height)
        self.potential = 0.0  # Φ of the current state

    def _phi(self, info: dict[str, Any]) -> tuple[float, float]:
        """Φ of the state ``info`` describes, and its derivative with respect to ``w_p``."""
        e = float(info["target_y"]) - float(info["y"])
        d = -self.factor * self._coef * e * e / (1.0 - self.gamma)
        return float(info["w_p"]) * d, d

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        obs, info = self.env.reset(seed=seed, options=options)
        self.potential, self._dphi = self._phi(info)
        return obs, info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        obs, r, term, trunc, info = self.env.step(action)
        phi, dphi = (0.0, 0.0) if term else self._phi(info)
        info = {"task_reward": float(r)} | info
        shaping = self.gamma * phi - self.potential
        if "dR_dw_p" in info:
            info["dR_dw_p"] = info["dR_dw_p"] + self.gamma * dphi - self._dphi
        self.potential, self._dphi = phi, dphi
        return obs, float(r) + shaping, term, trunc, info



class HeightPenalty(gym.Wrapper):
    """A departure from the paper's reward, for learning from: ``−gain · w_p · |y_err|`` more per step, the
    task's own reward in ``info["task_reward"]``.

    Unlike :class:`HeightPotential` this changes the optimum, towards the target height: the paper's
    ``−w_p c y_err²`` is −0.007 per step at 3 cm off (``c = 15``, ``w_p = 0.5``), beside a contact bonus of 8,
    where ``gain = 5`` adds −0.075. ``info["dR_dw_p"]`` gets the term's derivative, so relabelling stays exact.

    >>> from fpctl.env import ForcePositionEnv
    >>> env = HeightPenalty(ForcePositionEnv(), 5.0)
    >>> _ = env.reset(seed=0)
    >>> _, r, _, _, info = env.step([0.0, 0.0])
    >>> e = abs(info["target_y"] - info["y"])
    >>> bool(abs(r - (info["task_reward"] - 5.0 * info["w_p"] * e)) < 1e-12)
    True
    """

    def __init__(self, env: gym.Env, gain: float) -> None:
        super().__init__(env)
        if not (np.isfinite(gain) and gain >= 0):
            raise ConfigError(f"height_penalty: must be a finite number >= 0, got {gain!r}")
        self.gain = float(gain)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        obs, r, term, trunc, info = self.env.step(action)
        d = -self.gain * abs(float(info["target_y"]) - float(info["y"]))
        info = {"task_reward": float(r)} | info
        if "dR_dw_p" in info:
            info["dR_dw_p"] = info["dR_dw_p"] + d
        return obs, float(r) + float(info["w_p"]) * d, term, trunc, info

class ForcePenalty(gym.Wrapper):
    """A departure from the paper's reward, for learning from: ``−gain · w_F · |F_x − F_x*|`` more per step in
    contact (``w_F = 1 − w_p``), the task's own reward in ``info["task_reward"]``.

    The force's counterpart of :class:`HeightPenalty`: the paper's ``−w_F c (F_x − F_x*)²`` is −0.025 per step
    at 1 N off (``c = 0.05``, ``w_F = 0.5``), beside a contact bonus of 8, where ``gain = 0.5`` adds −0.25.
    ``info["dR_dw_p"]`` gets the term's derivative (``+gain |F_x − F_x*|``), so relabelling stays exact.

    >>> from fpctl.env import ForcePositionEnv
    >>> env = ForcePenalty(ForcePositionEnv(), 0.5)
    >>> _ = env.reset(seed=0)
    >>> _, r, _, _, info = env.step([0.0, 0.0])
    >>> info["phase"], r == info["task_reward"]  # free space: nothing added
    ('free', True)
    """

    def __init__(self, env: gym.Env, gain: float) -> None:
        super().__init__(env)
        if not (np.isfinite(gain) and gain >= 0):
            raise ConfigError(f"force_penalty: must be a finite number >= 0, got {gain!r}")
        self.gain = float(gain)
        self.target = float(env.unwrapped.config.task.target_force)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        obs, r, term, trunc, info = self.env.step(action)
        info = {"task_reward": float(r)} | info
        if info["phase"] != "contact":
            return obs, float(r), term, trunc, info
        e = self.gain * abs(float(info["F_x"]) - self.target)
        if "dR_dw_p" in info:
            info["dR_dw_p"] = info["dR_dw_p"] + e
        return obs, float(r) - (1.0 - float(info["w_p"])) * e, term, trunc, info


class InputScale(gym.ObservationWrapper):
    """The observation times fixed factors, as an agent's networks read it (an input normalisation of the
    agent; the task's observation is unchanged). The space's finite bounds are scaled alike.

    >>> import numpy as np
    >>> from fpctl.env import ForcePositionEnv
    >>> env = InputScale(ForcePositionEnv(), np.array([1, 1, 1, 1, 1, 1, 10, 1, 1.0]))
    >>> float(env.observation_space.high[6])
    10.0
    """

    def __init__(self, env: gym.Env, scale: np.ndarray) -> None:
        super().__init__(env)
        scale = np.asarray(scale, dtype=np.float64)
        base = env.observation_space
        if scale.shape != base.shape or not np.all(np.isfinite(scale) & (scale > 0)):
            raise ConfigError(f"input scale: {base.shape[0]} finite factors > 0, got {scale.tolist()!r}")
        self.scale = scale
        self.observation_space = spaces.Box(base.low * scale, base.high * scale, dtype=base.dtype)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return observation * self.scale


def residual_action(base: np.ndarray, correction: Any, scale: float) -> np.ndarray:
    """The action a residual agent applies: the base controller's action plus ``scale`` times its own correction
    (in ``[-1, 1]``), clipped to ``[-1, 1]``; in units of each joint's effort limit, as every action is."""
    return np.clip(np.asarray(base, dtype=np.float64) + scale * np.clip(np.asarray(correction, dtype=np.float64),
                                                                        -1.0, 1.0), -1.0, 1.0)


class ResidualAction(gym.Wrapper):
    """The task as a residual agent sees it: a base controller acts, and the agent corrects it.

    The applied action is :func:`residual_action` of the base's action and the agent's, and the agent's
    observation is the task's followed by the base's action for it (``n`` numbers in ``[-1, 1]``). The base
    is reset at every reset and reads the task's observation only, as a controller on a real arm does.

    Parameters
    ----------
    env : gymnasium.Env
        The task (possibly inside wrappers that keep its observation).
    base : fpctl.controllers.Controller
        The controller corrected (anything with ``reset()`` and ``act(obs) -> action``).
    scale : float
        The largest correction, as a fraction of each joint's effort limit.
    """

    def __init__(self, env: gym.Env, base: Any, scale: float) -> None:
        super().__init__(env)
        if not scale > 0.0:
            raise ConfigError(f"residual_scale: must be > 0, got {scale!r}")
        self.base, self.scale = base, float(scale)
        n = int(env.action_space.shape[0])
        obs = env.observation_space
        self.observation_space = spaces.Box(np.concatenate([obs.low, -np.ones(n)]),
                                            np.concatenate([obs.high, np.ones(n)]), dtype=obs.dtype)
        self._base_action = np.zeros(n)

    def _observe(self, obs: np.ndarray) -> np.ndarray:
        return np.concatenate([obs, self._base_action]).astype(self.observation_space.dtype)

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self.base.reset()
        self._base_action = self.base.act(obs)
        return self._observe(obs), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(residual_action(self._base_action, action,
                                                                                 self.scale))
        self._base_action = self.base.act(obs)
        return self._observe(obs), reward, terminated, truncated, info
