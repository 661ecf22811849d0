r"""The paper's SAC agent (SPEC §9) on stable-baselines3, with a fast update.

Networks (section 3.4 of the paper):

* actor: ``Linear(9, 256) → LayerNorm → ReLU → Linear(256, 256) → LayerNorm →
  ReLU → Linear(256, 128) → ReLU`` then the heads ``μ, log σ = Linear(128, 2)``,
  a tanh-squashed Gaussian;
* two critics with the same trunk on the 11 numbers (state, action) and a
  ``Linear(128, 1)`` head, and their Polyak-averaged targets.

Adam with two learning rates (actor ``3e-4``, critic ``1e-3``; stable-baselines3
has one), automatic entropy with target ``-2``, buffer 300,000, batch 256,
``τ = 0.005``, ``γ = 0.99``. Hyperparameters are read from ``rl/sac.toml``
(:class:`SACSettings`).

:class:`PaperSAC` is stable-baselines3's ``SAC`` with the same algorithm and a
faster :meth:`~PaperSAC.train`: fused Adam, one fused Polyak update
(``torch._foreach_lerp_``), no gradients into the critics' weights from the
actor loss (SB3 computes and discards them), and one host synchronisation per
update for logging. The sequence of updates of each gradient step is SB3's own.

For weight-conditioned training, :class:`WeightRelabelBuffer` (setting
``relabel``) replays stored transitions under new position weights.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.sac.policies import Actor, SACPolicy
from torch import nn
from torch.nn import functional as F

from fpctl.config import _f
from fpctl.controllers.base import Settings, load_settings

__all__ = ["PaperSAC", "PaperSACPolicy", "SACSettings", "WeightRelabelBuffer", "load_sac_settings", "trunk"]


@dataclass(frozen=True)
class SACSettings(Settings):
    """SAC hyperparameters (``rl/sac.toml``); defaults are the paper's (SPEC §9)."""

    _name = "sac"
    steps: int = _f(300_000, "steps", "Environment steps of training.", lo=1, hi=100_000_000)
    hidden1: int = _f(256, "", "Width of the first hidden layer (LayerNorm, ReLU).", lo=1, hi=4096)
    hidden2: int = _f(256, "", "Width of the second hidden layer (LayerNorm, ReLU).", lo=1, hi=4096)
    hidden3: int = _f(128, "", "Width of the third hidden layer (ReLU).", lo=1, hi=4096)
    actor_lr: float = _f(3e-4, "", "Adam learning rate of the actor (and of the entropy coefficient).",
                         lo=0.0, lo_open=True, hi=1.0)
    critic_lr: float = _f(1e-3, "", "Adam learning rate of the critics.", lo=0.0, lo_open=True, hi=1.0)
    target_entropy: float = _f(-2.0, "nats", "Target entropy of the automatic temperature.", lo=-100.0, hi=100.0)
    buffer_size: int = _f(300_000, "transitions", "Replay buffer size.", lo=1, hi=100_000_000)
    batch_size: int = _f(256, "", "Minibatch size.", lo=1, hi=65536)
    tau: float = _f(0.005, "", "Polyak coefficient of the target critics.", lo=0.0, hi=1.0)
    gamma: float = _f(0.99, "", "Discount factor.", lo=0.0, hi=1.0)
    learning_starts: int = _f(1000, "steps", "Random-action steps before the first update (paper: not stated).",
                              lo=0)
    gradient_steps: int = _f(1, "", "Gradient steps per environment step.", lo=1, hi=100)
    curriculum: bool = _f(True, "", "Near-wall starts with probability init.curriculum_prob (training only).")
    eval_every: int = _f(5000, "steps", "Greedy evaluation period (Fig. 5).", lo=1)
    eval_episodes: int = _f(5, "", "Episodes of each greedy evaluation during training (seeds 1000..).", lo=1)
    checkpoint_every: int = _f(10_000, "steps", "Checkpoint period (model, optimisers, replay buffer).", lo=1)
    threads: int = _f(1, "", "torch threads per training process.", lo=1, hi=256)
    conditioned: bool = _f(False, "", "Weight-conditioned training: w_p appended to the observation "
                           "(fpctl.env.WeightConditioned) and drawn per episode from [w_p_low, w_p_high].")
    w_p_low: float = _f(0.1, "", "Lowest position weight drawn in conditioned training.", lo=0.0, hi=1.0)
    w_p_high: float = _f(0.9, "", "Highest position weight drawn in conditioned training.", lo=0.0, hi=1.0)
    relabel: float = _f(0.0, "", "Conditioned training: the fraction of each minibatch given a new w_p, drawn "
                        "uniformly from [w_p_low, w_p_high], with the reward recomputed for it (exact: the "
                        "reward is affine in w_p). 0 trains on the weights the episodes were played with.",
                        lo=0.0, hi=1.0)
    bf16: bool = _f(False, "", "Mixed precision: the networks' forward passes in bfloat16 (torch.autocast; "
                    "weights, optimiser states and losses stay float32). Uses AMX/AVX-512-BF16 where present.")

    def _check(self) -> None:
        if self.w_p_low > self.w_p_high:
            self._fail("w_p_high", f"must be >= w_p_low ({self.w_p_low:g}), got {self.w_p_high:g}")
        if self.relabel > 0 and not self.conditioned:
            self._fail("relabel", f"needs conditioned = true (w_p must be in the observation), got {self.relabel:g}")


