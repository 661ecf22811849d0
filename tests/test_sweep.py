"""The Pareto sweep (Fig. 9): weights, the conditioned observation, resume, executors, report files."""

from __future__ import annotations

import json
import re
from dataclasses import asdict

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from fpctl import sweep
from fpctl.cli import main
from fpctl.config import Config, ConfigError
from fpctl.env import ForcePositionEnv, ResetOptionError, WeightConditioned
from fpctl.learn.settings import SACSettings

TINY = dict(hidden1=16, hidden2=16, hidden3=8, learning_starts=100, buffer_size=2000, eval_every=100,
            eval_episodes=1, checkpoint_every=100)


# -- weights -------------------------------------------------------------------------


@pytest.mark.parametrize(("text", "expected"), [
    ("0.1:0.9:0.1", (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)),
    ("0:1:0.25", (0.0, 0.25, 0.5, 0.75, 1.0)),
    ("0.3", (0.3,)),
    ("0.7, 0.2", (0.7, 0.2)),
])
def test_weights_from(text, expected):
    from fpctl.cli._common import weights_from

    assert weights_from(text) == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize(("text", "message"), [
    ("0.1:1.2:0.1", r"in \[0, 1\], got 1\.1"),
    ("0.5,-0.1", r"in \[0, 1\], got -0\.1"),
    ("0.1:0.9:0.3", "whole number"),
    ("0.1:0.9", "start:stop:step"),
    ("0.9:0.1:0.1", "step > 0"),
    ("0.2,0.2", "duplicate"),
    ("a,b", "not numbers"),
    ("", "no weights"),
])
def test_weights_from_refuses_bad_input(text, message):
    from fpctl.cli._common import CLIError, weights_from

    with pytest.raises(CLIError, match="--weights: .*" + message):
        weights_from(text)


def test_seeds_from():
    from fpctl.cli._common import CLIError, seeds_from

    assert seeds_from("42,43") == (42, 43)
    for bad in ("42,42", "-1", "x", ""):
        with pytest.raises(CLIError, match="--seeds"):
            seeds_from(bad)
    with pytest.raises(CLIError, match="^--sac-seeds: comma-separated distinct"):
        seeds_from("1,1", "--sac-seeds")


# -- the conditioned observation -----------------------------------------------------


def test_reset_option_w_p_sets_the_reward_weights():
    rng = np.random.default_rng(0)
    actions = np.clip(np.array([0.4, 0.1]) + 0.3 * rng.standard_normal((150, 2)), -1, 1)
    ref = ForcePositionEnv(Config().with_overrides(["reward.w_p=0.8"]))
    env = ForcePositionEnv()
    ref.reset(seed=5, options={"ee": (0.70, 0.40)})
    _, info = env.reset(seed=5, options={"ee": (0.70, 0.40), "w_p": 0.8})
    assert info["w_p"] == 0.8
    phases = set()
    for a in actions:
        _, r_ref, *_ = ref.step(a)
        _, r, *_, info = env.step(a)
        phases.add(info["phase"])
        assert r == pytest.approx(r_ref, rel=1e-12, abs=1e-12)
    assert phases == {"free", "contact"}  # both reward branches were compared
    _, info = env.reset(seed=5)  # without the option: the config's weight again
    assert info["w_p"] == 0.5
    with pytest.raises(ResetOptionError, match=r"w_p: .*\[0, 1\], got 1\.5"):
        env.reset(options={"w_p": 1.5})


