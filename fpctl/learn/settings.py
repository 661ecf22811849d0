"""The learned agents' hyperparameters (``rl/sac.toml``, ``rl/crossq.toml``), validated like the task config;
no torch needed."""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np

from fpctl.config import Settings, load_settings, param
from fpctl.resources import shipped

__all__ = ["ALGORITHMS", "COMPILE_PAYBACK", "NOT_CROSSQ", "CrossQSettings", "SACSettings", "load_agent_settings",
           "load_sac_settings"]

#: Gradient steps after which compiling the step of fpctl.learn.fast has paid for itself, in each number
#: format: the compile's time over the time it saves per step, measured (docs/decisions.rst, "When the step
#: compiles"). A count of steps, not seconds, so that the decision is the same on a fast CPU and a slow one.
COMPILE_PAYBACK = MappingProxyType({"bfloat16": 25_000, "float32": 100_000})


@dataclass(frozen=True)
class SACSettings(Settings):
    """SAC hyperparameters (``rl/sac.toml``); defaults are the paper's (task §9)."""

    _name = "sac"
    steps: int = param(300_000, "steps", "Environment steps of training.", lo=1, hi=100_000_000)
    hidden1: int = param(256, "", "Width of the first hidden layer (LayerNorm, ReLU).", lo=1, hi=4096)
    hidden2: int = param(256, "", "Width of the second hidden layer (LayerNorm, ReLU).", lo=1, hi=4096)
    hidden3: int = param(128, "", "Width of the third hidden layer (ReLU).", lo=1, hi=4096)
    actor_lr: float = param(3e-4, "", "Adam learning rate of the actor (and of the entropy coefficient).",
                         lo=0.0, lo_open=True, hi=1.0)
    critic_lr: float = param(1e-3, "", "Adam learning rate of the critics.", lo=0.0, lo_open=True, hi=1.0)
    target_entropy: float = param(-2.0, "nats", "Target entropy of the automatic temperature.", lo=-100.0, hi=100.0)
    buffer_size: int = param(300_000, "transitions", "Replay buffer size.", lo=1, hi=100_000_000)
    batch_size: int = param(256, "", "Minibatch size.", lo=1, hi=65536)
    tau: float = param(0.005, "", "Polyak coefficient of the target critics.", lo=0.0, hi=1.0)
    gamma: float = param(0.99, "", "Discount factor.", lo=0.0, hi=1.0)
    y_err_gain: float = param(1.0, "", "Factor on the observation's height error as the agent reads it (the "
                              "networks' input; the task's observation is unchanged, and the exported policy "
                              "records it as input_scale): y_err is in metres, 0.05 at 5 cm off, beside inputs of "
                              "order 1.", lo=0.0, lo_open=True, hi=1000.0)
    reward_scale: float = param(1.0, "", "Factor on the reward SAC learns from (fpctl.env.RewardScale; the logs and "
                                "evaluations keep the task's): positive, so the unregularised optimum is the "
                                "paper's; it weighs the reward against the entropy bonus.", lo=0.0, lo_open=True,
                                hi=1e6)
    reward_shift: float = param(0.0, "", "A constant subtracted from every reward SAC learns from, before "
                                "reward_scale (fpctl.env.RewardScale; the logs and evaluations keep the task's): "
                                "episodes end only by truncation, which bootstraps, so every value moves by "
                                "reward_shift / (1 − γ) and the optimum is the paper's; 8, the contact bonus, "
                                "centres the values the critics fit in contact.", lo=-1e6, hi=1e6)
    height_potential: float = param(0.0, "", "Potential-based shaping of the height term (fpctl.env.HeightPotential; "
                                    "the logs and evaluations keep the task's reward): SAC learns from R + γΦ(s') − Φ(s), "
                                    "Φ = height_potential · r_y / (1 − γ), the value of holding the current height. "
                                    "0 is the paper's reward; any value leaves the optimal policy the paper's.",
                                    lo=0.0, hi=1000.0)
    height_penalty: float = param(0.0, "", "A departure from the paper's reward, in what SAC learns from only "
                                  "(fpctl.env.HeightPenalty; the logs and evaluations keep the task's): "
                                  "-height_penalty · w_p · |y_err| more per step, which moves the optimum towards "
                                  "the target height. 0 is the paper's reward.", lo=0.0, hi=1000.0)
    force_penalty: float = param(0.0, "", "A departure from the paper's reward, in what SAC learns from only "
                                 "(fpctl.env.ForcePenalty; the logs and evaluations keep the task's): "
                                 "-force_penalty · w_F · |F_x - F_x*| more per step in contact, which moves the "
                                 "optimum towards the target force. 0 is the paper's reward.", lo=0.0, hi=1000.0)
    n_steps: int = param(1, "steps", "Steps of reward in the critics' target: 1 is the paper's one-step target; "
                         "n > 1 the n-step return (stable-baselines3's NStepReplayBuffer), which carries the "
                         "height term n times faster along the wall.", lo=1, hi=100)
    learning_starts: int = param(1000, "steps", "Random-action steps before the first update (paper: not stated).",
                              lo=0)
    gradient_steps: int = param(1, "", "Gradient steps per environment step.", lo=1, hi=100)
    curriculum: bool = param(True, "", "Near-wall starts with probability init.curriculum_prob (training only).")
    eval_every: int = param(5000, "steps", "Greedy evaluation period (Fig. 5).", lo=1)
    eval_episodes: int = param(5, "", "Episodes of each greedy evaluation during training (seeds 1000..).", lo=1)
    checkpoint_every: int = param(10_000, "steps", "Checkpoint period (model, optimisers, replay buffer).", lo=1)
    threads: int = param(1, "", "torch threads per training process.", lo=1, hi=256)
    conditioned: bool = param(False, "", "Weight-conditioned training: w_p appended to the observation "
                           "(fpctl.env.WeightConditioned) and drawn per episode from [w_p_low, w_p_high].")
    w_p_low: float = param(0.1, "", "Lowest position weight drawn in conditioned training.", lo=0.0, hi=1.0)
    w_p_high: float = param(0.9, "", "Highest position weight drawn in conditioned training.", lo=0.0, hi=1.0)
    relabel: float = param(0.0, "", "Conditioned training: the fraction of each minibatch given a new w_p, drawn "
                        "uniformly from [w_p_low, w_p_high], with the reward recomputed for it (exact: the "
                        "reward is affine in w_p). 0 trains on the weights the episodes were played with.",
                        lo=0.0, hi=1.0)
    residual: str = param("", "", "A base controller the agent corrects (a controller's name, e.g. hybrid, with "
                          "its shipped settings for the arm): the action applied is the base's plus "
                          "residual_scale times the agent's (fpctl.env.ResidualAction), and the agent reads the "
                          "base's action after the task's observation. Empty: no base, the paper's agent.")
    residual_scale: float = param(0.3, "", "With residual: the largest correction, as a fraction of each joint's "
                                  "effort limit.", lo=0.0, lo_open=True, hi=2.0)
    fast_update: bool = param(True, "", "The gradient step of fpctl.learn.fast (the critic and actor losses as "
                              "two functions of the weights, the same step as stable-baselines3's), compiled as "
                              "compile says, else run eagerly. false: stable-baselines3's own SAC.train, in "
                              "float32 (the reference the fast step is tested against; slower).")
    compile: bool | str = param("auto", "", "With fast_update: torch.compile the step (true), never (false), or "
                                "'auto': compile when the run has more gradient steps left than COMPILE_PAYBACK, "
                                f"{COMPILE_PAYBACK['bfloat16']:,} in bfloat16 and {COMPILE_PAYBACK['float32']:,} "
                                "in float32: the compile (about 35 s with an empty "
                                "cache) over the 1.3 ms and 0.3 ms the compiled step saved per step, measured "
                                "on a Sapphire Rapids (docs/decisions.rst, 'When the step compiles').",
                                choices=("auto",))
    bf16: bool | str = param("auto", "", "Mixed precision: the networks' forward passes in bfloat16 (torch.autocast; "
                             "weights, optimiser states and losses stay float32). 'auto': only where the CPU "
                             "multiplies bfloat16 natively (AMX, fpctl.cpu.native_bf16); elsewhere bfloat16 is "
                             "several times slower than float32.", choices=("auto",))
    float32_heads: bool = param(False, "", "In bfloat16 (fast_update's step): the networks' last layers (the critics' "
                                "Q, the actor's mean and log-std) multiply in float32, so that Q is not rounded to "
                                "bfloat16's 8 bits (a step of 4 at the Q of about 700 in contact). No effect in "
                                "float32.")
    actor_average: float = param(0.0, "", "Polyak rate of an averaged copy of the actor, moved towards the actor "
                                 "after every gradient step; the greedy evaluations and the exported policy are "
                                 "that copy's, the training is unchanged (evals.csv also logs the actor as trained, "
                                 "in columns actor_return, actor_pos_error and so on). 0: no copy, the actor as "
                                 "trained. 2e-4 averages over about 5,000 updates.", lo=0.0, hi=1.0)

    def uses_bf16(self) -> bool:
        """Whether this process trains in bfloat16: ``bf16``, with ``"auto"`` decided by the CPU.

        The one place ``bf16`` is resolved (the gradient steps of
        :mod:`fpctl.learn.fast` and :class:`fpctl.learn.sac.PaperSAC` ask it).

        Returns
        -------
        bool
            False without ``fast_update`` (stable-baselines3's step is float32); else ``bf16``
            if it is true or false, and for ``"auto"`` :func:`fpctl.cpu.native_bf16` (the CPU has AMX).

        Examples
        --------
        >>> SACSettings(bf16=False).uses_bf16(), SACSettings(bf16=True).number_format()
        (False, 'bfloat16')
        """
        if not self.fast_update:
            return False  # stable-baselines3's step computes in float32
        if self.bf16 == "auto":
            from fpctl.cpu import native_bf16

            return native_bf16()
        return bool(self.bf16)

    def input_scale(self, obs_dim: int) -> np.ndarray:
        """The factors on the ``obs_dim`` numbers the networks read: :attr:`y_err_gain` on the height
        error (:class:`fpctl.observation.Layout`), 1 elsewhere (a conditioned policy's ``w_p`` included).

        >>> SACSettings(y_err_gain=10.0).input_scale(9).tolist()
        [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 10.0, 1.0, 1.0]
        """
        from fpctl.observation import Layout

        scale = np.ones(obs_dim)
        scale[Layout.of(self.task_inputs(obs_dim)).y_err] = self.y_err_gain
        return scale

    def task_inputs(self, obs_dim: int) -> int:
        """How many of the ``obs_dim`` numbers the networks read are the task's observation (``2 n + 5``, first):
        less a conditioned policy's ``w_p`` (last) and a residual agent's base action (``n`` numbers, after the
        task's: ``obs_dim = 3 n + 5``).

        >>> SACSettings(residual="hybrid").task_inputs(11), SACSettings(conditioned=True).task_inputs(10)
        (9, 9)
        """
        n = obs_dim - int(self.conditioned)
        return 2 * (n - 5) // 3 + 5 if self.residual else n

    def number_format(self) -> str:
        """The format of the networks' products on this CPU, ``"bfloat16"`` or ``"float32"`` (:meth:`uses_bf16`)."""
        return "bfloat16" if self.uses_bf16() else "float32"

    def updates(self, done_steps: int, total_steps: int) -> int:
        """Gradient steps of a run from environment step ``done_steps`` to ``total_steps``.

        ``gradient_steps`` of them after every environment step past ``learning_starts``.

        Examples
        --------
        >>> SACSettings(learning_starts=1000).updates(0, 3000)
        2000
        """
        return max(0, total_steps - max(done_steps, self.learning_starts)) * self.gradient_steps

    def compiles(self, gradient_steps: int) -> bool:
        """Whether the gradient step is compiled for a run with ``gradient_steps`` of them still to do.

        The one place ``compile`` is resolved. Only the step of ``fast_update``
        compiles; ``"auto"`` compiles when ``gradient_steps`` exceeds the
        :data:`COMPILE_PAYBACK` of the run's :meth:`number_format`.

        Examples
        --------
        >>> s = SACSettings(bf16=False)
        >>> s.compiles(COMPILE_PAYBACK["float32"]), s.compiles(COMPILE_PAYBACK["float32"] + 1)
        (False, True)
        >>> SACSettings(compile=True, fast_update=False).compiles(10**6)
        False
        """
        if not self.fast_update:
            return False
        if self.compile == "auto":
            return gradient_steps > COMPILE_PAYBACK[self.number_format()]
        return bool(self.compile)

    def _check(self) -> None:
        if self.w_p_low > self.w_p_high:
            self._fail("w_p_high", f"must be >= w_p_low ({self.w_p_low:g}), got {self.w_p_high:g}")
        if self.relabel > 0 and not self.conditioned:
            self._fail("relabel", f"needs conditioned = true (w_p must be in the observation), got {self.relabel:g}")
        if self.height_potential > 0 and self.gamma >= 1.0:
            self._fail("height_potential", f"needs a discount below 1 (Φ is the discounted value of the height term), "
                                           f"got gamma = {self.gamma:g}")
        if self.float32_heads and not self.fast_update:
            self._fail("float32_heads", "needs fast_update = true (stable-baselines3's step computes in float32)")
        if self.bf16 is True and not self.fast_update:
            self._fail("bf16", "true needs fast_update = true (stable-baselines3's step computes in float32); "
                               "give false or 'auto'")
        if self.residual and self.conditioned:
            self._fail("residual", "a weight-conditioned residual agent is not supported: give one of residual "
                                   "and conditioned")
        if self.n_steps > 1 and self.relabel > 0:
            self._fail("n_steps", f"n-step returns cannot be relabelled with new weights: give relabel = 0, or "
                                  f"n_steps = 1 (got {self.n_steps})")


