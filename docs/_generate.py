"""Generate documentation pages from the code and the shipped results: config tables, CLI reference, Fig. 9."""

from __future__ import annotations

import argparse
import textwrap
from pathlib import Path
from typing import Any


def _esc(text: str) -> str:
    """Plain text for reStructuredText: ``|`` would start a substitution, ``*`` emphasis."""
    return text.replace("|", "\\|").replace("*", "\\*")


def _rst_table(headers: list[str], rows: list[list[str]]) -> str:
    out = [".. list-table::", "   :header-rows: 1", "   :widths: auto", ""]
    for row in [headers, *rows]:
        out.append("   * - " + (row[0] or " "))
        out += [f"     - {c or ' '}" for c in row[1:]]
    return "\n".join(out) + "\n"


def config_tables() -> str:
    from fpctl.config import describe_fields

    rows_by_section: dict[str, list[list[str]]] = {}
    for r in describe_fields():
        default = r["default"]
        text = f"``{list(default)}``" if isinstance(default, tuple) else f"``{default!r}``"
        rows_by_section.setdefault(r["section"], []).append(
            [f"``{r['section']}.{r['name']}``", text, _esc(r["unit"]), r["range"], _esc(r["doc"]), r["spec"]])
    parts = []
    for section, rows in rows_by_section.items():
        parts.append(f"``[{section}]``\n{'^' * (len(section) + 6)}\n\n")
        parts.append(_rst_table(["field", "default", "unit", "allowed", "meaning", "§"], rows))
        parts.append("\n")
    return "".join(parts)


