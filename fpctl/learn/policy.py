"""Exported SAC policies: ``safetensors`` weights and a JSON description.

A policy is two files side by side, ``NAME.safetensors`` (the actor's weights,
nothing else) and ``NAME.json`` (architecture, observation and action
conventions, training settings and config, seed, steps, metrics). Its
``training.machine`` says how the training computed: the CPU's model, the
number format of the products (``"bfloat16"`` or ``"float32"``, what
``bf16 = "auto"`` chose there) and whether the gradient step was compiled;
policies exported before it was recorded have none, and load the same. The
weights are float32 either way.

The description says what it goes with: ``weights_sha256``, the SHA-256 of the
weights file (hex), and ``arm``, the name of the arm the policy was trained on
(:func:`fpctl.model.arm_name`: the URDF's or robot sub-chain's name, empty for
the paper's arm). Loading compares the weights with the digest and, where the
caller names the task's arm, that arm with the policy's (:func:`check_arm`); a
description without either field is refused, so that files which do not belong
together are never run. Loading runs
no pickle and no code from either file; a corrupt or mismatched file is a
:class:`PolicyError` that says what is wrong. The network is
:class:`~fpctl.learn.nets.PolicyNet`.

Its ``network`` entry (:func:`network_description`) holds every constant needed
to rebuild the network and use it without fpctl: the number format, the
observation's layout and the factors on it, each layer in order with its
tensors' names, sizes and the LayerNorm's epsilon, the output's squashing and
the torque it stands for. Loading checks that it describes the network
:class:`~fpctl.learn.nets.PolicyNet` computes; a description written before it
was recorded has none and loads the same (:func:`refresh_description` adds it).
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import torch as th

from fpctl._io import write_atomic
from fpctl.config import Config
from fpctl.errors import FpctlError
from fpctl.learn import nets
from fpctl.learn.nets import PolicyNet, hidden, torch_threads
from fpctl.observation import Layout

__all__ = ["FORMAT", "PolicyError", "check_arm", "export_policy", "load_policy", "network_description",
           "policy_paths", "refresh_description"]

FORMAT = "fpctl-sac-actor"
VERSION = 1

#: What a policy file may describe, checked before anything is allocated: every layer's width and the
#: input and output sizes at most MAX_WIDTH, at most MAX_PARAMETERS in all, a JSON file of at most MAX_JSON bytes.
MAX_WIDTH = 4096
MAX_PARAMETERS = 20_000_000
MAX_JSON = 1_000_000
#: The longest arm name a description may give (a robot and its moving joints: ``ur5__shoulder_lift_elbow_wrist_1``).
MAX_ARM_NAME = 200
_FLOATS = {"F16": th.float16, "BF16": th.bfloat16, "F32": th.float32, "F64": th.float64}
_HEX64 = re.compile(r"[0-9a-fA-F]{64}")
#: What each operation of a description's ``network.layers`` computes, in torch's conventions.
OPERATIONS = {
    "linear": "y = x @ weight.T + bias (weight: out x in)",
    "layer_norm": "y = (x - mean(x)) / sqrt(var(x) + eps) * weight + bias, over the last axis, var the biased "
                  "variance (torch.nn.LayerNorm)",
    "relu": "y = max(x, 0)",
    "tanh": "y = tanh(x)",
}


class PolicyError(FpctlError, ValueError):
    """A policy file is missing, corrupt, or does not match its description."""


def policy_paths(path: str | Path) -> tuple[Path, Path]:
    """The two files of the policy at ``path`` (with or without a suffix): weights, description."""
    p = Path(path)
    base = p.with_suffix("") if p.suffix in (".safetensors", ".json") else p
    return base.with_suffix(".safetensors"), base.with_suffix(".json")


def export_policy(model: Any, path: str | Path, meta: dict[str, Any], *, arm: str,
                  actor: Any = None) -> tuple[Path, Path]:
    """Write the actor of a trained :class:`fpctl.learn.sac.PaperSAC` as safetensors + JSON.

    Parameters
    ----------
    model : PaperSAC
        The trained agent; only its actor is written (the averaged copy, where its settings'
        ``actor_average`` keep one).
    path : str or Path
        The policy's path, with or without a suffix (:func:`policy_paths`).
    meta : dict
        More entries of the description (``training``, ``seed``, ``steps``, ``metrics``, ...).
    arm : str
        The name of the arm it was trained on (:func:`fpctl.model.arm_name`; empty: the paper's arm),
        recorded as ``arm`` with the weights' SHA-256 as ``weights_sha256``.
    actor : stable-baselines3 Actor, optional
        The actor to write, one of ``model``'s; default its
        :attr:`~fpctl.learn.sac.PaperSAC.deployed_actor` (``model.actor`` gives the actor as trained
        where the settings keep an averaged copy).

    Returns
    -------
    tuple of Path
        The weights file and the description, each written atomically (the weights first).
    """
    from safetensors.torch import save

    if not isinstance(arm, str):
        raise TypeError(f"arm must be an arm's name (fpctl.model.arm_name), got {type(arm).__name__}")
    actor = model.deployed_actor if actor is None else actor  # the averaged copy where the settings keep one
    s = model.settings
    widths = hidden(s)
    folded = hasattr(actor, "set_bn_training_mode")  # a CrossQ actor: batch renormalised
    net = PolicyNet(int(actor.observation_space.shape[0]), int(actor.action_space.shape[0]), widths,
                    norm="none" if folded else "layer_norm")
    if folded:  # its renormalisations, in evaluation mode, folded into the linear layers after them
        from fpctl.learn.crossq import folded_actor

        linears, head = folded_actor(actor)
        state = {f"latent.{2 * i}.{k}": v for i, layer in enumerate(linears) for k, v in layer.state_dict().items()}
        state |= {f"mu.{k}": v for k, v in head.state_dict().items()}
    else:
        state = {f"latent.{k}": v for k, v in actor.latent_pi.state_dict().items()}
        state |= {f"mu.{k}": v for k, v in actor.mu.state_dict().items()}
    net.load_state_dict(state)  # checks that the two architectures agree
    w_path, j_path = policy_paths(path)
    tensors = {k: v.detach().contiguous().float() for k, v in net.state_dict().items()}
    weights = save(tensors)
    write_atomic(w_path, weights)
    own = {"weights": w_path.name, "weights_sha256": hashlib.sha256(weights).hexdigest(), "arm": arm}
    desc = {
        "format": FORMAT,
        "version": VERSION,
        "architecture": {"obs_dim": net.obs_dim, "act_dim": net.act_dim, "hidden": list(widths),
                         "layers": "Linear-LayerNorm-ReLU, Linear-LayerNorm-ReLU, Linear-ReLU, Linear (mu)",
                         "output": "tanh(mu)"} | ({"norm": "none", "layers": (
                             "Linear-ReLU, Linear-ReLU, Linear-ReLU, Linear (mu): a CrossQ actor, each batch "
                             "renormalisation folded into the linear layer after it")} if folded else {}),
        "observation": f"the environment's {s.task_inputs(net.obs_dim)} numbers, as is (task §4)",
        "conditioned": None,
        "action": "tanh(mu) in [-1, 1]: joint torque / URDF effort limit",
    } | own | meta | own  # what the weights are and their arm are this function's, whatever meta says
    if s.conditioned:
        desc["observation"] = (f"the environment's {net.obs_dim - 1} numbers, as is (task §4), then the reward's "
                               "position weight w_p (fpctl.env.WeightConditioned)")
        desc["conditioned"] = {"w_p_range": [s.w_p_low, s.w_p_high]}
    extra = net.obs_dim - s.task_inputs(net.obs_dim) - int(s.conditioned)  # a residual agent's base action
    if extra:
        desc["observation"] += (f", then the base controller's action ({s.residual}: {extra} numbers in [-1, 1], "
                                "fpctl.env.ResidualAction); the action applied is the base's plus residual.scale "
                                "times this policy's, clipped to [-1, 1]")
    scale = s.input_scale(net.obs_dim)
    if not np.all(scale == 1.0):  # the networks read the observation times these factors (fpctl.env.InputScale)
        desc["input_scale"] = scale.tolist()
        desc["observation"] += ", each times input_scale"
    net.input_scale = scale
    desc["network"] = network_description(net, model.env.get_attr("config")[0], s.conditioned, residual=extra)
    write_atomic(j_path, json.dumps(desc, indent=2, default=str))
    return w_path, j_path


def network_description(net: PolicyNet, config: Config, conditioned: bool, residual: int = 0) -> dict[str, Any]:
    """The ``network`` entry of a policy's description: every constant needed to rebuild ``net`` without fpctl.

    Parameters
    ----------
    net : PolicyNet
        The network (its sizes, layers and ``input_scale``; on any device, ``meta`` included).
    config : Config
        The task it was trained on: the observation's scales and the arm's effort limits.
    conditioned : bool
        Whether its last input is the reward's position weight ``w_p`` (:class:`fpctl.env.WeightConditioned`).
    residual : int
        How many inputs after the task's are a base controller's action (a residual agent's, one per joint).

    Returns
    -------
    dict
        ``dtype``; ``input`` (``size``, ``layout``: what each number is, ``scale``: the factors it is multiplied
        by before the first layer); ``layers``, in order, each an ``op`` of :data:`OPERATIONS` with its
        sizes, its tensors' names in the weights file and, for ``layer_norm``, ``eps``; ``output`` (``size``,
        ``range``, ``torque_scale``: the joint torque in N m that an output of 1 commands, the arm's effort
        limits, the environment clipping the action to ``range`` first); ``operations``: :data:`OPERATIONS`.

    Examples
    --------
    >>> from fpctl.config import Config
    >>> from fpctl.learn.nets import PolicyNet
    >>> d = network_description(PolicyNet(9, 2, (256, 256, 128)), Config(), conditioned=False)
    >>> [layer["op"] for layer in d["layers"]][:4], d["layers"][1]["eps"], d["output"]["torque_scale"]
    (['linear', 'layer_norm', 'relu', 'linear'], 1e-05, [40.0, 20.0])
    """
    from fpctl.model import arm_from_config

    return {
        "dtype": "float32",
        "input": {"size": net.obs_dim, "layout": _layout(net.obs_dim, config, conditioned, residual),
                  "scale": [float(x) for x in net.input_scale]},
        "layers": _layers(net),
        "output": {"size": net.act_dim, "range": [-1.0, 1.0],
                   "torque_scale": [float(x) for x in arm_from_config(config).effort_limit]},
        "operations": OPERATIONS,
    }


def _layers(net: PolicyNet) -> list[dict[str, Any]]:
    """What ``net`` computes, layer by layer, read from its modules: the trunk, ``mu``, then ``tanh``."""
    out: list[dict[str, Any]] = []
    for name, module in [*((f"latent.{i}", m) for i, m in enumerate(net.latent)), ("mu", net.mu)]:
        if isinstance(module, th.nn.Linear):
            out.append({"op": "linear", "in": module.in_features, "out": module.out_features,
                        "weight": f"{name}.weight", "bias": f"{name}.bias"})
        elif isinstance(module, th.nn.LayerNorm):
            out.append({"op": "layer_norm", "size": module.normalized_shape[0], "eps": module.eps,
                        "weight": f"{name}.weight", "bias": f"{name}.bias"})
        elif isinstance(module, th.nn.ReLU):
            out.append({"op": "relu"})
        else:  # pragma: no cover - PolicyNet is built of these three
            raise TypeError(f"{name}: {type(module).__name__} is not a layer a description can record")
    return [*out, {"op": "tanh"}]


def _layout(size: int, config: Config, conditioned: bool, residual: int = 0) -> list[str]:
    """What each of the ``size`` inputs is (task §4; then ``residual`` numbers of a base controller's action;
    with ``conditioned``, ``w_p`` last)."""
    lay = Layout.of(size - int(conditioned) - residual)
    vs, f_max, t = config.task.velocity_scale, config.wall.f_max, config.task.contact_threshold
    names = [f"q{i + 1} (rad)" for i in range(lay.n)] + [f"q{i + 1}_dot / {vs:g} (rad/s)" for i in range(lay.n)]
    names += [""] * (lay.size - len(names))
    names[lay.fx] = f"F_x / {f_max:g} (N: the wall's force on the end effector, negative when pressing)"
    names[lay.fy] = f"F_y / {f_max:g} (N)"
    names[lay.y_err] = "clip(y* - y_ee, -1, 1) (m: target height minus the end effector's)"
    names[lay.d_wall] = "clip(x_wall - x_ee, 0, 1) (m: the distance to the wall)"
    names[lay.contact] = f"contact: 1 if |F_x| > {t:g} N, else 0"
    names += [f"the base controller's action on joint {j + 1}, in [-1, 1]" for j in range(residual)]
    return names + (["w_p: the reward's position weight, in [0, 1]"] if conditioned else [])


def refresh_description(path: str | Path) -> Path:
    """Rewrite a policy's description as :func:`export_policy` writes it now: with its ``network`` entry.

    The policy must load (:func:`load_policy`: its pair intact); the entry is computed from the loaded
    network and the training config its description records, the weights are not touched, and
    everything else in the description is kept. Loads again after writing.

    Returns
    -------
    Path
        The description, rewritten atomically.
    """
    net, desc = load_policy(path)
    j_path = policy_paths(path)[1]
    try:
        config = Config.from_dict(desc["training"]["config"])
    except (KeyError, TypeError, ValueError) as exc:
        raise PolicyError(f"{j_path}: no training config to read the observation's scales and the arm from "
                          f"({exc})") from None
    desc["network"] = network_description(net, config, bool(desc.get("conditioned")),
                                          residual=net.act_dim if desc.get("residual") else 0)
    write_atomic(j_path, json.dumps(desc, indent=2, default=str))
    load_policy(path)
    return j_path


def load_policy(path: str | Path, arm: str | None = None) -> tuple[PolicyNet, dict[str, Any]]:
    """Load ``NAME.safetensors`` + ``NAME.json`` into a :class:`PolicyNet`.

    Parameters
    ----------
    path : str or Path
        The policy, with or without a suffix (:func:`policy_paths`).
    arm : str, optional
        The task's arm (:func:`fpctl.model.arm_name`; empty: the paper's): the policy must have been
        trained on it (:func:`check_arm`). ``None``: any arm (to read a policy, not to run it on a task).

    Raises
    ------
    PolicyError
        Missing file, unreadable JSON, wrong format, a description without the weights' digest or the
        arm's name, corrupt weights, weights that do not match the described architecture or are not
        the ones described (their SHA-256 differs), or a policy trained on another arm than ``arm``.
    """
    w_path, j_path = policy_paths(path)
    for p in (w_path, j_path):
        if not p.is_file():
            raise PolicyError(f"policy file not found: {p}")
    if j_path.stat().st_size > MAX_JSON:
        raise PolicyError(f"{j_path}: {j_path.stat().st_size} bytes; a policy description is at most {MAX_JSON}")
    try:
        desc = json.loads(j_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise PolicyError(f"{j_path}: not valid JSON ({type(exc).__name__}: {str(exc)[:80]})") from None
    if not isinstance(desc, dict) or desc.get("format") != FORMAT:
        raise PolicyError(f"{j_path}: not an fpctl policy description (format must be {FORMAT!r})")
    if desc.get("version") != VERSION:
        raise PolicyError(f"{j_path}: version {desc.get('version')!r} is not supported (expected {VERSION})")
    obs_dim, act_dim, widths, norm = _architecture(desc, j_path)
    digest = _recorded_digest(desc, j_path, w_path)
    _recorded_arm(desc, j_path)
    if arm is not None:
        check_arm(desc, arm, j_path)
    with th.device("meta"):  # the declared network's tensors, shapes only: nothing is allocated
        declared = PolicyNet(obs_dim, act_dim, widths, norm)
        shapes = {k: tuple(v.shape) for k, v in declared.state_dict().items()}
    _check_header(w_path, shapes, j_path.name)
    found = _sha256(w_path)
    if found != digest:
        raise PolicyError(f"{w_path}: not the weights that {j_path} describes (their SHA-256 is {found[:16]}..., "
                          f"its weights_sha256 {digest[:16]}...); keep each policy's two files together")
    with torch_threads(nets.INFERENCE_THREADS):  # small tensors too: on two busy cores 3-5 ms against 8-53 ms
        net = _read_weights(w_path, PolicyNet(obs_dim, act_dim, widths, norm))
    net.input_scale = _input_scale(desc, obs_dim, j_path)
    _check_network(desc, declared, net.input_scale, j_path)
    net.eval()
    return net, desc


def _read_weights(w_path: Path, net: PolicyNet) -> PolicyNet:
    """``net`` with the weights of ``w_path`` (their names and shapes checked already): finite, as float32."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    try:
        tensors = load_file(str(w_path))
    except (SafetensorError, OSError, ValueError) as exc:
        raise PolicyError(f"{w_path}: corrupt safetensors file ({exc})") from None
    if not all(th.isfinite(t).all() for t in tensors.values()):
        raise PolicyError(f"{w_path}: weights are not finite")
    net.load_state_dict({k: v.float() for k, v in tensors.items()}, strict=True)
    return net


