"""The task as a Gymnasium environment, ``fpctl/ForcePosition-v0``, with its wrappers and frame.

- :class:`ForcePositionEnv` (:mod:`fpctl.env.force_position`): the task of task §1–6, whose step's reward
  is :func:`reward` (task §5: the value and its :class:`RewardTerms`);
- :class:`WeightConditioned` (:mod:`fpctl.env.wrappers`): the reward's position
  weight as an extra observation; :class:`RewardScale` and :class:`InputScale`: the reward and the inputs
  scaled for learning; :class:`HeightPotential`: potential-based shaping of the height term; :class:`HeightPenalty`: a
  stronger height term (a departure from the paper's reward);
- :func:`~fpctl.env.render.render_arm` (:mod:`fpctl.env.render`): the ``rgb_array`` frame.
"""

from fpctl.env.force_position import (
    ForcePositionEnv,
    ResetOptionError,
    RewardTerms,
    SimulationDiverged,
    plant_scenario,
    reward,
    task_arm,
    task_config,
)
from fpctl.env.wrappers import (
    ForcePenalty,
    HeightPenalty,
    HeightPotential,
    InputScale,
    ResidualAction,
    RewardScale,
    WeightConditioned,
    residual_action,
)

__all__ = ["ForcePenalty", "ForcePositionEnv", "HeightPenalty", "HeightPotential", "InputScale", "ResetOptionError", "ResidualAction",
           "RewardScale", "RewardTerms", "SimulationDiverged", "WeightConditioned", "plant_scenario",
           "residual_action", "reward", "task_arm", "task_config"]
