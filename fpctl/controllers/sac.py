"""The learned controller: a policy exported by ``fpctl train`` (safetensors + JSON).

Inference needs torch only (no stable-baselines3): the deterministic action
``tanh(μ(obs))`` of the paper's actor (task §7: greedy evaluation).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fpctl.config import Settings, param
from fpctl.controllers.base import Controller, ControllerError
from fpctl.env import residual_action
from fpctl.resources import shipped

__all__ = ["SACController", "SACControllerSettings", "SACDRController", "SACDRControllerSettings", "shipped_policy"]


def shipped_policy(seed: int = 42, conditioned: bool = False, family: str = "sac", arm: str = "") -> Path:
    """Path of a shipped policy: ``rl/policies/{family}_seed{seed}`` (``sac``: trained on the
    nominal plant; ``sac_dr``: on drawn plants), or with ``conditioned`` the
    weight-conditioned ``rl/policies/sac_conditioned_seed{seed}``; for an arm other than the paper's
    (:func:`fpctl.model.arm_name`), ``rl/policies/{arm}/...``."""
    name = f"{family}_conditioned_seed{seed}" if conditioned else f"{family}_seed{seed}"
    return shipped("rl", "policies", arm) / name if arm else shipped("rl", "policies") / name


@dataclass(frozen=True)
class SACControllerSettings(Settings):
    """Which policy the ``sac`` controller runs."""

    _name = "sac"
    policy: str = param("", "", "Path of a policy (NAME.safetensors + NAME.json); empty: the shipped seed.")
    seed: int = param(42, "", "Training seed of the shipped policy used when policy is empty.", lo=0)
    w_p: float = param(0.5, "", "Position weight given to a weight-conditioned policy (ignored by the paper's "
                    "9-observation policies).", lo=0.0, hi=1.0)
    base: str = param("", "", "A residual policy's base controller: empty, the one its description records; "
                      "another name is refused (a residual policy corrects the base it was trained on).")


class SACController(Controller):
    """Runs an exported SAC policy greedily.

    The policy is the one its settings name, else the shipped one for the task's arm
    (:meth:`policy_of`). It must be intact (its weights those its description's
    SHA-256 names) and trained on the task's arm (its description's ``arm``,
    :func:`fpctl.model.arm_name`), with one input per observation and one output per
    joint; otherwise the controller is not built (:class:`ControllerError`).
    """

    name = "sac"
    Settings = SACControllerSettings
    returns_torque = False
    trained = True
    #: The shipped policies' family: ``rl/policies/{family}_seed{seed}``.
    family = "sac"
    #: A residual policy's base controller (its description's ``residual``), else None.
    base: Controller | None = None

    def __init__(self, config=None, settings=None) -> None:  # type: ignore[no-untyped-def]
        super().__init__(config, settings)
        from fpctl.learn.policy import PolicyError, check_arm, load_policy
        from fpctl.model import arm_name

        arm = arm_name(self.config)
        path = self.policy_of(self.settings, arm)
        try:
            self.net, self.description = load_policy(path)
        except PolicyError as exc:
            raise ControllerError(f"{self.name}: {exc}") from None
        self.conditioned = bool(self.description.get("conditioned"))
        size, n = self.layout.size, self.arm.nq
        self.base, self.scale = self._residual_base(path)
        want = size + (1 if self.conditioned else 0) + (n if self.base is not None else 0)
        if self.net.obs_dim != want or self.net.act_dim != n:
            kind = (f"a weight-conditioned policy has {want} ({size} and w_p)" if self.conditioned
                    else f"a residual policy has {want} ({size} and the base's {n})" if self.base is not None
                    else f"the task has {size}")
            raise ControllerError(f"{self.name}: policy {path} is for {self.net.obs_dim} observations and "
                                  f"{self.net.act_dim} actions; on this {n}-joint arm {kind} and {n}")
        try:  # after the sizes, which say more where they differ; the arm, where they agree
            check_arm(self.description, arm, path)
        except PolicyError as exc:
            raise ControllerError(f"{self.name}: {exc}") from None
        self.policy_path = str(path)
        self._obs = np.zeros(want)
        self._obs[-1] = self.settings.w_p

    def _residual_base(self, path: Path) -> tuple[Controller | None, float]:
        """A residual policy's base controller, with the settings its description records, and its scale;
        ``(None, 0)`` for another policy."""
        rec = self.description.get("residual")
        if rec is None:
            if self.settings.base:
                raise ControllerError(f"{self.name}.base: {path} is not a residual policy; leave base empty")
            return None, 0.0
        if (not isinstance(rec, dict) or not isinstance(rec.get("base"), str) or not isinstance(
                rec.get("base_settings"), dict) or not isinstance(rec.get("scale"), (int, float))
                or not 0.0 < float(rec["scale"]) <= 2.0):
            raise ControllerError(f"{self.name}: {path}: residual must record base (a controller's name), "
                                  f"base_settings (a table) and scale (in (0, 2]), got {str(rec)[:80]}")
        if self.settings.base and self.settings.base != rec["base"]:
            raise ControllerError(f"{self.name}.base: {path} corrects {rec['base']!r}, not "
                                  f"{self.settings.base!r}; a residual policy runs only on the base it was trained on")
        from fpctl.controllers import make

        return make(rec["base"], self.config, settings=rec["base_settings"]), float(rec["scale"])

    def _reset(self) -> None:
        if self.base is not None:
            self.base.reset()

    @classmethod
    def policy_of(cls, settings: SACControllerSettings, arm: str = "") -> Path:
        """The policy that ``settings`` name: their path, else the shipped one of their seed, for ``arm``
        (:func:`fpctl.model.arm_name`) if one is shipped for it, else for the paper's arm."""
        if settings.policy:
            return Path(settings.policy)
        own = shipped_policy(settings.seed, family=cls.family, arm=arm)
        if arm and own.with_suffix(".json").is_file():
            return own
        return shipped_policy(settings.seed, family=cls.family)

    @classmethod
    def data_files(cls, settings: SACControllerSettings, arm: str = "") -> list[Path]:
        from fpctl.learn.policy import policy_paths

        return list(policy_paths(cls.policy_of(settings, arm)))

    def _act(self, obs: np.ndarray) -> np.ndarray:
        if self.base is not None:  # the base's action, and this policy's correction of it
            u = self.base.act(obs)
            return residual_action(u, self.net.act(np.concatenate([obs, u])), self.scale)
        if self.conditioned:
            self._obs[:-1] = obs
            return self.net.act(self._obs)
        return self.net.act(obs)


@dataclass(frozen=True)
class SACDRControllerSettings(SACControllerSettings):
    """Which domain-randomised policy the ``sac_dr`` controller runs."""

    _name = "sac_dr"


class SACDRController(SACController):
    """The paper's SAC trained on drawn plants (``fpctl train --scenario randomized``), run greedily.

    The same network, reward and curriculum as ``sac``; only the plant of each
    training episode differs (:mod:`fpctl.scenario`). Shipped as
    ``rl/policies/sac_dr_seed{seed}``.
    """

    name = "sac_dr"
    Settings = SACDRControllerSettings
    family = "sac_dr"
