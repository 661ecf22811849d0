"""What an fpctl training run needs of a stable-baselines3 off-policy agent, whichever algorithm it is.

:class:`RunHooks` is mixed into :class:`~fpctl.learn.sac.PaperSAC` and
:class:`~fpctl.learn.crossq.PaperCrossQ`: the hook a run checkpoints from, the
gradient update a checkpoint was taken before, the settings' two constant
learning rates, and the actor that greedy evaluations run and an export writes.
"""

from __future__ import annotations

from typing import Any

__all__ = ["RunHooks"]


class RunHooks:
    """The training run's side of an agent (put before the stable-baselines3 class in the bases)."""

    #: Called as ``after_store(step)`` once a step's transition is in the buffer, before that step's
    #: gradient update: where a training run checkpoints (:mod:`fpctl.learn.checkpoint`).
    after_store: Any = None
    #: A checkpoint's step whose gradient update is still to do (set by :func:`fpctl.learn.checkpoint.load`).
    pending_update: bool = False
    #: Why a compiled gradient step could not be built in this process; None where it could or was not tried.
    _compile_failure: str | None = None
    #: The averaged copy of the actor, where the settings keep one (``actor_average``), else None.
    actor_average: Any = None

    def _on_step(self) -> None:
        super()._on_step()  # type: ignore[misc]
        if self.after_store is not None:
            self.after_store(self.num_timesteps)  # type: ignore[attr-defined]

    def make_pending_update(self) -> None:
        """The gradient update a checkpoint was taken before, if any (call once the logger is set up)."""
        if self.pending_update:
            self.pending_update = False
            self.train(self.gradient_steps, self.batch_size)  # type: ignore[attr-defined]

    def _update_learning_rate(self, optimizers: Any) -> None:
        """Constant learning rates, each optimiser its own (stable-baselines3 would set all to one schedule):
        they were set when the optimisers were made, from the settings' ``actor_lr`` and ``critic_lr``."""
        self.logger.record("train/actor_lr", self.settings.actor_lr)  # type: ignore[attr-defined]
        self.logger.record("train/critic_lr", self.settings.critic_lr)  # type: ignore[attr-defined]

    @property
    def deployed_actor(self) -> Any:
        """The actor that greedy evaluations run and :func:`~fpctl.learn.policy.export_policy` writes: the
        averaged copy where there is one, else the actor as trained."""
        return self.actor if self.actor_average is None else self.actor_average  # type: ignore[attr-defined]
