"""The paper's networks: one trunk for the actor and the critics, and the exported actor.

Section 3.4 of the paper: ``Linear → LayerNorm → ReLU``, twice, then
``Linear → ReLU``. Training (:class:`~fpctl.learn.sac.PaperSACPolicy`) and the
exported policy (:class:`PolicyNet`) build the same trunk here, so a trained
actor's weights load into the policy one to one:

>>> from fpctl.learn.nets import PolicyNet
>>> net = PolicyNet(9, 2, (256, 256, 128))
>>> sorted(net.state_dict())[:2]
['latent.0.bias', 'latent.0.weight']
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from torch import nn

__all__ = ["PolicyNet", "hidden", "trunk"]


def hidden(settings: Any) -> tuple[int, int, int]:
    """The three hidden widths of :class:`~fpctl.learn.settings.SACSettings`."""
    return (settings.hidden1, settings.hidden2, settings.hidden3)


def trunk(in_dim: int, widths: tuple[int, int, int]) -> nn.Sequential:
    """The paper's trunk: two LayerNorm-ReLU layers and a ReLU layer, of ``widths``."""
    h1, h2, h3 = widths
    return nn.Sequential(
        nn.Linear(in_dim, h1), nn.LayerNorm(h1), nn.ReLU(),
        nn.Linear(h1, h2), nn.LayerNorm(h2), nn.ReLU(),
        nn.Linear(h2, h3), nn.ReLU(),
    )


class PolicyNet(nn.Module):
    """The paper's actor without stable-baselines3: trunk, ``μ`` head; the action is ``tanh(μ)``."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, int, int]) -> None:
        super().__init__()
        self.latent = trunk(obs_dim, hidden)
        self.mu = nn.Linear(hidden[2], act_dim)
        self.obs_dim, self.act_dim, self.hidden = obs_dim, act_dim, tuple(hidden)
        #: Factors on the observation before the trunk (the policy description's ``input_scale``; ones).
        self.input_scale = np.ones(obs_dim)

    def forward(self, obs: th.Tensor) -> th.Tensor:
        return th.tanh(self.mu(self.latent(obs)))

    @th.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic action in ``[-1, 1]`` for one observation (numpy in, numpy out)."""
        x = th.as_tensor(np.asarray(obs * self.input_scale, dtype=np.float32)).reshape(1, -1)
        return self.forward(x)[0].numpy().astype(np.float64)