def spec_page() -> str:
    """The task's specification, for users, with every number read from the config and the URDF."""
    from fpctl.config import Config
    from fpctl.learn.settings import load_sac_settings
    from fpctl.model import ArmModel

    c, arm, s = Config(), ArmModel(), load_sac_settings()
    w, t, r, i = c.wall, c.task, c.reward, c.init
    (l1, l2), (tm1, tm2), (d1, d2) = arm.link_lengths, arm.effort_limit, arm.damping
    m1, m2 = (float(x.mass) for x in arm.model.inertias[1:3])
    lc1, lc2 = (float(x.lever[0]) for x in arm.model.inertias[1:3])
    n_steps = round(t.duration / t.dt)
    sub_ms = t.dt / t.substeps * 1e3
    f_safe = r.safety_fraction * w.f_max
    g = abs(c.arm.gravity)
    return f"""\
§1 Frames and the arm
---------------------

- World frame: ``x`` horizontal, towards the wall; ``y`` vertical, up; gravity
  ``(0, -{g:g})`` m/s² (``arm.gravity``): the arm moves in a vertical plane.
- Joint angles: ``q1`` is link 1's angle from ``+x``, counter-clockwise; ``q2`` is
  link 2's angle relative to link 1. The end effector (EE) is at
  ``x = l1 cos q1 + l2 cos(q1 + q2)``, ``y = l1 sin q1 + l2 sin(q1 + q2)``.
- The arm is ``urdf/planar_2dof.urdf`` (revolute joints about ``z``), the only place its
  numbers live: ``l1 = {l1:g}`` m, ``l2 = {l2:g}`` m, masses ``{m1:g}`` and ``{m2:g}`` kg, each link
  a uniform slender rod (centre of mass at ``{lc1:g}`` and ``{lc2:g}`` m, inertia ``m l²/12``
  about it), joint viscous damping ``{d1:g}`` and ``{d2:g}`` N m s/rad, torque limits
  ``τ_max = ({tm1:g}, {tm2:g})`` N m. The frame ``ee`` is at the tip of link 2.
- Dynamics: ``M(q) q̈ + C(q, q̇) + G(q) = τ - D q̇ + J(q)ᵀ F``, with ``M``, ``C``, ``G``
  and ``J`` (the EE's translational Jacobian in world axes) from Pinocchio
  (:mod:`fpctl.model`).
- The action is ``a ∈ [-1, 1]²``: the joint torque divided by ``τ_max``, clipped.

§2 The wall
-----------

- The plane ``x = x_wall = {w.x:g}`` m (``wall.x``), infinite in ``y``; only the EE
  touches it. Penetration ``δ = x_ee - x_wall``, normal speed ``v_n = ẋ_ee``.
- The paper's law (``wall.model = "paper"``, the default):
  ``F_x = -min(k δ + d max(v_n, 0), F_max)`` when ``δ ≥ 0``, else 0, with
  ``k = {w.stiffness:g}`` N/m, ``d = {w.damping:g}`` N s/m, ``F_max = {w.f_max:g}`` N; ``F_y = 0``.
- ``wall.model = "hunt_crossley"``: ``F = k δ^n (1 + 3/2 α v_n)`` with ``n = {w.hc_exponent:g}``,
  ``α = {w.hc_alpha:g}``; ``wall.friction`` adds Coulomb friction along ``y``.
- The target force is ``F_x* = {t.target_force:g}`` N (the wall pushes back on the EE);
  the EE is *in contact* when ``|F_x| > {t.contact_threshold:g}`` N.

§3 Time
-------

- Control period ``{t.dt:g}`` s; an episode lasts ``{t.duration:g}`` s (``{n_steps}`` steps) and is
  then truncated; it never terminates early.
- The physics takes ``{t.substeps}`` semi-implicit Euler sub-steps of ``{sub_ms:g}`` ms per control
  step (``v += a h``, then ``q += v h``), the wall force recomputed at each sub-step's
  start, the action held over the period.
- The observation, the reward, the contact flag and the metrics of a step use the
  force at the state reached at the end of the step (a force sensor read at
  ``{1 / t.dt:g}`` Hz).

§4 Observation
--------------

Nine numbers::

    [q1, q2, q̇1/{t.velocity_scale:g}, q̇2/{t.velocity_scale:g}, F_x/F_max, F_y/F_max,
     clip(y_err, -1, 1), clip(d_wall, 0, 1), contact]

with ``y_err = y* - y_ee`` (m), ``d_wall = x_wall - x_ee`` (m) and ``contact`` 0 or 1. The
joint velocities are scaled (``task.velocity_scale``), not clipped. Every controller
gets exactly this, plus the URDF's model and the nominal task. An arm of ``n`` joints
(``arm.urdf``) has the ``n`` angles and ``n`` scaled speeds first, then the same five
numbers: ``2 n + 5`` in all (:class:`fpctl.observation.Layout`); its action is its ``n``
torques over its effort limits.

§5 Reward
---------

Once per control step, after it:

- in free space (``|F_x| ≤ {t.contact_threshold:g}`` N): ``r_x = -{r.distance:g} d² + {r.progress:g} Δx``, with
  ``d = max(d_wall, 0)`` and ``Δx`` the step's progress towards the wall (m);
- in contact: ``r_x = w_F (-{r.force:g} (F_x - F_x*)²) + {r.contact_bonus:g}``;
- always: ``r_y = w_p (-{r.height:g} y_err²)``; ``r_safe = -{r.safety_penalty:g}`` when
  ``|F_x| > {r.safety_fraction:g} F_max`` (``{f_safe:g}`` N); ``r_smooth = -{r.smooth:g} ‖a‖²``;
- ``R = r_x + r_y + r_safe + r_smooth``, ``w_F = 1 - w_p``, ``w_p = {r.w_p:g}`` by default.

A perfect episode scores about +4000; the paper's SAC +3845.1, its PID -7218.7.

§6 Starts
---------

- At rest, the EE drawn uniformly from ``x ∈ [{i.x_range[0]:g}, {i.x_range[1]:g}]``,
  ``y ∈ [{i.y_range[0]:g}, {i.y_range[1]:g}]`` m, elbow ``{i.elbow}`` (``q2 < 0``).
- Target height ``y* = {t.target_y:g}`` m; with ``task.randomize_target`` drawn from
  ``[{t.target_y_range[0]:g}, {t.target_y_range[1]:g}]``.
- Training only (the curriculum): with probability ``{i.curriculum_prob:g}`` the start is near the wall
  instead, ``d_wall ∈ [{i.near_wall_d_range[0]:g}, {i.near_wall_d_range[1]:g}]`` m,
  ``y ∈ [{i.near_wall_y_range[0]:g}, {i.near_wall_y_range[1]:g}]`` m.
- ``reset(seed=s)`` gives the same episode on every run and machine.

§7 Evaluation protocol and metrics
----------------------------------

- 30 episodes, episode ``i`` reset with seed ``1000 + i``, curriculum off,
  deterministic policies (SAC: ``tanh(μ)``); every controller meets the same starts.
- ``pos_error`` (m): mean over the episode of ``‖p_ee - p*‖``, ``p* = (x_wall, y*)``.
- ``force_error`` (N): mean ``|F_x - F_x*|`` over contact steps; ``|F_x*|`` for an episode
  without contact.
- ``contact_ratio``: fraction of steps in contact; ``return``: sum of rewards with the
  default weights.
- Also: first-contact time, peak ``|F_x|``, steps over the safety limit, steady-state
  (last 2 s) mean ``|y_err|`` and force RMS error, mean ``‖τ‖``, and for optimising
  controllers the solve time per step (median, 99th percentile).
- Aggregates: mean, std, median and IQR over episodes; over training seeds, the mean
  of the per-seed means with a 95 % bootstrap interval.

§8 The paper's figures
----------------------

Figs. 1–4: training return, position error, force error and contact ratio per
episode (mean ± std over seeds 42, 43, 44); Fig. 5: the greedy evaluation every 5,000
steps; Fig. 6: one rollout's EE path and ``F_x(t)``; Fig. 7: ``x(t)``, ``y(t)``,
``F_x(t)`` with the contact onset; Fig. 8: the controllers side by side over the 30
episodes; Fig. 9: the position–force front for ``w_p = 0.1 … 0.9``; Table 1: the
comparison. :doc:`/reproduction` gives the command of each.

§9 The paper's SAC
------------------

Actor ``Linear(9, {s.hidden1}) → LayerNorm → ReLU → Linear({s.hidden1}, {s.hidden2}) → LayerNorm → ReLU →
Linear({s.hidden2}, {s.hidden3}) → ReLU`` and heads ``μ``, ``log σ`` (``Linear({s.hidden3}, 2)``), a tanh-squashed
Gaussian; two critics with the same trunk on state and action (11 inputs). Adam,
learning rates ``{s.actor_lr:g}`` (actor) and ``{s.critic_lr:g}`` (critics), automatic entropy with target
``{s.target_entropy:g}``, buffer {s.buffer_size:,}, batch {s.batch_size}, ``τ = {s.tau:g}``, ``γ = {s.gamma:g}``,
{s.steps:,} steps, seeds 42, 43, 44 (``rl/sac.toml``). The paper reports position error 0.0494 m, force error 0.4689 N,
contact ratio 0.9657 and return +3845.1 for SAC; 0.4473 m, 17.3194 N, 0.0031 and -7218.7
for its PID.

§10 The paper's PID
-------------------

A Cartesian PID on the EE's position error towards ``p*``, through ``Jᵀ``, with no force
feedback and no knowledge of the wall: the paper's baseline, reproduced as such.

§11 Reference rollouts
----------------------

``tests/data/golden_rollouts.json`` holds three 500-step rollouts made by an
implementation of this page written independently of fpctl (free-space motion;
approach, press and track; slamming into the wall past the force clip). Replayed
through ``reset(options=...)`` and ``step``, the environment reproduces their
observations to 1e-5 and rewards to 1e-4 at every step, on both physics backends
(``tests/test_env.py``).
"""


