"""The residual agent (``fpctl train --residual hybrid``): a learned correction of a model-based controller, trained
on the task as :class:`fpctl.env.ResidualAction` shows it, exported with its base and run by the controllers
``sac`` exactly as it was trained."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _cli import one_line_error

from fpctl.config import Config
from fpctl.controllers import make
from fpctl.env import ForcePositionEnv, ResidualAction, residual_action
from fpctl.learn.policy import load_policy
from fpctl.learn.settings import SACSettings
from fpctl.rollout import record, run_episode
from fpctl.train import train

SHORT = Config().with_overrides(["task.duration=1.0"])
TINY = {"hidden1": 16, "hidden2": 16, "hidden3": 8, "learning_starts": 100, "buffer_size": 2000, "batch_size": 32,
        "eval_every": 200, "eval_episodes": 1, "checkpoint_every": 200, "residual": "hybrid", "residual_scale": 0.3}


class _Base:
    """A base that records its resets and answers a fixed action."""

    def __init__(self, action):
        self.action, self.resets = np.asarray(action), 0

    def reset(self):
        self.resets += 1

    def act(self, obs):
        return self.action


def test_the_wrapper_adds_the_bases_action_and_shows_it():
    base = _Base([0.9, -0.2])
    env = ResidualAction(ForcePositionEnv(), base, scale=0.3)
    obs, _ = env.reset(seed=1000)
    assert obs.shape == (11,) and env.observation_space.shape == (11,) and np.allclose(obs[-2:], [0.9, -0.2])
    assert env.observation_space.contains(obs) and base.resets == 1
    inner = env.unwrapped
    _, _, _, _, info = env.step(np.array([1.0, 1.0]))
    np.testing.assert_allclose(info["tau"] / inner.arm.effort_limit, [1.0, 0.1], atol=1e-12)  # 0.9 + 0.3, clipped
    np.testing.assert_allclose(residual_action([0.5, -0.5], [2.0, -0.5], 0.3), [0.8, -0.65])
    env.reset(seed=1001)
    assert base.resets == 2
    with pytest.raises(Exception, match="residual_scale: must be > 0"):
        ResidualAction(ForcePositionEnv(), base, scale=0.0)


def test_a_residual_policy_runs_as_it_was_trained(tmp_path):
    """The exported policy records its base, its settings and the scale; the ``sac`` controller gives, step by
    step, the actions the trained policy gives on the wrapped task."""
    out = tmp_path / "run"
    meta = train(out, seed=2, steps=400, config=SHORT, settings=SACSettings(**TINY))
    net, desc = load_policy(out / "policy")
    assert net.obs_dim == 11 and desc["residual"]["base"] == "hybrid" and desc["residual"]["scale"] == 0.3
    assert desc["residual"]["base_settings"] == json.loads(json.dumps(meta["residual"]["base_settings"]))
    assert desc["network"]["input"]["layout"][-1] == "the base controller's action on joint 2, in [-1, 1]"
    cfg = Config()
    ctrl = make("sac", cfg, settings={"policy": str(out / "policy")})
    wrapped = ResidualAction(ForcePositionEnv(cfg), make("hybrid", cfg, settings=desc["residual"]["base_settings"]),
                             0.3)
    for seed in (1000, 1001):
        ours = run_episode(ForcePositionEnv(cfg), ctrl, seed=seed)
        ref = record(wrapped, net.act, seed=seed)
        np.testing.assert_array_equal(ours.tau, ref.tau)
    assert not np.array_equal(ref.tau, record(ForcePositionEnv(cfg), make("hybrid", cfg).act, seed=1001).tau)


def test_what_a_residual_agent_refuses(tmp_path, capsys):
    with pytest.raises(Exception, match="sac.residual: a weight-conditioned residual agent is not supported"):
        SACSettings(residual="hybrid", conditioned=True)
    for base, msg in (("mpc_oracle", "cannot be a base"), ("sac", "cannot be a base"), ("nosuch", "unknown controller")):
        one_line_error(capsys, ["train", "--residual", base, "--steps", "10", "--out", str(tmp_path / base)],
                       "sac.residual: ", msg)
    out = tmp_path / "run"
    train(out, seed=1, steps=150, config=SHORT, settings=SACSettings(**TINY))
    one_line_error(capsys, ["compare", "--controllers", "sac", "--ctrl-set", f"sac.policy={out / 'policy'}",
                            "--ctrl-set", "sac.base=mpc", "--episodes", "1", "--out", str(tmp_path / "c")],
                   "corrects 'hybrid', not 'mpc'")
    one_line_error(capsys, ["compare", "--controllers", "sac", "--ctrl-set", "sac.base=hybrid", "--episodes", "1",
                            "--out", str(tmp_path / "d")], "is not a residual policy")
