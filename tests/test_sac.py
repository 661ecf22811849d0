"""The paper's SAC: networks and learning rates (SPEC §9), training pipeline, export, loading."""

from __future__ import annotations

import csv
import functools
import io
import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch as th
from torch import nn

from fpctl.config import Config, ConfigError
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
    meta = train(out, seed=3, settings=s)
    assert meta["steps"] == 1000
    for f in ("episodes.csv", "evals.csv", "settings.json", "policy.safetensors", "policy.json",
              "checkpoint/weights.safetensors", "checkpoint/buffer.npz", "checkpoint/state.json"):
        assert (out / f).is_file(), f
    assert sorted(p.name for p in (out / "checkpoint").iterdir()) == ["buffer.npz", "state.json",
                                                                     "weights.safetensors"]
    episodes = list(csv.DictReader(io.StringIO((out / "episodes.csv").read_text())))
    evals = list(csv.DictReader(io.StringIO((out / "evals.csv").read_text())))
    assert [int(r["step"]) for r in episodes] == [500, 1000]
    assert [int(r["step"]) for r in evals] == [500, 1000]
    assert json.loads((out / "checkpoint/state.json").read_text())["step"] == 1000
    # Resume to 1500: the log continues, nothing before the checkpoint is lost or repeated.
    meta2 = train(out, seed=3, settings=SACSettings(steps=1500, **TINY), resume=True)
    assert meta2["steps"] == 1500
    evals = list(csv.DictReader(io.StringIO((out / "evals.csv").read_text())))
    assert [int(r["step"]) for r in evals] == [500, 1000, 1500]
    with pytest.raises(ValueError, match="seed 3"):
        train(out, seed=4, settings=SACSettings(steps=2000, **TINY), resume=True)
    with pytest.raises(FileNotFoundError):
        train(tmp_path / "empty", seed=3, settings=s, resume=True)


def test_exported_policy_matches_the_sb3_actor(tmp_path):
    env = ForcePositionEnv(curriculum=True)
    model = PaperSAC(env, SACSettings(**TINY), seed=5)
    model.learn(300)
    from fpctl.learn.policy import export_policy

    export_policy(model, tmp_path / "p", {"seed": 5, "steps": 300}, arm="")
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

    w, j = export_policy(model, tmp_path / "p", {}, arm="")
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
    train(out, seed=2, settings=SACSettings(steps=600, **TINY))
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
    train(out2, seed=2, settings=SACSettings(steps=500, **TINY))
    export_checkpoint(out2, tmp_path / "exported2", eval_episodes=1)
    a, _ = load_policy(out2 / "policy")
    b, _ = load_policy(tmp_path / "exported2")
    assert all(th.equal(v, b.state_dict()[k]) for k, v in a.state_dict().items())


class _Payload:
    """Unpickling it creates the file ``path``: proof that something was unpickled."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (Path.touch, (Path(self.path),))


def _plant_pickles(run, marker):
    """Pickles that would create ``marker`` in every place stable-baselines3 or numpy might read one."""
    import base64
    import pickle
    import zipfile

    raw = pickle.dumps(_Payload(marker))
    ckpt = run / "checkpoint"
    (ckpt / "replay_buffer.pkl").write_bytes(raw)
    data = {k: {":serialized:": base64.b64encode(raw).decode()} for k in ("policy_class", "settings")}
    with zipfile.ZipFile(ckpt / "model.zip", "w") as zf:
        zf.writestr("data", json.dumps(data))
        zf.writestr("policy.pth", raw)
        zf.writestr("pytorch_variables.pth", raw)
    (run / "policy.pkl").write_bytes(raw)


def test_a_crafted_pickle_in_a_run_folder_is_never_unpickled(tmp_path):
    from fpctl.train import TrainError

    run, marker = tmp_path / "run", tmp_path / "unpickled"
    s = SACSettings(steps=300, **TINY)
    train(run, seed=5, settings=s)
    assert _Payload(marker).__reduce__()[0] is Path.touch  # the payload is live: pickle.loads would create it
    _plant_pickles(run, marker)
    train(run, seed=5, settings=SACSettings(steps=400, **TINY), resume=True)
    export_checkpoint(run, tmp_path / "exported", eval_episodes=1)
    assert not marker.exists()
    # A buffer whose arrays are pickled objects: numpy is told never to unpickle, the load stops clearly.
    buf = run / "checkpoint" / "buffer.npz"
    np.savez(buf, observations=np.array([_Payload(marker)], dtype=object))
    with pytest.raises(TrainError, match="buffer.npz"):
        train(run, seed=5, settings=SACSettings(steps=500, **TINY), resume=True)
    # A folder written by an older fpctl (only stable-baselines3's pickles): refused, not loaded.
    for name in ("weights.safetensors", "buffer.npz"):
        (run / "checkpoint" / name).unlink()
    for call in (lambda: train(run, seed=5, settings=s, resume=True),
                 lambda: export_checkpoint(run, tmp_path / "exported2")):
        with pytest.raises(TrainError, match="older fpctl.*unpickling"):
            call()
    assert not marker.exists()


def test_nothing_in_the_package_unpickles():
    """No call that reads a pickle (or lets numpy, torch or stable-baselines3 read one) in fpctl's source."""
    import re

    import fpctl

    banned = re.compile(r"pickle\.loads?\(|cloudpickle|joblib|torch\.load\(|\bth\.load\(|load_replay_buffer|"
                        r"allow_pickle\s*=\s*True|\b(SAC|PaperSAC|model)\.load\(|shelve|marshal\.load")
    np_load = re.compile(r"np\.load\((?![^)]*allow_pickle=False)")
    hits = []
    for path in Path(fpctl.__file__).parent.rglob("*.py"):
        for n, line in enumerate(path.read_text().splitlines(), 1):
            if banned.search(line) or np_load.search(line):
                hits.append(f"{path.name}:{n}: {line.strip()}")
    assert hits == []