def task_card(dest: Path) -> str:
    """The task at a glance: an animation of one episode (the project's own renderer) and a summary box."""
    from fpctl import ENV_ID
    from fpctl.controllers import make
    from fpctl.env import ForcePositionEnv
    from fpctl.plots import gif
    from fpctl.rollout import run_episode

    env = ForcePositionEnv()
    ro = run_episode(env, make("hybrid"), 1000)
    gif(env.arm, ro, env.config, dest / "task.gif", fps=20)
    c = env.config
    n = round(c.task.duration / c.task.dt)
    rows = [
        ["Action space", f"``{env.action_space}``: joint torques over the URDF's effort limits"],
        ["Observation space", f"``{env.observation_space}``: q, q̇/{c.task.velocity_scale:g}, F/F_max, height "
                              "error, distance to the wall, contact flag (§4)"],
        ["Make", f'``gymnasium.make("{ENV_ID}")`` (after ``import fpctl``)'],
        ["Reward", f"approach the wall, then hold F_x at {c.task.target_force:g} N and the EE at "
                   f"y* = {c.task.target_y:g} m; a penalty above {c.reward.safety_fraction * c.wall.f_max:g} N (§5)"],
        ["Episode", f"{n} steps of {c.task.dt:g} s, truncated, never terminated (§3)"],
        ["Start", f"at rest, the EE drawn in x ∈ [{c.init.x_range[0]:g}, {c.init.x_range[1]:g}], "
                  f"y ∈ [{c.init.y_range[0]:g}, {c.init.y_range[1]:g}] m (§6)"],
    ]
    return (".. figure:: /_generated/task.gif\n   :alt: the arm reaching the wall and pressing it\n   :width: 420px\n\n"
            "   One episode (start seed 1000, the hybrid controller): the arm, the wall, the target point "
            "(the red circle, on the wall at the target height) and the wall's force on the end effector (the green "
            "arrow), drawn by ``fpctl rollout --gif``.\n\n"
            + _rst_table(["", ""], rows).replace(":header-rows: 1", ":header-rows: 0").replace(
                "   * -  \n     -  \n", "", 1) + "\n")


def settings_table(cls: type, title: str, skip: tuple[str, ...] = ()) -> str:
    from dataclasses import fields
    from typing import get_type_hints

    from fpctl.config import range_text

    hints = get_type_hints(cls)
    rows = [[f"``{f.name}``", f"``{f.default!r}``", _esc(f.metadata["unit"]), range_text(f.metadata, hints[f.name]),
             _esc(f.metadata["doc"])] for f in fields(cls) if f.name not in skip]
    return f"{title}\n{'^' * len(title)}\n\n" + _rst_table(["setting", "default", "unit", "allowed", "meaning"],
                                                           rows) + "\n"


