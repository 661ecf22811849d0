r"""CrossQ (Bhatt et al., ICLR 2024) on the paper's task, as ``sb3_contrib.CrossQ`` implements it.

CrossQ is SAC without target networks: the critics are batch renormalised and
evaluate the minibatch's states and next states in one forward pass, so that
the normalisation sees both distributions; the actor is updated every
``policy_delay`` critic updates. The algorithm and its gradient step are
sb3-contrib's, unchanged. :class:`PaperCrossQ` adds what an fpctl run needs:
the settings of ``rl/crossq.toml`` (:class:`~fpctl.learn.settings.CrossQSettings`),
two learning rates with CrossQ's Adam (``β₁ = 0.5``), the paper's actor widths,
the replay buffers of weight-conditioned training, and the run's hooks
(:class:`~fpctl.learn.hooks.RunHooks`: checkpoints are
:mod:`fpctl.learn.checkpoint`'s, never pickles).

The exported policy is the actor in evaluation mode, where each batch
renormalisation is an affine map of its running statistics,
:math:`x \mapsto (x - \mu) / \sqrt{\sigma^2 + \epsilon} \cdot s + b`. Each one
stands before a linear layer and is folded into it
(:func:`folded_actor`), which leaves a plain multilayer perceptron, written in
the format of every fpctl policy (:class:`~fpctl.learn.nets.PolicyNet` with
``norm = "none"``).
"""

from __future__ import annotations

from typing import Any

import torch as th
from sb3_contrib import CrossQ
from sb3_contrib.common.torch_layers import BatchRenorm
from torch import nn

from fpctl.learn.buffer import replay_buffer_kwargs
from fpctl.learn.hooks import RunHooks
from fpctl.learn.settings import CrossQSettings

__all__ = ["PaperCrossQ", "folded_actor"]


class PaperCrossQ(RunHooks, CrossQ):
    """sb3-contrib's CrossQ with the settings of ``rl/crossq.toml`` and an fpctl run's hooks.

    Parameters
    ----------
    env : gymnasium.Env
        The training environment.
    settings : CrossQSettings
        Hyperparameters.
    seed : int
        Seed of torch, numpy and the environment's action sampling.
    """

    def __init__(self, env: Any, settings: CrossQSettings | None = None, seed: int | None = None,
                 **kwargs: Any) -> None:
        if not isinstance(settings, CrossQSettings):
            raise TypeError("PaperCrossQ needs CrossQSettings")
        self.settings = settings
        kwargs.setdefault("verbose", 0)
        kwargs |= replay_buffer_kwargs(settings)
        policy_kwargs = {
            "net_arch": {"pi": [settings.hidden1, settings.hidden2, settings.hidden3],
                         "qf": settings.critic_widths()},
            "batch_norm_momentum": settings.bn_momentum, "renorm_warmup_steps": settings.bn_warmup,
            "optimizer_kwargs": {"betas": (settings.adam_beta1, 0.999)},
        }
        super().__init__(
            "MlpPolicy", env, learning_rate=settings.actor_lr, buffer_size=settings.buffer_size,
            learning_starts=settings.learning_starts, batch_size=settings.batch_size, gamma=settings.gamma,
            train_freq=1, gradient_steps=settings.gradient_steps, ent_coef="auto",
            target_entropy=settings.target_entropy, policy_delay=settings.policy_delay, seed=seed, device="cpu",
            policy_kwargs=policy_kwargs, **kwargs,
        )

    def _setup_model(self) -> None:
        super()._setup_model()
        s = self.settings
        # Two learning rates (sb3-contrib builds both optimisers with one), each with CrossQ's betas.
        betas = (s.adam_beta1, 0.999)
        self.actor.optimizer = th.optim.Adam(self.actor.parameters(), lr=s.actor_lr, betas=betas)
        self.critic.optimizer = th.optim.Adam(self.critic.parameters(), lr=s.critic_lr, betas=betas)
        self.ent_coef_optimizer = th.optim.Adam([self.log_ent_coef], lr=s.actor_lr)


def folded_actor(actor: Any) -> tuple[list[nn.Linear], nn.Linear]:
    """The hidden linear layers and the ``mu`` head of a CrossQ actor in evaluation mode, with each batch
    renormalisation folded into the linear layer after it (the ReLUs between are unchanged).

    A renormalisation in evaluation mode is ``x * a + c`` with ``a = s / sqrt(var + eps)`` and
    ``c = b - mean * a``; the linear layer after it, ``W x + w``, becomes ``(W a) x + (W c + w)``.
    """
    pending: tuple[th.Tensor, th.Tensor] | None = None
    layers = []
    for module in [*actor.latent_pi, actor.mu]:
        if isinstance(module, BatchRenorm):
            a = module.scale.detach() / th.sqrt(module.ra_var + module.eps)
            pending = (a, module.bias.detach() - module.ra_mean * a)
        elif isinstance(module, nn.Linear):
            w, b = module.weight.detach(), module.bias.detach()
            if pending is not None:
                a, c = pending
                w, b = w * a, b + module.weight.detach() @ c
                pending = None
            out = nn.Linear(module.in_features, module.out_features)
            with th.no_grad():
                out.weight.copy_(w)
                out.bias.copy_(b)
            layers.append(out)
        elif not isinstance(module, nn.ReLU):
            raise TypeError(f"a CrossQ actor of {type(module).__name__} layers cannot be folded")
    if pending is not None:
        raise TypeError("a CrossQ actor whose last batch renormalisation has no linear layer after it")
    return layers[:-1], layers[-1]
