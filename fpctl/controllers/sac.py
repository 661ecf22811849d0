"""The learned controller: a policy exported by ``fpctl train`` (safetensors + JSON).

Inference needs torch only (no stable-baselines3): the deterministic action
``tanh(μ(obs))`` of the paper's actor (SPEC §7: greedy evaluation).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fpctl.config import Settings, param
from fpctl.controllers.base import Controller, ControllerError
from fpctl.resources import shipped

__all__ = ["SACController", "SACControllerSettings", "shipped_policy"]


def shipped_policy(seed: int = 42, conditioned: bool = False) -> Path:
    """Path of a shipped policy: ``rl/policies/sac_seed{seed}``, or with ``conditioned``
    the weight-conditioned ``rl/policies/sac_conditioned_seed{seed}``."""
    name = f"sac_conditioned_seed{seed}" if conditioned else f"sac_seed{seed}"
    return shipped("rl", "policies") / name


@dataclass(frozen=True)
class SACControllerSettings(Settings):
    """Which policy the ``sac`` controller runs."""

    _name = "sac"
    policy: str = param("", "", "Path of a policy (NAME.safetensors + NAME.json); empty: the shipped seed.")
    seed: int = param(42, "", "Training seed of the shipped policy used when policy is empty.", lo=0)
    w_p: float = param(0.5, "", "Position weight given to a weight-conditioned policy (ignored by the paper's "
                    "9-observation policies).", lo=0.0, hi=1.0)


class SACController(Controller):
    """Runs an exported SAC policy greedily."""

    name = "sac"
    Settings = SACControllerSettings
    returns_torque = False

    def __init__(self, config=None, settings=None) -> None:  # type: ignore[no-untyped-def]
        super().__init__(config, settings)
        from fpctl.learn.policy import PolicyError, load_policy

        path = self.settings.policy or shipped_policy(self.settings.seed)
        try:
            self.net, self.description = load_policy(path)
        except PolicyError as exc:
            raise ControllerError(f"sac: {exc}") from None
        self.conditioned = bool(self.description.get("conditioned"))
        want = 10 if self.conditioned else 9
        if self.net.obs_dim != want or self.net.act_dim != 2:
            kind = "a weight-conditioned policy has 10 (9 and w_p)" if self.conditioned else "the task has 9"
            raise ControllerError(f"sac: policy {path} is for {self.net.obs_dim} observations and "
                                  f"{self.net.act_dim} actions; {kind} and 2")
        self.policy_path = str(path)
        self._obs = np.zeros(want)
        self._obs[-1] = self.settings.w_p

    def _act(self, obs: np.ndarray) -> np.ndarray:
        if self.conditioned:
            self._obs[:9] = obs
            return self.net.act(self._obs)
        return self.net.act(obs)