def cli_reference() -> str:
    from fpctl.cli import build_parser

    parser = build_parser()
    parser.prog = "fpctl"
    out = [".. code-block:: text", ""]  # under the page's own title: a heading here would be a second one
    out += ["   " + line for line in parser.format_help().splitlines()]
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, p in sub.choices.items():
        title = f"``fpctl {name}``"
        out += ["", title, "-" * len(title), "", ".. code-block:: text", ""]
        out += ["   " + line for line in p.format_help().splitlines()]
    return "\n".join(out) + "\n"


def _shipped(path: Path) -> Any:
    """The shipped JSON file at ``path``, or None where it is not shipped (the page then says so)."""
    import json

    return json.loads(path.read_text()) if path.is_file() else None


def pareto_tables(pareto: Path) -> str:
    """The shipped sweep (``rl/pareto/pareto.json``) as tables, knee in bold."""

    from fpctl.sweep import LABELS

    data = _shipped(pareto)
    if data is None:
        return "*No sweep results are shipped (rl/pareto/pareto.json is missing).*\n"
    parts = []
    for family, rows in data["fronts"].items():
        k = data["knees"][family]
        body = []
        for i, r in enumerate(rows):
            w = f"**{r['w_p']:g} (knee)**" if i == k else f"{r['w_p']:g}"
            body.append([w, f"{r['pos_error']:.4f}", f"{r['force_error']:.3f}", f"{r['contact_ratio']:.4f}",
                         f"{r['ret']:.1f}",
                         "—" if family == "mpc" else f"{r['train_steps'] // max(len(r['seeds']), 1):,}"])
        parts.append(f"**{LABELS[family]}**\n\n")
        parts.append(_rst_table(["w_p", "position error (m)", "force error (N)", "contact ratio", "return",
                                 "training steps per seed"], body))
        parts.append("\n")
    if data.get("comparison"):
        body = [[f"{r['w_p']:g}", f"{r['pos_sac']:.4f}", f"{r['pos_cond']:.4f}", f"{r['pos_ratio']:.2f}",
                 f"{r['force_sac']:.3f}", f"{r['force_cond']:.3f}", f"{r['force_ratio']:.2f}",
                 "yes" if r["within_10pct"] else "no"] for r in data["comparison"]]
        parts.append("**Conditioned policy against one SAC per weight**\n\n")
        parts.append(_rst_table(["w_p", "pos, per weight", "pos, conditioned", "ratio", "force, per weight",
                                 "force, conditioned", "ratio", "within 10 %"], body))
    return "".join(parts)


def ablation_table(summary: Path) -> str:
    """The remedies compared over seeds (``rl/ablation/summary.json``, from ``benchmarks/sac_ablation.py``)."""
    data = _shipped(summary)
    if data is None:
        root = Path(__file__).resolve().parent.parent
        where = summary.relative_to(root) if summary.is_relative_to(root) else summary
        return f"*No comparison is shipped yet ({where} is missing).*\n"
    body = []
    for name, r in data["variants"].items():
        cells = [f"{r[m]['mean']:.4g} [{r[m]['low']:.4g}, {r[m]['high']:.4g}]"
                 for m in ("pos_error", "force_error", "contact_ratio", "ret")]
        steps = sorted({v["steps"] for v in r["seeds"].values()})
        body.append([f"``{name}``", _esc(r["description"]), f"{r['stuck']} of {r['n_seeds']}", *cells,
                     ", ".join(f"{s:,}" for s in steps)])
    return _rst_table(["variant", "what", "seeds stuck", "position error (m)", "force error (N)", "contact ratio",
                       "return", "steps"], body) + (
        f"\nSeeds {', '.join(sorted({s for r in data['variants'].values() for s in r['seeds']}))}; mean of the "
        f"per-seed means over 30 greedy episodes with its 95 % bootstrap interval; a seed is stuck when its "
        f"steady-state height error exceeds {data['stuck_threshold_m'] * 1000:.0f} mm. Trained on: "
        f"{'; '.join(sorted({v.get('cpu') or data.get('cpu', '?') for r in data['variants'].values() for v in r['seeds'].values()}))}.\n")


def scenario_table() -> str:
    """The shipped scenarios, read from fpctl/scenarios/*.toml."""
    from fpctl.scenario import load_scenario, scenario_names

    rows = []
    for name in scenario_names():
        s = load_scenario(name).to_plain()
        shown = "; ".join(f"``{k} = {v!r}``" for k, v in s["fields"].items()) or "(none)"
        rows.append([f"``{name}``", _esc(s["description"]), shown])
    return _rst_table(["scenario", "what", "fields (drawn at every reset)"], rows)


SCENARIO_ORDER = ["nominal", "wall_shift", "stiffness", "hunt_crossley", "payload", "sensor_noise", "delay",
                  "randomized"]


