"""The paper's SAC: networks and learning rates (SPEC §9), training pipeline, export, loading."""

from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest
import torch as th
from torch import nn

from fpctl.env import ForcePositionEnv
from fpctl.learn.policy import PolicyError, load_policy
from fpctl.learn.sac import PaperSAC
from fpctl.learn.settings import SACSettings, load_sac_settings
from fpctl.train import export_checkpoint, train

TINY = dict(hidden1=16, hidden2=16, hidden3=8, learning_starts=200, buffer_size=5000, eval_every=500,
            eval_episodes=1, checkpoint_every=500)


def _layers(seq):
    return [(type(m).__name__, getattr(m, "in_features", getattr(m, "normalized_shape", None)),
             getattr(m, "out_features", None)) for m in seq]


def test_shipped_hyperparameters_are_the_papers():
    s = load_sac_settings()
    assert (s.steps, s.buffer_size, s.batch_size, s.tau, s.gamma) == (300_000, 300_000, 256, 0.005, 0.99)
    assert (s.actor_lr, s.critic_lr, s.target_entropy) == (3e-4, 1e-3, -2.0)
    assert (s.hidden1, s.hidden2, s.hidden3) == (256, 256, 128)


def test_networks_layer_by_layer_and_two_learning_rates():
    model = PaperSAC(ForcePositionEnv(curriculum=True), load_sac_settings(), seed=0)
    actor = model.actor
    assert _layers(actor.latent_pi) == [("Linear", 9, 256), ("LayerNorm", (256,), None), ("ReLU", None, None),
                                        ("Linear", 256, 256), ("LayerNorm", (256,), None), ("ReLU", None, None),
                                        ("Linear", 256, 128), ("ReLU", None, None)]
    assert (actor.mu.in_features, actor.mu.out_features) == (128, 2)
    assert (actor.log_std.in_features, actor.log_std.out_features) == (128, 2)
    assert len(model.critic.q_networks) == 2 and len(model.critic_target.q_networks) == 2
    for q in model.critic.q_networks + model.critic_target.q_networks:
        assert _layers(q) == [("Linear", 11, 256), ("LayerNorm", (256,), None), ("ReLU", None, None),
                              ("Linear", 256, 256), ("LayerNorm", (256,), None), ("ReLU", None, None),
                              ("Linear", 256, 128), ("ReLU", None, None), ("Linear", 128, 1)]
    # The critics are independent networks (no shared weights).
    q0, q1 = model.critic.q_networks
    assert q0[0].weight.data_ptr() != q1[0].weight.data_ptr()
    assert [g["lr"] for g in actor.optimizer.param_groups] == [3e-4]
    assert [g["lr"] for g in model.critic.optimizer.param_groups] == [1e-3]
    assert model.target_entropy == -2.0 and model.batch_size == 256 and model.buffer_size == 300_000
    assert model.tau == 0.005 and model.gamma == 0.99
    # The actor's optimiser holds exactly the actor's parameters, the critic's the critics'.
    assert {id(p) for g in actor.optimizer.param_groups for p in g["params"]} == {id(p) for p in actor.parameters()}
    crit = {id(p) for g in model.critic.optimizer.param_groups for p in g["params"]}
    assert crit == {id(p) for p in model.critic.parameters()}


def test_learning_rates_stay_separate_while_training():
    model = PaperSAC(ForcePositionEnv(curriculum=True), SACSettings(**TINY), seed=0)
    model.learn(260)
    assert model.actor.optimizer.param_groups[0]["lr"] == 3e-4
    assert model.critic.optimizer.param_groups[0]["lr"] == 1e-3


def test_update_moves_every_network_and_the_targets_slowly():
    model = PaperSAC(ForcePositionEnv(curriculum=True), SACSettings(**TINY), seed=0)
    model.learn(210)
    before = {k: [p.detach().clone() for p in getattr(model, k).parameters()]
              for k in ("actor", "critic", "critic_target")}
    model.train(1, 64)
    for k, old in before.items():
        new = list(getattr(model, k).parameters())
        assert any(not th.equal(a, b) for a, b in zip(old, new)), k
    # Polyak: target' = target + tau (critic - target), with the critic after its update.
    for t_old, t_new, c in zip(before["critic_target"], model.critic_target.parameters(), model.critic.parameters()):
        np.testing.assert_allclose(t_new.detach(), t_old + 0.005 * (c.detach() - t_old), rtol=0, atol=1e-7)