def _check_network(desc: dict[str, Any], declared: PolicyNet, scale: np.ndarray, j_path: Path) -> None:
    """The description's ``network`` entry, where there is one, describes ``declared`` read with ``scale``."""
    if "network" not in desc:  # exported before it was recorded: PolicyNet's own constants
        return
    rec = desc["network"]
    where = f"{j_path}: network"
    if not isinstance(rec, dict):
        raise PolicyError(f"{where} must be a table (fpctl.learn.policy.network_description)")
    if rec.get("dtype") != "float32":
        raise PolicyError(f"{where}.dtype must be 'float32', got {str(rec.get('dtype'))[:40]!r}")
    expected = _layers(declared)
    layers = rec.get("layers")
    if not isinstance(layers, list) or len(layers) != len(expected):
        raise PolicyError(f"{where}.layers must list the {len(expected)} layers of the architecture, "
                          f"got {str(layers)[:60]}")
    for i, (got, want) in enumerate(zip(layers, expected)):
        if got != want:
            raise PolicyError(f"{where}.layers[{i}] is {str(got)[:120]}; the architecture's is {want}")
    inp, out = rec.get("input"), rec.get("output")
    if not isinstance(inp, dict) or inp.get("size") != declared.obs_dim:
        raise PolicyError(f"{where}.input.size must be obs_dim, {declared.obs_dim}")
    if not isinstance(out, dict) or out.get("size") != declared.act_dim:
        raise PolicyError(f"{where}.output.size must be act_dim, {declared.act_dim}")
    if inp.get("scale") != [float(x) for x in scale]:
        raise PolicyError(f"{where}.input.scale is {str(inp.get('scale'))[:60]}, but the policy reads its "
                          f"observation times {scale.tolist()} (input_scale; ones where absent)")