def scenario_results(folder: Path) -> str:
    """Tables of the shipped comparison on every scenario (docs/scenario_runs/NAME.json)."""
    import json

    runs = {p.stem: json.loads(p.read_text()) for p in sorted(folder.glob("*.json"))}
    if not runs:
        return "No shipped results.\n"
    names = [n for n in SCENARIO_ORDER if n in runs] + sorted(set(runs) - set(SCENARIO_ORDER))
    controllers = list(runs[names[0]]["controllers"])
    first = runs[names[0]]["protocol"]
    parts = [f"Measured with ``fpctl compare --controllers {','.join(controllers)} --scenario NAME`` "
             f"({first['episodes']} episodes, seeds {first['seeds'][0]}–{first['seeds'][-1]}, the controllers "
             "on the nominal task); the files are ``docs/scenario_runs/NAME.json`` (each run's "
             "``summary.json``). Means over the episodes.\n\n"]
    for metric, label, fmt in (("force_error", "Force error (N)", "{:.3f}"), ("contact_ratio", "Contact ratio", "{:.3f}"),
                               ("pos_error", "Position error (m)", "{:.4f}"), ("safety_steps", "Safety steps per episode",
                                                                              "{:.2f}")):
        # A scenario per row, so that the table is as wide as the controllers, not the scenarios, are many.
        rows = [[f"**{n}**" if n == "randomized" else f"``{n}``"]
                + [fmt.format(runs[n]["controllers"][c]["aggregates"][metric]["mean"]) for c in controllers]
                for n in names]
        parts.append(f"**{label}**\n\n" + _rst_table(["scenario", *(f"``{c}``" for c in controllers)], rows) + "\n")
    return "".join(parts)


def robustness_results(path: Path, dest: Path) -> str:
    """The shipped robustness sweep (docs/robustness_run/robustness.json): its figures and tables."""

    from fpctl.plots import robustness_figure
    from fpctl.robustness import LABELS, METRICS, SCENARIO, fmt

    report = _shipped(path)
    if report is None:
        return "No shipped robustness sweep.\n"
    p = report["protocol"]
    ctrls = report["controllers"]
    by = {(r["controller"], r["family"], str(r["magnitude"])): r["metrics"] for r in report["rows"]}
    parts = [(f"Measured with ``fpctl robustness --controllers {','.join(ctrls)}`` ({p['episodes']} episodes a "
              f"point, seeds {p['first_seed']}–{p['first_seed'] + p['episodes'] - 1}, every controller told the "
              "nominal task); the file is ``docs/robustness_run/robustness.json``. Each band is the 95 % "
              "bootstrap interval of the mean over the episodes; the dotted line is the nominal plant.\n\n")]
    for metric in ("force_error", "contact_ratio", "safety_steps"):
        robustness_figure(report, metric, LABELS[metric], dest / f"robustness_{metric}.png")
        parts.append(f".. figure:: /_generated/robustness_{metric}.png\n   :width: 100%\n\n   {LABELS[metric]}\n\n")
    for name, fam in report["families"].items():
        rows = []
        for mag in fam["magnitudes"]:
            label = f"**{mag}** (nominal)" if mag == fam["nominal"] else f"{mag}"
            rows.append([label] + [f"{fmt(by[(c, name, str(mag))]['force_error'], 'force_error')} / "
                                   f"{fmt(by[(c, name, str(mag))]['contact_ratio'], 'contact_ratio')}" for c in ctrls])
        parts.append(f"**{name}**: {_esc(fam['label'])}; force error (N) / contact ratio\n\n"
                     + _rst_table([_esc(fam["label"]), *(f"``{c}``" for c in ctrls)], rows) + "\n")
    for s in report["scenarios"]:
        rows = [[f"``{c}``"] + [fmt(by[(c, SCENARIO, s["name"])][m], m) for m in METRICS] for c in ctrls]
        parts.append(f"**scenario {s['name']}**: {_esc(s['description'])}\n\n"
                     + _rst_table(["controller", *(LABELS[m] for m in METRICS)], rows) + "\n")
    return "".join(parts)


