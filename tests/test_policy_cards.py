"""The shipped policies' page (issue 28): every description records the constants that rebuild its network without
fpctl, a plain-PyTorch snippet rebuilds each shipped policy from its two files, and a card per policy tells what it
was trained on, for how long, what it reaches and what it misses."""

from __future__ import annotations

import ast
import csv
import importlib.util
import json
import runpy
import shutil
import subprocess
import sys
from pathlib import Path

import docutils.core
import numpy as np
import pytest

from fpctl.config import Config
from fpctl.controllers.sac import shipped_policy
from fpctl.env import ForcePositionEnv
from fpctl.learn.policy import PolicyError, export_policy, load_policy, policy_paths, refresh_description
from fpctl.resources import shipped

REPO = Path(__file__).resolve().parents[1]
ROOT = shipped("rl", "policies")
SHIPPED = sorted(ROOT.rglob("*.json"))
SNIPPET = REPO / "docs" / "plain_pytorch.py"
TINY = {"hidden1": 16, "hidden2": 16, "hidden3": 8, "learning_starts": 100, "buffer_size": 500,
        "eval_every": 10**6, "eval_episodes": 1, "checkpoint_every": 10**6}
#: The paper's actor (section 3.4), written out here rather than read from fpctl.
PAPER_OPS = ["linear", "layer_norm", "relu", "linear", "layer_norm", "relu", "linear", "relu", "linear", "tanh"]


def _copy(tmp_path: Path, policy: Path, name: str = "p", **changes) -> Path:
    """A copy of ``policy``'s two files as ``tmp_path/name``, its description updated with ``changes``."""
    w, j = policy_paths(policy)
    shutil.copyfile(w, tmp_path / f"{name}.safetensors")
    (tmp_path / f"{name}.json").write_text(json.dumps(json.loads(j.read_text()) | changes, indent=2))
    return tmp_path / name


