r"""SAC's gradient step as two compiled graphs: the losses written as functions of the weights.

stable-baselines3's ``SAC.train`` runs each gradient step as some hundred small
PyTorch operations, and on a CPU most of its time is the cost of launching them,
not arithmetic. Here the same step is two functions of plain tensors, the critic
loss and the actor loss, each compiled once with ``torch.compile`` (its
backward pass too) so that the element-wise work between the matrix products is
fused, when the run is long enough to pay the compile back
(:meth:`~fpctl.learn.settings.SACSettings.compiles`); the matrix products run in
bfloat16 where the settings say so (by default only on a CPU with AMX,
:meth:`~fpctl.learn.settings.SACSettings.uses_bf16`). The weights stay the
stable-baselines3 modules' own parameters, updated by their own (fused) Adam
optimisers, so checkpoints and the exported policy do not change.

The step is stable-baselines3's, in its order and with its numbers:

1. the actor samples :math:`a_\pi, \log\pi` at the minibatch's states (noise
   :math:`\epsilon_1`) and, without gradients, at the next states (:math:`\epsilon_2`);
2. the critics regress on :math:`r + \gamma (1-d)(\min_j \bar Q_j(s', a') - \alpha\log\pi(a'|s'))`
   with the temperature :math:`\alpha = e^{\log\alpha}` of before this step;
3. the actor minimises :math:`\alpha\log\pi - \min_j Q_j(s, a_\pi)` through the
   critics as just updated;
4. :math:`\log\alpha` follows :math:`-(\log\pi + \bar{\mathcal H})`;
5. the target critics move by Polyak averaging.

Stable-baselines3 updates :math:`\log\alpha` first, but nothing else in the step
reads its new value, and the actor's weights are unchanged until step 3: the
order here gives the same numbers (``tests/test_sac.py`` checks one step against
stable-baselines3's own in float32, to 1e-5).
"""

from __future__ import annotations

import copy
import math
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from torch.nn import functional as F

__all__ = ["FastUpdate", "actor_params", "critic_params", "private_compile_cache"]

_LOG_STD = (-20.0, 2.0)  # stable-baselines3's clamp of the actor's log standard deviation
_EPS = 1e-6  # and its epsilon in the tanh correction
_HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)


def _linear_ln(seq: Any) -> list[th.Tensor]:
    """The parameters of a trunk (:func:`fpctl.learn.nets.trunk`) in the order :func:`_trunk` reads them."""
    idx = (0, 1, 3, 4, 6)
    return [t for i in idx for t in (seq[i].weight, seq[i].bias)]


def actor_params(actor: Any) -> list[th.Tensor]:
    """stable-baselines3 actor's parameters: trunk, ``mu``, ``log_std``."""
    return _linear_ln(actor.latent_pi) + [actor.mu.weight, actor.mu.bias, actor.log_std.weight, actor.log_std.bias]


def critic_params(critic: Any) -> list[th.Tensor]:
    """Both critics' parameters, one after the other: trunk, head."""
    return [t for q in critic.q_networks for t in _linear_ln(q) + [q[8].weight, q[8].bias]]


def _layers(p: list[th.Tensor], n: int) -> list[th.Tensor]:
    """The flat list of several networks' parameters (``n`` each, network after network) as ``n`` stacked
    tensors, ``[networks, ...]``: one batched matrix product per layer for all of them."""
    return [th.stack(p[i::n]) for i in range(n)]


def _dense(x: th.Tensor, w: th.Tensor, b: th.Tensor) -> th.Tensor:
    return th.baddbmm(b.unsqueeze(1), x, w.transpose(1, 2))


def _trunk(w: list[th.Tensor], x: th.Tensor) -> th.Tensor:
    for k in (0, 4):
        x = _dense(x, w[k], w[k + 1])
        x = F.relu(F.layer_norm(x, (x.shape[-1],)) * w[k + 2].unsqueeze(1) + w[k + 3].unsqueeze(1))
    return F.relu(_dense(x, w[8], w[9]))