def bound_distances(path: Path) -> str:
    """Each model-based controller's distance to the bound (``mpc_oracle``, told the plant) on every shipped
    scenario, from ``docs/robustness_oracle/robustness.json``."""

    from fpctl.compare import is_bound
    from fpctl.robustness import SCENARIO, fmt

    report = _shipped(path)
    if report is None:
        return "*No bound is shipped yet (docs/robustness_oracle/robustness.json is missing).*\n"
    p = report["protocol"]
    ctrls = report["controllers"]
    bound = next(c for c in ctrls if is_bound(c))
    by = {(r["controller"], r["magnitude"]): r["metrics"] for r in report["rows"] if r["family"] == SCENARIO}
    rows = []
    for s in report["scenarios"]:
        floor = by[(bound, s["name"])]["force_error"]["mean"]
        cells = [f"``{s['name']}``", f"{fmt(by[(bound, s['name'])]['force_error'], 'force_error')}"]
        for c in ctrls:
            if c == bound:
                continue
            m = by[(c, s["name"])]["force_error"]["mean"]
            d = None if m is None or floor is None else m - floor
            cells.append("–" if d is None else f"{d:+.3f}" if abs(d) >= 5e-4 else "0.000")
        rows.append(cells)
    head = (f"Force error (N) of the bound, and each controller's above it: ``fpctl robustness --controllers "
            f"{','.join(ctrls)} --families none --scenarios {','.join(s['name'] for s in report['scenarios'])}`` "
            f"({p['episodes']} episodes a scenario, seeds {p['first_seed']}–{p['first_seed'] + p['episodes'] - 1}; "
            "``docs/robustness_oracle/robustness.json``, every metric in ``robustness.md`` beside it). The bound, "
            f"``{bound}``, is the MPC told each episode's plant (wall, law, stiffness, payload, mass and damping "
            "scales, delay; not the sensors' noise and bias): a reference, not a controller a robot could run.\n\n")
    return head + _rst_table(["scenario", f"``{bound}`` (N)", *(f"``{c}`` − bound" for c in ctrls if c != bound)],
                             rows) + "\n"


def arms_picture(dest: Path) -> None:
    """``arms.png``: the three shipped arms at the task's contact pose, side by side, drawn by the
    environment's own renderer (the end effector on the wall, compressed by the 15 N it pushes back with)."""
    from PIL import Image, ImageDraw

    from fpctl.config import Config
    from fpctl.env import ForcePositionEnv
    from fpctl.env.render import render_arm

    root = Path(__file__).resolve().parent.parent
    frames = []
    arms = {"the paper's two links": Config(), "three links": Config().with_overrides(["arm.urdf=planar_3dof"]),
            "a UR5's planar sub-chain": Config.from_toml(root / "fpctl" / "tasks" / "ur5.toml")}
    for label, cfg in arms.items():
        arm, y = ForcePositionEnv(cfg).arm, cfg.task.target_y
        q = arm.ik(cfg.wall.x + 15.0 / cfg.wall.stiffness, y)
        frame = Image.fromarray(render_arm(arm.points(q), -15.0, cfg.wall.x, y))
        ImageDraw.Draw(frame).text((8, frame.height - 24), label, fill=(20, 20, 20))
        frames.append(frame)
    out = Image.new("RGB", (sum(f.width for f in frames), max(f.height for f in frames)), (250, 250, 250))
    x = 0
    for f in frames:
        out.paste(f, (x, 0))
        x += f.width
    out.save(dest / "arms.png")


def _policy_log(root: Path, policy: Path) -> tuple[Path | None, list[dict[str, str]]]:
    """The greedy evaluations of the run a shipped policy comes from: ``rl/logs/[<arm>/]<name>/evals.csv``,
    the name also without its ``sac_`` (``sac_seed42``: ``seed42``); ``(None, [])`` where there is none."""
    import csv

    rel = policy.relative_to(root / "rl" / "policies").with_suffix("")
    for name in (rel.name, rel.name.removeprefix("sac_")):
        path = root / "rl" / "logs" / rel.parent / name / "evals.csv"
        if path.is_file():
            with path.open(newline="") as f:
                return path, list(csv.DictReader(f))
    return None, []


def _differences(recorded: dict, reference: dict, skip: frozenset[str] = frozenset()) -> list[str]:
    """``section.field = value`` for every recorded leaf that differs from the reference's (absent ones skipped)."""
    out = []
    for key, value in recorded.items():
        if key in skip or key not in reference:
            continue
        ref = reference[key]
        if isinstance(value, dict):
            out += [f"{key}.{d}" for d in _differences(value, ref)]
        elif value != (list(ref) if isinstance(ref, tuple) else ref):
            out.append(f"{key} = {value!r}")
    return out


#: SAC settings that say how a run computed or was logged, not what it learnt: not listed as differing from the
#: paper's (the steps are the card's own line).
_BOOKKEEPING = frozenset({"steps", "eval_every", "eval_episodes", "checkpoint_every", "threads", "fast_update",
                          "compile", "bf16"})
#: A policy description's metrics: its key, the paper's key (fpctl.compare.PAPER), label, unit, whether lower is better.
_CARD_METRICS = (("pos_error", "pos_error", "position error", " m", True),
                 ("force_error", "force_error", "force error", " N", True),
                 ("contact_ratio", "contact_ratio", "contact ratio", "", False),
                 ("return", "ret", "return", "", False))


