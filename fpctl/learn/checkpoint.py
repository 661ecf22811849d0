"""Training checkpoints that execute nothing when loaded: safetensors, ``.npz`` and JSON.

A checkpoint is a folder of three files:

``weights.safetensors``
    The policy's networks (actor, critics, target critics, and the averaged actor where the settings
    keep one), the entropy coefficient, every Adam moment and step count, and torch's RNG state.
``buffer.npz``
    The replay buffer's filled rows, read with ``numpy.load(allow_pickle=False)``.
``state.json``
    Counters (step, updates, episodes), the seed, the SAC settings, the
    optimisers' hyperparameters and the states of numpy's, the action space's
    and the environment's generators.

stable-baselines3's own ``save`` writes ``model.zip`` and ``replay_buffer.pkl``,
which unpickle on load: a run folder is something people send each other, so
fpctl never reads those. A folder that holds only them (written by fpctl before
this format) is refused with :class:`OldCheckpoint`.

The checkpoint is taken after a step's transition is stored and before that
step's gradient update (:meth:`fpctl.learn.sac.PaperSAC._on_step`); :func:`load`
returns the model with that update still to do (``pending_update``), so that a
resumed run makes the same sequence of updates as one that never stopped.
"""

from __future__ import annotations

import io
import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from fpctl._io import write_atomic
from fpctl.errors import FpctlError

__all__ = ["FORMAT", "CheckpointError", "MissingCheckpoint", "OldCheckpoint", "load", "read_state", "save"]

FORMAT = "fpctl-sac-checkpoint"
VERSION = 1
WEIGHTS, BUFFER, STATE = "weights.safetensors", "buffer.npz", "state.json"
_OPTIMISERS = ("actor", "critic", "ent_coef")
_BUFFER_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


class CheckpointError(FpctlError, ValueError):
    """A checkpoint folder is missing, corrupt, or does not fit the run."""


class MissingCheckpoint(CheckpointError):
    """The folder holds no checkpoint at all."""


class OldCheckpoint(CheckpointError):
    """A checkpoint in stable-baselines3's pickle format (fpctl before the safe format): not loaded."""


def _optimisers(model: Any) -> dict[str, Any]:
    return {"actor": model.actor.optimizer, "critic": model.critic.optimizer, "ent_coef": model.ent_coef_optimizer}


def save(model: Any, folder: Path, step: int, seed: int, env_rng: dict[str, Any] | None = None,
         pending_update: bool = False) -> None:
    """Write ``model``'s full training state into ``folder`` (created; files replaced atomically).

    ``env_rng`` is the training environment's generator state to restart from
    (:meth:`fpctl.env.ForcePositionEnv.rng_state`, taken before the current episode's reset);
    ``pending_update`` says that the step's gradient update has not been made yet.
    """
    import torch as th
    from safetensors.torch import save as save_tensors

    folder.mkdir(parents=True, exist_ok=True)
    tensors = {f"policy.{k}": v.detach() for k, v in model.policy.state_dict().items()}
    tensors["log_ent_coef"] = model.log_ent_coef.detach()
    if model.actor_average is not None:
        tensors |= {f"actor_average.{k}": v.detach() for k, v in model.actor_average.state_dict().items()}
    groups = {}
    for name, opt in _optimisers(model).items():
        sd = opt.state_dict()
        groups[name] = sd["param_groups"]
        for idx, entry in sd["state"].items():
            for key, val in entry.items():
                tensors[f"optim.{name}.{idx}.{key}"] = th.as_tensor(val).detach()
    tensors["rng.torch"] = th.get_rng_state()
    write_atomic(folder / WEIGHTS, save_tensors({k: v.contiguous().clone() for k, v in tensors.items()}))

    buf = model.replay_buffer
    n = buf.buffer_size if buf.full else buf.pos
    arrays = {k: getattr(buf, k)[:n] for k in _BUFFER_ARRAYS}
    if hasattr(buf, "dr_dw"):
        arrays["dr_dw"] = buf.dr_dw[:n]
    raw = io.BytesIO()
    np.savez(raw, **arrays)
    write_atomic(folder / BUFFER, raw.getvalue())

    mt = np.random.get_state()
    state = {
        "format": FORMAT, "version": VERSION, "algo": algo_name(model.settings), "step": int(step), "seed": int(seed),
        "n_updates": int(model._n_updates), "episode_num": int(model._episode_num),
        "pending_update": bool(pending_update),
        "buffer": {"pos": int(buf.pos), "full": bool(buf.full), "rows": int(n)},
        "settings": asdict(model.settings), "param_groups": groups,
        "rng": {"numpy": {"key": mt[1].tolist(), "pos": int(mt[2]), "has_gauss": int(mt[3]),
                          "cached_gaussian": float(mt[4])},
                "action_space": model.action_space.np_random.bit_generator.state,
                "env": env_rng},
    }
    write_atomic(folder / STATE, json.dumps(state))