def _input_scale(desc: dict[str, Any], obs_dim: int, j_path: Path) -> np.ndarray:
    """The description's ``input_scale``: ``obs_dim`` finite factors in (0, 1000]; ones when absent."""
    if "input_scale" not in desc:
        return np.ones(obs_dim)
    raw = desc["input_scale"]
    try:
        scale = np.array(raw, dtype=np.float64)
    except (TypeError, ValueError):
        scale = np.array([])
    if scale.shape != (obs_dim,) or not np.all(np.isfinite(scale) & (scale > 0) & (scale <= 1000)):
        raise PolicyError(f"{j_path}: input_scale must be {obs_dim} numbers in (0, 1000], one per observation, "
                          f"got {str(raw)[:60]}")
    return scale


def check_arm(desc: dict[str, Any], arm: str, path: str | Path) -> None:
    """Refuse a policy trained on another arm than the task's ``arm``.

    Parameters
    ----------
    desc : dict
        The policy's description, as :func:`load_policy` returns it.
    arm : str
        The task's arm (:func:`fpctl.model.arm_name`; empty: the paper's).
    path : str or Path
        The policy (named in the error).

    Raises
    ------
    PolicyError
        The description names no arm, or another one (both are named).
    """
    j_path = policy_paths(path)[1]
    trained = _recorded_arm(desc, j_path)
    if trained != arm:
        raise PolicyError(f"{j_path}: trained on {_arm_label(trained)}, but the task's arm is {_arm_label(arm)}; "
                          "a policy runs only on the arm it was trained on (fpctl train on this arm trains one)")


