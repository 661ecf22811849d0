r"""The paper's SAC agent (task §9) on stable-baselines3, with a fast update.

Networks (section 3.4 of the paper):

* actor: ``Linear(9, 256) → LayerNorm → ReLU → Linear(256, 256) → LayerNorm →
  ReLU → Linear(256, 128) → ReLU`` then the heads ``μ, log σ = Linear(128, 2)``,
  a tanh-squashed Gaussian;
* two critics with the same trunk on the 11 numbers (state, action) and a
  ``Linear(128, 1)`` head, and their Polyak-averaged targets.

Adam with two learning rates (actor ``3e-4``, critic ``1e-3``; stable-baselines3
has one), automatic entropy with target ``-2``, buffer 300,000, batch 256,
``τ = 0.005``, ``γ = 0.99``. Hyperparameters are read from ``rl/sac.toml``
(:class:`~fpctl.learn.settings.SACSettings`).

:class:`PaperSAC` is stable-baselines3's ``SAC`` with the same algorithm and a
faster :meth:`~PaperSAC.train`. By default (``fast_update``) each gradient step is
:class:`fpctl.learn.fast.FastUpdate`'s: the two losses as functions of the weights,
compiled with ``torch.compile`` in a run long enough to pay for the compile
(setting ``compile``; where it cannot be built, the run goes on with the same
functions run eagerly, and says so once), else run eagerly. ``fast_update = false``
runs stable-baselines3's own step, the reference the fast one is tested against.
Either way the sequence of updates of each gradient step is SB3's own, and the
training loop is stable-baselines3's ``learn()``. Checkpoints are
:mod:`fpctl.learn.checkpoint`'s, never SB3's pickles.

For weight-conditioned training, :class:`~fpctl.learn.buffer.WeightRelabelBuffer`
(setting ``relabel``) replays stored transitions under new position weights.
"""

from __future__ import annotations

import copy
from dataclasses import asdict
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.sac.policies import Actor, SACPolicy
from torch import nn

from fpctl.learn.buffer import replay_buffer_kwargs
from fpctl.learn.hooks import RunHooks
from fpctl.learn.nets import hidden, trunk
from fpctl.learn.settings import SACSettings

__all__ = ["PaperSAC", "PaperSACPolicy"]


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
        actor.latent_pi = trunk(actor.features_dim, hidden(self.sac_settings))
        return actor.to(self.device)

    def make_critic(self, features_extractor: Any = None) -> ContinuousCritic:
        critic = super().make_critic(features_extractor)
        act_dim = int(np.prod(self.action_space.shape))
        nets = []
        for i in range(critic.n_critics):
            q = nn.Sequential(*trunk(critic.features_extractor.features_dim + act_dim, hidden(self.sac_settings)),
                              nn.Linear(self.sac_settings.hidden3, 1))
            critic.add_module(f"qf{i}", q)
            nets.append(q)
        critic.q_networks = nets
        return critic.to(self.device)

    def set_training_mode(self, mode: bool) -> None:
        """As SB3's, skipped when the networks are in that mode already.

        SB3 sets it twice per environment step (acting, then updating), each time by
        walking every module: about 1 ms a step. LayerNorm and the rest of these
        networks act alike in both modes, and a module's ``training`` flag is only ever
        set here, for all of them at once.
        """
        if self.training != mode:
            super().set_training_mode(mode)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data["sac_settings"] = asdict(self.sac_settings)
        data.pop("net_arch", None)
        return data