def test_resume_after_sigkill_continues_as_if_never_stopped(tmp_path):
    """Killed right after a checkpoint and resumed, a run ends with the weights and logs of one that ran
    straight through (same random streams), and its logs have each episode once."""
    import signal
    import subprocess
    import sys
    import time

    from safetensors.numpy import load_file

    tiny = dict(TINY, checkpoint_every=500, bf16=False, fast_update=True)  # the CLI reads rl/sac.toml: say all
    straight = tmp_path / "straight"
    train(straight, seed=3, settings=SACSettings(steps=1000, **tiny))
    killed = tmp_path / "killed"
    sets = [a for k, v in tiny.items() for a in ("--sac-set", f"{k}={str(v).lower() if isinstance(v, bool) else v}")]
    cmd = [sys.executable, "-c", "from fpctl.cli import main; raise SystemExit(main())", "train", "--seed", "3",
           "--steps", "1000", "--out", str(killed), "--quiet", *sets]
    state = killed / "checkpoint" / "state.json"
    deadline = time.monotonic() + 120
    with subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE) as proc:
        while _checkpoint_step(state) != 500:
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
    assert json.loads(state.read_text())["pending_update"] is True
    train(killed, seed=3, settings=SACSettings(steps=1000, **tiny), resume=True)
    a = load_file(straight / "checkpoint" / "weights.safetensors")
    b = load_file(killed / "checkpoint" / "weights.safetensors")
    assert sorted(a) == sorted(b)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    for log in ("episodes.csv", "evals.csv"):
        assert (killed / log).read_text() == (straight / log).read_text(), log
    steps = [int(r["step"]) for r in csv.DictReader(io.StringIO((killed / "episodes.csv").read_text()))]
    assert steps == [500, 1000]


def _checkpoint_step(state):
    try:  # the folder is swapped as a whole: for an instant there is none
        return json.loads(state.read_text())["step"]
    except (OSError, ValueError):
        return None


def test_one_writer_per_run_folder(tmp_path):
    from fpctl._io import FolderInUse, folder_lock

    run = tmp_path / "run"
    s = SACSettings(steps=200, **TINY)
    with folder_lock(run), pytest.raises(FolderInUse, match=rf"{run} is in use .*pid {os.getpid()}"):
        train(run, seed=1, settings=s)
    assert not (run / "episodes.csv").exists()
    (run / ".lock").write_text("999999999\n")  # left by a process that was killed: the lock itself is free
    train(run, seed=1, settings=s)
    assert (run / "policy.json").is_file()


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
    res = compare(["sac"], Config(), episodes=2, sac_seeds=seeds)["sac"]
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

    res = compare(["sac_dr", "pid"], Config(), episodes=1, sac_seeds=[42])
    assert res["sac_dr"].info["train_seeds"] == [42] and "over_seeds" not in res["pid"].info
    assert main(["compare", "--controllers", "sac_dr", "--sac-seeds", "42,9999", "--episodes", "1", "--quiet",
                 "--workers", "1", "--out", str(tmp_path)]) == 2  # seed 9999 has no policy: one line, not a traceback


def test_training_figures(tmp_path):
    from fpctl.cli import main

    out = tmp_path / "run"
    train(out, seed=3, settings=SACSettings(steps=1000, **TINY))
    assert main(["plot", "training", str(out), str(out), "--out", str(tmp_path / "figs")]) == 0
    for f in ("fig1_return.png", "fig2_pos_error.png", "fig3_force_error.png", "fig4_contact_ratio.png",
              "fig5_greedy_eval.png"):
        assert (tmp_path / "figs" / f).stat().st_size > 10_000
    assert main(["plot", "training", str(tmp_path / "nothing")]) == 2


def test_training_on_a_scenario_records_it(tmp_path):
    """Domain randomisation: training draws a plant at every reset; the run and the policy say which."""
    from fpctl.scenario import load_scenario

    out = tmp_path / "dr"
    meta = train(out, seed=6, settings=SACSettings(steps=600, **TINY),
                 scenario=load_scenario("randomized"))
    assert meta["training"]["scenario"]["name"] == "randomized"
    assert json.loads((out / "settings.json").read_text())["scenario"]["fields"]["wall.x"] == {"uniform": [0.70, 0.74]}
    _, desc = load_policy(out / "policy")
    assert desc["training"]["scenario"]["name"] == "randomized"
    exported = export_checkpoint(out, tmp_path / "exp", eval_episodes=1)
    assert exported["training"]["scenario"]["name"] == "randomized"