def _head(x: th.Tensor, w: th.Tensor, b: th.Tensor, float32: bool) -> th.Tensor:
    """A network's last layer, its output in float32: multiplied in the surrounding autocast's format, or
    (``float32``) in float32 whatever that is, so that the output is not rounded to bfloat16's 8 bits."""
    if not float32:
        return _dense(x, w, b).float()
    with th.autocast("cpu", enabled=False):
        return _dense(x.float(), w, b)


def _sample_actions(p: list[th.Tensor], obs: th.Tensor, eps: th.Tensor,
                    heads32: bool = False) -> tuple[th.Tensor, th.Tensor]:
    """Squashed-Gaussian actions and their log-densities (stable-baselines3's formulas) of ``S`` actors
    stacked (one in training): ``obs`` ``[S, B, n_obs]``, ``eps`` ``[S, B, n_act]``; returns ``[S, B, n_act]``,
    ``[S, B, 1]``.
    ``heads32``: the mean and log-std layers in float32 (:func:`_head`)."""
    w = _layers(p, 14)
    z = _trunk(w, obs)
    mu = _head(z, w[10], w[11], heads32)
    log_std = _head(z, w[12], w[13], heads32).clamp(*_LOG_STD)
    std = log_std.exp()
    u = mu + eps * std
    a = th.tanh(u)
    logp = (-((u - mu) ** 2) / (2 * std**2) - log_std - _HALF_LOG_2PI).sum(-1, keepdim=True)
    return a, logp - th.log(1 - a**2 + _EPS).sum(-1, keepdim=True)


def _q(p: list[th.Tensor], obs: th.Tensor, act: th.Tensor, heads32: bool = False) -> th.Tensor:
    """The critics' ``Q(s, a)`` of each of the ``S`` stacks, ``[S, n_critics, B, 1]``; ``heads32``: the last layer in float32
    (:func:`_head`)."""
    w = _layers(p, 12)
    n = w[0].shape[0] // obs.shape[0]  # critics per stack
    x = th.cat([obs, act.to(obs.dtype)], -1).repeat_interleave(n, 0)
    q = _head(_trunk(w, x), w[10], w[11], heads32)
    return q.reshape(obs.shape[0], n, *q.shape[1:])


def critic_loss(cp: list[th.Tensor], tp: list[th.Tensor], ap: list[th.Tensor], obs: th.Tensor, act: th.Tensor,
                rew: th.Tensor, nobs: th.Tensor, dones: th.Tensor, eps2: th.Tensor, alpha: th.Tensor,
                gamma: float | th.Tensor, bf16: bool, heads32: bool = False) -> tuple[th.Tensor, th.Tensor]:
    """Σ_stacks 0.5 Σ_j mean (Q_j(s, a) - y)², the target ``y`` without gradients (``ap``, ``tp`` detached),
    and each stack's term (detached); ``S`` is 1 in training.

    ``bf16``: the products in bfloat16; ``heads32``: but the networks' last layers in float32 (the
    settings' ``float32_heads``).
    """
    with th.autocast("cpu", dtype=th.bfloat16, enabled=bf16):
        with th.no_grad():
            next_a, next_logp = _sample_actions(ap, nobs, eps2, heads32)
            next_q = _q(tp, nobs, next_a, heads32).min(1).values - alpha * next_logp
            target = rew + (1 - dones) * gamma * next_q
        current = _q(cp, obs, act, heads32)
    per_stack = 0.5 * ((current - target.unsqueeze(1)) ** 2).mean(dim=(2, 3)).sum(1)
    return per_stack.sum(), per_stack.detach()


def actor_loss(ap: list[th.Tensor], cp: list[th.Tensor], obs: th.Tensor, eps1: th.Tensor, alpha: th.Tensor,
               bf16: bool, heads32: bool = False) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    """Σ_stacks mean(α log π - min_j Q_j(s, a_π)) through the critics ``cp`` (detached); also each stack's
    loss and log π (detached); ``bf16``, ``heads32`` as :func:`critic_loss`'s."""
    with th.autocast("cpu", dtype=th.bfloat16, enabled=bf16):
        a, logp = _sample_actions(ap, obs, eps1, heads32)
        min_q = _q(cp, obs, a, heads32).min(1).values
    per_stack = (alpha * logp - min_q).mean(dim=(1, 2))
    return per_stack.sum(), per_stack.detach(), logp.detach()