def _arm_label(name: str) -> str:
    return f"the arm {name!r}" if name else "the paper's arm ('')"


def _recorded_arm(desc: dict[str, Any], j_path: Path) -> str:
    """The description's ``arm``: a string of at most :data:`MAX_ARM_NAME` characters."""
    if "arm" not in desc:
        raise PolicyError(f"{j_path}: no arm, the name of the arm the policy was trained on (exported by an older "
                          "fpctl?); export it again (fpctl export), or add it (fpctl.model.arm_name of the training "
                          "config, '' for the paper's arm)")
    arm = desc["arm"]
    if not isinstance(arm, str) or len(arm) > MAX_ARM_NAME:
        raise PolicyError(f"{j_path}: arm must be an arm's name (fpctl.model.arm_name, '' for the paper's arm) of "
                          f"at most {MAX_ARM_NAME} characters, got {str(arm)[:40]!r}")
    return arm


def _recorded_digest(desc: dict[str, Any], j_path: Path, w_path: Path) -> str:
    """The description's ``weights_sha256``: 64 hexadecimal digits, lower case."""
    if "weights_sha256" not in desc:
        raise PolicyError(f"{j_path}: no weights_sha256, the SHA-256 of the weights it describes (exported by an "
                          f"older fpctl?); export it again (fpctl export), or add it (sha256sum {w_path.name}) "
                          "once you know the two files belong together")
    digest = desc["weights_sha256"]
    if not isinstance(digest, str) or not _HEX64.fullmatch(digest):
        raise PolicyError(f"{j_path}: weights_sha256 must be the 64 hexadecimal digits of a SHA-256, "
                          f"got {str(digest)[:40]!r}")
    return digest.lower()