class PaperSAC(RunHooks, SAC):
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
                 **kwargs: Any) -> None:
        if settings is None:
            raise TypeError("PaperSAC needs settings")
        from fpctl.learn.fast import private_compile_cache

        private_compile_cache()  # before the optimisers import torch._dynamo, which would pick the shared one
        self.settings = settings
        kwargs.setdefault("verbose", 0)
        if settings.n_steps > 1:
            kwargs["n_steps"] = settings.n_steps  # stable-baselines3's NStepReplayBuffer and its per-sample discounts
        kwargs |= replay_buffer_kwargs(settings)
        super().__init__(
            PaperSACPolicy, env, learning_rate=settings.actor_lr, buffer_size=settings.buffer_size,
            learning_starts=settings.learning_starts, batch_size=settings.batch_size, tau=settings.tau,
            gamma=settings.gamma, train_freq=1, gradient_steps=settings.gradient_steps, ent_coef="auto",
            target_entropy=settings.target_entropy, seed=seed, device="cpu",
            policy_kwargs={"sac_settings": asdict(settings)}, **kwargs,
        )

    _fast: Any = None  # the gradient step (fpctl.learn.fast.FastUpdate), built at the first update

    def _setup_model(self) -> None:
        super()._setup_model()
        s = self.settings
        # Two learning rates (SB3 builds both optimisers with one); fused Adam where torch has it.
        self.actor.optimizer = _adam(self.actor.parameters(), s.actor_lr)
        self.critic.optimizer = _adam(self.critic.parameters(), s.critic_lr)
        self.ent_coef_optimizer = _adam([self.log_ent_coef], s.actor_lr)
        #: The averaged copy of the actor (``settings.actor_average`` > 0), or None: what is evaluated and exported.
        self.actor_average: Any = None
        if s.actor_average > 0.0:
            optimizer, self.actor.optimizer = self.actor.optimizer, None
            self.actor_average = copy.deepcopy(self.actor).requires_grad_(False)
            self.actor.optimizer = optimizer
            self._average_pairs = (list(self.actor_average.parameters()), list(self.actor.parameters()))

    def average_actor(self) -> None:
        """Move the averaged copy of the actor towards the actor, by ``settings.actor_average`` (after a
        gradient step; nothing without a copy). The training never reads the copy."""
        if self.actor_average is not None:
            with th.no_grad():
                th._foreach_lerp_(*self._average_pairs, self.settings.actor_average)

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """``gradient_steps`` of SAC's gradient step, then the averaged actor's moves (if any).

        With ``fast_update`` (the default) the step is :class:`fpctl.learn.fast.FastUpdate`'s:
        compiled where :meth:`~fpctl.learn.settings.SACSettings.compiles` says so for the
        gradient steps left in the current ``learn()``, else the same functions run eagerly
        (an uncompiled step is compiled once a later, longer ``learn()`` pays for it); either
        way in the format of :meth:`~fpctl.learn.settings.SACSettings.uses_bf16`. Where the
        compiled step cannot be built (one line on stderr), this and every later step of the
        model runs eagerly, from the same minibatch and noise. Without ``fast_update`` it is
        stable-baselines3's own ``SAC.train``, in float32: the reference the fast step is
        tested against.
        """
        if self.settings.fast_update:
            self._fast_steps(gradient_steps, batch_size)
        else:
            super().train(gradient_steps, batch_size)
        for _ in range(gradient_steps):
            self.average_actor()

    def _fast_steps(self, gradient_steps: int, batch_size: int) -> None:
        from fpctl.learn.fast import FastUpdate

        self.policy.set_training_mode(True)
        self._update_learning_rate(None)
        # Once the step is compiled, or could not be, nothing is left to decide; else: this step's update and
        # those to the end of the learn() (SB3 sets _total_timesteps).
        if self._fast is None or (not self._fast.compiled and self._compile_failure is None):
            compile = self._compile_failure is None and self.settings.compiles(
                self.settings.updates(self.num_timesteps - 1, int(getattr(self, "_total_timesteps", 0))))
            if self._fast is None or compile:
                self._fast = FastUpdate(self, compile=compile)
        stats = th.zeros(4)
        for _ in range(gradient_steps):
            stats += self._fast(batch_size)
        if self._fast.failure is not None:
            self._compile_failure = self._fast.failure
        self._log_update(gradient_steps, stats)

    def _log_update(self, gradient_steps: int, stats: th.Tensor) -> None:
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