@pytest.mark.parametrize("compiled, n_steps", [(False, 1), (True, 1), (False, 3)])
def test_the_fast_step_is_stable_baselines3s_step(compiled, n_steps):
    """One gradient step of fpctl.learn.fast equals stable-baselines3's own SAC.train step in float32, from the
    same weights, minibatch and noise: every loss, every gradient, and (eagerly) the weights after Adam; with
    n-step returns too (stable-baselines3's NStepReplayBuffer, each sample's own discount)."""
    from stable_baselines3 import SAC
    from stable_baselines3.common.buffers import NStepReplayBuffer
    from stable_baselines3.common.logger import configure

    from fpctl.learn.fast import FastUpdate

    s = SACSettings(learning_starts=300, buffer_size=2000, batch_size=256, bf16=False, compile=compiled,
                    n_steps=n_steps)
    fast = PaperSAC(ForcePositionEnv(curriculum=True), s, seed=0)
    fast.learn(300)  # random actions into the buffer, no update yet
    assert isinstance(fast.replay_buffer, NStepReplayBuffer) == (n_steps > 1)
    if n_steps > 1:
        d = fast.replay_buffer.sample(256)
        assert d.discounts is not None and float(d.discounts.min()) < s.gamma  # some samples span several steps
    ref = PaperSAC(ForcePositionEnv(curriculum=True), s, seed=1)
    ref.policy.load_state_dict(fast.policy.state_dict())
    ref.replay_buffer = fast.replay_buffer
    for m in (fast, ref):
        m.set_logger(configure(None, []))
    fast._fast = FastUpdate(fast, compile=compiled)
    before = {k: v.clone() for k, v in fast.policy.state_dict().items()}
    grads = {}
    for name, m in (("fast", fast), ("ref", ref)):
        grads[name] = seen = {}
        for opt in (m.actor.optimizer, m.critic.optimizer, m.ent_coef_optimizer):
            opt.register_step_pre_hook(functools.partial(_record_grads, seen, m))
        np.random.seed(7)
        th.manual_seed(7)
        if name == "fast":
            m.train(1, 256)
        else:
            SAC.train(m, 1, 256)  # stable-baselines3's own step, with the same optimisers
    trained = sum(len(g["params"]) for o in (ref.actor.optimizer, ref.critic.optimizer, ref.ent_coef_optimizer)
                  for g in o.param_groups)
    assert sorted(grads["fast"]) == sorted(grads["ref"]) and len(grads["ref"]) == trained == 39
    for k, g in grads["ref"].items():
        np.testing.assert_allclose(grads["fast"][k], g, rtol=1e-4, atol=1e-5 * max(1.0, float(g.abs().max())),
                                   err_msg=k)
    assert th.equal(fast.log_ent_coef, ref.log_ent_coef)
    for (k, a), b in zip(fast.policy.state_dict().items(), ref.policy.state_dict().values()):
        assert not th.equal(a, before[k]), f"{k} did not move"
        if not compiled:  # Adam's first step is lr * g / |g|: where |g| ~ 1e-8, any reordering of a sum shows
            np.testing.assert_allclose(a, b, atol=1e-5, err_msg=k)


def _record_grads(seen, m, opt, *_):
    own = {q for g in opt.param_groups for q in g["params"]}
    seen.update({k: p.grad.clone() for k, p in zip(_names(m), _params(m)) if p.grad is not None and p in own})


def _params(m):
    return [p for p in m.policy.parameters()] + [m.log_ent_coef]


def _names(m):
    return [n for n, _ in m.policy.named_parameters()] + ["log_ent_coef"]


SHORT = Config().with_overrides(["task.duration=1.0"])  # 100-step episodes: checkpoints at episode ends


def test_each_seed_of_train_seeds_is_the_run_train_gives_it(tmp_path):
    """``train_seeds``: seed N, trained in a worker process beside another seed, ends with the weights, logs
    and policy, bit for bit, that ``train(seed=N)`` gives in this process; each seed writes a whole run
    folder; seeds stopped at a checkpoint and resumed end as ones that never stopped."""
    from safetensors.numpy import load_file

    from fpctl.train import train_seeds

    tiny = dict(TINY, learning_starts=100, eval_every=200, checkpoint_every=200)
    metas = train_seeds(tmp_path / "pair", [1, 2], steps=400, config=SHORT, settings=SACSettings(**tiny),
                        workers=2)
    assert sorted(metas) == [1, 2] and all(m["steps"] == 400 for m in metas.values())
    train(tmp_path / "alone", seed=1, steps=400, config=SHORT, settings=SACSettings(**tiny))
    train_seeds(tmp_path / "resumed", [1, 2], steps=200, config=SHORT, settings=SACSettings(**tiny),
                workers=2)
    assert json.loads((tmp_path / "resumed/seed2/checkpoint/state.json").read_text())["step"] == 200
    train_seeds(tmp_path / "resumed", [1, 2], steps=400, config=SHORT, settings=SACSettings(**tiny), resume=True,
                workers=1)
    for seed in (1, 2):
        run = tmp_path / "pair" / f"seed{seed}"
        for f in ("episodes.csv", "evals.csv", "settings.json", "policy.safetensors", "policy.json",
                  "checkpoint/weights.safetensors", "checkpoint/buffer.npz", "checkpoint/state.json"):
            assert (run / f).is_file(), f
        steps = [int(r["step"]) for r in csv.DictReader(io.StringIO((run / "episodes.csv").read_text()))]
        assert steps == [100, 200, 300, 400]
        assert load_policy(run / "policy")[1]["seed"] == seed
    pair, alone = load_file(tmp_path / "pair/seed1/checkpoint/weights.safetensors"), load_file(
        tmp_path / "alone/checkpoint/weights.safetensors")
    other = load_file(tmp_path / "pair/seed2/checkpoint/weights.safetensors")
    assert not np.array_equal(pair["policy.actor.mu.weight"], other["policy.actor.mu.weight"])
    assert sorted(pair) == sorted(alone)
    for k in pair:
        np.testing.assert_array_equal(pair[k], alone[k], err_msg=k)
    for log in ("episodes.csv", "evals.csv", "policy.safetensors"):
        assert (tmp_path / "pair/seed1" / log).read_bytes() == (tmp_path / "alone" / log).read_bytes(), log
    for seed in (1, 2):
        a = load_file(tmp_path / "pair" / f"seed{seed}/checkpoint/weights.safetensors")
        b = load_file(tmp_path / "resumed" / f"seed{seed}/checkpoint/weights.safetensors")
        assert sorted(a) == sorted(b)
        for k in a:
            np.testing.assert_array_equal(a[k], b[k], err_msg=f"seed {seed} {k}")
        for log in ("episodes.csv", "evals.csv"):
            assert (tmp_path / "pair" / f"seed{seed}" / log).read_text() == \
                (tmp_path / "resumed" / f"seed{seed}" / log).read_text()