def test_reward_derivative_gives_the_reward_under_any_weight():
    """R(w') = R(w) + (w' - w) dR/dw_p, checked against the env run at w' (both reward branches)."""
    rng = np.random.default_rng(1)
    actions = np.clip(np.array([0.4, 0.1]) + 0.3 * rng.standard_normal((150, 2)), -1, 1)
    env, other = ForcePositionEnv(), ForcePositionEnv()
    env.reset(seed=5, options={"ee": (0.70, 0.40), "w_p": 0.2})
    other.reset(seed=5, options={"ee": (0.70, 0.40), "w_p": 0.9})
    phases = set()
    for a in actions:
        _, r, *_, info = env.step(a)
        _, r_other, *_ = other.step(a)
        phases.add(info["phase"])
        assert r + (0.9 - 0.2) * info["dR_dw_p"] == pytest.approx(r_other, rel=1e-12, abs=1e-9)
    assert phases == {"free", "contact"}


def test_relabel_buffer_replays_transitions_under_new_weights():
    from stable_baselines3.common.buffers import ReplayBuffer

    from fpctl.learn.buffer import WeightRelabelBuffer

    env = WeightConditioned(ForcePositionEnv(), (0.1, 0.9))
    space = env.observation_space
    buf = WeightRelabelBuffer(300, space, env.action_space, device="cpu", w_range=(0.2, 0.4), fraction=1.0)
    plain = ReplayBuffer(300, space, env.action_space, device="cpu")
    obs, _ = env.reset(seed=3, options={"ee": (0.70, 0.40)})
    rng = np.random.default_rng(2)
    for _ in range(300):
        a = np.clip(np.array([0.4, 0.1]) + 0.3 * rng.standard_normal(2), -1, 1).astype(np.float32)
        nxt, r, term, _, info = env.step(a)
        for b in (buf, plain):
            b.add(obs[None], nxt[None], a[None], np.array([r]), np.array([term]), [info])
        obs = nxt
    w_old = float(obs[-1])
    np.random.seed(0)
    got = buf.sample(256)
    np.random.seed(0)
    ref = plain.sample(256)
    w = got.observations[:, -1].numpy()
    assert np.all((w >= 0.2) & (w <= 0.4)) and w.std() > 0.03  # uniform on [0.2, 0.4]: 0.058
    np.testing.assert_array_equal(got.next_observations[:, -1].numpy(), w)
    np.testing.assert_array_equal(got.observations[:, :9].numpy(), ref.observations[:, :9].numpy())
    np.testing.assert_array_equal(got.actions.numpy(), ref.actions.numpy())
    # The relabelled reward is the one the env gives under the new weight (float32 storage).
    d = buf.dr_dw[:, 0]
    idx = [int(np.flatnonzero(np.all(buf.actions[:, 0] == a, axis=1))[0]) for a in got.actions.numpy()]
    expected = ref.rewards.numpy()[:, 0] + (w - w_old) * d[idx]
    np.testing.assert_allclose(got.rewards.numpy()[:, 0], expected, rtol=1e-5, atol=1e-4)
    assert not np.allclose(got.rewards.numpy(), ref.rewards.numpy())
    buf.fraction = 0.5
    kept = buf.sample(256).observations[:, -1].numpy()
    assert np.sum(kept == w_old) == 128  # the other half keeps the weight it was played with
    with pytest.raises(ConfigError, match="relabel: needs conditioned"):
        SACSettings(relabel=1.0)


