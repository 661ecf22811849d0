"""CrossQ (``fpctl train --algo crossq``): sb3-contrib's algorithm on the paper's task, checkpointed and
resumed as SAC is, and exported as a plain network that computes what the actor computes in evaluation mode."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch as th
from _cli import one_line_error
from sb3_contrib import CrossQ
from sb3_contrib.common.torch_layers import BatchRenorm

from fpctl.config import Config
from fpctl.env import ForcePositionEnv
from fpctl.learn.crossq import PaperCrossQ, folded_actor
from fpctl.learn.policy import load_policy
from fpctl.learn.settings import CrossQSettings, load_agent_settings
from fpctl.train import train

SHORT = Config().with_overrides(["task.duration=1.0"])  # 100-step episodes: checkpoints at episode ends
TINY = {"hidden1": 16, "hidden2": 16, "hidden3": 8, "critic_width": 32, "learning_starts": 100, "batch_size": 32,
        "buffer_size": 2000, "eval_every": 200, "eval_episodes": 1, "checkpoint_every": 200, "bn_warmup": 50}


def test_the_shipped_settings_are_crossqs_with_the_papers_actor():
    s = load_agent_settings("crossq")
    assert isinstance(s, CrossQSettings) and (s.hidden1, s.hidden2, s.hidden3) == (256, 256, 128)
    assert (s.critic_width, s.actor_lr, s.critic_lr, s.adam_beta1, s.policy_delay) == (0, 1e-3, 1e-3, 0.5, 3)
    assert s.critic_widths() == [256, 256, 128] and CrossQSettings(critic_width=1024).critic_widths() == [1024, 1024]
    assert (s.steps, s.batch_size, s.buffer_size, s.gamma, s.target_entropy) == (300_000, 256, 300_000, 0.99, -2.0)
    assert s.number_format() == "float32" and not s.compiles(10**9)


def test_the_algorithm_is_sb3_contribs_with_two_learning_rates():
    """The gradient step is sb3-contrib's own (not overridden); the networks have the settings' widths, batch
    renormalised; each optimiser has its learning rate and CrossQ's betas."""
    s = CrossQSettings(**TINY)
    model = PaperCrossQ(ForcePositionEnv(curriculum=True), s, seed=0)
    assert PaperCrossQ.train is CrossQ.train and model.policy_delay == 3 and model.tau == 1.0
    linears = [m.out_features for m in model.actor.latent_pi if isinstance(m, th.nn.Linear)]
    assert linears == [16, 16, 8] and sum(isinstance(m, BatchRenorm) for m in model.actor.latent_pi) == 4
    assert [m.out_features for m in model.critic.qf0 if isinstance(m, th.nn.Linear)] == [32, 32, 1]
    narrow = PaperCrossQ(ForcePositionEnv(curriculum=True), CrossQSettings(**{**TINY, "critic_width": 0}), seed=0)
    assert [m.out_features for m in narrow.critic.qf1 if isinstance(m, th.nn.Linear)] == [16, 16, 8, 1]
    for opt, lr in ((model.actor.optimizer, s.actor_lr), (model.critic.optimizer, s.critic_lr),
                    (model.ent_coef_optimizer, s.actor_lr)):
        assert [(g["lr"], g["betas"][0]) for g in opt.param_groups] == [(lr, 0.5 if opt is not
                                                                         model.ent_coef_optimizer else 0.9)]


def test_settings_that_do_not_apply_are_refused(tmp_path, capsys):
    for field, value in (("tau", 0.01), ("fast_update", False), ("bf16", True), ("actor_average", 0.1),
                         ("n_steps", 3)):
        with pytest.raises(Exception, match=f"crossq.{field}: does not apply to CrossQ"):
            CrossQSettings(**{field: value})
    one_line_error(capsys, ["train", "--algo", "crossq", "--sac-set", "tau=0.01", "--steps", "10", "--out",
                            str(tmp_path / "x")], "crossq.tau: does not apply to CrossQ")
    one_line_error(capsys, ["train", "--algo", "td3", "--steps", "10", "--out", str(tmp_path / "x")],
                   "argument --algo: invalid choice")


def test_the_exported_policy_is_the_actor_in_evaluation_mode(tmp_path):
    """Past the renormalisation's warm-up, the folded network's action equals the actor's deterministic one
    (``predict``, evaluation mode) on random observations, to float32 rounding."""
    out = tmp_path / "run"
    meta = train(out, seed=3, steps=400, config=SHORT, settings=CrossQSettings(**TINY))
    assert meta["training"]["algo"] == "crossq" and meta["training"]["machine"]["compiled"] is False
    net, desc = load_policy(out / "policy")
    assert desc["architecture"]["norm"] == "none" and net.norm == "none"
    from fpctl.learn import checkpoint

    model, _ = checkpoint.load(out / "checkpoint", ForcePositionEnv(SHORT, curriculum=True))
    bn = [m for m in model.actor.latent_pi if isinstance(m, BatchRenorm)]
    assert all(int(m.steps) > TINY["bn_warmup"] for m in bn) and not all(th.all(m.ra_var == 1) for m in bn)
    obs = np.random.default_rng(0).uniform(-1, 1, (50, 9)).astype(np.float32)
    want = np.stack([model.predict(o, deterministic=True)[0] for o in obs])
    got = np.stack([net.act(o) for o in obs])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-5)
    linears, head = folded_actor(model.actor)
    assert [m.out_features for m in linears] == [16, 16, 8] and head.out_features == 2


def test_a_crossq_run_resumed_ends_as_one_that_never_stopped(tmp_path):
    from safetensors.numpy import load_file

    s = CrossQSettings(**TINY)
    train(tmp_path / "whole", seed=5, steps=400, config=SHORT, settings=s)
    train(tmp_path / "cut", seed=5, steps=200, config=SHORT, settings=s)
    assert json.loads((tmp_path / "cut/checkpoint/state.json").read_text())["algo"] == "crossq"
    train(tmp_path / "cut", seed=5, steps=400, config=SHORT, settings=s, resume=True)
    a, b = (load_file(tmp_path / p / "checkpoint/weights.safetensors") for p in ("whole", "cut"))
    assert sorted(a) == sorted(b) and any(".ra_mean" in k for k in a)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    for log in ("episodes.csv", "evals.csv"):
        assert (tmp_path / "whole" / log).read_text() == (tmp_path / "cut" / log).read_text()


def test_the_sac_controller_runs_a_crossq_policy(tmp_path):
    from fpctl.compare import evaluate

    out = tmp_path / "run"
    train(out, seed=1, steps=200, config=SHORT, settings=CrossQSettings(**TINY))
    res = evaluate("sac", Config(), episodes=1, seed=1000, settings={"policy": str(out / "policy")})
    assert np.isfinite(res.aggregates["pos_error"].mean)