#: The SAC settings a CrossQ run does not read, at their defaults there: its step is sb3-contrib's (no target
#: networks, nothing compiled, float32), one-step, without an averaged actor.
NOT_CROSSQ = ("tau", "fast_update", "compile", "bf16", "float32_heads", "actor_average", "n_steps")


@dataclass(frozen=True)
class CrossQSettings(SACSettings):
    """CrossQ hyperparameters (``rl/crossq.toml``): Bhatt et al., ICLR 2024, as ``sb3_contrib.CrossQ`` has it.

    The task, the reward, the curriculum, the budget and the logs are SAC's (:class:`SACSettings`, whose
    fields it keeps but those of :data:`NOT_CROSSQ`, which must stay at their defaults). The critics are
    batch renormalised, without target networks, and wider; the actor has the paper's three widths, batch
    renormalised instead of layer-normalised.
    """

    _name = "crossq"
    hidden1: int = param(256, "", "Width of the first hidden layer of the actor (and by default of the critics), "
                         "batch renormalised, ReLU.", lo=1, hi=4096)
    hidden2: int = param(256, "", "Width of the second hidden layer, likewise.", lo=1, hi=4096)
    hidden3: int = param(128, "", "Width of the third hidden layer, likewise.", lo=1, hi=4096)
    actor_lr: float = param(1e-3, "", "Adam learning rate of the actor (and of the entropy coefficient): CrossQ's.",
                            lo=0.0, lo_open=True, hi=1.0)
    critic_lr: float = param(1e-3, "", "Adam learning rate of the critics: CrossQ's.", lo=0.0, lo_open=True, hi=1.0)
    critic_width: int = param(0, "", "0: the critics have the paper's three widths (hidden1-3), batch "
                              "renormalised; n > 0: two layers of n, as the CrossQ paper's (2048) and sb3-contrib's "
                              "default (1024), which cost several times SAC's time per update on a CPU.", lo=0,
                              hi=4096)
    policy_delay: int = param(3, "updates", "Critic updates per update of the actor and the temperature.", lo=1,
                              hi=100)
    bn_momentum: float = param(0.01, "", "Batch renormalisation: the rate of its running statistics.", lo=0.0,
                               lo_open=True, hi=1.0)
    bn_warmup: int = param(100_000, "updates", "Batch renormalisation: updates that normalise by the batch's "
                           "statistics alone before the running ones renormalise them.", lo=0, hi=100_000_000)
    adam_beta1: float = param(0.5, "", "Adam's first-moment decay of every optimiser: CrossQ's 0.5 (Adam's own "
                              "default is 0.9).", lo=0.0, hi=1.0, hi_open=True)

    def critic_widths(self) -> list[int]:
        """The critics' hidden widths (:attr:`critic_width`)."""
        if self.critic_width:
            return [self.critic_width, self.critic_width]
        return [self.hidden1, self.hidden2, self.hidden3]

    def uses_bf16(self) -> bool:
        """False: sb3-contrib's step computes in float32."""
        return False

    def compiles(self, gradient_steps: int) -> bool:
        """False: sb3-contrib's step is not compiled."""
        return False

    def _check(self) -> None:
        super()._check()
        base = SACSettings()
        for name in NOT_CROSSQ:
            if getattr(self, name) != getattr(base, name):
                self._fail(name, f"does not apply to CrossQ (sb3-contrib's step: no target networks, float32, "
                                 f"uncompiled, one-step, no averaged actor); leave it at {getattr(base, name)!r}")


#: The learned agents ``fpctl train --algo`` trains: their settings and where their shipped settings are.
ALGORITHMS = MappingProxyType({"sac": (SACSettings, "sac.toml"), "crossq": (CrossQSettings, "crossq.toml")})


def load_agent_settings(algo: str, source: Any = None) -> SACSettings:
    """The settings of the learned agent ``algo`` (:data:`ALGORITHMS`) from ``rl/<algo>.toml`` (default), a
    path or a dict."""
    if algo not in ALGORITHMS:
        from fpctl.config import ConfigError

        raise ConfigError(f"--algo: must be one of {', '.join(ALGORITHMS)}, got {algo!r}")
    cls, file = ALGORITHMS[algo]
    if source is None:
        path = shipped("rl", file)
        source = path if path.is_file() else {}
    settings, _ = load_settings(cls, source, algo)
    return settings  # type: ignore[return-value]


def load_sac_settings(source: Any = None) -> SACSettings:
    """:class:`SACSettings` from ``rl/sac.toml`` (default), a path or a dict."""
    return load_agent_settings("sac", source)