def test_train_seeds_checks_every_folder_before_a_seed_starts(tmp_path):
    """A seed folder that holds a run (or, with resume, has no checkpoint) stops the command before any seed
    trains: nothing is written into the others."""
    from fpctl.train import CheckpointNotFound, RunExists, train_seeds

    s = SACSettings(**dict(TINY, learning_starts=50))
    train(tmp_path / "seed2", seed=2, steps=60, config=SHORT, settings=s)
    with pytest.raises(RunExists, match="seed2"):
        train_seeds(tmp_path, [1, 2], steps=60, config=SHORT, settings=s, workers=2)
    with pytest.raises(CheckpointNotFound, match="seed1"):
        train_seeds(tmp_path, [2, 1], steps=80, config=SHORT, settings=s, resume=True)
    assert not (tmp_path / "seed1").exists() or not any((tmp_path / "seed1").iterdir())
    assert json.loads((tmp_path / "seed2/checkpoint/state.json").read_text())["step"] == 60


def test_train_seeds_refuses_bad_input(tmp_path, capsys):
    from fpctl.cli import main

    for argv, msg in ((["--seeds", "1,1"], "distinct"), (["--seeds", "1,x"], "--seeds"),
                      (["--seeds", "1,2", "--seed", "3"], "--seed and --seeds"),
                      (["--seeds", "1,2", "--workers", "0"], "--workers: must be >= 1"),
                      (["--workers", "2"], "--workers: only with --seeds")):
        assert main(["train", *argv, "--out", str(tmp_path / "x"), "--steps", "10"]) == 2
        err = capsys.readouterr().err
        assert msg in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_seeds_train_the_weight_conditioned_policy_with_relabelling(tmp_path):
    from fpctl.train import train_seeds

    s = SACSettings(**dict(TINY, learning_starts=100), conditioned=True, relabel=1.0)
    train_seeds(tmp_path, [3, 4], steps=200, config=SHORT, settings=s, workers=2)
    for seed in (3, 4):
        _, desc = load_policy(tmp_path / f"seed{seed}" / "policy")
        assert desc["architecture"]["obs_dim"] == 10 and desc["conditioned"] == {"w_p_range": [0.1, 0.9]}
        with np.load(tmp_path / f"seed{seed}/checkpoint/buffer.npz", allow_pickle=False) as buf:
            assert "dr_dw" in buf.files and np.abs(buf["dr_dw"][:200]).max() > 0  # from each step's info


def test_the_compile_cache_is_private_to_the_user(tmp_path, monkeypatch):
    import stat

    from fpctl.learn.fast import private_compile_cache

    monkeypatch.setenv("TORCHINDUCTOR_CACHE_DIR", "set")  # so that the teardown restores what it was before
    monkeypatch.delenv("TORCHINDUCTOR_CACHE_DIR")
    monkeypatch.setenv("FPCTL_CACHE", str(tmp_path / "cache"))
    path = private_compile_cache()
    assert path == tmp_path / "cache" / "torch-inductor" and os.environ["TORCHINDUCTOR_CACHE_DIR"] == str(path)
    assert stat.S_IMODE(path.stat().st_mode) == 0o700
    from torch._inductor.runtime.cache_dir_utils import default_cache_dir

    monkeypatch.setenv("TORCHINDUCTOR_CACHE_DIR", default_cache_dir())  # as importing torch._dynamo sets it
    assert private_compile_cache() == path and os.environ["TORCHINDUCTOR_CACHE_DIR"] == str(path)
    monkeypatch.setenv("TORCHINDUCTOR_CACHE_DIR", str(tmp_path / "mine"))
    assert private_compile_cache() == tmp_path / "mine"  # the user's own choice stands