def _generator():
    spec = importlib.util.spec_from_file_location("docs_generate", REPO / "docs" / "_generate.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# -- the network's record ----------------------------------------------------------------------------


@pytest.mark.parametrize("description", SHIPPED, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_shipped_description_records_its_network(description):
    desc = json.loads(description.read_text())
    rec, net = desc["network"], load_policy(description)[0]
    assert rec["dtype"] == "float32"
    assert [layer["op"] for layer in rec["layers"]] == PAPER_OPS
    norms = [m for m in net.latent if type(m).__name__ == "LayerNorm"]
    assert [layer["eps"] for layer in rec["layers"] if layer["op"] == "layer_norm"] == [m.eps for m in norms] == [1e-5] * 2
    from safetensors import safe_open

    with safe_open(str(description.with_suffix(".safetensors")), framework="pt") as f:
        names = set(f.keys())
    assert {layer[k] for layer in rec["layers"] for k in ("weight", "bias") if k in layer} == names
    n_in = desc["architecture"]["obs_dim"]
    assert rec["input"]["size"] == len(rec["input"]["layout"]) == n_in
    assert rec["input"]["scale"] == desc.get("input_scale", [1.0] * n_in)
    env = ForcePositionEnv(Config.from_dict(desc["training"]["config"]))
    assert rec["output"]["torque_scale"] == env.tau_max.tolist() and rec["output"]["range"] == [-1.0, 1.0]
    assert rec["input"]["layout"][env.layout.contact].startswith("contact")
    assert (rec["input"]["layout"][-1].startswith("w_p")) == bool(desc["conditioned"])


def test_refresh_writes_what_export_writes(tmp_path):
    """The shipped descriptions got their network from refresh_description: the same entry export writes."""
    from fpctl.learn.sac import PaperSAC
    from fpctl.learn.settings import SACSettings

    settings = SACSettings(**TINY, y_err_gain=10.0)
    model = PaperSAC(ForcePositionEnv(), settings, seed=0)
    meta = {"training": {"settings": settings.__dict__, "config": Config().to_dict()}}
    _, j = export_policy(model, tmp_path / "p", meta, arm="")
    exported = json.loads(j.read_text())
    assert exported["network"]["input"]["scale"] == [1.0] * 6 + [10.0, 1.0, 1.0] == exported["input_scale"]
    j.write_text(json.dumps({k: v for k, v in exported.items() if k != "network"}))
    assert refresh_description(tmp_path / "p") == j
    assert json.loads(j.read_text()) == exported


def test_a_description_without_its_network_loads_the_same(tmp_path):
    desc = json.loads(policy_paths(shipped_policy(42))[1].read_text())
    old = _copy(tmp_path, shipped_policy(42))
    old.with_suffix(".json").write_text(json.dumps({k: v for k, v in desc.items() if k != "network"}))
    a, b = load_policy(old)[0], load_policy(shipped_policy(42))[0]
    for obs in np.random.default_rng(0).uniform(-1.0, 1.0, (10, 9)):
        np.testing.assert_array_equal(a.act(obs), b.act(obs))
    with pytest.raises(PolicyError, match="no training config"):
        no_config = _copy(tmp_path, old, "q", training={})
        refresh_description(no_config)


def _changed(network: dict, path: tuple, value) -> dict:
    out = json.loads(json.dumps(network))
    node = out
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return out


@pytest.mark.parametrize(("path", "value", "needle"), [
    (("layers", 1, "eps"), 1e-3, r"network\.layers\[1\] is"),
    (("layers", 2, "op"), "tanh", r"network\.layers\[2\] is"),
    (("layers", 0, "weight"), "latent.3.weight", r"network\.layers\[0\] is"),
    (("layers",), [], "must list the 10 layers"),
    (("dtype",), "float16", "dtype must be 'float32'"),
    (("input", "scale", 6), 10.0, r"input\.scale is .* times \[1\.0"),
    (("input", "size"), 10, "input.size must be obs_dim, 9"),
    (("output", "size"), 3, "output.size must be act_dim, 2"),
], ids=["eps", "op", "tensor", "layers", "dtype", "scale", "inputs", "outputs"])
def test_a_network_other_than_policynets_is_refused(tmp_path, path, value, needle):
    """A description that records another network than the one PolicyNet computes is refused in one line."""
    network = json.loads(policy_paths(shipped_policy(42))[1].read_text())["network"]
    p = _copy(tmp_path, shipped_policy(42), network=_changed(network, path, value))
    with pytest.raises(PolicyError, match=needle) as exc:
        load_policy(p)
    assert "\n" not in str(exc.value) and str(p.with_suffix(".json")) in str(exc.value)
    with pytest.raises(PolicyError, match="must be a table"):
        load_policy(_copy(tmp_path, shipped_policy(42), "q", network=[]))


# -- the plain-PyTorch snippet -----------------------------------------------------------------------


def test_the_snippet_needs_only_torch_safetensors_and_json():
    tree = ast.parse(SNIPPET.read_text())
    imported = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert imported == {"json", "sys", "pathlib", "torch", "safetensors"}
    # run as the docs say, from the repository's root: it prints the seed-42 policy's action, importing no fpctl
    code = ("import runpy, sys; runpy.run_path('docs/plain_pytorch.py', run_name='__main__'); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'fpctl'))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    action_line, modules = out.stdout.strip().splitlines()
    assert modules == "[]"
    obs, _ = ForcePositionEnv().reset(seed=1000)  # the snippet's observation is this one
    expected = load_policy(shipped_policy(42))[0].act(obs)
    shown = json.loads(action_line.split("action ")[1].split(" torque")[0])
    np.testing.assert_allclose(shown, expected, atol=1e-6)
    assert action_line in (REPO / "docs" / "policies.rst").read_text()  # the output the page shows


@pytest.mark.parametrize("description", SHIPPED, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_the_snippets_actions_are_policynets(description):
    snippet = runpy.run_path(str(SNIPPET))
    policy, network = snippet["load"](description.with_suffix(""))
    net = load_policy(description)[0]
    for obs in np.random.default_rng(7).uniform(-1.5, 1.5, (50, net.obs_dim)):
        np.testing.assert_allclose(snippet["act"](policy, network, obs).numpy(), net.act(obs), rtol=0, atol=1e-6)


def test_the_snippet_applies_the_input_scale(tmp_path):
    """A policy that reads the height error times 10 (sac.y_err_gain): the snippet and PolicyNet agree, and the
    factor changes the action."""
    desc = json.loads(policy_paths(shipped_policy(42))[1].read_text())
    scale = [1.0] * 6 + [10.0, 1.0, 1.0]
    network = _changed(desc["network"], ("input", "scale"), scale)
    p = _copy(tmp_path, shipped_policy(42), input_scale=scale, network=network)
    snippet = runpy.run_path(str(SNIPPET))
    policy, rec = snippet["load"](p)
    scaled, plain = load_policy(p)[0], load_policy(shipped_policy(42))[0]
    obs = np.array([1.2, -1.0, 0.1, 0.0, -0.2, 0.0, 0.05, 0.0, 1.0])
    np.testing.assert_allclose(snippet["act"](policy, rec, obs).numpy(), scaled.act(obs), rtol=0, atol=1e-6)
    assert np.abs(scaled.act(obs) - plain.act(obs)).max() > 1e-3


# -- the cards -------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def cards() -> dict[str, str]:
    """Each shipped policy's card, by its path under rl/policies, and the summary table ('')."""
    text = _generator().policy_cards(REPO)
    parts = text.split("\n``rl/policies/")
    out = {"": parts[0]}
    for part in parts[1:]:
        name, _, body = part.partition("``\n")
        out[name] = body
    return out


def test_every_shipped_policy_has_a_card(cards):
    assert sorted(cards) == sorted(["", *(p.relative_to(ROOT).with_suffix("").as_posix() for p in SHIPPED)])
    for p in SHIPPED:
        desc, card = json.loads(p.read_text()), cards[p.relative_to(ROOT).with_suffix("").as_posix()]
        assert f"{desc['steps']:,} steps (training seed {desc['seed']})" in card
        assert f"position error {desc['metrics']['pos_error']:.4g} m" in card
        assert desc["metrics_protocol"] in card
        assert f"``{p.relative_to(ROOT).with_suffix('').as_posix()}``" in cards[""]


def test_the_cards_read_the_training_logs(cards):
    """The seed-43 policy held a height offset of 115 mm at the end (rl/README.md): its card says it misses the
    paper's position error and shows the log's last position errors, each above 30 mm."""
    with (shipped("rl", "logs", "seed43") / "evals.csv").open() as f:
        last = list(csv.DictReader(f))[-5:]
    card, errors = cards["sac_seed43"], [f"{float(r['pos_error']) * 1000:.0f}" for r in last]
    assert "``rl/logs/seed43/evals.csv``, 60 greedy evaluations" in card
    assert f"({', '.join(errors)} mm)" in card
    assert "above 30 mm in 5 of its last 5 evaluations" in card
    assert "the paper's position error 0.0494 m (this: 0.1288)" in card
    # seed 42 beats the paper's position error (0.0373 m against 0.0494): not listed among what it misses
    assert "position error 0.0494" not in cards["sac_seed42"] and "force error 0.4689 N" in cards["sac_seed42"]
    # seed 44 of sac_dr was evaluated on 5 episodes at export: no comparison with the paper's 30-episode values
    assert "paper" not in cards["sac_dr_seed44"].split(":Misses:")[1]
    assert "48.8 steps/s" in cards["sac_dr_seed44"]


def test_the_cards_name_what_differs_from_the_defaults(cards):
    assert "``arm.urdf = 'planar_3dof'``" in cards["planar_3dof/sac_seed42"]
    assert "``relabel = 1.0``" in cards["sac_conditioned_seed42"] and "w_p = 0.5" in cards["sac_conditioned_seed42"]
    assert "scenario ``randomized``" in cards["sac_dr_seed42"]
    assert ":SAC settings not the paper's (task §9): none" in cards["sac_seed42"]
    assert ":Task fields not the task's defaults: none" in cards["sac_seed42"]


def test_a_card_prefers_the_recorded_steady_state_height_error(tmp_path):
    """Where the export recorded the steady-state height error, or the log has it, the card reads it, not the
    position error."""
    gen = _generator()
    policies = tmp_path / "rl" / "policies"
    policies.mkdir(parents=True)
    desc = json.loads(policy_paths(shipped_policy(42))[1].read_text())
    (policies / "sac_seed1.json").write_text(json.dumps(desc | {"metrics": desc["metrics"] | {"ss_y_error": 0.05}}))
    (policies / "sac_seed2.json").write_text(json.dumps(desc))
    log = tmp_path / "rl" / "logs" / "seed2"
    log.mkdir(parents=True)
    rows = "".join(f"{s},3800,0.09,0.5,0.96,0.012\n" for s in range(5000, 30001, 5000))
    (log / "evals.csv").write_text("step,return,pos_error,force_error,contact_ratio,ss_y_error\n" + rows)
    text = gen.policy_cards(tmp_path)
    one, two = text.split("``rl/policies/sac_seed1``")[1].split("``rl/policies/sac_seed2``")
    assert "steady-state height error 50 mm at export, above 30 mm" in one
    assert ":Its training log:" not in one  # no log of its own
    assert "height error" not in two.split(":Misses:")[1] and "position error (whole" not in two


def test_the_cards_are_restructuredtext_without_warnings():
    text = _generator().policy_cards(REPO)
    docutils.core.publish_doctree(text, settings_overrides={"halt_level": 2, "report_level": 2})


def test_the_policies_page_is_in_the_docs():
    page = (REPO / "docs" / "policies.rst").read_text()
    assert ".. literalinclude:: plain_pytorch.py" in page and ".. include:: _generated/policy_cards.rst" in page
    assert "   policies\n" in (REPO / "docs" / "index.rst").read_text()