def _height_misses(metrics: dict, evals: list[dict[str, str]]) -> str:
    """A steady-state height error above 30 mm: at export (30 episodes) where recorded, else in the log's last
    evaluations, else (logs before it was recorded) their position error; empty when below."""
    from fpctl.metrics import OFFSET_EVALS, OFFSET_HEIGHT

    limit, last = OFFSET_HEIGHT * 1000, evals[-OFFSET_EVALS:]
    if "ss_y_error" in metrics:
        e = metrics["ss_y_error"] * 1000
        return f"steady-state height error {e:.0f} mm at export, above {limit:.0f} mm" if e > limit else ""
    column = "ss_y_error" if last and all(r.get("ss_y_error") for r in last) else "pos_error"
    errs = [float(r[column]) * 1000 for r in last]
    above = sum(e > limit for e in errs)
    if not above:
        return ""
    what = ("steady-state height error" if column == "ss_y_error" else
            "no steady-state height error in its log; position error (whole episodes, the approach included)")
    return (f"{what} above {limit:.0f} mm in {above} of its last {len(last)} evaluations "
            f"({', '.join(f'{e:.0f}' for e in errs)} mm)")


def _paper_misses(desc: dict) -> str:
    """The paper's values (task §9) a policy of the paper's arm misses at export, on the paper's protocol only."""
    from fpctl.compare import PAPER, PAPER_EPISODES, PAPER_SEED

    if desc["arm"] or not desc.get("metrics_protocol", "").startswith(
            f"greedy, {PAPER_EPISODES} episodes, seeds {PAPER_SEED}"):
        return ""
    m, paper = desc["metrics"], PAPER["sac"]
    worse = [f"{label} {paper[p]:.4g}{unit} (this: {m[k]:.4g})" for k, p, label, unit, lower in _CARD_METRICS
             if (m[k] > paper[p] if lower else m[k] < paper[p])]
    return "the paper's " + ", ".join(worse) if worse else "none of the paper's values"


def _policy_card(root: Path, path: Path, task: dict, paper_sac: dict) -> tuple[str, list[str]]:
    """One policy's card (reStructuredText) and its row of the summary table."""
    import json

    desc = json.loads(path.read_text())
    rel = path.relative_to(root).with_suffix("").as_posix()
    t, m = desc["training"], desc["metrics"]
    s, cfg, machine = t["settings"], t["config"], t.get("machine", {})
    log, evals = _policy_log(root, path)
    cond, n_in = desc.get("conditioned"), desc["architecture"]["obs_dim"]
    plant = (f"scenario ``{t['scenario']['name']}`` ({_esc(t['scenario']['description'])})" if t.get("scenario")
             else "the nominal plant")
    inputs = (f"{n_in} inputs, the reward's position weight w_p last, drawn per episode from "
              f"{cond['w_p_range']}" if cond else f"{n_in} inputs, not weight-conditioned")
    fields = ", ".join(f"``{d}``" for d in _differences(cfg, task)) or "none"
    settings = ", ".join(f"``{d}``" for d in _differences(s, paper_sac, _BOOKKEEPING)) or "none"
    speed = f"{desc['steps_per_second']:.1f} steps/s" if "steps_per_second" in desc else "steps/s not recorded"
    cpu = _esc(machine["cpu"]) if machine.get("cpu") else "not recorded"
    fmt = machine.get("number_format") or {True: "bfloat16", False: "float32"}.get(s.get("bf16"), "not recorded")
    reached = ", ".join(f"{label} {m[k]:.4g}{unit}" for k, _, label, unit, _ in _CARD_METRICS)
    if "ss_y_error" in m:
        reached += f", steady-state height error {m['ss_y_error'] * 1000:.0f} mm"
    at = f", w_p = {cfg['reward']['w_p']:g}" if cond else ""
    arm = f"the arm ``{desc['arm']}``" if desc["arm"] else "the paper's two-link arm"
    lines = [
        f"``{rel}``", "^" * (len(rel) + 4), "",
        f":Trained on: {arm}, {plant}; {inputs}",
        f":Task fields not the task's defaults: {fields}",
        f":SAC settings not the paper's (task §9): {settings}",
        f":For: {desc['steps']:,} steps (training seed {desc['seed']}); {speed}; CPU {cpu}; products in {fmt}",
        f":Reaches: {reached} ({_esc(desc.get('metrics_protocol', 'protocol not recorded'))}{at})",
    ]
    if evals:
        last = evals[-1]
        lines.append(f":Its training log: ``{log.relative_to(root).as_posix()}``, {len(evals)} greedy evaluations; "
                     f"the last, at step {int(last['step']):,}: position error {float(last['pos_error']):.4g} m, "
                     f"force error {float(last['force_error']):.4g} N, contact ratio "
                     f"{float(last['contact_ratio']):.4g}, return {float(last['return']):.4g}")
    misses = "; ".join(x for x in (_height_misses(m, evals), _paper_misses(desc)) if x) or "nothing measured here"
    lines += [f":Misses: {misses}", ""]
    row = [f"``{rel.removeprefix('rl/policies/')}``", f"{desc['steps']:,}",
           *(f"{m[k]:.4g}" for k, *_ in _CARD_METRICS)]
    return "\n".join(lines) + "\n", row


