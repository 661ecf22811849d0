"""Training the paper's SAC: logs, greedy evaluations, checkpoints, resume, export.

``fpctl train --seed 42 --steps 300000 --out runs/sac_seed42`` writes, under ``--out``:

- ``episodes.csv`` — every training episode: step, return, position error, force
  error, contact ratio, whether it started near the wall (curriculum);
- ``evals.csv`` — a greedy evaluation every ``eval_every`` steps (return, position
  error, force error, contact ratio over ``eval_episodes`` episodes, seeds 1000…);
- ``checkpoint/`` — model with its optimisers, the replay buffer, and the step
  count, every ``checkpoint_every`` steps (atomically); ``--resume`` continues
  from it and loses at most the steps since (the episode in progress restarts);
- ``policy.safetensors`` + ``policy.json`` — the exported actor (:mod:`fpctl.learn.policy`);
- ``settings.json`` — the resolved SAC settings and task config (and the scenario, if any).
"""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

from fpctl._io import write_atomic
from fpctl.config import Config
from fpctl.env import ForcePositionEnv, WeightConditioned
from fpctl.errors import FpctlError
from fpctl.learn.settings import SACSettings, load_sac_settings
from fpctl.metrics import episode_metrics
from fpctl.rollout import Recorder, record
from fpctl.scenario import Scenario

__all__ = ["CheckpointNotFound", "TrainError", "evaluate_greedy", "export_checkpoint", "train"]

EPISODE_FIELDS = ["step", "episode", "return", "pos_error", "force_error", "contact_ratio", "near_wall"]
EVAL_FIELDS = ["step", "return", "pos_error", "force_error", "contact_ratio"]


class TrainError(FpctlError, ValueError):
    """A run folder cannot be resumed or exported (another seed's checkpoint, say)."""


class CheckpointNotFound(TrainError, FileNotFoundError):
    """A run folder has no checkpoint to resume or export."""


def evaluate_greedy(actor_fn: Any, config: Config, episodes: int, seed: int = 1000) -> dict[str, float]:
    """Mean metrics of the deterministic policy ``actor_fn(obs) -> action`` (SPEC §7 starts)."""
    env = ForcePositionEnv(config)
    rows = []
    for i in range(episodes):
        ro = record(env, actor_fn, seed=seed + i)
        m = episode_metrics(ro, config, target_y=ro.extra["target_y"])
        rows.append((m.ret, m.pos_error, m.force_error, m.contact_ratio))
    a = np.mean(rows, axis=0)
    return {"return": float(a[0]), "pos_error": float(a[1]), "force_error": float(a[2]),
            "contact_ratio": float(a[3])}


def _greedy(model: Any, settings: SACSettings, config: Config) -> Any:
    """The model's deterministic policy, ``obs -> action``; a conditioned one gets the config's ``w_p``."""
    w_p = config.reward.w_p

    def act(obs: np.ndarray) -> np.ndarray:
        if settings.conditioned:
            obs = np.append(obs, w_p)
        return model.predict(obs, deterministic=True)[0]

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
        """Per-episode metrics, greedy evaluations, checkpoints and a live progress bar."""

        def __init__(self, run: _Run) -> None:
            super().__init__()
            self.run = run
            self.episode = Recorder(run.config.task.dt)

        def _on_step(self) -> bool:
            run = self.run
            info = self.locals["infos"][0]
            self.episode.add(float(self.locals["rewards"][0]), info)
            step = self.num_timesteps
            if self.locals["dones"][0]:
                self._end_episode(step, info)
            if step % run.settings.eval_every == 0:
                ev = evaluate_greedy(run.greedy, run.config, run.settings.eval_episodes)
                run.evals.write({"step": step} | ev)
                run.last_eval = ev
            if step % run.settings.checkpoint_every == 0:
                run.checkpoint(self.model, step)
            run.tick(step)
            return True

        def _end_episode(self, step: int, info: dict[str, Any]) -> None:
            run, ep = self.run, self.episode
            m = episode_metrics(ep.rollout(), run.config, target_y=info["target_y"])
            near = bool(ep.x and run.config.wall.x - ep.x[0] < 0.05)
            run.episodes.write({"step": step, "episode": run.episodes.n + 1, "return": m.ret,
                                "pos_error": m.pos_error, "force_error": m.force_error,
                                "contact_ratio": m.contact_ratio, "near_wall": int(near)})
            run.last = {"return": m.ret, "contact": m.contact_ratio}
            ep.clear()

    return TrainingLog