def algo_name(settings: Any) -> str:
    """The name of the agent that trains with ``settings`` (:data:`fpctl.learn.settings.ALGORITHMS`): their
    settings' own name."""
    return settings._name


def agent_class(settings: Any) -> type:
    """The agent that trains with ``settings``: :class:`~fpctl.learn.crossq.PaperCrossQ` for
    :class:`~fpctl.learn.settings.CrossQSettings`, else :class:`~fpctl.learn.sac.PaperSAC`."""
    if algo_name(settings) == "crossq":
        from fpctl.learn.crossq import PaperCrossQ

        return PaperCrossQ
    from fpctl.learn.sac import PaperSAC

    return PaperSAC


def read_state(folder: Path) -> dict[str, Any]:
    """The checkpoint's ``state.json``, checked; :class:`OldCheckpoint` for stable-baselines3's format."""
    path = folder / STATE
    if not path.is_file() and not (folder / "model.zip").is_file():
        raise MissingCheckpoint(f"no checkpoint in {folder}")
    if not (folder / WEIGHTS).is_file():
        raise OldCheckpoint(f"{folder} holds a checkpoint of an older fpctl (model.zip, replay_buffer.pkl), which "
                            f"is not loaded: unpickling a file can run code. Train into another --out, or export "
                            f"the run with the fpctl version that wrote it")
    try:
        state = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not an fpctl checkpoint (format must be {FORMAT!r})")
    if state.get("version") != VERSION:
        raise CheckpointError(f"{path}: version {state.get('version')!r} is not supported (expected {VERSION})")
    for key in ("step", "seed", "n_updates", "episode_num"):
        if not isinstance(state.get(key), int) or isinstance(state.get(key), bool) or state[key] < 0:
            raise CheckpointError(f"{path}: {key!r} must be a whole number >= 0, got {state.get(key)!r}")
    for key in ("settings", "param_groups", "buffer", "rng"):
        if not isinstance(state.get(key), dict):
            raise CheckpointError(f"{path}: {key!r} must be a table, got {type(state.get(key)).__name__}")
    return state


