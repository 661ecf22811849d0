"""The paper's networks: one trunk for the actor and the critics, and the exported actor.

Section 3.4 of the paper: ``Linear → LayerNorm → ReLU``, twice, then
``Linear → ReLU``. Training (:class:`~fpctl.learn.sac.PaperSACPolicy`) and the
exported policy (:class:`PolicyNet`) build the same trunk here, so a trained
actor's weights load into the policy one to one:

>>> from fpctl.learn.nets import PolicyNet
>>> net = PolicyNet(9, 2, (256, 256, 128))
>>> sorted(net.state_dict())[:2]
['latent.0.bias', 'latent.0.weight']

One action is a batch of one: a few small products, fastest on one thread.
:meth:`PolicyNet.act` computes on :data:`INFERENCE_THREADS` torch threads and
puts the process's setting back after, so code beside it that uses torch keeps
its own:

>>> import numpy as np, torch
>>> before = torch.get_num_threads()
>>> net.act(np.zeros(9)).shape
(2,)
>>> torch.get_num_threads() == before
True
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import torch as th
from torch import nn

__all__ = ["INFERENCE_THREADS", "LAYER_NORM_EPS", "NORMS", "PolicyNet", "hidden", "torch_threads", "trunk"]

#: The trunks a policy may have: the paper's (``"layer_norm"``), or a plain one (``"none"``: a CrossQ actor,
#: its batch renormalisations folded into its linear layers, :func:`fpctl.learn.crossq.folded_actor`).
NORMS = ("layer_norm", "none")

#: The LayerNorm's epsilon (torch's default), recorded in every exported policy's description.
LAYER_NORM_EPS = 1e-5
#: Torch threads for one action of :meth:`PolicyNet.act` and for reading a policy's weights
#: (:func:`fpctl.learn.policy.load_policy`); ``None``: the process's setting. On a machine whose cores are
#: busy, torch's default of one thread per core made each action wait for threads that were not running
#: (measured: SAC episodes 6-31x slower, ``benchmarks/sac_inference.py``).
INFERENCE_THREADS: int | None = 1


def hidden(settings: Any) -> tuple[int, int, int]:
    """The three hidden widths of :class:`~fpctl.learn.settings.SACSettings`."""
    return (settings.hidden1, settings.hidden2, settings.hidden3)


@contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """Within the block torch computes on ``n`` threads; the process's setting is put back after.

    ``None``, or the number already set, changes nothing. Setting the number costs
    a fraction of a microsecond; the setting is the process's, so a thread of the
    same process that runs torch meanwhile computes on ``n`` threads too.
    """
    before = th.get_num_threads()
    if n is None or n == before:
        yield
        return
    th.set_num_threads(n)
    try:
        yield
    finally:
        th.set_num_threads(before)


def trunk(in_dim: int, widths: tuple[int, int, int], norm: str = "layer_norm") -> nn.Sequential:
    """The paper's trunk: two LayerNorm-ReLU layers and a ReLU layer, of ``widths``; with ``norm = "none"``,
    three Linear-ReLU layers."""
    h1, h2, h3 = widths
    if norm == "none":
        return nn.Sequential(nn.Linear(in_dim, h1), nn.ReLU(), nn.Linear(h1, h2), nn.ReLU(), nn.Linear(h2, h3),
                             nn.ReLU())
    if norm != "layer_norm":
        raise ValueError(f"norm must be one of {', '.join(NORMS)}, got {norm!r}")
    return nn.Sequential(
        nn.Linear(in_dim, h1), nn.LayerNorm(h1, eps=LAYER_NORM_EPS), nn.ReLU(),
        nn.Linear(h1, h2), nn.LayerNorm(h2, eps=LAYER_NORM_EPS), nn.ReLU(),
        nn.Linear(h2, h3), nn.ReLU(),
    )


class PolicyNet(nn.Module):
    """The paper's actor without stable-baselines3: trunk, ``μ`` head; the action is ``tanh(μ)``. ``norm``:
    the trunk's (:data:`NORMS`)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, int, int], norm: str = "layer_norm") -> None:
        super().__init__()
        self.latent = trunk(obs_dim, hidden, norm)
        self.norm = norm
        self.mu = nn.Linear(hidden[2], act_dim)
        self.obs_dim, self.act_dim, self.hidden = obs_dim, act_dim, tuple(hidden)
        #: Factors on the observation before the trunk (the policy description's ``input_scale``; ones).
        self.input_scale = np.ones(obs_dim)

    def forward(self, obs: th.Tensor) -> th.Tensor:
        return th.tanh(self.mu(self.latent(obs)))

    @th.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic action in ``[-1, 1]`` for one observation (numpy in, numpy out), computed on
        :data:`INFERENCE_THREADS` torch threads (:func:`torch_threads`)."""
        x = th.as_tensor(np.asarray(obs * self.input_scale, dtype=np.float32)).reshape(1, -1)
        with torch_threads(INFERENCE_THREADS):
            return self.forward(x)[0].numpy().astype(np.float64)