class _Run:
    """One training run's folder: its logs, checkpoints and progress display."""

    def __init__(self, out: Path, config: Config, settings: SACSettings, seed: int) -> None:
        self.out, self.config, self.settings, self.seed = out, config, settings, seed
        self.ckpt = out / "checkpoint"
        self.last: dict[str, float] = {}
        self.last_eval: dict[str, float] = {}
        self.greedy: Any = None  # the policy being trained, obs -> action (set once the model exists)
        self.bar: Any = None
        self.task: Any = None

    def checkpoint(self, model: Any, step: int) -> None:
        tmp = self.out / ".checkpoint.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        model.save(tmp / "model.zip")
        model.save_replay_buffer(tmp / "replay_buffer.pkl")
        (tmp / "state.json").write_text(json.dumps({"step": step, "seed": self.seed}))
        old = self.out / ".checkpoint.old"
        shutil.rmtree(old, ignore_errors=True)
        if self.ckpt.exists():
            os.replace(self.ckpt, old)
        os.replace(tmp, self.ckpt)
        shutil.rmtree(old, ignore_errors=True)

    def resume_step(self) -> int:
        """The step count of the folder's checkpoint, which must be of this run's seed."""
        state_file = self.ckpt / "state.json"
        if not state_file.is_file():
            raise CheckpointNotFound(f"--resume: no checkpoint in {self.ckpt}")
        state = json.loads(state_file.read_text())
        if state["seed"] != self.seed:
            raise TrainError(f"--resume: the checkpoint is of seed {state['seed']}, not {self.seed}")
        return int(state["step"])

    def open_logs(self, resumed_at: int | None) -> None:
        """The CSV logs; on resume, their rows up to the checkpoint are kept."""
        keep = resumed_at if resumed_at is not None else -1
        self.episodes = _CSV(self.out / "episodes.csv", EPISODE_FIELDS, keep)
        self.evals = _CSV(self.out / "evals.csv", EVAL_FIELDS, keep)

    def close_logs(self) -> None:
        self.episodes.close()
        self.evals.close()

    def tick(self, step: int) -> None:
        if self.bar is not None:
            desc = ""
            if self.last:
                desc = f"return {self.last['return']:8.1f}  contact {self.last['contact']:.3f}"
            if self.last_eval:
                desc += f"  | eval pos {self.last_eval['pos_error']:.4f} m contact {self.last_eval['contact_ratio']:.3f}"
            self.bar.update(self.task, completed=step, info=desc)


def _training_env(config: Config, s: SACSettings, scenario: Scenario | None = None) -> Any:
    """The training environment: the task with the curriculum (on ``scenario``'s drawn plants, if one is
    given), weight-conditioned if asked, monitored."""
    from stable_baselines3.common.monitor import Monitor

    base = ForcePositionEnv(config, curriculum=s.curriculum, scenario=scenario)
    return Monitor(WeightConditioned(base, (s.w_p_low, s.w_p_high)) if s.conditioned else base)


