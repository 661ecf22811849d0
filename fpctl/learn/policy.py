"""Exported SAC policies: ``safetensors`` weights and a JSON description.

A policy is two files side by side, ``NAME.safetensors`` (the actor's weights,
nothing else) and ``NAME.json`` (architecture, observation and action
conventions, training settings and config, seed, steps, metrics). Loading runs
no pickle and no code from either file; a corrupt or mismatched file is a
:class:`PolicyError` that says what is wrong. The network is
:class:`~fpctl.learn.nets.PolicyNet`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch as th

from fpctl._io import write_atomic
from fpctl.errors import FpctlError
from fpctl.learn.nets import PolicyNet, hidden

__all__ = ["FORMAT", "PolicyError", "export_policy", "load_policy", "policy_paths"]

FORMAT = "fpctl-sac-actor"
VERSION = 1


class PolicyError(FpctlError, ValueError):
    """A policy file is missing, corrupt, or does not match its description."""


def policy_paths(path: str | Path) -> tuple[Path, Path]:
    """The two files of the policy at ``path`` (with or without a suffix): weights, description."""
    p = Path(path)
    base = p.with_suffix("") if p.suffix in (".safetensors", ".json") else p
    return base.with_suffix(".safetensors"), base.with_suffix(".json")


def export_policy(model: Any, path: str | Path, meta: dict[str, Any]) -> tuple[Path, Path]:
    """Write the actor of a trained :class:`fpctl.learn.sac.PaperSAC` as safetensors + JSON.

    Returns the two paths. Both are written atomically.
    """
    from safetensors.torch import save

    actor = model.actor
    s = model.settings
    widths = hidden(s)
    net = PolicyNet(int(actor.observation_space.shape[0]), int(actor.action_space.shape[0]), widths)
    state = {f"latent.{k}": v for k, v in actor.latent_pi.state_dict().items()}
    state |= {f"mu.{k}": v for k, v in actor.mu.state_dict().items()}
    net.load_state_dict(state)  # checks that the two architectures agree
    w_path, j_path = policy_paths(path)
    tensors = {k: v.detach().contiguous().float() for k, v in net.state_dict().items()}
    write_atomic(w_path, save(tensors))
    desc = {
        "format": FORMAT,
        "version": VERSION,
        "architecture": {"obs_dim": net.obs_dim, "act_dim": net.act_dim, "hidden": list(widths),
                         "layers": "Linear-LayerNorm-ReLU, Linear-LayerNorm-ReLU, Linear-ReLU, Linear (mu)",
                         "output": "tanh(mu)"},
        "observation": "the environment's 9 numbers, as is (SPEC §4)",
        "conditioned": None,
        "action": "tanh(mu) in [-1, 1]: joint torque / URDF effort limit",
        "weights": w_path.name,
    } | meta
    if s.conditioned:
        desc["observation"] = ("the environment's 9 numbers, as is (SPEC §4), then the reward's position "
                               "weight w_p (fpctl.env.WeightConditioned)")
        desc["conditioned"] = {"w_p_range": [s.w_p_low, s.w_p_high]}
    write_atomic(j_path, json.dumps(desc, indent=2, default=str))
    return w_path, j_path


def load_policy(path: str | Path) -> tuple[PolicyNet, dict[str, Any]]:
    """Load ``NAME.safetensors`` + ``NAME.json`` into a :class:`PolicyNet`.

    Raises
    ------
    PolicyError
        Missing file, unreadable JSON, wrong format, corrupt weights, or weights that
        do not match the described architecture.
    """
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    w_path, j_path = policy_paths(path)
    for p in (w_path, j_path):
        if not p.is_file():
            raise PolicyError(f"policy file not found: {p}")
    try:
        desc = json.loads(j_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise PolicyError(f"{j_path}: not valid JSON ({exc})") from None
    if not isinstance(desc, dict) or desc.get("format") != FORMAT:
        raise PolicyError(f"{j_path}: not an fpctl policy description (format must be {FORMAT!r})")
    if desc.get("version") != VERSION:
        raise PolicyError(f"{j_path}: version {desc.get('version')!r} is not supported (expected {VERSION})")
    try:
        arch = desc["architecture"]
        net = PolicyNet(int(arch["obs_dim"]), int(arch["act_dim"]), tuple(int(h) for h in arch["hidden"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise PolicyError(f"{j_path}: bad architecture entry ({exc})") from None
    try:
        tensors = load_file(str(w_path))
    except (SafetensorError, OSError, ValueError) as exc:
        raise PolicyError(f"{w_path}: corrupt safetensors file ({exc})") from None
    try:
        net.load_state_dict(tensors, strict=True)
    except RuntimeError as exc:
        raise PolicyError(f"{w_path}: weights do not match the architecture in {j_path.name}: "
                          f"{str(exc).splitlines()[0]}") from None
    if not all(th.isfinite(t).all() for t in tensors.values()):
        raise PolicyError(f"{w_path}: weights are not finite")
    net.eval()
    return net, desc
