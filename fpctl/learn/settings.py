"""SAC's hyperparameters (``rl/sac.toml``), validated like the task config; no torch needed."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from fpctl.config import Settings, load_settings, param
from fpctl.resources import shipped

__all__ = ["SACSettings", "load_sac_settings"]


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
    fast_update: bool = param(True, "", "The gradient step as two compiled graphs (fpctl.learn.fast: torch.compile "
                           "of the critic and actor losses, the same step as stable-baselines3's); false: the "
                           "eager step of fpctl.learn.sac.PaperSAC.train.")
    bf16: bool = param(False, "", "Mixed precision: the networks' forward passes in bfloat16 (torch.autocast; "
                    "weights, optimiser states and losses stay float32). Uses AMX/AVX-512-BF16 where present.")

    def _check(self) -> None:
        if self.w_p_low > self.w_p_high:
            self._fail("w_p_high", f"must be >= w_p_low ({self.w_p_low:g}), got {self.w_p_high:g}")
        if self.relabel > 0 and not self.conditioned:
            self._fail("relabel", f"needs conditioned = true (w_p must be in the observation), got {self.relabel:g}")


def load_sac_settings(source: Any = None) -> SACSettings:
    """:class:`SACSettings` from ``rl/sac.toml`` (default), a path or a dict."""
    if source is None:
        path = shipped("rl", "sac.toml")
        source = path if path.is_file() else {}
    settings, _ = load_settings(SACSettings, source, "sac")
    return settings  # type: ignore[return-value]