def private_compile_cache() -> Path:
    """Point everything PyTorch's compiler writes at a folder only this user can write: ``<fpctl cache>/torch-inductor``.

    Inductor's cache holds pickled graphs and compiled shared libraries that later
    compiles load. Its default, ``<temp dir>/torchinductor_<user>``, is a name in a
    folder every user can write, so another account can create it first. Three
    things send files there:

    * ``TORCHINDUCTOR_CACHE_DIR`` unset: the graphs, the generated C++, its
      libraries and locks;
    * that variable set to the shared default by torch itself:
      ``torch._inductor.runtime.cache_dir_utils.cache_dir()`` writes it into the
      environment the first time it is called, which importing ``torch._dynamo``
      does (building any optimiser imports it), so a set variable alone does not
      show the user's choice;
    * the precompiled headers (``.h``, ``.h.gch``), whose folder
      ``torch._inductor.codecache`` fixes at import under the shared default
      whatever the variable says (``_HEADER_DIR``; torch 2.13).

    So the variable is set here unless it names another folder than torch's
    default (then it is the user's choice, and stays), and the headers' folder is
    moved into the chosen one (where a later torch no longer has ``_HEADER_DIR``,
    precompiled headers are switched off instead). Call it before anything imports
    ``torch._dynamo`` or ``torch._inductor`` (:class:`~fpctl.learn.sac.PaperSAC`
    does, first thing), or torch leaves an empty ``torchinductor_<user>`` folder
    behind. Returns the folder.
    """
    chosen = os.environ.get("TORCHINDUCTOR_CACHE_DIR")
    # Only a loaded torch._inductor can have set the variable; importing it here would set it.
    if chosen and "torch._inductor" in sys.modules:
        from torch._inductor.runtime.cache_dir_utils import default_cache_dir

        if os.path.abspath(chosen) == os.path.abspath(default_cache_dir()):
            chosen = None
    if chosen:
        path = Path(chosen)
    else:
        from fpctl._codegen import cache_dir

        path = cache_dir() / "torch-inductor"
        path.mkdir(parents=True, exist_ok=True, mode=0o700)
        os.chmod(path, 0o700)
        os.environ["TORCHINDUCTOR_CACHE_DIR"] = str(path)
    _headers_into(path)
    return path


def _workers_off_the_current_folder() -> None:
    """Keep the current folder off the import path of the Python processes Inductor starts.

    Inductor gives its compile workers and its probes of the CPU
    (``python -c ...``) a ``PYTHONPATH`` of this process's ``sys.path``
    (``torch._inductor.utils.python_subprocess_env``), unless
    ``TORCH_CUSTOM_PYTHONPATH`` says otherwise. ``sys.path`` can hold the current
    folder (``""`` under ``python -c`` or ``-m``, the folder itself where a
    ``module:Class`` controller was looked up there), and a ``ctypes.py`` or
    ``triton.py`` there would then be imported by those processes. So, unless the
    user has set it, the variable is set to ``sys.path`` without the current
    folder and without relative entries (read against the current folder);
    those processes import only torch and the standard library.
    """
    if "TORCH_CUSTOM_PYTHONPATH" in os.environ:
        return
    here = os.path.realpath(os.getcwd())
    keep = [p for p in sys.path if p and os.path.isabs(p) and os.path.realpath(p) != here]
    os.environ["TORCH_CUSTOM_PYTHONPATH"] = os.pathsep.join(dict.fromkeys(keep))


def _reason(exc: BaseException) -> str:
    """One line on why a compile failed: the compiler's own error (Dynamo wraps it), its first line."""
    seen = set()
    while getattr(exc, "inner_exception", None) is not None and id(exc) not in seen:
        seen.add(id(exc))
        exc = exc.inner_exception  # type: ignore[attr-defined]
    text = next((line.strip() for line in str(exc).splitlines() if line.strip()), "")
    reason = f"{type(exc).__name__}: {text}" if text else type(exc).__name__
    return reason if len(reason) <= 300 else reason[:297] + "..."