def _sha256(path: Path) -> str:
    """The SHA-256 of a file (hex), read in pieces."""
    h = hashlib.sha256()
    try:
        with path.open("rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    except OSError as exc:
        raise PolicyError(f"{path}: cannot be read ({exc})") from None
    return h.hexdigest()


def _architecture(desc: dict[str, Any], j_path: Path) -> tuple[int, int, tuple[int, int, int], str]:
    """The description's input size, output size, three hidden widths, bounded (:data:`MAX_WIDTH`,
    :data:`MAX_PARAMETERS`), and the trunk's normalisation (:data:`fpctl.learn.nets.NORMS`; absent: the
    paper's LayerNorm)."""
    arch = desc.get("architecture")
    if not isinstance(arch, dict):
        raise PolicyError(f"{j_path}: architecture must be a table with obs_dim, act_dim and hidden")
    widths = arch.get("hidden")
    if not isinstance(widths, list) or len(widths) != 3:
        raise PolicyError(f"{j_path}: architecture.hidden must be a list of 3 layer widths (the paper's trunk), "
                          f"got {str(widths)[:60]}")
    sizes = {"obs_dim": arch.get("obs_dim"), "act_dim": arch.get("act_dim")}
    sizes |= {f"hidden[{i}]": h for i, h in enumerate(widths)}
    for name, n in sizes.items():
        if not isinstance(n, int) or isinstance(n, bool) or not 1 <= n <= MAX_WIDTH:
            raise PolicyError(f"{j_path}: architecture.{name} must be a whole number in [1, {MAX_WIDTH}], "
                              f"got {str(n)[:40]}")
    obs_dim, act_dim, (h1, h2, h3) = sizes["obs_dim"], sizes["act_dim"], widths
    params = (obs_dim + 3) * h1 + (h1 + 3) * h2 + (h2 + 1) * h3 + (h3 + 1) * act_dim
    if params > MAX_PARAMETERS:
        raise PolicyError(f"{j_path}: the architecture has {params:,} parameters; at most {MAX_PARAMETERS:,}")
    norm = arch.get("norm", "layer_norm")
    if norm not in nets.NORMS:
        raise PolicyError(f"{j_path}: architecture.norm must be one of {', '.join(nets.NORMS)}, got {str(norm)[:40]!r}")
    return obs_dim, act_dim, (h1, h2, h3), norm


def _check_header(w_path: Path, shapes: dict[str, tuple[int, ...]], described_in: str) -> None:
    """The weights file holds exactly the tensors of ``shapes``, each floating point: read from its header."""
    from safetensors import SafetensorError, safe_open

    try:
        with safe_open(str(w_path), framework="pt") as f:
            found = {k: (f.get_slice(k).get_dtype(), tuple(f.get_slice(k).get_shape())) for k in f.keys()}  # noqa: SIM118
    except (SafetensorError, OSError, ValueError) as exc:
        raise PolicyError(f"{w_path}: corrupt safetensors file ({exc})") from None
    if set(found) != set(shapes):
        missing, extra = sorted(set(shapes) - set(found)), sorted(set(found) - set(shapes))
        raise PolicyError(f"{w_path}: weights do not match the architecture in {described_in}: "
                          f"missing {missing[:4]}, unexpected {extra[:4]}")
    for k, (dtype, shape) in found.items():
        if dtype not in _FLOATS:
            raise PolicyError(f"{w_path}: tensor {k} is {dtype}; weights must be floating point "
                              f"({', '.join(_FLOATS)})")
        if shape != shapes[k]:
            raise PolicyError(f"{w_path}: weights do not match the architecture in {described_in}: tensor {k} "
                              f"has shape {list(shape)}, the architecture needs {list(shapes[k])}")
