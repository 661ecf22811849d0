"""The position–force Pareto front (paper section 4.9, Fig. 9) as a sweep of jobs.

A sweep evaluates one *family* of controllers at a set of position weights
``w_p`` (the reward's ``w_F = 1 - w_p``):

``sac``
    One SAC per weight (and training seed), trained with the weight in its reward
    by :func:`fpctl.train.train` — the paper's sweep.
``conditioned``
    One weight-conditioned policy (:class:`fpctl.env.WeightConditioned`),
    evaluated at every weight with no retraining.
``mpc``
    The MPC with its tuned cost weights rescaled: ``w_y ← w_y · w_p / 0.5`` and
    ``w_F ← w_F · (1 - w_p) / 0.5``, so that ``w_p = 0.5`` is the shipped tuning
    (with ``--ctrl-set mpc.FIELD=VALUE`` overrides on top of it, before the rescaling).

Every point is an independent job whose result is written atomically to
``OUT/<family>/wp<w>_seed<s>/result.json``; a sweep that is run again skips the
points whose result exists (and resumes half-trained SAC runs from their
checkpoints). Jobs run in parallel processes on this machine (``local``) or on a
Ray cluster (``ray``; ``pip install 'fpctl[ray]'``). On a multi-machine cluster
``OUT`` must be on a file system every node sees, for checkpoints and resume;
results are also returned to the driver, which writes them itself.

After the jobs, :func:`write_report` gathers every family found under ``OUT``
and writes ``pareto.json``, ``pareto.md`` and ``fig9.png``.

The command line's ``--weights`` and ``--seeds`` are read by
``fpctl.cli._common.weights_from`` and ``seeds_from``.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fpctl import executors
from fpctl._io import finished_result, write_atomic, write_result
from fpctl.compare import checked_ctrl_set, evaluate, md_table, settings_fingerprint, settings_with
from fpctl.config import Config, ConfigError
from fpctl.controllers import Controller, make
from fpctl.errors import FpctlError
from fpctl.learn.settings import SACSettings
from fpctl.metrics import mean_interval
from fpctl.plots import fig9
from fpctl.resources import source_commit

__all__ = [
    "FAMILIES",
    "PAPER_RANGE",
    "Job",
    "SweepError",
    "collect",
    "knee",
    "make_jobs",
    "run_job",
    "run_jobs",
    "write_report",
]

FAMILIES = ("sac", "conditioned", "mpc")
#: The paper's reported range of its front (section 4.9): position (m), force (N).
PAPER_RANGE = {"pos_error": (0.046, 0.052), "force_error": (0.453, 0.493)}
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
    if family not in FAMILIES:
        raise SweepError(f"family must be one of {', '.join(FAMILIES)}, got {family!r}")
    if episodes < 1:
        raise SweepError(f"--episodes: must be >= 1, got {episodes}")
    if any(ctrl_set.values() if ctrl_set else ()) and family != "mpc":
        raise SweepError("--ctrl-set: only with --controller mpc (a SAC's settings in the sweep are its own: the "
                         "policy it trains or is given, and the weight)")
    cfg = (config or Config()).to_dict()
    if family == "sac":
        if steps < 1:
            raise SweepError(f"--steps: must be >= 1, got {steps}")
        return [Job("sac", w, str(out), seed=s, steps=int(steps), config=cfg, settings=dict(settings or {}),
                    episodes=episodes, eval_seed=eval_seed) for w in weights for s in seeds]
    if family == "conditioned":
        return _conditioned_jobs(weights, out, policy, cfg, settings, episodes, eval_seed)
    # The MPC as loaded for the task's arm, and the paper's tuning, which _mpc_point rescales: both, so that
    # an edit of either runs the points again; and the overrides.
    own = checked_ctrl_set(ctrl_set, ["mpc"], config or Config(), "--controller").get("mpc", {})
    mark = settings_fingerprint("mpc", config or Config(), own)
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


def _mean(values: Sequence[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.mean(vals)) if vals else None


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
                 resume=None, progress=False)  # None: from its checkpoint if it has one, else afresh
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


def _mpc_point(job: Job, cfg: Config) -> tuple[Controller, dict[str, Any]]:
    """The MPC with its tuned cost weights rescaled to the job's weight (0.5: the shipped tuning, with the job's
    overrides)."""
    base, _ = settings_with("mpc", cfg, job.ctrl_set, job.settings or None)  # the arm's own tuning
    scaled = asdict(base) | {"w_y": base.w_y * job.w_p / 0.5, "w_F": base.w_F * (1.0 - job.w_p) / 0.5}
    return make("mpc", cfg, settings=scaled), {"w_y": scaled["w_y"], "w_F": scaled["w_F"]}


#: How each family makes the controller of one point (and what it adds to the result).
_POINTS: dict[str, Callable[[Job, Config], tuple[Controller, dict[str, Any]]]] = {
    "sac": _sac_point, "conditioned": _conditioned_point, "mpc": _mpc_point,
}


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
    ctrl, extra = _POINTS[job.family](job, cfg)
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


def _stackable(group: Sequence[Job]) -> bool | None:
    """Whether the seeds of ``group`` can train as one stack: ``False`` (fresh), ``True`` (resume), ``None`` (no).

    They can when none has a checkpoint yet, or when all have a stacked run's
    checkpoint (its own generators saved) at the same step; a point trained alone
    before (or a mix) is resumed alone.
    """
    from fpctl.learn import checkpoint

    steps = set()
    for job in group:
        try:
            state = checkpoint.read_state(job.dir / "checkpoint")
        except checkpoint.MissingCheckpoint:
            steps.add(None)
            continue
        except checkpoint.CheckpointError:
            return None  # told by the point itself, trained alone
        if "sampler" not in state["rng"]:
            return None
        steps.add(state["step"])
    if steps == {None}:
        return False
    return True if len(steps) == 1 else None


def run_group(group: Sequence[Job]) -> list[dict[str, Any]]:
    """Run the seeds of one weight of a SAC sweep: trained side by side (:class:`fpctl.train.SeedStack`),
    then each evaluated as :func:`run_job` does. A group of one, or one that cannot be stacked
    (see ``_stackable``), runs point by point."""
    from fpctl.train import recover_run

    todo = [j for j in group if _finished(j) is None]
    for j in todo:
        if j.family == "sac":
            recover_run(j.dir)  # a checkpoint cut between its two renames is whole again before it is read
    stack = _stackable(todo) if len(todo) > 1 and todo[0].family == "sac" else None
    if stack is None:
        return [run_job(j) for j in group]
    from fpctl.train import SeedStack

    first = todo[0]
    cfg = Config.from_dict(first.config)
    train_cfg = cfg.with_overrides([f"reward.w_p={first.w_p!r}"])
    t0 = time.perf_counter()
    seeds = [j.seed for j in todo]
    with SeedStack(first.out, seeds, first.steps, train_cfg, SACSettings(**first.settings), resume=stack,
                   folders=[j.dir for j in todo], overwrite=True) as runs:
        runs.run(first.steps)
        metas = runs.finish(time.perf_counter() - t0)
    for j in todo:
        ctrl = make("sac", cfg, settings={"policy": str(j.dir / "policy")})
        _evaluate_point(j, cfg, ctrl, {"train_steps": metas[j.seed]["steps"], "resumed": stack,
                                       "stacked_with": seeds}, t0)
    return [run_job(j) for j in group]  # every point now has its result.json


def groups(jobs: Sequence[Job]) -> list[list[int]]:
    """The jobs' indices in the units they run in: the seeds of one weight of a SAC sweep together (when its
    settings have the stacked step, ``fast_update``), every other job alone."""
    units: dict[str, list[int]] = {}
    for i, job in enumerate(jobs):
        key = job.key()
        if job.family == "sac" and job.settings.get("fast_update", True):
            key.pop("seed")
        else:
            key["index"] = i
        units.setdefault(json.dumps(key, sort_keys=True, default=str), []).append(i)
    return list(units.values())


def run_jobs(jobs: Sequence[Job], executor: str = "local", *, workers: int | None = None,
             address: str | None = None, on_done: Callable[[Job, dict[str, Any]], None] | None = None
             ) -> list[dict[str, Any]]:
    """Run the jobs that have no result yet; return every job's result, in order
    (:func:`fpctl.executors.run_cached`, in the units of :func:`groups`).

    Parameters
    ----------
    executor : {"local", "ray"}
        ``local``: a pool of ``workers`` processes (default: the number of CPU
        cores; 1 runs in this process). ``ray``: one Ray task per unit (1 CPU
        each) on the cluster at ``address`` (default: a local Ray instance).
    on_done : callable, optional
        Called with each job and its result as it finishes (progress display).
    """
    return executors.run_cached(jobs, run_group, executor, workers=workers, address=address, on_done=on_done,
                                units=groups, normalise=_normalised)


def collect(out: str | Path) -> dict[str, list[dict[str, Any]]]:
    """Every family's front found under ``out``: per weight, the mean over training seeds.

    Returns ``{family: [{"w_p", "seeds", "train_steps", <metric>: mean, "ci": {<metric>: [low, high]},
    "by_seed": {<metric>: [value per seed]}, ...}, ...]}`` sorted by weight; ``ci`` (95 % bootstrap
    interval over seeds, :func:`fpctl.metrics.mean_interval`) is empty with one seed. A point made with
    ``--ctrl-set`` overrides has them as ``ctrl_set``.
    """
    out = Path(out)
    fronts: dict[str, list[dict[str, Any]]] = {}
    for family in FAMILIES:
        by_w: dict[float, list[dict[str, Any]]] = {}
        for p in sorted((out / family).glob("wp*_seed*/result.json")):
            try:
                r = json.loads(p.read_text())
            except (json.JSONDecodeError, OSError):
                continue
            by_w.setdefault(float(r["w_p"]), []).append(r)
        rows = []
        for w in sorted(by_w):
            rs = sorted(by_w[w], key=lambda r: int(r.get("policy_seed", r["seed"])))
            row: dict[str, Any] = {"w_p": w, "seeds": [int(r.get("policy_seed", r["seed"])) for r in rs],
                                   "train_steps": int(sum(r.get("train_steps", 0) for r in rs))}
            row["ci"], row["by_seed"] = {}, {}
            overrides = next((r["job"]["ctrl_set"] for r in rs if r.get("job", {}).get("ctrl_set")), None)
            if overrides:
                row["ctrl_set"] = overrides
            for m in METRICS:
                vals = [r["metrics"].get(m) for r in rs]
                row[m] = _mean(vals)
                row["by_seed"][m] = vals
                known = [v for v in vals if v is not None]
                if len(known) >= 2:  # an interval says something from two seeds on
                    row["ci"][m] = list(mean_interval(known)[1:])
            rows.append(row)
        if rows:
            fronts[family] = rows
    return fronts


def knee(rows: Sequence[dict[str, Any]]) -> int:
    """Index of a front's knee: the point nearest the utopia point after normalisation.

    Both errors are scaled to ``[0, 1]`` by their range over the front; the knee
    minimises the Euclidean distance to ``(0, 0)`` (the best position and force
    error of the front together).
    """
    p = np.array([[r["pos_error"], r["force_error"]] for r in rows], dtype=float)
    lo, span = p.min(axis=0), np.ptp(p, axis=0)
    span[span == 0] = 1.0
    return int(np.argmin(np.linalg.norm((p - lo) / span, axis=1)))


LABELS = {"sac": "SAC, one per weight", "conditioned": "SAC, weight-conditioned", "mpc": "MPC (rescaled weights)"}


def _ratio(a: float, b: float) -> float:
    if b == 0.0:
        return 1.0 if a == 0.0 else math.inf
    return a / b


def _matches(cond: float, per: dict[str, Any], m: str) -> bool:
    """The conditioned error is no worse than the per-weight one: at most the top of its 95 % interval
    over seeds, or at most 10 % above its mean."""
    top = per["ci"].get(m, [per[m], per[m]])[1] if per.get("ci") else per[m]
    return bool(cond <= max(top, 1.1 * per[m]))


def comparison_rows(fronts: dict[str, list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """The conditioned policies against the per-weight sweep, at the weights both have.

    Each row has both errors of both (means over seeds), their ratios (conditioned /
    per-weight) and the per-weight 95 % intervals; ``within_10pct`` is true when
    neither conditioned error is more than 10 % worse, ``matches`` when neither is
    above the per-weight interval's top or 10 % above its mean.
    """
    if "sac" not in fronts or "conditioned" not in fronts:
        return []
    per = {r["w_p"]: r for r in fronts["sac"]}
    rows = []
    for c in fronts["conditioned"]:
        s = per.get(c["w_p"])
        if s is None:
            continue
        rp, rf = _ratio(c["pos_error"], s["pos_error"]), _ratio(c["force_error"], s["force_error"])
        rows.append({"w_p": c["w_p"], "pos_sac": s["pos_error"], "pos_cond": c["pos_error"], "pos_ratio": rp,
                     "force_sac": s["force_error"], "force_cond": c["force_error"], "force_ratio": rf,
                     "pos_sac_ci": s.get("ci", {}).get("pos_error"),
                     "force_sac_ci": s.get("ci", {}).get("force_error"),
                     "pos_cond_ci": c.get("ci", {}).get("pos_error"),
                     "force_cond_ci": c.get("ci", {}).get("force_error"),
                     "within_10pct": bool(rp <= 1.1 and rf <= 1.1),
                     "matches": _matches(c["pos_error"], s, "pos_error") and _matches(c["force_error"], s,
                                                                                     "force_error")})
    return rows


def _ci(mean: float, ci: list[float] | None, fmt: str) -> str:
    """A mean, with its 95 % interval over seeds when there is one."""
    return f"{mean:{fmt}}" + (f" [{ci[0]:{fmt}}, {ci[1]:{fmt}}]" if ci else "")


def _cell(row: dict[str, Any], m: str, fmt: str) -> str:
    return _ci(row[m], row.get("ci", {}).get(m), fmt)


def markdown(fronts: dict[str, list[dict[str, Any]]]) -> str:
    """The fronts as Markdown tables (one per family, the knee in bold), and the comparison."""
    lines = []
    for family, rows in fronts.items():
        k = knee(rows)
        lines += [f"### {LABELS[family]}", ""]
        if any(r.get("ci") for r in rows):
            lines += ["Means over the training seeds, with 95 % bootstrap intervals over seeds in brackets.", ""]
        changed = sorted({f"{n}={v}" for r in rows for n, v in r.get("ctrl_set", {}).items()})
        if changed:
            lines += [f"Settings changed (--ctrl-set): {', '.join(changed)}.", ""]
        cells = []
        for i, r in enumerate(rows):
            w = f"**{r['w_p']:g} (knee)**" if i == k else f"{r['w_p']:g}"
            seeds = "—" if family == "mpc" else ",".join(map(str, r["seeds"]))
            steps = "—" if family == "mpc" else str(r["train_steps"])
            cells.append([w, _cell(r, "pos_error", ".4f"), _cell(r, "force_error", ".3f"), f"{r['contact_ratio']:.4f}",
                          f"{r['ret']:.1f}", f"{r['safety_steps']:.2f}", seeds, steps])
        lines += md_table(["w_p", "pos err (m)", "force err (N)", "contact", "return", "safety steps",
                           "training seeds", "train steps"], cells)
        lines.append("")
    comp = comparison_rows(fronts)
    if comp:
        total = sum(r["train_steps"] for r in fronts["sac"])
        cond_steps = max(r["train_steps"] for r in fronts["conditioned"])
        ok = sum(r["within_10pct"] for r in comp)
        match = sum(r["matches"] for r in comp)
        lines += ["### Conditioned policy vs one SAC per weight", "",
                  (f"Training steps: {cond_steps} (the conditioned runs) vs {total} (the per-weight sweep). "
                   f"Within 10 % on both errors at {ok} of {len(comp)} weights; no worse than the per-weight "
                   f"95 % interval's top (or 10 % above its mean) on both errors at {match} of {len(comp)}."), ""]
        cells = [[f"{r['w_p']:g}", _ci(r["pos_sac"], r["pos_sac_ci"], ".4f"), _ci(r["pos_cond"], r["pos_cond_ci"], ".4f"),
                  f"{r['pos_ratio']:.2f}", _ci(r["force_sac"], r["force_sac_ci"], ".3f"),
                  _ci(r["force_cond"], r["force_cond_ci"], ".3f"), f"{r['force_ratio']:.2f}",
                  "yes" if r["within_10pct"] else "no", "yes" if r["matches"] else "no"] for r in comp]
        lines += md_table(["w_p", "pos per-weight", "pos conditioned", "ratio", "force per-weight",
                           "force conditioned", "ratio", "within 10 %", "within interval or 10 %"], cells)
        lines.append("")
    lines.append(f"Paper's reported range: position {PAPER_RANGE['pos_error'][0]}–{PAPER_RANGE['pos_error'][1]} m, "
                 f"force {PAPER_RANGE['force_error'][0]}–{PAPER_RANGE['force_error'][1]} N.")
    return "\n".join(lines) + "\n"


def write_report(out: str | Path) -> dict[str, list[dict[str, Any]]]:
    """Gather every family under ``out``; write ``pareto.json``, ``pareto.md`` and ``fig9.png``."""
    out = Path(out)
    fronts = collect(out)
    if not fronts:
        raise SweepError(f"no sweep results under {out}")
    knees = {f: knee(r) for f, r in fronts.items()}
    from fpctl import __version__

    write_atomic(out / "pareto.json", json.dumps({"fpctl_version": __version__, "fpctl_commit": source_commit(),
                                                  "fronts": fronts, "knees": knees,
                                                  "comparison": comparison_rows(fronts),
                                                  "paper_range": PAPER_RANGE}, indent=2))
    write_atomic(out / "pareto.md", markdown(fronts))
    fig9(fronts, out / "fig9.png", knees=knees, paper_range=PAPER_RANGE, labels=LABELS)
    return fronts


def check_config(config: Config) -> None:
    """A sweep sets ``reward.w_p`` itself; refuse a ``--set reward.w_p`` that would be ignored."""
    if config.reward.w_p != Config().reward.w_p:
        raise ConfigError("reward.w_p: set by the sweep (--weights); do not also pass it with --set or --config")