@pytest.mark.filterwarnings("ignore:.*Box observation space (minimum|maximum) value is:UserWarning")
@pytest.mark.filterwarnings("ignore:.*is different from the unwrapped version:UserWarning")
def test_weight_conditioned_observation():
    env = WeightConditioned(ForcePositionEnv(), (0.1, 0.9))
    plain = ForcePositionEnv()
    assert env.observation_space.shape == (10,)
    assert (env.observation_space.low[-1], env.observation_space.high[-1]) == (0.0, 1.0)
    obs, info = env.reset(seed=7)
    ref, _ = plain.reset(seed=7)
    np.testing.assert_array_equal(obs[:9], ref)  # same starts as the paper's task
    assert obs[9] == info["w_p"] and 0.1 <= obs[9] <= 0.9
    o2, *_ = env.step(np.array([0.3, -0.2]))
    r2, *_ = plain.step(np.array([0.3, -0.2]))
    np.testing.assert_allclose(o2[:9], r2, atol=1e-12)
    assert o2[9] == obs[9]
    drawn = [env.reset()[0][9] for _ in range(200)]
    assert min(drawn) >= 0.1 and max(drawn) <= 0.9 and np.std(drawn) > 0.15  # uniform on [0.1, 0.9]: 0.23
    again = WeightConditioned(ForcePositionEnv(), (0.1, 0.9))
    assert again.reset(seed=7)[0][9] == obs[9]  # seeded: reproducible
    fixed = WeightConditioned(ForcePositionEnv(), 0.3)
    assert fixed.reset(seed=1)[0][9] == 0.3 and fixed.reset()[0][9] == 0.3
    assert fixed.reset(options={"w_p": 0.6})[0][9] == 0.6
    with pytest.raises(ConfigError, match="w_p"):
        WeightConditioned(ForcePositionEnv(), (0.9, 0.1))
    check_env(WeightConditioned(ForcePositionEnv(), 0.4), skip_render_check=True)


@pytest.mark.parametrize("relabel", [0.0, 1.0])
def test_conditioned_training_exports_a_10_input_policy_the_controller_runs(tmp_path, relabel):
    from fpctl.controllers import make
    from fpctl.train import train

    s = SACSettings(**TINY, conditioned=True, relabel=relabel)
    train(tmp_path / "run", seed=0, steps=200, settings=s)
    train(tmp_path / "run", seed=0, steps=300, settings=s, resume=True)
    with np.load(tmp_path / "run/checkpoint/buffer.npz", allow_pickle=False) as buffer:  # resumed
        assert ("dr_dw" in buffer.files) == (relabel > 0)  # the relabelling buffer's own array
    desc = json.loads((tmp_path / "run" / "policy.json").read_text())
    assert desc["architecture"]["obs_dim"] == 10 and desc["conditioned"] == {"w_p_range": [0.1, 0.9]}
    lo = make("sac", settings={"policy": str(tmp_path / "run" / "policy"), "w_p": 0.1})
    hi = make("sac", settings={"policy": str(tmp_path / "run" / "policy"), "w_p": 0.9})
    obs, _ = ForcePositionEnv().reset(seed=1000)
    a_lo, a_hi = lo.act(obs), hi.act(obs)
    np.testing.assert_allclose(a_lo, lo.net.act(np.append(obs, 0.1)), atol=1e-7)
    assert not np.allclose(a_lo, a_hi)  # the weight is an input


# -- jobs, resume, executors, report -----------------------------------------------


def _tiny_jobs(out, weights=(0.3,), steps=200):
    return sweep.make_jobs("sac", weights, out, seeds=(1,), steps=steps, settings=asdict(SACSettings(**TINY)),
                           episodes=1)


def test_half_finished_sweep_resumes(tmp_path):
    jobs = _tiny_jobs(tmp_path, weights=(0.3, 0.7), steps=200)
    first = sweep.run_jobs(jobs[:1], workers=1)[0]  # the sweep was interrupted after its first point
    done_file = jobs[0].dir / "result.json"
    before = done_file.read_text()
    # ... and in the middle of the second one's training: a checkpoint at 100 steps
    from fpctl.train import train

    train(jobs[1].dir, seed=1, steps=100, config=Config().with_overrides(["reward.w_p=0.7"]),
          settings=SACSettings(**TINY))
    seen = []
    results = sweep.run_jobs(jobs, workers=1, on_done=lambda j, r: seen.append(j.w_p))
    assert done_file.read_text() == before  # not retrained
    assert json.dumps(results[0], sort_keys=True) == json.dumps(first, sort_keys=True)
    assert results[1]["resumed"] is True and results[1]["train_steps"] == 200
    assert sorted(seen) == [0.3, 0.7]
    # A changed job (more steps) is not mistaken for the finished one.
    longer = _tiny_jobs(tmp_path, weights=(0.3,), steps=300)
    assert sweep.run_jobs(longer, workers=1)[0]["train_steps"] == 300
    # A result written before a field with a default existed (an older fpctl) is still reused ...
    path = jobs[1].dir / "result.json"
    old = json.loads(path.read_text())
    del old["job"]["settings"]["relabel"], old["job"]["policy_sha256"], old["job"]["config"]["reward"]["smooth"]
    old["seconds"] = -1.0
    path.write_text(json.dumps(old))
    assert sweep.run_jobs(jobs[1:], workers=1)[0]["seconds"] == -1.0
    # ... but not one whose settings differ from this job's.
    old["job"]["settings"]["batch_size"] = 7
    path.write_text(json.dumps(old))
    assert sweep.run_jobs(jobs[1:], workers=1)[0]["seconds"] > 0