def test_smoke_run_logs_checkpoints_resumes_and_exports(tmp_path):
    out = tmp_path / "run"
    s = SACSettings(steps=1000, **TINY)
    meta = train(out, seed=3, settings=s, progress=False)
    assert meta["steps"] == 1000
    for f in ("episodes.csv", "evals.csv", "settings.json", "policy.safetensors", "policy.json",
              "checkpoint/model.zip", "checkpoint/replay_buffer.pkl", "checkpoint/state.json"):
        assert (out / f).is_file(), f
    episodes = list(csv.DictReader(io.StringIO((out / "episodes.csv").read_text())))
    evals = list(csv.DictReader(io.StringIO((out / "evals.csv").read_text())))
    assert [int(r["step"]) for r in episodes] == [500, 1000]
    assert [int(r["step"]) for r in evals] == [500, 1000]
    assert json.loads((out / "checkpoint/state.json").read_text())["step"] == 1000
    # Resume to 1500: the log continues, nothing before the checkpoint is lost or repeated.
    meta2 = train(out, seed=3, settings=SACSettings(steps=1500, **TINY), resume=True, progress=False)
    assert meta2["steps"] == 1500
    evals = list(csv.DictReader(io.StringIO((out / "evals.csv").read_text())))
    assert [int(r["step"]) for r in evals] == [500, 1000, 1500]
    with pytest.raises(ValueError, match="seed 3"):
        train(out, seed=4, settings=SACSettings(steps=2000, **TINY), resume=True, progress=False)
    with pytest.raises(FileNotFoundError):
        train(tmp_path / "empty", seed=3, settings=s, resume=True, progress=False)


def test_exported_policy_matches_the_sb3_actor(tmp_path):
    env = ForcePositionEnv(curriculum=True)
    model = PaperSAC(env, SACSettings(**TINY), seed=5)
    model.learn(300)
    from fpctl.learn.policy import export_policy

    export_policy(model, tmp_path / "p", {"seed": 5, "steps": 300})
    net, desc = load_policy(tmp_path / "p")
    assert desc["architecture"]["hidden"] == [16, 16, 8] and desc["seed"] == 5
    rng = np.random.default_rng(0)
    for _ in range(50):
        obs = rng.normal(size=9)
        sb3, _ = model.predict(obs, deterministic=True)
        np.testing.assert_allclose(net.act(obs), sb3, atol=1e-6)


def test_loading_refuses_bad_files(tmp_path):
    env = ForcePositionEnv()
    model = PaperSAC(env, SACSettings(**TINY), seed=0)
    from fpctl.learn.policy import export_policy

    w, j = export_policy(model, tmp_path / "p", {})
    with pytest.raises(PolicyError, match="not found"):
        load_policy(tmp_path / "nope")
    raw = w.read_bytes()
    w.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(PolicyError, match="corrupt safetensors"):
        load_policy(tmp_path / "p")
    w.write_bytes(raw)
    desc = json.loads(j.read_text())
    desc["architecture"]["hidden"] = [32, 16, 8]
    j.write_text(json.dumps(desc))
    with pytest.raises(PolicyError, match="do not match the architecture"):
        load_policy(tmp_path / "p")
    j.write_text("{not json")
    with pytest.raises(PolicyError, match="not valid JSON"):
        load_policy(tmp_path / "p")
    j.write_text(json.dumps({"format": "something-else"}))
    with pytest.raises(PolicyError, match="not an fpctl policy"):
        load_policy(tmp_path / "p")


def test_export_of_a_checkpoint(tmp_path):
    out = tmp_path / "run"
    train(out, seed=2, settings=SACSettings(steps=600, **TINY), progress=False)
    meta = export_checkpoint(out, tmp_path / "exported", eval_episodes=1)
    assert meta["steps"] == 600 and meta["seed"] == 2
    net, desc = load_policy(tmp_path / "exported")
    assert desc["steps"] == 600 and isinstance(net, nn.Module)
    # checkpoint_every (500) does not divide 600, and with 500 it would: either way the final
    # checkpoint is the final network, the one train() exported itself.
    final, _ = load_policy(out / "policy")
    for k, v in final.state_dict().items():
        assert th.equal(v, net.state_dict()[k]), k
    out2 = tmp_path / "run2"
    train(out2, seed=2, settings=SACSettings(steps=500, **TINY), progress=False)
    export_checkpoint(out2, tmp_path / "exported2", eval_episodes=1)
    a, _ = load_policy(out2 / "policy")
    b, _ = load_policy(tmp_path / "exported2")
    assert all(th.equal(v, b.state_dict()[k]) for k, v in a.state_dict().items())