@pytest.mark.parametrize("field", ["bf16", "compile"])
def test_number_format_and_compile_take_auto_true_or_false(field, tmp_path, capsys):
    """``bf16`` and ``compile``: "auto" by default (and in rl/sac.toml), true and false from TOML and from
    ``--sac-set``; anything else is one line naming the field and what it takes."""
    from fpctl.cli import main

    assert getattr(SACSettings(), field) == "auto" and getattr(load_sac_settings(), field) == "auto"
    for text, value in (("true", True), ("false", False), ('"auto"', "auto")):
        path = tmp_path / "sac.toml"
        path.write_text(f"[settings]\n{field} = {text}\n")
        assert getattr(load_sac_settings(path), field) == value
    from fpctl.cli._common import sac_settings

    for text, value in (("true", True), ("false", False), ("auto", "auto")):
        args = type("Args", (), {"sac_settings": None, "sac_set": [f"{field}={text}"]})()
        assert getattr(sac_settings(args), field) == value
    for bad in ("yes", 1, "True", "", None, [True]):
        with pytest.raises(ConfigError) as err:
            SACSettings(**{field: bad})
        assert str(err.value) == f"sac.{field}: must be true, false or 'auto', got {bad!r}"
    assert main(["train", "--sac-set", f"{field}=yes", "--steps", "10", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert f"sac.{field}: must be true, false or 'auto', got 'yes'" in err and len(err.splitlines()) == 1


@pytest.mark.parametrize("native", [True, False])
def test_auto_trains_in_bfloat16_only_where_the_cpu_multiplies_it_natively(native, monkeypatch):
    """``bf16 = "auto"`` follows fpctl.cpu.native_bf16, which the fast step's products follow; stable-baselines3's
    own step (``fast_update = false``) is float32 and says so."""
    import fpctl.cpu
    from fpctl.learn.fast import FastUpdate

    monkeypatch.setattr(fpctl.cpu, "native_bf16", lambda: native)
    auto = SACSettings(**TINY)
    assert auto.uses_bf16() is native and auto.number_format() == ("bfloat16" if native else "float32")
    for forced in (True, False):
        s = SACSettings(**TINY, bf16=forced)
        assert s.uses_bf16() is forced and s.number_format() == ("bfloat16" if forced else "float32")
    model = PaperSAC(ForcePositionEnv(curriculum=True), auto, seed=0)
    assert FastUpdate(model, compile=False).bf16 is native
    seen = []
    real = th.autocast

    def autocast(*args, **kwargs):  # the eager step's format, as it asks torch for it
        seen.append(kwargs.get("enabled"))
        return real(*args, **kwargs)

    monkeypatch.setattr(th, "autocast", autocast)
    eager = PaperSAC(ForcePositionEnv(curriculum=True), auto, seed=0)  # a short run: FastUpdate, uncompiled
    eager.learn(TINY["learning_starts"] + 2)
    assert not eager._fast.compiled and seen and set(seen) == {native}
    sb3 = SACSettings(**TINY, fast_update=False)
    assert not sb3.uses_bf16() and sb3.number_format() == "float32"
    with pytest.raises(ConfigError, match="bf16: true needs fast_update = true"):
        SACSettings(**TINY, fast_update=False, bf16=True)


def test_a_run_records_its_number_format_and_cpu(tmp_path):
    """settings.json and the exported policy.json say which format the run computed in, on which CPU, and
    whether its step was compiled; an export of the checkpoint says the same; a policy from before loads."""
    from fpctl.cpu import cpu_model

    out = tmp_path / "run"
    s = SACSettings(steps=300, **TINY)
    train(out, seed=1, settings=s)
    want = {"cpu": cpu_model(), "number_format": s.number_format(), "compiled": False}
    assert json.loads((out / "settings.json").read_text())["machine"] == want
    _, desc = load_policy(out / "policy")
    assert desc["training"]["machine"] == want and desc["training"]["settings"]["bf16"] == "auto"
    assert export_checkpoint(out, tmp_path / "exported", eval_episodes=1)["training"]["machine"] == want
    forced = SACSettings(steps=300, **dict(TINY, bf16=False))
    train(tmp_path / "f32", seed=1, settings=forced)
    assert load_policy(tmp_path / "f32" / "policy")[1]["training"]["machine"]["number_format"] == "float32"
    from fpctl.controllers.sac import shipped_policy

    _, old = load_policy(shipped_policy(42))  # exported before the machine was recorded
    assert "machine" not in old["training"]


def test_a_short_run_does_not_compile_its_step(tmp_path, monkeypatch):
    """``compile = "auto"`` compiles only past COMPILE_PAYBACK gradient steps (a count, not a time):
    a short run runs the same step eagerly; ``compile = true`` always compiles."""
    from fpctl.learn.settings import COMPILE_PAYBACK

    s = SACSettings(**TINY)
    payback = COMPILE_PAYBACK[s.number_format()]
    assert min(COMPILE_PAYBACK.values()) > 1000
    assert s.updates(0, 1000) == 800 and not s.compiles(800)
    assert s.compiles(payback + 1) and not s.compiles(payback)
    assert SACSettings(compile=True).compiles(1) and not SACSettings(compile=False).compiles(10**8)
    assert not SACSettings(compile=True, fast_update=False).compiles(10**8)
    model = PaperSAC(ForcePositionEnv(curriculum=True), s, seed=0)
    model.learn(TINY["learning_starts"] + 5)
    assert model._fast is not None and not model._fast.compiled  # fast's step, eagerly
    # A later learn() long enough to pay the compile back compiles its step (stopped before it does).
    from fpctl.learn import fast

    class Built(Exception):
        pass

    def spy(model, compile=True):
        raise Built(compile)

    monkeypatch.setattr(fast, "FastUpdate", spy)
    with pytest.raises(Built) as built:
        model.learn(payback + 10, reset_num_timesteps=False)
    assert built.value.args == (True,)


def test_a_compiled_step_writes_nothing_to_the_shared_temp_folder(tmp_path):
    """With the private compile cache, one compiled training step leaves no ``torchinductor_*`` folder and
    no file in the temp directory: the graphs, the generated C++, its libraries and the precompiled headers
    are all in ``<fpctl cache>/torch-inductor`` (a fresh process, so that the environment is clean)."""
    import subprocess
    import sys

    tmp, cache = tmp_path / "tmp", tmp_path / "cache"
    tmp.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith("TORCHINDUCTOR_")}
    env |= {"TMPDIR": str(tmp), "FPCTL_CACHE": str(cache)}
    script = (
        "import tempfile\n"
        "from fpctl.env import ForcePositionEnv\n"
        "from fpctl.learn.sac import PaperSAC\n"
        "from fpctl.learn.settings import SACSettings\n"
        f"assert tempfile.gettempdir() == {str(tmp)!r}\n"
        "s = SACSettings(hidden1=16, hidden2=16, hidden3=8, learning_starts=64, batch_size=32, buffer_size=500,\n"
        "                compile=True)\n"
        "model = PaperSAC(ForcePositionEnv(curriculum=True), s, seed=0)\n"
        "model.learn(66)\n"
        "assert model._fast.compiled\n"
    )
    done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=600,
                          check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    private = cache / "torch-inductor"
    assert any(private.rglob("*.so")) and any(private.rglob("*.gch"))  # it did compile, there
    assert not list(tmp.glob("torchinductor_*"))
    assert [p for p in tmp.rglob("*") if not p.is_dir()] == []


def test_n_step_returns_train_checkpoint_and_resume(tmp_path, capsys):
    """n_steps = 3 trains into stable-baselines3's n-step buffer, which a checkpoint restores on resume; with
    relabelling (whose rewards are one-step) it is refused in one line."""
    from stable_baselines3.common.buffers import NStepReplayBuffer

    from fpctl.cli import main
    from fpctl.learn import checkpoint

    s = dict(TINY, learning_starts=100, eval_every=200, checkpoint_every=200, n_steps=3, bf16=False)
    out = tmp_path / "run"
    train(out, seed=2, steps=200, config=SHORT, settings=SACSettings(**s))
    train(out, seed=2, steps=400, config=SHORT, settings=SACSettings(**s), resume=True)
    model, state = checkpoint.load(out / "checkpoint", lambda st: ForcePositionEnv(SHORT, curriculum=True))
    assert state["step"] == 400 and isinstance(model.replay_buffer, NStepReplayBuffer)
    assert model.replay_buffer.n_steps == 3 and model.replay_buffer.pos == 400
    assert main(["train", "--conditioned", "--sac-set", "relabel=1", "--sac-set", "n_steps=3", "--steps", "10",
                 "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "sac.n_steps: n-step returns cannot be relabelled" in err


def test_reward_scale_scales_what_sac_learns_from_not_the_logs(tmp_path):
    """reward_scale = 10: the buffer holds ten times the task's rewards; reward_shift = 8 with scale 2 holds
    2 (r - 8); the logged returns are the task's in both (the same as a run without them, over the random
    steps before learning starts)."""
    from fpctl.learn import checkpoint

    s = dict(TINY, learning_starts=300, eval_every=300, checkpoint_every=300, bf16=False)
    runs = {}
    for scale, shift in ((1.0, 0.0), (10.0, 0.0), (2.0, 8.0)):
        out = tmp_path / f"scale{scale:g}_{shift:g}"
        train(out, seed=5, steps=300, config=SHORT,
              settings=SACSettings(**s, reward_scale=scale, reward_shift=shift))
        model, _ = checkpoint.load(out / "checkpoint", lambda st: ForcePositionEnv(SHORT, curriculum=True))
        runs[scale] = (model.replay_buffer.rewards[:300, 0].copy(), (out / "episodes.csv").read_text())
    np.testing.assert_allclose(runs[10.0][0], 10.0 * runs[1.0][0], rtol=1e-6)
    np.testing.assert_allclose(runs[2.0][0], 2.0 * (runs[1.0][0] - 8.0), rtol=1e-6, atol=1e-4)  # float32 rows
    assert runs[10.0][1] == runs[1.0][1] == runs[2.0][1] and len(runs[1.0][1].splitlines()) == 4  # 3 episodes
    with pytest.raises(ValueError, match="reward_scale"):
        SACSettings(reward_scale=0.0)


def test_height_potential_is_potential_based_and_leaves_the_logs_the_task_s(tmp_path):
    """height_potential = 1: each shaped reward is the task's plus γΦ(s') − Φ(s), with Φ = −w_p 15 y_err² / (1 − γ)
    computed here from the plant's height; the discounted shaped return telescopes to the task's plus
    γ^T Φ(s_T) − Φ(s_0); dR/dw_p gives the shaped reward of another weight exactly (relabelling); training logs
    the task's returns, the same as without shaping over the random steps."""
    from fpctl.env import HeightPotential, RewardScale
    from fpctl.learn import checkpoint

    gamma = 0.99

    def phi(info, w):
        return -w * 15.0 * (info["target_y"] - info["y"]) ** 2 / (1.0 - gamma)

    actions = np.random.default_rng(3).uniform(-1, 1, size=(100, 2))
    rewards = {}
    for w in (0.5, 0.8):
        env = RewardScale(HeightPotential(ForcePositionEnv(SHORT), 1.0, gamma), 2.0)
        _, info = env.reset(seed=11, options={"w_p": w})
        first, shaped, task, dr, prev = phi(info, w), 0.0, 0.0, [], info
        rewards[w] = []
        for t, a in enumerate(actions):
            _, r, term, trunc, info = env.step(a)
            assert r == pytest.approx(2.0 * (info["task_reward"] + gamma * phi(info, w) - phi(prev, w)), abs=1e-9)
            shaped += gamma**t * r / 2.0
            task += gamma**t * info["task_reward"]
            rewards[w].append(r)
            dr.append(info["dR_dw_p"])
            prev = info
        assert trunc and not term
        assert shaped == pytest.approx(task + gamma**100 * phi(info, w) - first, rel=1e-9)
        if w == 0.5:
            derivative = np.array(dr)
    np.testing.assert_allclose(np.array(rewards[0.5]) + 0.3 * derivative, rewards[0.8], rtol=1e-9, atol=1e-9)

    s = dict(TINY, learning_starts=300, eval_every=300, checkpoint_every=300, bf16=False)
    runs = {}
    for k in (0.0, 1.0):
        out = tmp_path / f"phi{k:g}"
        train(out, seed=5, steps=300, config=SHORT, settings=SACSettings(**s, height_potential=k))
        model, _ = checkpoint.load(out / "checkpoint", lambda st: ForcePositionEnv(SHORT, curriculum=True))
        runs[k] = (model.replay_buffer.rewards[:300, 0].copy(), (out / "episodes.csv").read_text())
    assert not np.allclose(runs[1.0][0], runs[0.0][0])
    assert runs[1.0][1] == runs[0.0][1]
    with pytest.raises(ValueError, match="height_potential"):
        SACSettings(height_potential=1.0, gamma=1.0)


def _learned_rewards_and_logs(tmp_path, field, values):
    """For each value of the SAC setting ``field``, a 300-step run of seed 6: the rewards its replay buffer holds
    (what SAC learned from) and its episodes.csv (the task's rewards)."""
    from fpctl.learn import checkpoint

    s = dict(TINY, learning_starts=300, eval_every=300, checkpoint_every=300, bf16=False)
    buffers, logs = [], []
    for k in values:
        out = tmp_path / f"{field}{k:g}"
        train(out, seed=6, steps=300, config=SHORT, settings=SACSettings(**s, **{field: k}))
        model, _ = checkpoint.load(out / "checkpoint", lambda st: ForcePositionEnv(SHORT, curriculum=True))
        buffers.append(model.replay_buffer.rewards[:300, 0].copy())
        logs.append((out / "episodes.csv").read_text())
    return buffers, logs


def test_height_penalty_adds_its_term_to_what_sac_learns_from_only(tmp_path):
    """height_penalty = 5 (a departure from the paper's reward): each learned reward is the task's less
    5 w_p |y_err| of the plant's height, dR/dw_p gives another weight's exactly, and the logs keep the task's."""
    from fpctl.env import HeightPenalty

    actions = np.random.default_rng(4).uniform(-1, 1, size=(100, 2))
    rewards = {}
    for w in (0.5, 0.2):
        env = HeightPenalty(ForcePositionEnv(SHORT), 5.0)
        env.reset(seed=12, options={"w_p": w})
        rewards[w] = []
        for a in actions:
            _, r, _, _, info = env.step(a)
            assert r == pytest.approx(info["task_reward"] - 5.0 * w * abs(info["target_y"] - info["y"]), abs=1e-12)
            rewards[w].append((r, info["dR_dw_p"]))
    got = np.array([r + (0.2 - 0.5) * d for r, d in rewards[0.5]])
    np.testing.assert_allclose(got, [r for r, _ in rewards[0.2]], rtol=1e-9, atol=1e-9)

    buffers, logs = _learned_rewards_and_logs(tmp_path, "height_penalty", (0.0, 5.0))
    assert np.all(buffers[1] < buffers[0]) and logs[0] == logs[1]


def test_force_penalty_adds_its_term_in_contact_to_what_sac_learns_from_only(tmp_path):
    """force_penalty = 0.5 (a departure from the paper's reward): in contact each learned reward is the task's
    less 0.5 w_F |F_x - F_x*|, in free space the task's; dR/dw_p gives another weight's exactly; the trainer
    learns from it and logs the task's."""
    from fpctl.env import ForcePenalty

    target = SHORT.task.target_force
    rewards, phases = {}, set()
    for w in (0.5, 0.2):
        env = ForcePenalty(ForcePositionEnv(SHORT), 0.5)
        env.reset(seed=12, options={"w_p": w})
        rewards[w] = []
        for _ in range(100):
            _, r, _, _, info = env.step(np.array([0.8, -0.3]))  # into the wall and pressing
            pen = 0.5 * (1 - w) * abs(info["F_x"] - target) if info["phase"] == "contact" else 0.0
            assert r == pytest.approx(info["task_reward"] - pen, abs=1e-12)
            phases.add(info["phase"])
            rewards[w].append((r, info["dR_dw_p"]))
    assert phases == {"free", "contact"}
    got = np.array([r + (0.2 - 0.5) * d for r, d in rewards[0.5]])
    np.testing.assert_allclose(got, [r for r, _ in rewards[0.2]], rtol=1e-9, atol=1e-9)

    buffers, logs = _learned_rewards_and_logs(tmp_path, "force_penalty", (0.0, 0.5))
    assert np.all(buffers[1] <= buffers[0]) and np.any(buffers[1] < buffers[0]) and logs[0] == logs[1]


def test_y_err_gain_scales_what_the_networks_read_and_the_policy_records_it(tmp_path):
    """y_err_gain = 10: the networks read the height error ten times larger, in training, in its greedy
    evaluations and in the exported policy (input_scale), while the environment's observation is the task's."""
    from fpctl.learn.policy import PolicyError, load_policy

    s = SACSettings(**dict(TINY, learning_starts=100, eval_every=200, checkpoint_every=200, bf16=False),
                    y_err_gain=10.0)
    out = tmp_path / "run"
    train(out, seed=4, steps=200, config=SHORT, settings=s)
    net, desc = load_policy(out / "policy")
    assert desc["input_scale"] == [1.0] * 6 + [10.0, 1.0, 1.0] and net.input_scale[6] == 10.0
    from fpctl.learn import checkpoint
    from fpctl.train import _training_env

    model, _ = checkpoint.load(out / "checkpoint", lambda st: _training_env(SHORT, st))
    assert float(model.observation_space.high[6]) == 10.0  # the agent's space is the scaled one
    rng = np.random.default_rng(1)
    for _ in range(20):
        obs = rng.uniform(-1, 1, size=9)
        expected, _ = model.predict(obs * s.input_scale(9), deterministic=True)
        np.testing.assert_allclose(net.act(obs), expected, atol=1e-6)
    bad = json.loads((out / "policy.json").read_text()) | {"input_scale": [1.0] * 8}
    (out / "policy.json").write_text(json.dumps(bad))
    with pytest.raises(PolicyError, match="input_scale must be 9 numbers"):
        load_policy(out / "policy")


def test_float32_heads_give_q_in_float32_in_a_bfloat16_step():
    """``float32_heads``: in a bfloat16 step the critics' Q is the float32 product of the last layer with
    the bfloat16 trunk's features (not rounded to 8 bits, where Q of about 700 takes steps of 4); without it,
    Q takes bfloat16's few values. The same critics and states, against a float32 reference of the head."""
    from fpctl.learn.fast import _layers, _q, _trunk, critic_params

    m = PaperSAC(ForcePositionEnv(), SACSettings(learning_starts=10, buffer_size=100, bf16=True), seed=0)
    cp = [p.detach().clone() for p in critic_params(m.critic)]
    cp[11] = cp[11] + 700.0  # Q1's output bias: values of the size of the contact regime's
    cp[23] = cp[23] + 700.0
    gen = th.Generator().manual_seed(0)
    obs = th.rand((1, 64, m.observation_space.shape[0]), generator=gen)
    act = th.rand((1, 64, m.action_space.shape[0]), generator=gen) * 2 - 1
    with th.no_grad(), th.autocast("cpu", dtype=th.bfloat16):
        rounded = _q(cp, obs, act).squeeze(-1)
        kept = _q(cp, obs, act, heads32=True).squeeze(-1)
        w = _layers(cp, 12)
        z = _trunk(w, th.cat([obs, act], -1).repeat_interleave(2, 0)).float()
    ref = (z @ w[10].transpose(1, 2) + w[11].unsqueeze(1)).reshape(kept.shape)
    assert kept.dtype == th.float32 and rounded.dtype == th.float32
    np.testing.assert_allclose(kept, ref, rtol=0, atol=1e-3)
    assert bool(th.all(rounded.remainder(4.0) == 0))  # bfloat16 between 512 and 1024: multiples of 4
    assert len(th.unique(kept)) > kept.numel() // 2 > 4 * len(th.unique(rounded)), (th.unique(kept).numel(), th.unique(rounded))


def test_float32_heads_need_the_fast_step():
    with pytest.raises(Exception, match="float32_heads: needs fast_update"):
        SACSettings(float32_heads=True, fast_update=False)


def test_an_averaged_actor_is_evaluated_and_exported_and_leaves_the_training_alone(tmp_path):
    """``actor_average``: a Polyak-averaged copy of the actor, which the greedy evaluations and the exported
    policy use. The training is the same, bit for bit (the copy is never read by it); evals.csv logs the actor
    as trained beside the copy; a run stopped at a checkpoint and resumed ends with the same copy as one that
    never stopped; the exported weights are the copy's."""
    from safetensors.numpy import load_file

    from fpctl.train import train_seeds

    tiny = dict(TINY, learning_starts=100, eval_every=200, checkpoint_every=200, bf16=False)
    rate = 0.05
    train_seeds(tmp_path / "plain", [1], steps=400, config=SHORT, settings=SACSettings(**tiny))
    avg = SACSettings(**tiny, actor_average=rate)
    train_seeds(tmp_path / "avg", [1], steps=400, config=SHORT, settings=avg)
    train_seeds(tmp_path / "resumed", [1], steps=200, config=SHORT, settings=avg)
    train_seeds(tmp_path / "resumed", [1], steps=400, config=SHORT, settings=avg, resume=True)
    plain, with_avg, resumed = (load_file(tmp_path / p / "seed1/checkpoint/weights.safetensors")
                                for p in ("plain", "avg", "resumed"))
    averaged = sorted(k for k in with_avg if k.startswith("actor_average."))
    assert averaged and sorted(set(with_avg) - set(averaged)) == sorted(plain)
    for k in set(plain) - {"rng.torch"}:  # the training: the same bits
        np.testing.assert_array_equal(with_avg[k], plain[k], err_msg=k)
    for k in set(with_avg) - {"rng.torch"}:
        np.testing.assert_array_equal(with_avg[k], resumed[k], err_msg=k)
    # After 300 updates at 5 %, the copy is the actor's recent past: near it, not it.
    mu, avg_mu = with_avg["policy.actor.mu.weight"], with_avg["actor_average.mu.weight"]
    assert not np.array_equal(mu, avg_mu) and np.abs(avg_mu - mu).max() < np.abs(mu).max()
    rows = list(csv.DictReader(io.StringIO((tmp_path / "avg/seed1/evals.csv").read_text())))
    assert list(rows[0]) == ["step", "return", "pos_error", "force_error", "contact_ratio", "ss_y_error",
                             "actor_return", "actor_pos_error", "actor_force_error", "actor_contact_ratio",
                             "actor_ss_y_error"]
    plain_rows = list(csv.DictReader(io.StringIO((tmp_path / "plain/seed1/evals.csv").read_text())))
    assert [r["actor_return"] for r in rows] == [r["return"] for r in plain_rows]  # the actor as trained
    assert [r["return"] for r in rows] != [r["return"] for r in plain_rows]  # the copy is another policy
    net, _ = load_policy(tmp_path / "avg/seed1/policy")
    np.testing.assert_array_equal(net.state_dict()["mu.weight"].numpy(), avg_mu)
