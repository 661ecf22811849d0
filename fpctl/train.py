"""Training the paper's SAC: logs, greedy evaluations, checkpoints, resume, export.

``fpctl train --seed 42 --steps 300000 --out runs/sac_seed42`` writes, under ``--out``:

- ``episodes.csv`` — every training episode: step, return, position error, force
  error, contact ratio, whether it started near the wall (curriculum);
- ``evals.csv`` — a greedy evaluation every ``eval_every`` steps (return, position
  error, force error, contact ratio over ``eval_episodes`` episodes, seeds 1000…);
- ``checkpoint/`` — networks, optimisers, replay buffer, counters and generator
  states (:mod:`fpctl.learn.checkpoint`: safetensors, ``.npz`` and JSON, nothing
  that unpickles), every ``checkpoint_every`` steps, the folder replaced as a
  whole; ``--resume`` continues from it and loses at most the steps since (the
  episode in progress restarts). A checkpoint taken at the end of an episode
  continues the same random streams: the run goes on as if it had never stopped;
- ``policy.safetensors`` + ``policy.json`` — the exported actor (:mod:`fpctl.learn.policy`);
- ``settings.json`` — the SAC settings and task config (and the scenario, if any), and
  under ``machine`` what they resolved to on the machine that trains: its CPU, the number
  format (``bf16 = "auto"``) and whether the gradient step is compiled (``compile = "auto"``);
  the exported ``policy.json`` records the same under ``training``.

One process writes a run folder at a time (:func:`fpctl._io.folder_lock`).
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from fpctl._io import check_output, folder_lock, recover_folder, swap_in, write_atomic
from fpctl.config import Config
from fpctl.env import (
    ForcePenalty,
    ForcePositionEnv,
    HeightPenalty,
    HeightPotential,
    InputScale,
    RewardScale,
    WeightConditioned,
)
from fpctl.errors import FpctlError
from fpctl.learn.settings import SACSettings, load_sac_settings
from fpctl.metrics import OFFSET_HEIGHT, episode_metrics, height_offsets
from fpctl.rollout import Recorder, record
from fpctl.scenario import Scenario

__all__ = ["RUN_FILES", "CheckpointNotFound", "RunExists", "TrainError", "evaluate_greedy",
           "export_checkpoint", "health_warning", "recover_run", "train", "train_seeds"]

EPISODE_FIELDS = ["step", "episode", "return", "pos_error", "force_error", "contact_ratio", "near_wall"]
EVAL_FIELDS = ["step", "return", "pos_error", "force_error", "contact_ratio", "ss_y_error"]
#: With an averaged actor (``actor_average``), evals.csv's columns of the actor as trained, beside the averaged's.
TRAINED_EVAL_FIELDS = [f"actor_{k}" for k in EVAL_FIELDS[1:]]


class TrainError(FpctlError, ValueError):
    """A run folder cannot be resumed or exported (another seed's checkpoint, say)."""


class CheckpointNotFound(TrainError, FileNotFoundError):
    """A run folder has no checkpoint to resume or export."""


class RunExists(TrainError, FileExistsError):
    """A fresh run's folder already holds another run (give ``resume`` or ``overwrite``)."""


#: What a run writes into its folder: a fresh run into a folder holding any of them is refused or, with
#: ``overwrite``, starts by removing them.
RUN_FILES = ("checkpoint", "episodes.csv", "evals.csv", "settings.json", "policy.safetensors", "policy.json", "tb")


class _ResetSnapshot(gym.Wrapper):
    """Remembers the environment's generator state (and seed) before each reset, for checkpoints."""

    def __init__(self, env: Any) -> None:
        super().__init__(env)
        self.before_reset: dict[str, Any] | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> Any:
        self.before_reset = {"seed": seed, "state": self.env.unwrapped.rng_state()}
        return self.env.reset(seed=seed, options=options)


def evaluate_greedy(actor_fn: Any, config: Config, episodes: int, seed: int = 1000,
                    view: AgentView | None = None) -> dict[str, float]:
    """Mean metrics of the deterministic policy ``actor_fn(obs) -> action`` (task §7 starts); with ``view``, on
    the task as that agent sees it (a residual agent's: with its base controller, :class:`AgentView`)."""
    env = ForcePositionEnv(config) if view is None else view(ForcePositionEnv(config))
    rows = []
    for i in range(episodes):
        ro = record(env, actor_fn, seed=seed + i)
        m = episode_metrics(ro, config, target_y=ro.extra["target_y"])
        rows.append((m.ret, m.pos_error, m.force_error, m.contact_ratio, m.ss_y_error))
    a = np.mean(rows, axis=0)
    return {"return": float(a[0]), "pos_error": float(a[1]), "force_error": float(a[2]),
            "contact_ratio": float(a[3]), "ss_y_error": float(a[4])}


def _greedy(model: Any, settings: SACSettings, config: Config, trained: bool = False) -> Any:
    """The model's deterministic policy, ``obs -> action``; a conditioned one gets the config's ``w_p``.

    The deployed actor (:attr:`~fpctl.learn.sac.PaperSAC.deployed_actor`: the averaged copy where there is
    one), or with ``trained`` the actor as trained.
    """
    import torch as th

    w_p = config.reward.w_p
    scale = settings.input_scale(model.observation_space.shape[0])
    actor = model.actor if trained else model.deployed_actor

    def act(obs: np.ndarray) -> np.ndarray:
        if settings.conditioned:
            obs = np.append(obs, w_p)
        if actor is model.actor:
            return model.predict(obs * scale, deterministic=True)[0]
        with th.no_grad():
            a = actor(th.as_tensor(obs * scale, dtype=th.float32)[None], deterministic=True)[0].numpy()
        return model.policy.unscale_action(a)

    return act


class _CSV:
    """An append-only CSV log that is flushed after every row."""

    def __init__(self, path: Path, fields: list[str], keep_until: int | None) -> None:
        self.path, self.fields = path, fields
        rows = []
        if path.is_file() and keep_until is not None:  # resume: keep the rows up to the checkpoint
            rows = [r for r in csv.DictReader(io.StringIO(path.read_text())) if int(r["step"]) <= keep_until]
        buf = io.StringIO()
        w = csv.DictWriter(buf, fields)
        w.writeheader()
        w.writerows(rows)
        write_atomic(path, buf.getvalue())
        self.fh = path.open("a", newline="")
        self.writer = csv.DictWriter(self.fh, fields)
        self.rows = rows
        self.n = len(rows)

    def write(self, row: dict[str, Any]) -> None:
        self.writer.writerow(row)
        self.fh.flush()
        self.n += 1

    def close(self) -> None:
        self.fh.close()


def _callback_class() -> type:
    from stable_baselines3.common.callbacks import BaseCallback

    class TrainingLog(BaseCallback):
        """stable-baselines3's side of a run: each step to :meth:`_Run.record_step`, the pending update."""

        def __init__(self, run: _Run) -> None:
            super().__init__()
            self.run = run

        def _on_step(self) -> bool:
            self.run.record_step(self.num_timesteps, float(self.locals["rewards"][0]), self.locals["infos"][0],
                                 bool(self.locals["dones"][0]))
            return True

        def _on_training_start(self) -> None:
            self.model.make_pending_update()

    return TrainingLog


class _Run:
    """One training run's folder: its logs, checkpoints and what it reports as it goes (``on_step``,
    ``on_warning``: see :func:`train`)."""

    def __init__(self, out: Path, config: Config, settings: SACSettings, seed: int, env: Any = None,
                 on_step: Callable[[int, dict[str, float], dict[str, float]], None] | None = None,
                 on_warning: Callable[[str], None] | None = None) -> None:
        self.out, self.config, self.settings, self.seed, self.env = out, config, settings, seed, env
        self.on_step, self.on_warning = on_step, on_warning or _to_stderr
        #: How the greedy evaluations show the task to the agent: a base controller of their own, not the training
        #: episode's, which an evaluation between two of its steps must not reset.
        self.view = AgentView(config, settings)
        self.ckpt = out / "checkpoint"
        self.last: dict[str, float] = {}
        self.last_eval: dict[str, float] = {}
        self.model: Any = None
        self.episodes: _CSV | None = None  # the logs, once open_logs has opened them
        self.evals: _CSV | None = None
        self.episode: Recorder | None = None  # the episode in progress
        self.greedy: Any = None  # the policy being trained, obs -> action (set once the model exists)
        self.trained_greedy: Any = None  # with an averaged actor, the actor as trained, obs -> action
        self.eval_rows: list[dict[str, Any]] = []  # the greedy evaluations so far (the run's health)
        self.warned = False

    def checkpoint(self, model: Any, step: int, pending_update: bool) -> None:
        """Write the checkpoint folder as a whole (a new one beside, then swapped in: :func:`fpctl._io.swap_in`)."""
        from fpctl.learn import checkpoint

        tmp = self.out / ".checkpoint.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        env_rng = self.env.get_wrapper_attr("before_reset") if self.env is not None else None
        try:
            checkpoint.save(model, tmp, step, self.seed, env_rng, pending_update)
        except OSError as exc:  # a full disk: the last checkpoint is kept; the error names where it is
            shutil.rmtree(tmp, ignore_errors=True)
            if isinstance(exc.filename, str) and exc.filename.startswith(str(tmp)):
                exc.filename = str(self.ckpt) + exc.filename[len(str(tmp)):]
            raise
        swap_in(tmp, self.ckpt)

    def recover(self) -> None:
        """After a crash between the two renames of a checkpoint's swap: ``checkpoint/`` from the complete
        copy beside it (the new one, else the old one), and no leftovers. The caller holds the folder's lock."""
        recover_run(self.out, locked=True)

    def start(self, overwrite: bool) -> None:
        """Make sure a fresh run does not silently replace another: a folder that holds a run's files is
        refused (:class:`RunExists`), or with ``overwrite`` emptied of them first."""
        found = [n for n in RUN_FILES if (self.out / n).exists()]
        if not found:
            return
        if not overwrite:
            from fpctl.learn import checkpoint

            try:
                at = checkpoint.read_state(self.ckpt)["step"]
            except checkpoint.CheckpointError:
                raise RunExists(f"--out: {self.out} already holds a training run's files ({', '.join(found)}) but "
                                "no checkpoint to resume; give another --out, or start it again with --overwrite"
                                ) from None
            raise RunExists(f"--out: {self.out} already holds a training run (a checkpoint at step {at}); continue "
                            "it with --resume, give another --out, or start it again with --overwrite")
        for n in found:
            path = self.out / n
            if path.is_dir():
                shutil.rmtree(path)
            else:
                path.unlink()

    def after_store(self, step: int) -> None:
        """PaperSAC's hook: the periodic checkpoint, after the step's transition is stored."""
        if step % self.settings.checkpoint_every == 0:
            self.checkpoint(self.model, step, pending_update=step > self.settings.learning_starts)

    def resume(self) -> tuple[Any, dict[str, Any], int | None]:
        """The model of the folder's checkpoint, which must be of this run's seed, with the environment's
        generators set to continue where it stopped; the checkpoint's ``state.json``; the seed to give
        the next reset (that of the episode the checkpoint was taken in, if it was the first)."""
        from fpctl.learn import checkpoint

        self.resumable_state()
        try:
            model, state = checkpoint.load(self.ckpt, self.env)
        except checkpoint.CheckpointError as exc:
            raise TrainError(f"--resume: {exc}") from None
        env_rng = state["rng"].get("env")
        if env_rng is not None:
            try:
                self.env.unwrapped.set_rng_state(env_rng["state"])
            except (KeyError, TypeError, ValueError) as exc:
                raise TrainError(f"--resume: {self.ckpt / 'state.json'}: bad environment generator state "
                                 f"({exc})") from None
        seed = env_rng.get("seed") if env_rng is not None else None
        return model, state, None if seed is None else int(seed)

    def resumable_state(self) -> dict[str, Any]:
        """The folder's checkpoint's ``state.json``, refused as ``--resume`` refuses it: none
        (:class:`CheckpointNotFound`), unreadable, or of another seed (:class:`TrainError`)."""
        from fpctl.learn import checkpoint

        try:
            state = checkpoint.read_state(self.ckpt)
        except checkpoint.MissingCheckpoint:
            raise CheckpointNotFound(f"--resume: no checkpoint in {self.ckpt}") from None
        except checkpoint.CheckpointError as exc:
            raise TrainError(f"--resume: {exc}") from None
        if state["seed"] != self.seed:
            raise TrainError(f"--resume: {self.ckpt} is of seed {state['seed']}, not {self.seed}")
        return state

    def open_logs(self, resumed_at: int | None) -> None:
        """The CSV logs; on resume, their rows up to the checkpoint are kept."""
        keep = resumed_at if resumed_at is not None else -1
        self.episodes = _CSV(self.out / "episodes.csv", EPISODE_FIELDS, keep)
        fields = EVAL_FIELDS + (TRAINED_EVAL_FIELDS if self.settings.actor_average > 0.0 else [])
        self.evals = _CSV(self.out / "evals.csv", fields, keep)
        self.eval_rows = list(self.evals.rows)
        self.warned = bool(height_offsets(self.eval_rows))  # told before the checkpoint: not again

    def close_logs(self) -> None:
        """Close the logs (if open; again is a no-op)."""
        for log in (self.episodes, self.evals):
            if log is not None:
                log.close()
        self.episodes = self.evals = None

    def write_settings(self, steps: int, scenario: dict[str, Any] | None, machine: dict[str, Any],
                       **extra: Any) -> None:
        """``settings.json``: the SAC settings, task config, seed, steps, what the settings resolve to on
        this machine (:func:`_machine`) (and the scenario, if any), fpctl's version and commit
        (:func:`fpctl.resources.source_commit`)."""
        from fpctl import __version__
        from fpctl.learn.checkpoint import algo_name
        from fpctl.resources import source_commit

        write_atomic(self.out / "settings.json", json.dumps(
            {"fpctl_version": __version__, "fpctl_commit": source_commit(), "algo": algo_name(self.settings),
             "sac": self.settings.__dict__,
             "config": self.config.to_dict(), "seed": self.seed, "steps": steps,
             "machine": machine} | extra | ({"scenario": scenario} if scenario else {}), indent=2))

    def record_step(self, step: int, reward: float, info: dict[str, Any], done: bool) -> None:
        """One environment step: the episode's log at its end, the greedy evaluation, ``on_step``."""
        if self.episode is None:
            self.episode = Recorder(self.config.task.dt)
        reward = float(info.get("task_reward", reward))  # the task's reward, not the one scaled for learning
        self.episode.add(reward, info)
        if done:
            ep = self.episode
            m = episode_metrics(ep.rollout(), self.config, target_y=info["target_y"])
            near = bool(ep.x and self.config.wall.x - ep.x[0] < 0.05)
            self.episodes.write({"step": step, "episode": self.episodes.n + 1, "return": m.ret,
                                 "pos_error": m.pos_error, "force_error": m.force_error,
                                 "contact_ratio": m.contact_ratio, "near_wall": int(near)})
            self.last = {"return": m.ret, "contact": m.contact_ratio}
            ep.clear()
        if step % self.settings.eval_every == 0:
            ev = evaluate_greedy(self.greedy, self.config, self.settings.eval_episodes, view=self.view)
            trained = {}
            if self.trained_greedy is not None:  # an averaged actor is evaluated above: the actor as trained too
                trained = {f"actor_{k}": v for k, v in evaluate_greedy(
                    self.trained_greedy, self.config, self.settings.eval_episodes, view=self.view).items()}
            self.evals.write({"step": step} | ev | trained)
            self.last_eval = ev
            self.eval_rows.append({"step": step} | ev)
            self.check_health()
        if self.on_step is not None:
            self.on_step(step, self.last, self.last_eval)

    def check_health(self) -> None:
        """Warn once (``on_warning``, one line) when the greedy policy holds a height offset
        (:func:`health_warning`)."""
        line = None if self.warned else health_warning(self.seed, self.eval_rows)
        if line is not None:
            self.warned = True
            self.on_warning(line)


def _to_stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def health_warning(seed: int, eval_rows: list[dict[str, Any]]) -> str | None:
    """The line that says a run's greedy policy holds a height offset (:func:`fpctl.metrics.height_offsets`):
    pressing the wall at the wrong height for evaluations in a row, which more training rarely mends; None
    while it does not."""
    found = height_offsets(eval_rows)
    if not found:
        return None
    first, last = found[0]
    rows = eval_rows[first:last + 1]
    errs = [float(r["ss_y_error"]) for r in rows]
    return (f"fpctl train: warning: seed {seed}: the greedy policy has pressed the wall with a steady-state "
            f"height error of {min(errs):.3f}-{max(errs):.3f} m (above {OFFSET_HEIGHT * 1000:.0f} mm) for "
            f"{len(rows)} evaluations in a row, steps {rows[0]['step']}-{rows[-1]['step']}: it is likely stuck at a "
            f"height offset (evals.csv; fpctl plot training marks it)")


def _machine(settings: SACSettings, updates: int) -> dict[str, Any]:
    """What ``settings`` resolve to on this machine for a run of ``updates`` gradient steps: the CPU's
    model, the number format (:meth:`~fpctl.learn.settings.SACSettings.number_format`) and whether the
    step is compiled (:meth:`~fpctl.learn.settings.SACSettings.compiles`)."""
    from fpctl.cpu import cpu_model

    return {"cpu": cpu_model(), "number_format": settings.number_format(), "compiled": settings.compiles(updates)}


def recover_run(folder: str | Path, locked: bool = False) -> None:
    """Rebuild a run folder's ``checkpoint/`` after a crash between the two renames of its swap, from the
    complete copy beside it: the new ``.checkpoint.tmp`` when its ``state.json`` (written last) is there,
    else the old one; then remove the leftovers. Takes the folder's lock unless ``locked`` (the caller
    holds it). A folder that does not exist is left alone."""
    from fpctl.learn.checkpoint import STATE

    folder = Path(folder)
    if not folder.is_dir():
        return
    with contextlib.nullcontext() if locked else folder_lock(folder):
        recover_folder(folder / "checkpoint", partial=(".checkpoint.tmp", ".checkpoint.old"),
                       complete=lambda copy: (copy / STATE).is_file())


def _fell_back(machine: dict[str, Any], reason: str) -> dict[str, Any]:
    """``machine`` of a run whose compiled step could not be built: it trained with the eager step."""
    return machine | {"compiled": False, "compile_failed": reason}


class AgentView:
    """How the agent of settings ``s`` sees the task: a residual agent's (``s.residual``) inside
    :class:`fpctl.env.ResidualAction` with its base controller, made once for ``config`` (the nominal task,
    as every controller is); any other agent's as it is. ``view(env)`` wraps an environment in it."""

    def __init__(self, config: Config, s: SACSettings) -> None:
        self.name, self.scale = s.residual, s.residual_scale
        #: The residual agent's base controller (None for another agent).
        self.base: Any = None
        if not s.residual:
            return
        from fpctl.controllers import ControllerError, get_spec, make

        try:
            cls = get_spec(s.residual).load()
            if getattr(cls, "oracle", False) or getattr(cls, "trained", False):
                raise TrainError(f"sac.residual: {s.residual!r} cannot be a base: a residual agent corrects a "
                                 "model-based controller a robot could run (not a learned policy, not a bound)")
            self.base = make(s.residual, config)
        except ControllerError as exc:
            raise TrainError(f"sac.residual: {exc}") from None

    def __call__(self, env: Any) -> Any:
        from fpctl.env import ResidualAction

        return env if self.base is None else ResidualAction(env, self.base, self.scale)

    def record(self) -> dict[str, Any] | None:
        """What a residual agent's policy records of its base (``residual`` in its description): the base's
        name, its settings and where they came from, and the scale; None for another agent."""
        if self.base is None:
            return None
        from dataclasses import asdict

        return {"base": self.name, "scale": self.scale, "base_settings": asdict(self.base.settings),
                "base_provenance": self.base.provenance}


def _training_env(config: Config, s: SACSettings, scenario: Scenario | None = None) -> Any:
    """The training environment: the task with the curriculum (on ``scenario``'s drawn plants, if one is
    given), weight-conditioned if asked, monitored."""
    from stable_baselines3.common.monitor import Monitor

    env = AgentView(config, s)(ForcePositionEnv(config, curriculum=s.curriculum, scenario=scenario))
    if s.conditioned:
        env = WeightConditioned(env, (s.w_p_low, s.w_p_high))
    # SAC learns from the scaled reward; the logs take info["task_reward"], the task's own in full precision (the
    # reward stable-baselines3 hands its callbacks is float32), so a run's logs are the same with any scale.
    if s.height_penalty > 0:  # a departure from the paper's reward (docs/decisions.rst), in training only
        env = HeightPenalty(env, s.height_penalty)
    if s.force_penalty > 0:  # likewise
        env = ForcePenalty(env, s.force_penalty)
    if s.height_potential > 0:  # shaped before scaling, so that the scale applies to the shaped reward
        env = HeightPotential(env, s.height_potential, s.gamma)
    env = RewardScale(env, s.reward_scale, s.reward_shift)
    if s.y_err_gain != 1.0:
        env = InputScale(env, s.input_scale(env.observation_space.shape[0]))  # what the networks read
    return Monitor(_ResetSnapshot(env))


def _learn(run: _Run, model: Any, total: int, done_steps: int, resume: bool) -> None:
    """SB3's learning loop from ``done_steps`` to ``total``, logged, evaluated and checkpointed as it goes."""
    if total > done_steps:
        model.learn(total - done_steps, callback=_callback_class()(run), reset_num_timesteps=not resume,
                    progress_bar=False)


def _export(model: Any, out: Path, config: Config, seed: int, steps: int, episodes: int,
            extra: dict[str, Any] | None = None, scenario: dict[str, Any] | None = None,
            machine: dict[str, Any] | None = None) -> dict[str, Any]:
    """Evaluate the model greedily and export its actor to ``out`` (.safetensors + .json); the metadata.

    ``scenario`` (plain data) is recorded with the training settings when the policy was trained on one,
    ``machine`` (:func:`_machine`, as the run's ``settings.json`` has it) where it is known.
    """
    from fpctl import __version__
    from fpctl.learn.checkpoint import algo_name
    from fpctl.learn.policy import export_policy
    from fpctl.model import arm_name
    from fpctl.resources import source_commit

    s = model.settings
    view = AgentView(config, s)
    final = evaluate_greedy(_greedy(model, s, config), config, episodes, view=view)
    training = ({"algo": algo_name(s), "settings": s.__dict__, "config": config.to_dict()} | ({"machine": machine} if machine else {})
                | ({"scenario": scenario} if scenario else {}))
    residual = view.record()
    meta = ({"residual": residual} if residual else {}) | {
            "training": training, "seed": seed, "steps": steps, "fpctl_version": __version__,
            "fpctl_commit": source_commit(),
            "metrics": final, "metrics_protocol": f"greedy, {episodes} episodes, seeds 1000.."} | (extra or {})
    export_policy(model, out, meta, arm=arm_name(config))  # with its weights' digest and the arm it was trained on
    return meta


def train(out: str | Path, seed: int = 42, steps: int | None = None, config: Config | None = None,
          settings: SACSettings | None = None, resume: bool | None = False, tensorboard: bool = False,
          scenario: Scenario | None = None, overwrite: bool = False,
          on_step: Callable[[int, dict[str, float], dict[str, float]], None] | None = None,
          on_warning: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Train the paper's SAC and export its policy; returns the final greedy metrics.

    Parameters
    ----------
    out : path
        Run folder (created). With ``resume=True`` it must hold a checkpoint.
    resume : bool or None
        Continue from the folder's checkpoint; ``None``: when it has one, else start
        afresh (replacing what the folder holds), as a sweep's point does.
    overwrite : bool
        Start afresh in a folder that holds another run, removing its files
        (:data:`RUN_FILES`); without it such a folder is refused.
    steps : int, optional
        Total environment steps (default ``settings.steps``, the paper's 300,000).
    scenario : Scenario, optional
        Train on plants drawn from it at every reset (domain randomisation); the
        task, the reward and the curriculum are ``config``'s, and the greedy
        evaluations run on the nominal plant.
    on_step : callable, optional
        Called after every environment step as ``on_step(step, episode, evaluation)``: the last
        finished training episode's ``{"return", "contact"}`` and the last greedy evaluation's
        metrics (each ``{}`` until there is one); for a progress display, which this function
        does not draw.
    on_warning : callable, optional
        Called with the one line that says the run is likely stuck at a height offset
        (:func:`health_warning`), once; default: printed to stderr.

    Raises
    ------
    CheckpointNotFound
        ``resume=True`` and the folder has no checkpoint.
    RunExists
        A fresh run (``resume=False``, no ``overwrite``) into a folder that holds a run.
    TrainError
        ``resume=True`` and the checkpoint is of another seed.
    """
    import torch as th

    import fpctl.learn.policy  # noqa: F401 - now, so that the export at the end runs the code the run started with
    from fpctl.learn.checkpoint import agent_class

    cfg = config or Config()
    s = settings or load_sac_settings()
    total = int(steps if steps is not None else s.steps)
    out = check_output(out)
    with folder_lock(out):
        th.set_num_threads(s.threads)
        env = _training_env(cfg, s, scenario)
        run = _Run(out, cfg, s, seed, env, on_step, on_warning)
        run.recover()
        if resume is None:
            resume, overwrite = (run.ckpt / "state.json").is_file(), True
        if not resume:
            run.start(overwrite)
        plain = scenario.to_plain() if scenario is not None else None
        if resume:
            model, _, reset_seed = run.resume()
            if reset_seed is not None:
                model.env.seed(reset_seed)
            done_steps = int(model.num_timesteps)
        else:
            done_steps = 0
            model = agent_class(s)(env, s, seed=seed, tensorboard_log=str(out / "tb") if tensorboard else None)
        run.model = model
        model.after_store = run.after_store
        run.greedy = _greedy(model, s, cfg)
        run.trained_greedy = _greedy(model, s, cfg, trained=True) if model.actor_average is not None else None
        machine = _machine(s, s.updates(done_steps - int(model.pending_update), total))
        run.write_settings(total, plain, machine)
        run.open_logs(done_steps if resume else None)
        t0 = time.perf_counter()
        _learn(run, model, total, done_steps, resume)
        elapsed = time.perf_counter() - t0
        run.close_logs()
        # The loop's last step has had its update: the final checkpoint has none pending, and it, its
        # export and policy.* below are the same network.
        run.checkpoint(model, model.num_timesteps, pending_update=False)
        speed = {"steps_per_second": (model.num_timesteps - done_steps) / max(elapsed, 1e-9)}
        if model._compile_failure is not None:  # it fell back to the eager step: say so where it was recorded
            machine = _fell_back(machine, model._compile_failure)
            run.write_settings(total, plain, machine)
        return _export(model, out / "policy", cfg, seed, int(model.num_timesteps), s.eval_episodes, speed, plain,
                       machine)


def _train_one(job: dict[str, Any]) -> dict[str, Any]:
    """One seed of :func:`train_seeds`, in a worker: :func:`train`, its warning left to the parent, which reads
    it from the run's logs as it reads the progress."""
    return train(job["out"], seed=job["seed"], steps=job["steps"], config=job["config"], settings=job["settings"],
                 resume=job["resume"], tensorboard=job["tensorboard"], scenario=job["scenario"],
                 overwrite=job["overwrite"], on_warning=_ignore)


def _ignore(line: str) -> None:
    pass


def _check_seed_folder(folder: Path, seed: int, resume: bool, overwrite: bool) -> None:
    """Refuse, before any seed starts, what :func:`train` would refuse in ``folder``; changes nothing."""
    run = _Run(folder, Config(), SACSettings(), seed)
    if resume:
        run.resumable_state()
    elif not overwrite:
        run.start(overwrite=False)


def _rows(path: Path) -> list[dict[str, str]]:
    """The complete rows of a run's CSV log that another process may be writing."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError:
        return []
    if not text.endswith("\n"):
        text = text[:text.rfind("\n") + 1]
    return list(csv.DictReader(io.StringIO(text)))


class _Watch:
    """Each seed's progress and health from its run's logs, for :func:`train_seeds`'s ``on_step`` and
    ``on_warning``, polled once a second by :meth:`loop` until ``stop`` is set."""

    def __init__(self, folders: dict[int, Path], on_step: Any, on_warning: Callable[[str], None],
                 stop: Any) -> None:
        self.folders, self.on_step, self.on_warning, self.stop = folders, on_step, on_warning, stop
        self.warned: set[int] = set()

    def poll(self) -> None:
        for seed, folder in self.folders.items():
            episodes, evals = _rows(folder / "episodes.csv"), _rows(folder / "evals.csv")
            if seed not in self.warned:
                line = health_warning(seed, evals)
                if line is not None:
                    self.warned.add(seed)
                    self.on_warning(line)
            if self.on_step is not None and episodes:
                last = {"return": float(episodes[-1]["return"]), "contact": float(episodes[-1]["contact_ratio"])}
                ev = {k: float(v) for k, v in evals[-1].items() if k != "step"} if evals else {}
                self.on_step(seed, int(episodes[-1]["step"]), last, ev)

    def loop(self) -> None:
        while not self.stop.wait(1.0):
            self.poll()


def train_seeds(out: str | Path, seeds: list[int], steps: int | None = None, config: Config | None = None,
                settings: SACSettings | None = None, resume: bool = False, scenario: Scenario | None = None,
                overwrite: bool = False, workers: int | None = None, tensorboard: bool = False,
                on_step: Callable[[int, int, dict[str, float], dict[str, float]], None] | None = None,
                on_warning: Callable[[str], None] | None = None) -> dict[int, dict[str, Any]]:
    """Train several seeds, each the run :func:`train` gives it, in parallel processes; each seed's metadata.

    Seed ``N`` trains in ``out/seed<N>`` exactly as ``train(out / f"seed{N}", N, ...)`` would (the
    same numbers), one process per seed, ``workers`` at a time (default: one per CPU core, at most
    one per seed; 1 trains them one after another in this process). Every folder is checked before
    the first seed starts (:class:`RunExists`, :class:`CheckpointNotFound`, :class:`TrainError`, as
    :func:`train` raises them). ``resume=True`` continues every seed from its checkpoint;
    ``overwrite`` starts afresh in seed folders that hold runs.

    ``on_step(seed, step, episode, evaluation)`` and ``on_warning(line)`` are :func:`train`'s, with
    the seed, read from the runs' logs about once a second (``step`` that of the seed's last
    finished episode); the warning is printed to stderr without ``on_warning``.
    """
    import os
    import threading

    from fpctl.executors import run

    s = settings or load_sac_settings()
    cfg = config or Config()
    seeds = [int(x) for x in seeds]
    if not seeds or len(set(seeds)) != len(seeds) or min(seeds) < 0:
        raise TrainError(f"--seeds: give distinct non-negative seeds, got {seeds}")
    total = int(steps if steps is not None else s.steps)
    out = check_output(out)
    folders = {seed: out / f"seed{seed}" for seed in seeds}
    n = max(1, min(workers or os.cpu_count() or 1, len(seeds)))
    jobs = [{"out": folders[seed], "seed": seed, "steps": total, "config": cfg, "settings": s, "resume": resume,
             "tensorboard": tensorboard, "scenario": scenario, "overwrite": overwrite} for seed in seeds]
    metas: dict[int, dict[str, Any]] = {}
    with folder_lock(out):
        for seed, folder in folders.items():
            _check_seed_folder(check_output(folder), seed, resume, overwrite)
        stop = threading.Event()
        watch = _Watch(folders, on_step, on_warning or _to_stderr, stop)
        if resume:  # a warning given before the checkpoint that a run resumes from is not given again
            watch.warned = {seed for seed in seeds if health_warning(seed, _rows(folders[seed] / "evals.csv"))}
        watcher = threading.Thread(target=watch.loop, daemon=True, name="fpctl-train-progress")
        watcher.start()

        def done(i: int, meta: dict[str, Any]) -> None:
            metas[seeds[i]] = meta

        try:
            run(_train_one, jobs, done, workers=n)
        finally:
            stop.set()
            watcher.join()
        watch.poll()  # the runs' last rows
    return {seed: metas[seed] for seed in seeds}


def export_checkpoint(run_dir: str | Path, out: str | Path, eval_episodes: int | None = None) -> dict[str, Any]:
    """Export the policy of a run's latest checkpoint (e.g. of a run still in progress).

    Evaluates it greedily first (``eval_episodes``, default the run's setting) and
    records those metrics and the step count in the JSON description.

    Raises
    ------
    CheckpointNotFound
        The folder has no checkpoint.
    """
    from fpctl.learn import checkpoint

    run_dir = Path(run_dir)
    if eval_episodes is not None and eval_episodes < 1:
        raise TrainError(f"--episodes: must be >= 1, got {eval_episodes}")
    check_output(f"{out}.json", "--out", folder=False)
    ckpt = run_dir / "checkpoint"
    run: dict[str, Any] = {}

    def make_env(settings: SACSettings) -> Any:  # called by load once the checkpoint is known to be there
        try:
            run["info"] = json.loads((run_dir / "settings.json").read_text())
            run["config"] = Config.from_dict(run["info"]["config"])
        except KeyError as exc:
            raise TrainError(f"{run_dir / 'settings.json'}: no {exc} entry (not a run folder of fpctl train?)") from None
        except (OSError, ValueError, TypeError) as exc:
            raise TrainError(f"{run_dir / 'settings.json'}: cannot be read ({exc})") from None
        return _training_env(run["config"], settings)

    try:
        model, state = checkpoint.load(ckpt, make_env)
    except checkpoint.MissingCheckpoint as exc:
        raise CheckpointNotFound(str(exc)) from None
    except checkpoint.CheckpointError as exc:
        raise TrainError(str(exc)) from None
    cfg, info = run["config"], run["info"]
    n = eval_episodes or model.settings.eval_episodes
    return _export(model, Path(out), cfg, state["seed"], state["step"], n, scenario=info.get("scenario"),
                   machine=info.get("machine"))
