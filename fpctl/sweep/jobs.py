"""A Pareto sweep's jobs: one point each (a family at one weight and training seed), run and cached.

:func:`make_jobs` makes the points of a family over the weights, :func:`run_jobs`
runs those without a result yet (:func:`fpctl.executors.run_cached`; a SAC point
trains in a worker process of its own), each writing its
``OUT/<family>/wp<w>_seed<s>/result.json``. :mod:`fpctl.sweep.report` reads them.
"""

from __future__ import annotations

import hashlib
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fpctl import executors
from fpctl._io import finished_result, write_result
from fpctl.compare import checked_ctrl_set, evaluate, settings_fingerprint, settings_with
from fpctl.config import Config, ConfigError
from fpctl.controllers import Controller, get_spec, make, names
from fpctl.errors import FpctlError
from fpctl.learn.settings import SACSettings
from fpctl.resources import source_commit

__all__ = ["FAMILIES", "METRICS", "Job", "SweepError", "check_config", "make_jobs", "run_job", "run_jobs",
           "run_jobs_alone", "weighted"]

FAMILIES = ("sac", "conditioned", "mpc")
METRICS = ("pos_error", "force_error", "contact_ratio", "ret", "safety_steps", "first_contact_time")


class SweepError(FpctlError, ValueError):
    """A sweep argument is invalid (names the argument and the allowed values)."""


@dataclass(frozen=True)
class Job:
    """One point of a sweep: a family at one weight (and training seed).

    Plain data (picklable, sent to worker processes and Ray tasks).
    """

    family: str
    w_p: float
    out: str
    seed: int = 0
    steps: int = 0
    config: dict[str, Any] = field(default_factory=dict)
    settings: dict[str, Any] = field(default_factory=dict)
    policy: str = ""
    policy_sha256: str = ""
    episodes: int = 30
    eval_seed: int = 1000
    fingerprint: str = ""  # the MPC's (fpctl.compare.settings_fingerprint): a retuned or edited MPC runs again
    ctrl_set: dict[str, Any] = field(default_factory=dict)  # the MPC's --ctrl-set overrides

    @property
    def dir(self) -> Path:
        return Path(self.out) / self.family / f"wp{self.w_p:.3f}_seed{self.seed}"

    @property
    def path(self) -> Path:
        """The point's ``result.json``."""
        return self.dir / "result.json"

    def key(self) -> dict[str, Any]:
        """What a finished result must match to be reused."""
        d = asdict(self)
        d.pop("out")
        return d


def make_jobs(family: str, weights: Sequence[float], out: str | Path, *, seeds: Sequence[int] = (42,),
              steps: int = 0, config: Config | None = None, settings: dict[str, Any] | None = None,
              policy: str | Path | Sequence[str | Path] = "", episodes: int = 30,
              eval_seed: int = 1000, ctrl_set: dict[str, dict[str, Any]] | None = None) -> list[Job]:
    """The jobs of a sweep of ``family`` over ``weights`` (and ``seeds`` for ``sac``; for ``conditioned``,
    ``policy`` may be several policies, one per training seed).

    ``ctrl_set`` (``{"mpc": {field: value}}``, ``--ctrl-set``): overrides of the MPC's settings, for the
    ``mpc`` family only (the SAC's settings are the sweep's own: its policies and weights).
    """
    learned = family in ("sac", "conditioned")
    if not learned:
        if family not in names():
            raise SweepError(f"family must be sac, conditioned or a controller's name ({', '.join(names())}), "
                             f"got {family!r}")
        if not weighted(family):
            raise SweepError(f"--controller: {family} has no weighted front (its class's settings_for_weight "
                             "gives none); mpc has one")
    if episodes < 1:
        raise SweepError(f"--episodes: must be >= 1, got {episodes}")
    if any(ctrl_set.values() if ctrl_set else ()) and learned:
        raise SweepError("--ctrl-set: only with --controller NAME (a SAC's settings in the sweep are its own: the "
                         "policy it trains or is given, and the weight)")
    cfg = (config or Config()).to_dict()
    if family == "sac":
        if steps < 1:
            raise SweepError(f"--steps: must be >= 1, got {steps}")
        return [Job("sac", w, str(out), seed=s, steps=int(steps), config=cfg, settings=dict(settings or {}),
                    episodes=episodes, eval_seed=eval_seed) for w in weights for s in seeds]
    if family == "conditioned":
        return _conditioned_jobs(weights, out, policy, cfg, settings, episodes, eval_seed)
    # The controller as loaded for the task's arm, and its tuning, which _weighted_point makes for each weight:
    # both, so that an edit of either runs the points again; and the overrides.
    own = checked_ctrl_set(ctrl_set, [family], config or Config(), "--controller").get(family, {})
    mark = settings_fingerprint(family, config or Config(), own)
    return [Job(family, w, str(out), config=cfg, settings=dict(settings or {}), episodes=episodes,
                eval_seed=eval_seed, fingerprint=mark, ctrl_set=dict(own)) for w in weights]


