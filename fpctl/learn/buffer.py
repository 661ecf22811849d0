"""Replay buffers beyond stable-baselines3's: relabelling the reward's position weight."""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples

__all__ = ["WeightRelabelBuffer", "replay_buffer_kwargs"]


def replay_buffer_kwargs(settings: Any) -> dict[str, Any]:
    """The keyword arguments that give a stable-baselines3 agent the replay buffer of ``settings``:
    :class:`WeightRelabelBuffer` where they relabel (``relabel`` > 0), else none (the agent's own)."""
    if settings.relabel <= 0:
        return {}
    return {"replay_buffer_class": WeightRelabelBuffer,
            "replay_buffer_kwargs": {"w_range": (settings.w_p_low, settings.w_p_high), "fraction": settings.relabel}}


class WeightRelabelBuffer(ReplayBuffer):
    """A replay buffer that replays each transition under a new position weight.

    For weight-conditioned training (:class:`fpctl.env.WeightConditioned`: the
    last observation entry is ``w_p``). Every transition stores the reward's
    derivative ``dR_dw_p`` from the step's ``info``; at sampling, a fraction of
    the minibatch gets a weight ``w`` drawn uniformly from ``w_range``, written
    into the observation and the next observation, and the reward
    ``R + (w - w_p) dR_dw_p``. The reward is affine in ``w_p`` and the dynamics
    do not depend on it, so the relabelled transition is one the task could
    have produced under ``w``: every step trains the critics at many weights
    (hindsight relabelling of the preference, as in multi-objective RL).

    Parameters
    ----------
    w_range : (float, float)
        Where the new weights are drawn from.
    fraction : float
        The fraction of each minibatch relabelled, in ``[0, 1]``.
    """

    def __init__(self, *args: Any, w_range: tuple[float, float] = (0.1, 0.9), fraction: float = 1.0,
                 **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        if self.optimize_memory_usage:
            raise ValueError("WeightRelabelBuffer: optimize_memory_usage is not supported")
        self.w_range = (float(w_range[0]), float(w_range[1]))
        self.fraction = float(fraction)
        self.dr_dw = np.zeros((self.buffer_size, self.n_envs), dtype=np.float32)

    def add(self, obs: np.ndarray, next_obs: np.ndarray, action: np.ndarray, reward: np.ndarray,
            done: np.ndarray, infos: list[dict[str, Any]]) -> None:
        self.dr_dw[self.pos] = [info["dR_dw_p"] for info in infos]
        super().add(obs, next_obs, action, reward, done, infos)

    def _get_samples(self, batch_inds: np.ndarray, env: Any = None) -> ReplayBufferSamples:
        n = len(batch_inds)
        env_inds = np.random.randint(0, high=self.n_envs, size=(n,))
        obs = self.observations[batch_inds, env_inds, :].copy()
        next_obs = self.next_observations[batch_inds, env_inds, :].copy()
        rewards = self.rewards[batch_inds, env_inds].copy()
        k = round(self.fraction * n)
        if k:
            w = np.random.uniform(self.w_range[0], self.w_range[1], size=k).astype(obs.dtype)
            rewards[:k] += (w - obs[:k, -1]) * self.dr_dw[batch_inds[:k], env_inds[:k]]
            obs[:k, -1] = w
            next_obs[:k, -1] = w
        dones = self.dones[batch_inds, env_inds] * (1 - self.timeouts[batch_inds, env_inds])
        data = (self._normalize_obs(obs, env), self.actions[batch_inds, env_inds, :],
                self._normalize_obs(next_obs, env), dones.reshape(-1, 1),
                self._normalize_reward(rewards.reshape(-1, 1), env))
        return ReplayBufferSamples(*tuple(map(self.to_torch, data)))
