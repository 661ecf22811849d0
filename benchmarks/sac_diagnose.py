"""Why a SAC policy presses the wall at the wrong height: its critics, its actor and the reward along the wall.

For each training run folder (its ``checkpoint/`` holds the critics, which an exported policy does not), at
end-effector heights along the wall with the target force pressed (15 N, at rest):

- the critics' value ``min(Q1, Q2)`` of the actor's greedy action, and of the best of 64 sampled actions: does Q
  even prefer the target height?
- the same value as the gradient step computed it: under ``torch.autocast`` bfloat16 when the run trained in
  bfloat16 (``settings.json``'s ``machine.number_format``), and how many distinct values it takes along the wall;
- the actor's vertical push beyond holding the arm up, ``F_y`` of ``J⁻ᵀ (τ − G(q))`` (N), greedy and the
  spread of its samples;
- the reward's per-step terms there (``r_x``, ``r_y``) for a policy that holds still;
- from ``evals.csv``, the step from which the greedy policy held a height offset (and the offset).

Writes ``diagnosis.json`` and ``diagnosis.png`` to ``--out``::

    python benchmarks/sac_diagnose.py runs/ablation/baseline/seed42 runs/ablation/baseline/seed43 \\
        --out rl/ablation/diagnosis
"""

from __future__ import annotations

import argparse
import csv
import io
import json
from pathlib import Path
from typing import Any

import numpy as np