def _conditioned_jobs(weights: Sequence[float], out: str | Path, policy: str | Path | Sequence[str | Path],
                      cfg: dict[str, Any], settings: dict[str, Any] | None, episodes: int,
                      eval_seed: int) -> list[Job]:
    """One job per weight and weight-conditioned policy (several: one per training seed, each its own seed)."""
    from fpctl.learn.policy import PolicyError, load_policy, policy_paths
    from fpctl.model import arm_name

    policies = [policy] if isinstance(policy, (str, Path)) else list(policy)
    if not policies or not all(str(p) for p in policies):
        raise SweepError("--conditioned: the path of a weight-conditioned policy is required")
    jobs, seen = [], {}
    for p in policies:
        try:
            _, desc = load_policy(p, arm=arm_name(Config.from_dict(cfg)))  # another arm's: refused now
        except PolicyError as exc:
            raise SweepError(f"--conditioned: {exc}") from None
        if not desc.get("conditioned"):
            raise SweepError(f"--conditioned: {p} is not a weight-conditioned policy "
                             "(train one with fpctl train --conditioned)")
        seed = int(desc.get("seed", 0))
        if seed in seen:
            raise SweepError(f"--conditioned: {p} and {seen[seed]} are both of training seed {seed}; give one "
                             "policy per seed")
        seen[seed] = p
        # The weights' hash is part of the job: a retrained policy at the same path is evaluated again.
        digest = hashlib.sha256(policy_paths(p)[0].read_bytes()).hexdigest()
        jobs += [Job("conditioned", w, str(out), seed=seed, config=cfg, settings=dict(settings or {}),
                     policy=str(p), policy_sha256=digest, episodes=episodes, eval_seed=eval_seed)
                 for w in weights]
    return jobs


def _summary(result: Any) -> dict[str, float | None]:
    """Episode means of the metrics; ``None`` (JSON null) where undefined (no contact: no first contact)."""
    out: dict[str, float | None] = {}
    for m in METRICS:
        v = float(np.nanmean([getattr(e, m) for e in result.episodes])) if any(
            math.isfinite(getattr(e, m)) for e in result.episodes) else None
        out[m] = v
    return out


def _finished(job: Job) -> dict[str, Any] | None:
    """The job's ``result.json`` when it exists and was made by this very job, else ``None``."""
    return finished_result(job.path, job.key(), _normalised)


def _normalised(key: dict[str, Any]) -> dict[str, Any]:
    """A job key with the defaults of fields added since it was written filled in.

    So that a result stays reusable when a later version adds a field whose
    default is the old behaviour (a new SAC setting, a new config entry).
    """
    d = dict(key)
    d.setdefault("policy_sha256", "")
    d.setdefault("fingerprint", "")
    d.setdefault("ctrl_set", {})
    try:
        d["config"] = Config.from_dict(d.get("config") or {}).to_dict()
        if d.get("family") == "sac" and d.get("settings"):
            d["settings"] = asdict(SACSettings(**d["settings"]))
    except (ConfigError, TypeError, ValueError):
        pass  # unreadable: compared as written, so it will not match
    return d


def _sac_point(job: Job, cfg: Config) -> tuple[Controller, dict[str, Any]]:
    """Train (or resume) one SAC with the job's weight in its reward; the controller of its policy."""
    from fpctl.train import train

    train_cfg = cfg.with_overrides([f"reward.w_p={job.w_p!r}"])
    settings = SACSettings(**job.settings)
    resume = (job.dir / "checkpoint" / "state.json").is_file()
    meta = train(job.dir, seed=job.seed, steps=job.steps, config=train_cfg, settings=settings,
                 resume=None)  # None: from its checkpoint if it has one, else afresh
    ctrl = make("sac", cfg, settings={"policy": str(job.dir / "policy")})
    return ctrl, {"train_steps": meta["steps"], "resumed": resume}


def _conditioned_point(job: Job, cfg: Config) -> tuple[Controller, dict[str, Any]]:
    """The weight-conditioned policy, told the job's weight."""
    ctrl = make("sac", cfg, settings={"policy": job.policy, "w_p": job.w_p})
    if not ctrl.conditioned:
        raise SweepError(f"--conditioned: {job.policy} is not a weight-conditioned policy "
                         "(train one with fpctl train --conditioned)")
    return ctrl, {"train_steps": int(ctrl.description.get("steps", 0)),
                  "policy_seed": int(ctrl.description.get("seed", 0))}


