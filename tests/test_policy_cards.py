"""The shipped policies' page (issue 28): every description records the constants that rebuild its network without
fpctl."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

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