def _states(env: Any, cfg: Any, heights: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """The observations (and joint angles) of the end effector pressing the wall with the target force, at rest."""
    pen = abs(cfg.task.target_force) / cfg.wall.stiffness  # the spring's share of the force at rest
    obs, qs = [], []
    for y in heights:
        o, _ = env.reset(seed=0, options={"ee": (cfg.wall.x + pen, float(y))})
        obs.append(o)
        qs.append(np.array(env.unwrapped._stepper.q))
    return np.array(obs, dtype=np.float32), qs


def diagnose(run: Path, heights: np.ndarray, samples: int = 64) -> dict[str, Any]:
    import torch as th

    from fpctl.config import Config
    from fpctl.env import ForcePositionEnv
    from fpctl.learn import checkpoint
    from fpctl.metrics import height_offsets

    settings = json.loads((run / "settings.json").read_text())
    cfg = Config.from_dict(settings["config"])
    env = ForcePositionEnv(cfg)
    model, state = checkpoint.load(run / "checkpoint", lambda s: ForcePositionEnv(cfg, curriculum=s.curriculum))
    obs, qs = _states(env, cfg, heights)
    o = th.as_tensor(obs)
    with th.no_grad():
        mean, log_std, _ = model.actor.get_action_dist_params(o)
        greedy = th.tanh(mean)
        q_greedy = th.min(*model.critic(o, greedy)).squeeze(-1).numpy()
        gen = th.Generator().manual_seed(0)
        eps = th.randn((samples, *mean.shape), generator=gen)
        sampled = th.tanh(mean + log_std.exp() * eps)  # (samples, heights, 2)
        q_s = th.stack([th.min(*model.critic(o, a)).squeeze(-1) for a in sampled]).numpy()
        trained_in = settings.get("machine", {}).get("number_format", "float32")
        with th.autocast("cpu", dtype=th.bfloat16, enabled=trained_in == "bfloat16"):
            q_trained = th.min(*model.critic(o, greedy)).squeeze(-1).float().numpy()
    tau_max = env.tau_max
    fy_greedy, fy_spread = [], []
    for k, q in enumerate(qs):
        # The push on the wall's plane that is not holding the arm up: J^-T (tau - G(q)) (translational rows).
        jt_inv = np.linalg.pinv(env.arm.J(q)[:2].T)
        g = env.arm.G(q)
        f = np.array([jt_inv @ (a * tau_max - g) for a in sampled[:, k].numpy()])
        fy_greedy.append(float((jt_inv @ (greedy[k].numpy() * tau_max - g))[1]))
        fy_spread.append(float(f[:, 1].std()))
    rests = _resting_heights(model, cfg, settings)
    c = env.unwrapped._c
    r_x = float(c.contact_bonus)  # at the target force: no force error
    r_y = [float(-c.k_height * (cfg.task.target_y - y) ** 2) for y in heights]
    rows = list(csv.DictReader(io.StringIO((run / "evals.csv").read_text())))
    stretches = height_offsets(rows)
    offset = None
    if stretches:
        first, last = stretches[0]
        offset = {"from_step": int(rows[first]["step"]), "to_step": int(rows[last]["step"]),
                  "ss_y_error": [float(r["ss_y_error"]) for r in rows[first:last + 1]]}
    return {"run": str(run), "step": state["step"], "heights": heights.tolist(), "target_y": cfg.task.target_y,
            "q_greedy": q_greedy.tolist(), "q_best_sampled": q_s.max(axis=0).tolist(),
            "number_format": trained_in, "q_greedy_as_trained": q_trained.tolist(),
            "q_distinct_as_trained": len(set(q_trained.tolist())),
            "fy_greedy": fy_greedy, "fy_spread": fy_spread, "r_x": r_x, "r_y": r_y, "rests_at": rests,
            "height_offset": offset, "evals": [{k: float(v) for k, v in r.items() if v not in ("", None)}
                                               for r in rows]}


def _resting_heights(model: Any, cfg: Any, settings: dict[str, Any], seeds: range = range(1000, 1005)) -> list[float]:
    """Where the greedy policy rests: its mean height over the last 2 s of evaluation episodes ``seeds``."""
    from fpctl.env import ForcePositionEnv
    from fpctl.learn.settings import SACSettings
    from fpctl.rollout import record

    s = SACSettings(**settings["sac"])
    env = ForcePositionEnv(cfg)
    scale = s.input_scale(model.observation_space.shape[0])
    tail = int(round(2.0 / cfg.task.dt))
    out = []
    for seed in seeds:
        ro = record(env, lambda o: model.predict(o * scale, deterministic=True)[0], seed=seed)
        out.append(round(float(np.mean(ro.y[-tail:])), 4))
    return out


def figure(results: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(18, 4))
    for k, r in enumerate(results):
        name = f"{Path(r['run']).parent.name}/{Path(r['run']).name} ({r['step']} steps)"
        h = np.array(r["heights"])
        axes[0].plot(h, r["q_greedy"], color=f"C{k}", label=name)
        axes[0].plot(h, r["q_best_sampled"], color=f"C{k}", ls=":")
        if r.get("number_format") == "bfloat16":
            axes[0].step(h, r["q_greedy_as_trained"], color=f"C{k}", ls="--", lw=0.8, where="mid")
        axes[1].plot(h, r["fy_greedy"], color=f"C{k}")
        axes[1].fill_between(h, np.array(r["fy_greedy"]) - r["fy_spread"], np.array(r["fy_greedy"]) + r["fy_spread"],
                             color=f"C{k}", alpha=0.15)
        steps = [e["step"] for e in r["evals"]]
        axes[3].plot(steps, [e.get("ss_y_error", e["pos_error"]) for e in r["evals"]], color=f"C{k}")
    h = np.array(results[0]["heights"])
    axes[2].plot(h, results[0]["r_y"], color="k", label="r_y (height)")
    axes[2].axhline(0.0, color="grey", lw=0.5)
    axes[2].set_title(f"reward per step at 15 N (r_x = +{results[0]['r_x']:g})")
    for ax in axes[:3]:
        ax.axvline(results[0]["target_y"], color="k", ls="--", lw=1)
        ax.set_xlabel("height y (m), pressing the wall at 15 N")
        ax.grid(alpha=0.3)
    axes[0].set_title("min(Q1, Q2): greedy —, best of 64 ···, in bfloat16 as trained - -", fontsize=9)
    axes[1].set_title("actor: F_y beyond gravity (N), ± sample std")
    axes[3].set_title("greedy |y err| in training (m)")
    axes[3].set_xlabel("environment steps")
    axes[3].set_yscale("log")
    axes[3].grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", help="training run folders with a checkpoint/")
    ap.add_argument("--out", default="results/diagnosis")
    args = ap.parse_args()
    heights = np.round(np.linspace(0.05, 0.52, 48), 3)  # the paper arm reaches y = 0.53 m at the wall
    results = [diagnose(Path(r), heights) for r in args.runs]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "diagnosis.json").write_text(json.dumps(results, indent=1) + "\n")
    figure(results, out / "diagnosis.png")
    for r in results:
        i_star = int(np.argmin(np.abs(np.array(r["heights"]) - r["target_y"])))
        i_best = int(np.argmax(r["q_greedy"]))
        print(f"{r['run']} at step {r['step']}: Q(y*={r['target_y']}) = {r['q_greedy'][i_star]:.1f}, highest Q "
              f"{r['q_greedy'][i_best]:.1f} at y = {r['heights'][i_best]}; {r['q_distinct_as_trained']} distinct values "
              f"as trained ({r['number_format']}); F_y greedy at y*: "
              f"{r['fy_greedy'][i_star]:+.1f} N; rests at y = {r['rests_at']} m (starts 1000..)")
    print(f"wrote {out / 'diagnosis.json'}, {out / 'diagnosis.png'}")


if __name__ == "__main__":
    main()