def _headers_into(path: Path) -> None:
    """Inductor's precompiled headers under ``path`` (see :func:`private_compile_cache`)."""
    from torch._inductor import codecache

    if hasattr(codecache, "_HEADER_DIR") and hasattr(codecache, "_HEADER_LOCK_DIR"):
        codecache._HEADER_DIR = str(path / "precompiled_headers")
        codecache._HEADER_LOCK_DIR = str(path / "precompiled_headers" / "locks")
    else:  # pragma: no cover - a torch that keeps its headers elsewhere: none, rather than a shared folder
        import torch._inductor.config

        torch._inductor.config.cpp_cache_precompile_headers = False


class FastUpdate:
    """The gradient step of a :class:`~fpctl.learn.sac.PaperSAC` (see the module's text).

    Parameters
    ----------
    model : PaperSAC
        Its networks, optimisers, temperature, replay buffer and settings (the number format,
        :meth:`~fpctl.learn.settings.SACSettings.uses_bf16`). The noise comes from torch's global
        generator and the minibatch from the buffer's ``sample``, as in stable-baselines3's ``train``.
    compile : bool
        ``torch.compile`` the two losses (the first steps then take some seconds
        to compile, tens of seconds with an empty cache; the compiled code is
        cached on disk by PyTorch, in :func:`private_compile_cache`). False runs
        the same functions eagerly. Which one a training run takes is
        :meth:`fpctl.learn.settings.SACSettings.compiles`'s decision.

    Notes
    -----
    A compiled step that cannot be built (no C++ compiler, a cache removed or
    corrupted under it, any error of ``torch.compile``, Dynamo or Inductor) does
    not end the training: the step runs eagerly instead, an uncompiled run's
    numbers, and one line on stderr says why (:attr:`failure`). Inductor compiles at the
    first call of each loss, forward at the call and backward at the first
    ``backward()``, so the actor's compile comes after the critics' Adam step has
    changed their weights and moments. The first compiled step (:meth:`attempt`)
    therefore starts from a copy of everything a step changes (weights,
    gradients, optimiser states, the generators of the minibatch and the noise)
    and, where it fails, puts it all back before the eager step runs: no half of
    a step is applied twice and the eager step draws the same minibatch and noise.
    The compile is not tried again.

    The loss functions take the networks' weights stacked on a leading axis (the
    two critics are one batched product per layer); the model's actor is a stack
    of one.
    """

    def __init__(self, model: Any, compile: bool = True) -> None:
        self.model = model
        self.actor = actor_params(model.actor)
        self.critic = critic_params(model.critic)
        self.target = critic_params(model.critic_target)
        #: Whether the products run in bfloat16 (the settings' ``bf16`` as resolved on this CPU).
        self.bf16 = model.settings.uses_bf16()
        #: Whether, in bfloat16, the networks' last layers multiply in float32 (the settings' ``float32_heads``).
        self.heads32 = self.bf16 and model.settings.float32_heads
        #: Whether the two losses are compiled (``compile``, and the compiled step could be built).
        self.compiled = bool(compile)
        #: Why the compiled step could not be built (it then runs eagerly); None when it could, or was not asked.
        self.failure: str | None = None
        self._built = False  # whether a compiled step has run to its end
        self.critic_loss, self.actor_loss = critic_loss, actor_loss
        if compile:
            _workers_off_the_current_folder()
            private_compile_cache()
            try:
                self.critic_loss = th.compile(critic_loss, dynamic=False)
                self.actor_loss = th.compile(actor_loss, dynamic=False)
            except Exception as exc:  # noqa: BLE001 - whatever stops the compile, the eager step runs
                self._fall_back(exc)

    def _fall_back(self, exc: BaseException) -> None:
        """The eager losses from now on, and the one line on stderr that says why."""
        self.compiled = False
        self.critic_loss, self.actor_loss = critic_loss, actor_loss
        self.failure = _reason(exc)
        print(f"fpctl: the compiled gradient step could not be built ({self.failure}); training goes on with "
              "the eager step", file=sys.stderr, flush=True)

    def _state(self) -> tuple[Any, ...]:
        """A copy of what a step changes: weights, gradients, optimiser states, the generators it draws from."""
        m = self.model
        params = [*self.actor, *self.critic, *self.target, m.log_ent_coef]
        optimisers = [m.actor.optimizer, m.critic.optimizer, m.ent_coef_optimizer]
        states = [{p: {k: v.clone() if isinstance(v, th.Tensor) else copy.deepcopy(v) for k, v in st.items()}
                   for p, st in o.state.items()} for o in optimisers]
        generators = (th.get_rng_state(), np.random.get_state())
        return params, [p.detach().clone() for p in params], [p.grad for p in params], optimisers, states, generators

    def _restore(self, saved: tuple[Any, ...]) -> None:
        """Everything :meth:`_state` copied, as it was."""
        params, values, grads, optimisers, states, (torch_rng, numpy_rng) = saved
        with th.no_grad():
            for p, v, g in zip(params, values, grads):
                p.copy_(v)
                p.grad = g
        for o, st in zip(optimisers, states):
            o.state.clear()
            o.state.update(st)
        th.set_rng_state(torch_rng)
        np.random.set_state(numpy_rng)

    def __call__(self, batch_size: int) -> th.Tensor:
        """One step on a minibatch of ``batch_size`` from the model's buffer; returns
        ``[alpha, alpha_loss, critic_loss, actor_loss]``.

        Eagerly where the compiled step could not be built (see the class's notes).
        """
        out = self.attempt(batch_size)
        return self._step(batch_size) if out is None else out

    def attempt(self, batch_size: int) -> th.Tensor | None:
        """One step as :meth:`__call__` takes it, or ``None`` where the compiled step could not be built.

        ``None`` leaves the model, its optimisers and the generators as they
        were before the call (nothing of the step is applied), and this object
        eager from then on (:attr:`compiled` false, :attr:`failure` why).
        """
        if not self.compiled or self._built:
            return self._step(batch_size)
        saved = self._state()
        try:
            out = self._step(batch_size)
        except Exception as exc:  # noqa: BLE001 - compiling is the one difference from the eager step
            self._restore(saved)
            self._fall_back(exc)
            return None
        self._built = True
        return out

    def _step(self, batch_size: int) -> th.Tensor:
        m = self.model
        d = m.replay_buffer.sample(batch_size)
        obs = d.observations.float().unsqueeze(0)  # as SB3's feature extractor; a stack of one network
        nobs = d.next_observations.float().unsqueeze(0)
        act, rew, dones = (getattr(d, k).float().unsqueeze(0) for k in ("actions", "rewards", "dones"))
        # An n-step buffer gives each sample its own discount (gamma^k, k <= n); a one-step buffer, gamma.
        gamma = float(m.gamma) if d.discounts is None else d.discounts.float().unsqueeze(0)
        shape = (1, batch_size, m.action_space.shape[0])
        # The noise of both samples, in stable-baselines3's order and from its generator calls.
        eps1 = th.empty(shape).normal_()
        eps2 = th.empty(shape).normal_()
        log_alpha = m.log_ent_coef.detach().reshape(1, 1, 1)
        alpha = th.exp(log_alpha)
        c_loss, c_losses = self.critic_loss(self.critic, [p.detach() for p in self.target],
                                            [p.detach() for p in self.actor], obs, act, rew, nobs, dones, eps2,
                                            alpha, gamma, self.bf16, self.heads32)
        m.critic.optimizer.zero_grad(set_to_none=True)
        c_loss.backward()
        m.critic.optimizer.step()
        a_loss, a_losses, logp = self.actor_loss(self.actor, [p.detach() for p in self.critic], obs, eps1, alpha,
                                                 self.bf16, self.heads32)
        m.actor.optimizer.zero_grad(set_to_none=True)
        a_loss.backward()
        m.actor.optimizer.step()
        with th.no_grad():
            # The temperature's loss -mean(log_alpha (log_pi + H)) and its gradient, written out.
            drive = (logp + float(m.target_entropy)).mean(dim=(1, 2))[0]
            m.log_ent_coef.grad = -drive.reshape(m.log_ent_coef.shape).clone()
            m.ent_coef_optimizer.step()
            th._foreach_lerp_(self.target, self.critic, float(m.tau))
            return th.stack([alpha.reshape(()), -(log_alpha.reshape(()) * drive), c_losses[0], a_losses[0]])
