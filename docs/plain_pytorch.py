"""A shipped fpctl policy in plain PyTorch: torch, safetensors and json only, no fpctl.

Run from the repository's root: ``python docs/plain_pytorch.py [rl/policies/NAME]``.
"""

import json
import sys
from pathlib import Path

import torch
from safetensors.torch import load_file


def load(path):
    """The network of the policy at ``path`` (NAME.json + NAME.safetensors), and its description's ``network``."""
    path = Path(path)
    network = json.loads(path.with_suffix(".json").read_text())["network"]
    weights = load_file(str(path.with_suffix(".safetensors")))
    layers = []
    for layer in network["layers"]:  # in order; what each op computes: network["operations"]
        if layer["op"] == "linear":
            module = torch.nn.Linear(layer["in"], layer["out"])
        elif layer["op"] == "layer_norm":
            module = torch.nn.LayerNorm(layer["size"], eps=layer["eps"])
        elif layer["op"] == "relu":
            module = torch.nn.ReLU()
        elif layer["op"] == "tanh":
            module = torch.nn.Tanh()
        else:
            raise ValueError(f"unknown layer {layer['op']!r}")
        if "weight" in layer:
            module.load_state_dict({"weight": weights[layer["weight"]], "bias": weights[layer["bias"]]})
        layers.append(module)
    return torch.nn.Sequential(*layers).eval(), network


def act(policy, network, obs):
    """The action in [-1, 1] (one per joint) for one observation (its numbers in network["input"]["layout"])."""
    scale = torch.tensor(network["input"]["scale"], dtype=torch.float64)
    x = (torch.as_tensor(obs, dtype=torch.float64) * scale).to(torch.float32).reshape(1, -1)
    with torch.no_grad():
        return policy(x)[0]


if __name__ == "__main__":
    policy, network = load(sys.argv[1] if len(sys.argv) > 1 else "rl/policies/sac_seed42")
    # The first observation of the episode of start seed 1000 (the arm at rest, 0.29 m from the wall).
    obs = [1.4608320404755815, -1.0936457879363541, 0.0, 0.0, 0.0, 0.0, -0.38057627705094943, 0.29179213930374065, 0.0]
    if network["input"]["size"] == len(obs) + 1:  # a weight-conditioned policy reads w_p last
        obs.append(0.5)
    action = act(policy, network, obs)
    torque = action * torch.tensor(network["output"]["torque_scale"])  # N m, one per joint
    print("action", [round(a, 6) for a in action.tolist()], "torque (N m)", [round(t, 4) for t in torque.tolist()])