def _learn(run: _Run, model: Any, total: int, done_steps: int, resume: bool, progress: bool) -> None:
    """SB3's learning loop from ``done_steps`` to ``total``, logged, evaluated and checkpointed as it goes."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    cb = _callback_class()(run)
    with Progress(TextColumn(f"seed {run.seed}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  TimeRemainingColumn(), TextColumn("{task.fields[info]}"), disable=not progress) as bar:
        run.bar, run.task = bar, bar.add_task("train", total=total, completed=done_steps, info="")
        if total > done_steps:
            model.learn(total - done_steps, callback=cb, reset_num_timesteps=not resume, progress_bar=False)


def _export(model: Any, out: Path, config: Config, seed: int, steps: int, episodes: int,
            extra: dict[str, Any] | None = None, scenario: dict[str, Any] | None = None) -> dict[str, Any]:
    """Evaluate the model greedily and export its actor to ``out`` (.safetensors + .json); the metadata.

    ``scenario`` (plain data) is recorded with the training settings when the policy was trained on one.
    """
    from fpctl.learn.policy import export_policy

    s = model.settings
    final = evaluate_greedy(_greedy(model, s, config), config, episodes)
    training = {"settings": s.__dict__, "config": config.to_dict()} | ({"scenario": scenario} if scenario else {})
    meta = {"training": training, "seed": seed, "steps": steps,
            "metrics": final, "metrics_protocol": f"greedy, {episodes} episodes, seeds 1000.."} | (extra or {})
    export_policy(model, out, meta)
    return meta


def train(out: str | Path, seed: int = 42, steps: int | None = None, config: Config | None = None,
          settings: SACSettings | None = None, resume: bool = False, progress: bool = True,
          tensorboard: bool = False, scenario: Scenario | None = None) -> dict[str, Any]:
    """Train the paper's SAC and export its policy; returns the final greedy metrics.

    Parameters
    ----------
    out : path
        Run folder (created). With ``resume=True`` it must hold a checkpoint.
    steps : int, optional
        Total environment steps (default ``settings.steps``, the paper's 300,000).
    scenario : Scenario, optional
        Train on plants drawn from it at every reset (domain randomisation); the
        task, the reward and the curriculum are ``config``'s, and the greedy
        evaluations run on the nominal plant.

    Raises
    ------
    CheckpointNotFound
        ``resume=True`` and the folder has no checkpoint.
    TrainError
        ``resume=True`` and the checkpoint is of another seed.
    """
    import torch as th

    from fpctl.learn.sac import PaperSAC

    cfg = config or Config()
    s = settings or load_sac_settings()
    total = int(steps if steps is not None else s.steps)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    th.set_num_threads(s.threads)
    run = _Run(out, cfg, s, seed)
    env = _training_env(cfg, s, scenario)
    plain = scenario.to_plain() if scenario is not None else None
    if resume:
        done_steps = run.resume_step()
        model = PaperSAC.load_checkpoint(run.ckpt / "model.zip", env)
        try:
            model.load_replay_buffer(run.ckpt / "replay_buffer.pkl")
        except ModuleNotFoundError as exc:  # a buffer class pickled under a module path that has moved
            raise TrainError(f"--resume: the replay buffer in {run.ckpt} was written by an older fpctl "
                             f"({exc}); start a new run or export the checkpoint's policy") from None
    else:
        done_steps = 0
        model = PaperSAC(env, s, seed=seed, tensorboard_log=str(out / "tb") if tensorboard else None)
    run.greedy = _greedy(model, s, cfg)
    write_atomic(out / "settings.json", json.dumps({"sac": s.__dict__, "config": cfg.to_dict(), "seed": seed,
                                                   "steps": total} | ({"scenario": plain} if plain else {}),
                                                  indent=2))
    run.open_logs(done_steps if resume else None)
    t0 = time.perf_counter()
    _learn(run, model, total, done_steps, resume, progress)
    elapsed = time.perf_counter() - t0
    run.close_logs()
    # The last checkpoint of the loop was written before the last gradient step: write the final model,
    # so that the checkpoint, its export and policy.* below are the same network.
    run.checkpoint(model, model.num_timesteps)
    speed = {"steps_per_second": (model.num_timesteps - done_steps) / max(elapsed, 1e-9)}
    return _export(model, out / "policy", cfg, seed, int(model.num_timesteps), s.eval_episodes, speed, plain)


def export_checkpoint(run_dir: str | Path, out: str | Path, eval_episodes: int | None = None) -> dict[str, Any]:
    """Export the policy of a run's latest checkpoint (e.g. of a run still in progress).

    Evaluates it greedily first (``eval_episodes``, default the run's setting) and
    records those metrics and the step count in the JSON description.

    Raises
    ------
    CheckpointNotFound
        The folder has no checkpoint.
    """
    run_dir = Path(run_dir)
    ckpt = run_dir / "checkpoint"
    if not (ckpt / "model.zip").is_file():
        raise CheckpointNotFound(f"no checkpoint in {ckpt}")
    state = json.loads((ckpt / "state.json").read_text())
    info = json.loads((run_dir / "settings.json").read_text())
    cfg = Config.from_dict(info["config"])
    from fpctl.learn.sac import PaperSAC

    model = PaperSAC.load_checkpoint(ckpt / "model.zip")
    n = eval_episodes or model.settings.eval_episodes
    return _export(model, Path(out), cfg, int(state["seed"]), int(state["step"]), n, scenario=info.get("scenario"))