def test_a_sac_point_cut_short_resumes_from_its_checkpoint(tmp_path):
    """Each SAC point trains in a worker of its own; one whose training was cut short (a checkpoint at step
    100 of 200) resumes from it, and the other seed starts afresh."""
    from fpctl.train import train

    settings = asdict(SACSettings(**TINY))
    jobs = sweep.make_jobs("sac", (0.5,), tmp_path, seeds=(1, 2), steps=200, settings=settings, episodes=1)
    train(jobs[0].dir, seed=1, steps=100, config=Config().with_overrides(["reward.w_p=0.5"]),
          settings=SACSettings(**TINY))
    results = sweep.run_jobs(jobs, workers=2)
    assert [r["resumed"] for r in results] == [True, False]
    for seed, r in zip((1, 2), results):
        assert r["seed"] == seed and r["train_steps"] == 200
        assert json.loads((tmp_path / "sac" / f"wp0.500_seed{seed}" / "policy.json").read_text())["seed"] == seed
    assert results[0]["metrics"] != results[1]["metrics"]


def test_interval_and_the_comparison_with_it(tmp_path):
    """The front's intervals over seeds are fpctl.metrics.mean_interval's, from two seeds on (none from one)."""
    from fpctl.metrics import mean_interval

    _, lo, hi = mean_interval([1.0, 2.0, 4.0])
    assert 1.0 <= lo < 7 / 3 < hi <= 4.0
    for w, seeds in ((0.5, (1, 2, 3)), (0.7, (1,))):
        for seed, pos in zip(seeds, (0.1, 0.2, 0.4)):
            folder = tmp_path / f"sac/wp{w}_seed{seed}"
            folder.mkdir(parents=True)
            (folder / "result.json").write_text(json.dumps({"family": "sac", "w_p": w, "seed": seed, "metrics": {
                "pos_error": pos, "force_error": 1.0}}))
    half, most = sweep.collect(tmp_path)["sac"]
    assert half["ci"]["pos_error"] == pytest.approx([lo / 10, hi / 10]) and half["ci"]["force_error"] == [1.0, 1.0]
    assert most["seeds"] == [1] and most["ci"] == {}
    per = {"w_p": 0.5, "pos_error": 0.2, "force_error": 1.0, "ci": {"pos_error": [0.1, 0.3], "force_error": [0.9, 1.05]}}
    cond = {"w_p": 0.5, "pos_error": 0.29, "force_error": 1.09}
    (row,) = sweep.comparison_rows({"sac": [per], "conditioned": [cond]})
    assert row["matches"] and not row["within_10pct"]  # inside the position interval, force within 10 %
    (row,) = sweep.comparison_rows({"sac": [per], "conditioned": [dict(cond, force_error=1.11)]})
    assert not row["matches"]  # above both the interval's top and 1.1 x the mean
    assert "0.2000 [0.1000, 0.3000]" in sweep.markdown({"sac": [per | {
        "seeds": [1, 2, 3], "train_steps": 3, "contact_ratio": 0.9, "ret": 1.0, "safety_steps": 0.0}]})