def _weighted_point(job: Job, cfg: Config) -> tuple[Controller, dict[str, Any]]:
    """A controller's settings made for the job's weight by its class (:meth:`Controller.settings_for_weight`;
    the MPC's: its tuned cost weights rescaled, 0.5 the shipped tuning), from the arm's own with the job's
    overrides; the result records the weighted settings' values."""
    cls = get_spec(job.family).load()
    base, _ = settings_with(job.family, cfg, job.ctrl_set, job.settings or None)  # the arm's own tuning
    weighted = cls.settings_for_weight(base, job.w_p)
    plain, before = asdict(weighted), asdict(base)
    names = cls.weighted_settings or tuple(k for k in plain if plain[k] != before[k])
    return make(job.family, cfg, settings=plain), {k: plain[k] for k in names}


def weighted(name: str) -> bool:
    """Whether controller ``name`` has a weighted front (its class's :meth:`Controller.settings_for_weight`)."""
    cls = get_spec(name).load()
    return cls.settings_for_weight(cls.Settings(), 0.5) is not None


#: How each family makes the controller of one point (and what it adds to the result).
_POINTS: dict[str, Callable[[Job, Config], tuple[Controller, dict[str, Any]]]] = {
    "sac": _sac_point, "conditioned": _conditioned_point,
}  # any other family: a controller's name, its settings made for each weight (_weighted_point)


def run_job(job: Job) -> dict[str, Any]:
    """Run one point (train and/or evaluate) and write its ``result.json``.

    Returns the result at once when a ``result.json`` made by the same job exists.
    The evaluation is task §7's (``job.episodes`` starts from ``job.eval_seed``),
    on the task with its configured weights, so that returns are comparable
    across the front (task §7: the return uses the default weights).
    """
    old = _finished(job)
    if old is not None:
        return old
    job.dir.mkdir(parents=True, exist_ok=True)
    cfg = Config.from_dict(job.config)
    t0 = time.perf_counter()
    ctrl, extra = _POINTS.get(job.family, _weighted_point)(job, cfg)
    return _evaluate_point(job, cfg, ctrl, extra, t0)


def _evaluate_point(job: Job, cfg: Config, ctrl: Controller, extra: dict[str, Any], t0: float) -> dict[str, Any]:
    """Evaluate a point's controller, write its ``result.json`` and return it."""
    from fpctl import __version__

    res = evaluate(job.family, cfg, episodes=job.episodes, seed=job.eval_seed, controller=ctrl)
    result = {"job": job.key(), "family": job.family, "w_p": job.w_p, "seed": job.seed,
              "metrics": _summary(res), "seconds": time.perf_counter() - t0, "fpctl_version": __version__,
              "fpctl_commit": source_commit()} | extra
    report = {k: v for k, v in ctrl.report().items()
              if isinstance(v, str) or (isinstance(v, (int, float)) and math.isfinite(v))}
    if report:
        result["report"] = report
    write_result(job.path, result)
    return result


def run_jobs_alone(jobs: Sequence[Job]) -> list[dict[str, Any]]:
    """:func:`run_job` of each (a unit of :func:`fpctl.executors.run_cached`)."""
    return [run_job(j) for j in jobs]


def run_jobs(jobs: Sequence[Job], executor: str = "local", *, workers: int | None = None,
             address: str | None = None, on_done: Callable[[Job, dict[str, Any]], None] | None = None
             ) -> list[dict[str, Any]]:
    """Run the jobs that have no result yet; return every job's result, in order
    (:func:`fpctl.executors.run_cached`, each job a unit: a SAC point trains in a process of its own).

    Parameters
    ----------
    executor : {"local", "ray"}
        ``local``: a pool of ``workers`` processes (default: the number of CPU
        cores; 1 runs in this process). ``ray``: one Ray task per unit (1 CPU
        each) on the cluster at ``address`` (default: a local Ray instance).
    on_done : callable, optional
        Called with each job and its result as it finishes (progress display).
    """
    return executors.run_cached(jobs, run_jobs_alone, executor, workers=workers, address=address,
                                on_done=on_done, normalise=_normalised)


def check_config(config: Config) -> None:
    """A sweep sets ``reward.w_p`` itself; refuse a ``--set reward.w_p`` that would be ignored."""
    if config.reward.w_p != Config().reward.w_p:
        raise ConfigError("reward.w_p: set by the sweep (--weights); do not also pass it with --set or --config")