def load(folder: Path, env: Any) -> tuple[Any, dict[str, Any]]:
    """The :class:`~fpctl.learn.sac.PaperSAC` saved in ``folder``, on ``env``, and its ``state.json``.

    ``env`` is the training environment, or a function that makes it from the
    checkpoint's :class:`~fpctl.learn.settings.SACSettings`.

    Reads only safetensors, ``.npz`` without pickle, and JSON. The model's
    ``pending_update`` is True when the saved step's gradient update is still
    to do (see the module's text); the caller restores the environment's
    generators from ``state["rng"]["env"]``.

    Raises
    ------
    CheckpointError
        A file is missing, corrupt, or its contents do not fit the settings it names.
    """
    import torch as th
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    from fpctl.learn.settings import ALGORITHMS

    state = read_state(folder)
    algo = state.get("algo", "sac")  # a checkpoint from before CrossQ: SAC's
    if algo not in ALGORITHMS:
        raise CheckpointError(f"{folder / STATE}: algo must be one of {', '.join(ALGORITHMS)}, got {str(algo)[:40]!r}")
    try:
        settings = ALGORITHMS[algo][0](**state["settings"])
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{folder / STATE}: bad settings ({exc})") from None
    try:
        tensors = load_file(str(folder / WEIGHTS))
    except (SafetensorError, OSError, ValueError) as exc:
        raise CheckpointError(f"{folder / WEIGHTS}: corrupt safetensors file ({exc})") from None
    model = agent_class(settings)(env(settings) if callable(env) else env, settings, seed=None)
    try:
        policy = {k[len("policy."):]: v for k, v in tensors.items() if k.startswith("policy.")}
        model.policy.load_state_dict(policy, strict=True)
        with th.no_grad():
            model.log_ent_coef.copy_(tensors["log_ent_coef"])
        if model.actor_average is not None:
            model.actor_average.load_state_dict(
                {k[len("actor_average."):]: v for k, v in tensors.items() if k.startswith("actor_average.")},
                strict=True)
        for name, opt in _optimisers(model).items():
            entries: dict[int, dict[str, Any]] = {}
            prefix = f"optim.{name}."
            for k, v in tensors.items():
                if k.startswith(prefix):
                    idx, key = k[len(prefix):].split(".", 1)
                    entries.setdefault(int(idx), {})[key] = v
            opt.load_state_dict({"state": entries, "param_groups": state["param_groups"][name]})
        th.set_rng_state(tensors["rng.torch"])
    except (KeyError, RuntimeError, ValueError, TypeError) as exc:
        raise CheckpointError(f"{folder / WEIGHTS}: does not fit the settings in {STATE}: "
                              f"{str(exc).splitlines()[0]}") from None
    _load_buffer(model.replay_buffer, folder / BUFFER, state["buffer"])
    try:
        rng = state["rng"]
        np.random.set_state(("MT19937", np.asarray(rng["numpy"]["key"], dtype=np.uint32), rng["numpy"]["pos"],
                             rng["numpy"]["has_gauss"], rng["numpy"]["cached_gaussian"]))
        model.action_space.np_random.bit_generator.state = rng["action_space"]
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{folder / STATE}: bad generator state ({exc})") from None
    model.num_timesteps = state["step"]
    model._n_updates = state["n_updates"]
    model._episode_num = state["episode_num"]
    model.pending_update = state.get("pending_update") is True
    # A checkpoint of an earlier fpctl's stacked --seeds run also holds that seed's own generators ("rng.noise",
    # rng.sampler), which nothing reads now: it resumes as a single run, drawing from the global ones.
    return model, state


def _load_buffer(buf: Any, path: Path, meta: dict[str, Any]) -> None:
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError) as exc:
        raise CheckpointError(f"{path}: not a readable .npz file ({exc})") from None
    names = _BUFFER_ARRAYS + (("dr_dw",) if hasattr(buf, "dr_dw") else ())
    rows = meta.get("rows")
    if not isinstance(rows, int) or not 0 <= rows <= buf.buffer_size:
        raise CheckpointError(f"{path}: {rows!r} rows do not fit a buffer of {buf.buffer_size}")
    for k in names:
        target = getattr(buf, k)
        a = arrays.get(k)
        if a is None or a.shape != (rows,) + target.shape[1:] or a.dtype != target.dtype:
            got = "missing" if a is None else f"{a.dtype} {a.shape}"
            raise CheckpointError(f"{path}: {k!r} must be {target.dtype} {(rows,) + target.shape[1:]}, got {got}")
        target[:rows] = a
    pos, full = meta.get("pos"), meta.get("full")
    if not isinstance(pos, int) or not isinstance(full, bool) or not 0 <= pos < max(buf.buffer_size, 1) + 1:
        raise CheckpointError(f"{path}: bad buffer position {pos!r} / full {full!r}")
    buf.pos, buf.full = pos % buf.buffer_size, full