def policy_cards(root: Path) -> str:
    """A card per shipped policy (``rl/policies/**/*.json``), from its description and its training log
    (``rl/logs/**/evals.csv``): what it was trained on, for how long, what it reaches and what it misses."""
    from fpctl.config import Config
    from fpctl.learn.settings import SACSettings

    top = root / "rl" / "policies"
    paths = sorted(top.rglob("*.json"), key=lambda p: (p.parent != top, p.parent.name, "conditioned" in p.stem,
                                                        "_dr_" in p.stem, p.stem))  # sac, sac_dr, conditioned
    task, paper_sac = Config().to_dict(), SACSettings().__dict__
    cards, rows = zip(*(_policy_card(root, p, task, paper_sac) for p in paths)) if paths else ((), ())
    if not paths:
        return "*No policies are shipped (rl/policies/ has no description).*\n"
    return (_rst_table(["policy", "steps", "position error (m)", "force error (N)", "contact ratio", "return"],
                       list(rows)) + "\n" + "".join(cards))


def learning_curves_figure(root: Path, dest: Path) -> None:
    """The reproduction page's learning curves over seeds, from the shipped logs: the shipped runs (the paper's
    settings), the ablation's baseline and its candidate remedy."""
    from fpctl.compare import PAPER
    from fpctl.plots import learning_curves

    groups = {
        "shipped sac, the paper's settings (300k)": sorted((root / "rl" / "logs").glob("seed4[0-9]")),
        "ablation baseline (100k)": sorted((root / "rl" / "ablation" / "baseline").glob("seed*")),
        "fp32_height_abs5_avg, averaged actor (100k)": sorted(
            (root / "rl" / "ablation" / "fp32_height_abs5_avg").glob("seed*")),
        "fp32_height_abs5_avg, averaged actor (300k)": sorted(
            (root / "rl" / "ablation" / "steps300k" / "fp32_height_abs5_avg").glob("seed*")),
    }
    groups = {k: [r for r in v if (r / "evals.csv").is_file()] for k, v in groups.items()}
    learning_curves({k: v for k, v in groups.items() if v}, dest / "learning_curves.png", reference=PAPER["sac"],
                    reference_label="paper Table 1 (SAC)")


def generate(dest: Path) -> None:
    from fpctl.controllers.hybrid import HybridSettings
    from fpctl.controllers.impedance import ImpedanceSettings
    from fpctl.controllers.mpc import MPCSettings
    from fpctl.controllers.pid import PIDSettings
    from fpctl.learn.settings import NOT_CROSSQ, CrossQSettings, SACSettings

    dest.mkdir(parents=True, exist_ok=True)
    root = Path(__file__).resolve().parent.parent
    files = {
        "config_tables.rst": config_tables(),
        "spec.rst": spec_page(),
        "task_card.rst": task_card(dest),
        "controller_settings.rst": "".join(settings_table(c, t) for c, t in (
            (PIDSettings, "pid"), (ImpedanceSettings, "impedance"), (HybridSettings, "hybrid"),
            (MPCSettings, "mpc"), (SACSettings, "sac (rl/sac.toml)"))) + settings_table(
            CrossQSettings, "crossq (rl/crossq.toml: fpctl train --algo crossq)", skip=NOT_CROSSQ),
        "cli.rst": cli_reference(),
        "pareto.rst": pareto_tables(root / "rl" / "pareto" / "pareto.json"),
        "ablation.rst": ablation_table(root / "rl" / "ablation" / "summary.json"),
        "ablation300.rst": ablation_table(root / "rl" / "ablation" / "steps300k" / "summary.json"),
        "scenarios.rst": scenario_table(),
        "scenario_results.rst": scenario_results(root / "docs" / "scenario_runs"),
        "robustness_results.rst": robustness_results(root / "docs" / "robustness_run" / "robustness.json", dest),
        "bound_distances.rst": bound_distances(root / "docs" / "robustness_oracle" / "robustness.json"),
        "policy_cards.rst": policy_cards(root),
    }
    for fig, name in ((root / "rl" / "pareto" / "fig9.png", "fig9.png"),
                      (root / "rl" / "ablation" / "diagnosis" / "diagnosis.png", "diagnosis.png")):
        if fig.is_file():
            (dest / name).write_bytes(fig.read_bytes())
    arms_picture(dest)
    learning_curves_figure(root, dest)
    for name, text in files.items():
        path = dest / name
        if not path.is_file() or path.read_text() != text:
            path.write_text(text)


if __name__ == "__main__":  # pragma: no cover
    generate(Path(__file__).resolve().parent / "_generated")
    print(textwrap.dedent("generated docs/_generated/*.rst"))