def test_several_conditioned_policies_one_per_seed(tmp_path):
    from fpctl.train import train_seeds

    s = SACSettings(**TINY, conditioned=True)
    train_seeds(tmp_path / "c", [3, 4], steps=150, settings=s)
    policies = [tmp_path / "c" / f"seed{k}" / "policy" for k in (3, 4)]
    jobs = sweep.make_jobs("conditioned", (0.2, 0.8), tmp_path / "sweep", policy=policies, episodes=1)
    assert [(j.w_p, j.seed) for j in jobs] == [(0.2, 3), (0.8, 3), (0.2, 4), (0.8, 4)]
    sweep.run_jobs(jobs, workers=1)
    (front,) = sweep.collect(tmp_path / "sweep").values()
    assert [r["seeds"] for r in front] == [[3, 4], [3, 4]]
    for r in front:
        lo, hi = r["ci"]["pos_error"]
        assert min(r["by_seed"]["pos_error"]) <= lo <= r["pos_error"] <= hi <= max(r["by_seed"]["pos_error"])
    with pytest.raises(sweep.SweepError, match="both of training seed 3"):
        sweep.make_jobs("conditioned", (0.2,), tmp_path / "sweep", policy=[policies[0], policies[0]])


def test_conditioned_points_are_evaluated_again_when_the_policy_changes(tmp_path):
    from fpctl.train import train

    s = SACSettings(**TINY, conditioned=True)
    train(tmp_path / "run", seed=0, steps=150, settings=s)
    policy = tmp_path / "run" / "policy"
    jobs = sweep.make_jobs("conditioned", (0.4,), tmp_path / "sweep", policy=policy, episodes=1)
    first = sweep.run_jobs(jobs, workers=1)[0]
    again = sweep.make_jobs("conditioned", (0.4,), tmp_path / "sweep", policy=policy, episodes=1)
    assert sweep.run_jobs(again, workers=1)[0]["seconds"] == first["seconds"]  # reused, same file
    train(tmp_path / "run", seed=0, steps=300, settings=s, resume=True)  # same path, new weights
    retrained = sweep.make_jobs("conditioned", (0.4,), tmp_path / "sweep", policy=policy, episodes=1)
    assert retrained[0].policy_sha256 != jobs[0].policy_sha256
    assert sweep.run_jobs(retrained, workers=1)[0]["train_steps"] == 300 and first["train_steps"] == 150


def test_local_and_ray_executors_agree(tmp_path):
    pytest.importorskip("ray")
    local = sweep.run_jobs(_tiny_jobs(tmp_path / "local"), "local", workers=1)
    remote = sweep.run_jobs(_tiny_jobs(tmp_path / "ray"), "ray", workers=1)
    assert local[0]["metrics"] == remote[0]["metrics"]
    assert local[0]["metrics"]["ret"] != 0.0


def test_report_files_hold_the_runs(tmp_path):
    jobs = sweep.make_jobs("mpc", (0.2, 0.8), tmp_path, episodes=1)
    results = sweep.run_jobs(jobs, workers=1)
    assert results[0]["w_y"] == pytest.approx(results[1]["w_y"] / 4)  # 0.2/0.5 vs 0.8/0.5 of the tuned w_y
    fronts = sweep.write_report(tmp_path)
    data = json.loads((tmp_path / "pareto.json").read_text())
    assert [r["w_p"] for r in data["fronts"]["mpc"]] == [0.2, 0.8]
    for r, res in zip(data["fronts"]["mpc"], results):
        assert r["pos_error"] == res["metrics"]["pos_error"]
        assert r["force_error"] == res["metrics"]["force_error"]
    md = (tmp_path / "pareto.md").read_text()
    for res in results:
        assert f"{res['metrics']['pos_error']:.4f}" in md and f"{res['metrics']['force_error']:.3f}" in md
    assert re.search(r"\*\*0\.[28] \(knee\)\*\*", md)
    from PIL import Image

    with Image.open(tmp_path / "fig9.png") as im:
        assert im.size[0] > 500 and im.size[1] > 300
    assert fronts == data["fronts"]