def load_sac_settings(source: Any = None) -> SACSettings:
    """:class:`SACSettings` from ``rl/sac.toml`` (default), a path or a dict."""
    if source is None:
        here = Path(__file__).resolve().parent
        paths = [here / "_rl" / "sac.toml", here.parent / "rl" / "sac.toml"]
        source = next((p for p in paths if p.is_file()), {})
    settings, _ = load_settings(SACSettings, source, "sac")
    return settings  # type: ignore[return-value]


def trunk(in_dim: int, s: SACSettings) -> nn.Sequential:
    """The paper's trunk: two LayerNorm-ReLU layers and a ReLU layer."""
    return nn.Sequential(
        nn.Linear(in_dim, s.hidden1), nn.LayerNorm(s.hidden1), nn.ReLU(),
        nn.Linear(s.hidden1, s.hidden2), nn.LayerNorm(s.hidden2), nn.ReLU(),
        nn.Linear(s.hidden2, s.hidden3), nn.ReLU(),
    )


class PaperSACPolicy(SACPolicy):
    """SB3's SAC policy with the paper's LayerNorm trunks in the actor and both critics."""

    def __init__(self, *args: Any, sac_settings: dict | None = None, **kwargs: Any) -> None:
        self.sac_settings = SACSettings(**(sac_settings or {}))
        s = self.sac_settings
        kwargs["net_arch"] = {"pi": [s.hidden1, s.hidden2, s.hidden3], "qf": [s.hidden1, s.hidden2, s.hidden3]}
        kwargs.setdefault("activation_fn", nn.ReLU)
        super().__init__(*args, **kwargs)

    def make_actor(self, features_extractor: Any = None) -> Actor:
        actor = super().make_actor(features_extractor)
        actor.latent_pi = trunk(actor.features_dim, self.sac_settings)
        return actor.to(self.device)

    def make_critic(self, features_extractor: Any = None) -> ContinuousCritic:
        critic = super().make_critic(features_extractor)
        act_dim = int(np.prod(self.action_space.shape))
        nets = []
        for i in range(critic.n_critics):
            q = nn.Sequential(*trunk(critic.features_extractor.features_dim + act_dim, self.sac_settings),
                              nn.Linear(self.sac_settings.hidden3, 1))
            critic.add_module(f"qf{i}", q)
            nets.append(q)
        critic.q_networks = nets
        return critic.to(self.device)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data["sac_settings"] = asdict(self.sac_settings)
        data.pop("net_arch", None)
        return data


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