def test_a_checkpoint_loads_when_its_pickled_class_paths_no_longer_import(tmp_path):
    """Checkpoints name the policy, settings and buffer classes by module path; fpctl supplies them instead."""
    import base64
    import pickle
    import zipfile

    out = tmp_path / "run"
    train(out, seed=5, settings=SACSettings(steps=300, **TINY), progress=False)
    moved = base64.b64encode(pickle.dumps(_Missing())).decode()  # unpickles to an import of a module that is gone
    src, dst = out / "checkpoint" / "model.zip", tmp_path / "model.zip"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            raw = zin.read(item.filename)
            if item.filename == "data":
                data = json.loads(raw)
                for key in ("policy_class", "settings", "replay_buffer_class"):
                    data[key][":serialized:"] = moved
                raw = json.dumps(data).encode()
            zout.writestr(item, raw)
    with pytest.raises(ModuleNotFoundError):
        PaperSAC.load(dst, device="cpu")  # what stable-baselines3 alone would do
    model = PaperSAC.load_checkpoint(dst)
    assert model.settings == SACSettings(steps=300, **TINY)
    original = PaperSAC.load_checkpoint(src)
    for k, v in original.actor.state_dict().items():
        assert th.equal(v, model.actor.state_dict()[k]), k


class _Missing:
    def __reduce__(self):
        import importlib

        return (importlib.import_module, ("fpctl_module_that_moved",))


def test_sac_controller_refuses_a_missing_policy():
    from fpctl.controllers import ControllerError, make

    with pytest.raises(ControllerError, match="policy file not found"):
        make("sac", settings={"policy": "/nonexistent/policy"})


def test_shipped_seed42_policy_makes_contact():
    from fpctl.compare import evaluate
    from fpctl.config import Config

    agg = evaluate("sac", Config(), episodes=3).aggregates
    assert agg["contact_ratio"].mean >= 0.9


def test_compare_aggregates_over_sac_seeds():
    from fpctl.compare import compare
    from fpctl.config import Config
    from fpctl.controllers.sac import shipped_policy

    seeds = [s for s in (42, 43, 44) if shipped_policy(s).with_suffix(".json").is_file()]
    if len(seeds) < 2:
        pytest.skip("needs two shipped policies")
    res = compare(["sac"], Config(), episodes=2, sac_seeds=seeds, show_progress=False)["sac"]
    over = res.info["over_seeds"]["contact_ratio"]
    per_seed = [res.info["per_seed"][s]["contact_ratio"] for s in seeds]
    assert over["mean"] == pytest.approx(np.mean(per_seed))
    assert over["low"] <= over["mean"] <= over["high"]
    assert len(res.episodes) == 2 * len(seeds)


def test_sac_dr_runs_the_policy_trained_on_drawn_plants():
    from fpctl.controllers import make

    ctrl = make("sac_dr")
    assert ctrl.policy_path.endswith("sac_dr_seed42")
    assert ctrl.description["training"]["scenario"]["name"] == "randomized"
    assert ctrl.description["steps"] == 300_000
    assert make("sac").description["training"].get("scenario") is None  # the paper's: one plant


def test_compare_evaluates_sac_dr_once_per_training_seed(tmp_path):
    from fpctl.cli import main
    from fpctl.compare import compare
    from fpctl.config import Config

    res = compare(["sac_dr", "pid"], Config(), episodes=1, sac_seeds=[42], show_progress=False)
    assert res["sac_dr"].info["train_seeds"] == [42] and "over_seeds" not in res["pid"].info
    assert main(["compare", "--controllers", "sac_dr", "--sac-seeds", "42,9999", "--episodes", "1", "--quiet",
                 "--workers", "1", "--out", str(tmp_path)]) == 2  # seed 9999 has no policy: one line, not a traceback


def test_training_figures(tmp_path):
    from fpctl.cli import main

    out = tmp_path / "run"
    train(out, seed=3, settings=SACSettings(steps=1000, **TINY), progress=False)
    assert main(["plot", "training", str(out), str(out), "--out", str(tmp_path / "figs")]) == 0
    for f in ("fig1_return.png", "fig2_pos_error.png", "fig3_force_error.png", "fig4_contact_ratio.png",
              "fig5_greedy_eval.png"):
        assert (tmp_path / "figs" / f).stat().st_size > 10_000
    assert main(["plot", "training", str(tmp_path / "nothing")]) == 2


def test_training_on_a_scenario_records_it(tmp_path):
    """Domain randomisation: training draws a plant at every reset; the run and the policy say which."""
    from fpctl.scenario import load_scenario

    out = tmp_path / "dr"
    meta = train(out, seed=6, settings=SACSettings(steps=600, **TINY), progress=False,
                 scenario=load_scenario("randomized"))
    assert meta["training"]["scenario"]["name"] == "randomized"
    assert json.loads((out / "settings.json").read_text())["scenario"]["fields"]["wall.x"] == {"uniform": [0.70, 0.74]}
    _, desc = load_policy(out / "policy")
    assert desc["training"]["scenario"]["name"] == "randomized"
    exported = export_checkpoint(out, tmp_path / "exp", eval_episodes=1)
    assert exported["training"]["scenario"]["name"] == "randomized"
