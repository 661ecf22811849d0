"""Training the paper's SAC: logs, greedy evaluations, checkpoints, resume, export.

``fpctl train --seed 42 --steps 300000 --out runs/sac_seed42`` writes, under ``--out``:

- ``episodes.csv`` — every training episode: step, return, position error, force
  error, contact ratio, whether it started near the wall (curriculum);
- ``evals.csv`` — a greedy evaluation every ``eval_every`` steps (return, position
  error, force error, contact ratio over ``eval_episodes`` episodes, seeds 1000…);
- ``checkpoint/`` — model with its optimisers, the replay buffer, and the step
  count, every ``checkpoint_every`` steps (atomically); ``--resume`` continues
  from it and loses at most the steps since (the episode in progress restarts);
- ``policy.safetensors`` + ``policy.json`` — the exported actor (:mod:`fpctl.policy`);
- ``settings.json`` — the resolved SAC settings and task config.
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
from fpctl.metrics import Rollout, episode_metrics
from fpctl.sac import SACSettings

__all__ = ["evaluate_greedy", "train"]

EPISODE_FIELDS = ["step", "episode", "return", "pos_error", "force_error", "contact_ratio", "near_wall"]
EVAL_FIELDS = ["step", "return", "pos_error", "force_error", "contact_ratio"]


def evaluate_greedy(actor_fn: Any, config: Config, episodes: int, seed: int = 1000) -> dict[str, float]:
    """Mean metrics of the deterministic policy ``actor_fn(obs) -> action`` (SPEC §7 starts)."""
    from fpctl.env import ForcePositionEnv

    env = ForcePositionEnv(config)
    rows = []
    for i in range(episodes):
        obs, info = env.reset(seed=seed + i)
        rec: dict[str, list] = {k: [] for k in ("x", "y", "F_x", "reward", "tau")}
        for _ in range(config.task.n_steps):
            obs, r, _, _, info = env.step(actor_fn(obs))
            for k in ("x", "y", "F_x", "tau"):
                rec[k].append(info[k])
            rec["reward"].append(r)
        m = episode_metrics(Rollout(**{k: np.asarray(v) for k, v in rec.items()}, dt=config.task.dt), config,
                            target_y=info["target_y"])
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
            self._reset_episode()

        def _reset_episode(self) -> None:
            self.ep = {k: [] for k in ("x", "y", "F_x", "reward", "tau")}

        def _on_step(self) -> bool:
            run = self.run
            info = self.locals["infos"][0]
            for k in ("x", "y", "F_x", "tau"):
                self.ep[k].append(info[k])
            self.ep["reward"].append(float(self.locals["rewards"][0]))
            step = self.num_timesteps
            if self.locals["dones"][0]:
                m = episode_metrics(Rollout(**{k: np.asarray(v) for k, v in self.ep.items()},
                                            dt=run.config.task.dt), run.config, target_y=info["target_y"])
                near = bool(self.ep["x"] and run.config.wall.x - self.ep["x"][0] < 0.05)
                run.episodes.write({"step": step, "episode": run.episodes.n + 1, "return": m.ret,
                                    "pos_error": m.pos_error, "force_error": m.force_error,
                                    "contact_ratio": m.contact_ratio, "near_wall": int(near)})
                run.last = {"return": m.ret, "contact": m.contact_ratio}
                self._reset_episode()
            if step % run.settings.eval_every == 0:
                ev = evaluate_greedy(run.greedy, run.config, run.settings.eval_episodes)
                run.evals.write({"step": step} | ev)
                run.last_eval = ev
            if step % run.settings.checkpoint_every == 0:
                run.checkpoint(self.model, step)
            run.tick(step)
            return True

    return TrainingLog


class _Run:
    def __init__(self, out: Path, config: Config, settings: SACSettings, seed: int, progress: bool) -> None:
        self.out, self.config, self.settings, self.seed = out, config, settings, seed
        self.ckpt = out / "checkpoint"
        self.progress_enabled = progress
        self.last: dict[str, float] = {}
        self.last_eval: dict[str, float] = {}
        self.greedy: Any = None  # the policy being trained, obs -> action (set once the model exists)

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

    def tick(self, step: int) -> None:
        if self.bar is not None:
            desc = ""
            if self.last:
                desc = f"return {self.last['return']:8.1f}  contact {self.last['contact']:.3f}"
            if self.last_eval:
                desc += f"  | eval pos {self.last_eval['pos_error']:.4f} m contact {self.last_eval['contact_ratio']:.3f}"
            self.bar.update(self.task, completed=step, info=desc)

    bar: Any = None
    task: Any = None


def train(out: str | Path, seed: int = 42, steps: int | None = None, config: Config | None = None,
          settings: SACSettings | None = None, resume: bool = False, progress: bool = True,
          tensorboard: bool = False) -> dict[str, Any]:
    """Train the paper's SAC and export its policy; returns the final greedy metrics.

    Parameters
    ----------
    out : path
        Run folder (created). With ``resume=True`` it must hold a checkpoint.
    steps : int, optional
        Total environment steps (default ``settings.steps``, the paper's 300,000).
    """
    import torch as th
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )
    from stable_baselines3.common.monitor import Monitor

    from fpctl.env import ForcePositionEnv, WeightConditioned
    from fpctl.policy import export_policy
    from fpctl.sac import PaperSAC, load_sac_settings

    cfg = config or Config()
    s = settings or load_sac_settings()
    total = int(steps if steps is not None else s.steps)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    th.set_num_threads(s.threads)
    run = _Run(out, cfg, s, seed, progress)
    base = ForcePositionEnv(cfg, curriculum=s.curriculum)
    env = Monitor(WeightConditioned(base, (s.w_p_low, s.w_p_high)) if s.conditioned else base)
    done_steps = 0
    if resume:
        state_file = run.ckpt / "state.json"
        if not state_file.is_file():
            raise FileNotFoundError(f"--resume: no checkpoint in {run.ckpt}")
        state = json.loads(state_file.read_text())
        if state["seed"] != seed:
            raise ValueError(f"--resume: the checkpoint is of seed {state['seed']}, not {seed}")
        model = PaperSAC.load(run.ckpt / "model.zip", env=env, device="cpu")
        model.load_replay_buffer(run.ckpt / "replay_buffer.pkl")
        done_steps = int(state["step"])
    else:
        model = PaperSAC(env, s, seed=seed, tensorboard_log=str(out / "tb") if tensorboard else None)
    run.greedy = _greedy(model, s, cfg)
    write_atomic(out / "settings.json", json.dumps({"sac": s.__dict__, "config": cfg.to_dict(), "seed": seed,
                                                   "steps": total}, indent=2))
    keep = done_steps if resume else None
    run.episodes = _CSV(out / "episodes.csv", EPISODE_FIELDS, keep if resume else -1)
    run.evals = _CSV(out / "evals.csv", EVAL_FIELDS, keep if resume else -1)
    t0 = time.perf_counter()
    cb = _callback_class()(run)
    with Progress(TextColumn(f"seed {seed}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  TimeRemainingColumn(), TextColumn("{task.fields[info]}"), disable=not progress) as bar:
        run.bar, run.task = bar, bar.add_task("train", total=total, completed=done_steps, info="")
        if total > done_steps:
            model.learn(total - done_steps, callback=cb, reset_num_timesteps=not resume, progress_bar=False)
    elapsed = time.perf_counter() - t0
    run.episodes.close()
    run.evals.close()
    # The last checkpoint of the loop was written before the last gradient step: write the final model,
    # so that the checkpoint, its export and policy.* below are the same network.
    run.checkpoint(model, model.num_timesteps)
    final = evaluate_greedy(run.greedy, cfg, s.eval_episodes)
    meta = {"training": {"settings": s.__dict__, "config": cfg.to_dict()}, "seed": seed,
            "steps": int(model.num_timesteps), "metrics": final,
            "metrics_protocol": f"greedy, {s.eval_episodes} episodes, seeds 1000..",
            "steps_per_second": (model.num_timesteps - done_steps) / max(elapsed, 1e-9)}
    export_policy(model, out / "policy", meta)
    return meta


def export_checkpoint(run_dir: str | Path, out: str | Path, eval_episodes: int | None = None) -> dict[str, Any]:
    """Export the policy of a run's latest checkpoint (e.g. of a run still in progress).

    Evaluates it greedily first (``eval_episodes``, default the run's setting) and
    records those metrics and the step count in the JSON description.
    """
    from fpctl.policy import export_policy
    from fpctl.sac import PaperSAC

    run_dir = Path(run_dir)
    ckpt = run_dir / "checkpoint"
    if not (ckpt / "model.zip").is_file():
        raise FileNotFoundError(f"no checkpoint in {ckpt}")
    state = json.loads((ckpt / "state.json").read_text())
    info = json.loads((run_dir / "settings.json").read_text())
    cfg = Config.from_dict(info["config"])
    model = PaperSAC.load(ckpt / "model.zip", device="cpu")
    s = model.settings
    n = eval_episodes or s.eval_episodes

    final = evaluate_greedy(_greedy(model, s, cfg), cfg, n)
    meta = {"training": {"settings": s.__dict__, "config": cfg.to_dict()}, "seed": state["seed"],
            "steps": int(state["step"]), "metrics": final, "metrics_protocol": f"greedy, {n} episodes, seeds 1000.."}
    export_policy(model, out, meta)
    return meta