class PaperSAC(SAC):
    """SB3 SAC with the paper's two learning rates and a faster gradient step.

    Parameters
    ----------
    env : gymnasium.Env
        The training environment.
    settings : SACSettings
        Hyperparameters.
    seed : int
        Seed of torch, numpy and the environment's action sampling.
    """

    def __init__(self, env: Any, settings: SACSettings | None = None, seed: int | None = None,
                 policy: Any = None, **kwargs: Any) -> None:
        if policy is not None:  # stable-baselines3's load(): it restores the settings with the rest
            super().__init__(policy, env, **kwargs)
            return
        if settings is None:
            raise TypeError("PaperSAC needs settings")
        self.settings = settings
        kwargs.setdefault("verbose", 0)
        if settings.relabel > 0:
            kwargs["replay_buffer_class"] = WeightRelabelBuffer
            kwargs["replay_buffer_kwargs"] = {"w_range": (settings.w_p_low, settings.w_p_high),
                                              "fraction": settings.relabel}
        super().__init__(
            PaperSACPolicy, env, learning_rate=settings.actor_lr, buffer_size=settings.buffer_size,
            learning_starts=settings.learning_starts, batch_size=settings.batch_size, tau=settings.tau,
            gamma=settings.gamma, train_freq=1, gradient_steps=settings.gradient_steps, ent_coef="auto",
            target_entropy=settings.target_entropy, seed=seed, device="cpu",
            policy_kwargs={"sac_settings": asdict(settings)}, **kwargs,
        )

    def _setup_model(self) -> None:
        super()._setup_model()
        s = self.settings
        # Two learning rates (SB3 builds both optimisers with one); fused Adam where torch has it.
        self.actor.optimizer = _adam(self.actor.parameters(), s.actor_lr)
        self.critic.optimizer = _adam(self.critic.parameters(), s.critic_lr)
        self.ent_coef_optimizer = _adam([self.log_ent_coef], s.actor_lr)
        self._critic_params = list(self.critic.parameters())
        self._target_params = list(self.critic_target.parameters())

    def _update_learning_rate(self, optimizers: Any) -> None:
        """Constant learning rates, each optimiser its own (SB3 would set all to one schedule)."""
        self.logger.record("train/actor_lr", self.settings.actor_lr)
        self.logger.record("train/critic_lr", self.settings.critic_lr)

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """SB3's SAC gradient step, with fused optimisers and Polyak update, and lazy logging."""
        self.policy.set_training_mode(True)
        self._update_learning_rate(None)
        actor, critic, critic_target = self.actor, self.critic, self.critic_target
        log_alpha, target_entropy = self.log_ent_coef, float(self.target_entropy)
        stats = th.zeros(4)
        autocast = th.autocast("cpu", dtype=th.bfloat16, enabled=self.settings.bf16)
        for _ in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size)  # type: ignore[union-attr]
            with autocast:
                actions_pi, log_prob = actor.action_log_prob(data.observations)
            log_prob = log_prob.float().reshape(-1, 1)
            alpha = th.exp(log_alpha.detach())
            alpha_loss = -(log_alpha * (log_prob + target_entropy).detach()).mean()
            self.ent_coef_optimizer.zero_grad(set_to_none=True)
            alpha_loss.backward()
            self.ent_coef_optimizer.step()
            with th.no_grad(), autocast:
                next_actions, next_log_prob = actor.action_log_prob(data.next_observations)
                next_q = th.min(th.cat(critic_target(data.next_observations, next_actions), dim=1), dim=1,
                                keepdim=True)[0]
            with th.no_grad():
                next_q = next_q.float() - alpha * next_log_prob.float().reshape(-1, 1)
                target_q = data.rewards + (1 - data.dones) * self.gamma * next_q
            with autocast:
                current_q = critic(data.observations, data.actions)
            critic_loss = 0.5 * sum(F.mse_loss(q.float(), target_q) for q in current_q)
            critic.optimizer.zero_grad(set_to_none=True)
            critic_loss.backward()
            critic.optimizer.step()
            # The actor loss needs gradients through the critics to the action, not into the critics'
            # weights (SB3 computes and then discards those): switching them off saves their matmuls.
            for p in self._critic_params:
                p.requires_grad_(False)
            with autocast:
                min_q_pi = th.min(th.cat(critic(data.observations, actions_pi), dim=1), dim=1, keepdim=True)[0]
            actor_loss = (alpha * log_prob - min_q_pi.float()).mean()
            actor.optimizer.zero_grad(set_to_none=True)
            actor_loss.backward()
            actor.optimizer.step()
            for p in self._critic_params:
                p.requires_grad_(True)
            with th.no_grad():
                th._foreach_lerp_(self._target_params, self._critic_params, self.tau)
                stats += th.stack([alpha.reshape(()), alpha_loss.detach(), critic_loss.detach(), actor_loss.detach()])
        self._n_updates += gradient_steps
        stats = (stats / gradient_steps).tolist()
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/ent_coef", stats[0])
        self.logger.record("train/ent_coef_loss", stats[1])
        self.logger.record("train/critic_loss", stats[2])
        self.logger.record("train/actor_loss", stats[3])


def _adam(params: Any, lr: float) -> th.optim.Adam:
    params = list(params)
    try:
        return th.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError):  # pragma: no cover - torch without fused CPU Adam
        return th.optim.Adam(params, lr=lr, foreach=True)