def test_knee_and_comparison():
    rows = [{"w_p": 0.1, "pos_error": 1.0, "force_error": 0.0}, {"w_p": 0.5, "pos_error": 0.2, "force_error": 0.1},
            {"w_p": 0.9, "pos_error": 0.0, "force_error": 1.0}]
    assert sweep.knee(rows) == 1
    cond = [dict(r, pos_error=r["pos_error"] * 1.05 + 1e-3, force_error=r["force_error"] * 1.2 + 1e-3)
            for r in rows]
    comp = sweep.comparison_rows({"sac": rows, "conditioned": cond})
    assert [c["within_10pct"] for c in comp] == [False, False, False]
    comp = sweep.comparison_rows({"sac": cond, "conditioned": rows})
    assert all(c["within_10pct"] for c in comp)


def test_cli_errors_name_the_argument(capsys, tmp_path):
    assert main(["sweep", "pareto", "--weights", "0:2:0.5", "--out", str(tmp_path)]) == 2
    assert "--weights" in capsys.readouterr().err
    assert main(["sweep", "pareto", "--set", "reward.w_p=0.3", "--out", str(tmp_path)]) == 2
    assert "reward.w_p" in capsys.readouterr().err
    assert main(["sweep", "pareto", "--controller", "pid", "--out", str(tmp_path)]) == 2
    assert "--controller" in capsys.readouterr().err
    from fpctl.controllers.sac import shipped_policy

    code = main(["sweep", "pareto", "--conditioned", str(shipped_policy(42)), "--weights", "0.5", "--episodes", "1",
                 "--out", str(tmp_path), "--quiet"])
    assert code == 2
    assert "not a weight-conditioned policy" in capsys.readouterr().err


def test_shipped_sweep_report_is_made_from_its_results():
    """rl/pareto's tables and figure data are the collected results, over three training seeds a weight, and
    the conditioned ones are the shipped policies' (one per seed)."""
    import hashlib
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "rl"
    data = json.loads((root / "pareto" / "pareto.json").read_text())
    fronts = json.loads(json.dumps(sweep.collect(root / "pareto")))
    assert data["fronts"] == fronts
    assert data["comparison"] == json.loads(json.dumps(sweep.comparison_rows(fronts)))
    assert set(fronts) == {"sac", "conditioned", "mpc"} and all(len(rows) == 9 for rows in fronts.values())
    for family in ("sac", "conditioned"):
        assert all(r["seeds"] == [42, 43, 44] and r["ci"]["pos_error"][0] <= r["pos_error"] <= r["ci"]["pos_error"][1]
                   for r in fronts[family]), family
    shipped = {}
    for seed in (42, 43, 44):
        policy = root / "policies" / f"sac_conditioned_seed{seed}"
        digest = hashlib.sha256(policy.with_suffix(".safetensors").read_bytes()).hexdigest()
        shipped[seed] = (digest, json.loads(policy.with_suffix(".json").read_text()))
    results = [json.loads(p.read_text()) for p in (root / "pareto" / "conditioned").glob("*/result.json")]
    assert len(results) == 27
    for r in results:
        digest, desc = shipped[r["policy_seed"]]
        assert r["job"]["policy_sha256"] == digest and r["train_steps"] == desc["steps"]
    at_half = next(r for r in fronts["conditioned"] if r["w_p"] == 0.5)
    for seed, pos in zip(at_half["seeds"], at_half["by_seed"]["pos_error"]):
        assert pos == pytest.approx(shipped[seed][1]["metrics"]["pos_error"], rel=1e-6)  # the export's own evaluation