"""
Bring your own arm: three links, and a UR5's planar sub-chain
=============================================================

The same task on two other arms: the shipped redundant three-link arm
(``arm.urdf = "planar_3dof"``) and the shoulder-lift, elbow and wrist-1 joints of a
UR5 with its other joints held (``fpctl/tasks/ur5.toml``). The environment takes
the number of joints from the model: 3 actions, 11 observations. The hybrid
controller holds each arm's starting posture in the end effector's null space,
and loads the settings tuned for that arm. See :doc:`/arms`.
"""

from pathlib import Path

import matplotlib.pyplot as plt

import fpctl
from fpctl.compare import compare
from fpctl.config import Config
from fpctl.controllers import make
from fpctl.env import ForcePositionEnv
from fpctl.env.render import render_arm
from fpctl.rollout import run_episode

root = Path(fpctl.__file__).resolve().parent
arms = {"three links": Config().with_overrides(["arm.urdf=planar_3dof"]),
        "UR5 sub-chain": Config.from_toml(root / "tasks" / "ur5.toml")}
for label, cfg in arms.items():
    env = ForcePositionEnv(cfg)
    res = compare(["hybrid"], cfg, episodes=3)["hybrid"].aggregates
    print(f"{label}: {env.arm.nq} joints, observation {env.observation_space.shape}, action {env.action_space.shape}; "
          f"hybrid over 3 episodes: pos err {res['pos_error'].mean:.4f} m, force err {res['force_error'].mean:.3f} N, "
          f"contact {res['contact_ratio'].mean:.3f}")

# %%
# Each arm pressing the wall at the end of an episode (start seed 1000), drawn by
# the environment's own renderer: the target point in red, the wall's force in green.
fig, axes = plt.subplots(1, 2, figsize=(10, 5))
for ax, (label, cfg) in zip(axes, arms.items()):
    env = ForcePositionEnv(cfg)
    ro = run_episode(env, make("hybrid", cfg), 1000)
    ax.imshow(render_arm(env.arm.points(ro.q[-1]), float(ro.F_x[-1]), cfg.wall.x, ro.extra["target_y"]))
    ax.set_title(label)
    ax.axis("off")
plt.show()

# %%
# SAC on each arm: ``fpctl train`` unchanged, one seed each (``rl/logs/<arm>/seed42``),
# its curves drawn by :func:`fpctl.plots.training_figures`. The shipped policies
# (``rl/policies/<arm>/sac_seed42``) are what ``sac`` runs on that arm.
import tempfile

from fpctl.model import arm_name
from fpctl.plots import training_figures

logs = root.parent / "rl" / "logs"
with tempfile.TemporaryDirectory() as tmp:
    for label, cfg in arms.items():
        paths = training_figures([logs / arm_name(cfg) / "seed42"], Path(tmp) / arm_name(cfg))
        fig, axes = plt.subplots(1, 2, figsize=(12, 3.5))
        for ax, path in zip(axes, [p for p in paths if p.name.startswith(("fig1", "fig3"))]):
            ax.imshow(plt.imread(path))
            ax.axis("off")
        fig.suptitle(f"SAC on the {label}")
        plt.show()
