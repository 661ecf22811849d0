"""Commands that look at the task: ``fpctl model``, ``fpctl episode``, ``fpctl controllers``."""

from __future__ import annotations

import argparse
import json
from typing import TYPE_CHECKING, Any

import numpy as np

from fpctl.cli._common import CLIError, add_config_args, add_plant_args, config_from, floats, scenario_from
from fpctl.config import Config

if TYPE_CHECKING:
    from fpctl.model import ArmModel

__all__ = ["add_parsers", "model_report"]

_PAPER_START = (0.42, 0.64)  # the start of the paper's figures (task §6), solved elbow up


def model_report(cfg: Config, q: np.ndarray | None, v: np.ndarray | None, tau: np.ndarray | None,
                 f_ext: np.ndarray | None, arm: ArmModel | None = None) -> dict[str, Any]:
    """The dynamics at a state, as plain numbers (what ``fpctl model --json`` prints).

    ``q``, ``v`` and ``tau`` hold one number per joint of the arm (``arm``, or the config's
    arm built afresh); ``f_ext`` is the force on the end effector (N), by default the wall's.
    """
    from fpctl.contact import ContactLaw
    from fpctl.model import arm_from_config

    arm = arm_from_config(cfg) if arm is None else arm
    q = arm.ik(*_PAPER_START, cfg.init.elbow, cfg.init.posture or None) if q is None else q
    v = np.zeros(arm.nq) if v is None else v
    tau = np.zeros(arm.nq) if tau is None else tau
    p, pdot = arm.fk(q), arm.ee_velocity(q, v)
    if f_ext is None:
        f_ext = np.array(ContactLaw(cfg.wall).force(p[0], p[1], pdot[0], pdot[1]))
    return {
        "urdf": arm.source,
        "q": q.tolist(),
        "v": v.tolist(),
        "tau": tau.tolist(),
        "f_ext": f_ext.tolist(),
        "M": arm.M(q).tolist(),
        "C": arm.C(q, v).tolist(),
        "G": arm.G(q).tolist(),
        "J": arm.J(q).tolist(),
        "ee_position": p.tolist(),
        "ee_velocity": pdot.tolist(),
        "qdd": arm.forward_dynamics(q, v, tau, f_ext).tolist(),
        "effort_limit": arm.effort_limit.tolist(),
        "damping": arm.damping.tolist(),
        "link_lengths": arm.link_lengths.tolist(),
    }


def _cmd_model(args: argparse.Namespace) -> int:
    from fpctl.model import arm_from_config

    cfg = config_from(args)
    arm = arm_from_config(cfg)
    per_joint = f"one per joint of the {arm.nq}-joint arm"
    q = floats(args.q, arm.nq, "--q", per_joint) if args.q else None
    v = floats(args.v, arm.nq, "--v", per_joint) if args.v else None
    tau = floats(args.tau, arm.nq, "--tau", per_joint) if args.tau else None
    f = floats(args.f_ext, 2, "--f-ext", "Fx,Fy") if args.f_ext else None
    with np.errstate(over="ignore", invalid="ignore"):
        rep = model_report(cfg, q, v, tau, f, arm=arm)
    bad = [k for k, val in rep.items() if not isinstance(val, str) and not np.all(np.isfinite(np.asarray(val)))]
    if bad:
        raise CLIError(f"--q/--v/--tau/--f-ext: the dynamics at this state are not finite numbers "
                       f"({', '.join(bad)} overflow); give a state of physical size")
    if args.json:
        print(json.dumps(rep, indent=2))
        return 0
    from rich.console import Console
    from rich.table import Table

    con = Console()
    con.print(f"[bold]Arm[/bold] {rep['urdf']}")
    con.print(f"links {rep['link_lengths']} m, effort limits {rep['effort_limit']} N m, "
              f"damping {rep['damping']} N m s/rad")
    state = Table(title="State", show_header=True)
    for col in ("", "value", "unit"):
        state.add_column(col)
    for key, unit in (("q", "rad"), ("v", "rad/s"), ("tau", "N m"), ("f_ext", "N (on the EE)"),
                      ("ee_position", "m"), ("ee_velocity", "m/s")):
        state.add_row(key, _fmt(rep[key]), unit)
    con.print(state)
    dyn = Table(title="Dynamics (Eq. 2: M qdd + C + G = tau + tau_d + J^T F)", show_header=True)
    for col in ("term", "value", "unit"):
        dyn.add_column(col)
    dyn.add_row("M(q)", _fmt(rep["M"]), "kg m^2")
    dyn.add_row("C(q, v)", _fmt(rep["C"]), "N m")
    dyn.add_row("G(q)", _fmt(rep["G"]), "N m")
    dyn.add_row("J(q)", _fmt(rep["J"]), "m/rad")
    dyn.add_row("qdd", _fmt(rep["qdd"]), "rad/s^2")
    con.print(dyn)
    return 0


def _fmt(x: Any) -> str:
    a = np.asarray(x, dtype=float)
    if a.ndim == 2:
        return "\n".join("[" + "  ".join(f"{v: .6f}" for v in row) + "]" for row in a)
    return "[" + "  ".join(f"{v: .6f}" for v in a) + "]"


# -- fpctl episode -----------------------------------------------------------------


def _cmd_episode(args: argparse.Namespace) -> int:
    import gymnasium as gym

    import fpctl
    from fpctl.metrics import episode_metrics
    from fpctl.rollout import record

    cfg = config_from(args)
    env = gym.make(fpctl.ENV_ID, config=cfg, scenario=scenario_from(args))
    env.action_space.seed(args.seed)
    zero = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)  # one per joint of the arm
    policy = (lambda obs: env.action_space.sample()) if args.policy == "random" else (lambda obs: zero)
    ro = record(env, policy, seed=args.seed)
    m = episode_metrics(ro, ro.extra["plant"], target_y=ro.extra["target_y"])
    print(f"one episode, seed {args.seed}, {args.policy} actions, {len(ro.x)} steps:")
    for k, val in m.as_dict().items():
        print(f"  {k:20s} {val: .6g}")
    return 0


# -- fpctl controllers -------------------------------------------------------------


def _cmd_controllers(args: argparse.Namespace) -> int:
    from fpctl.controllers import get_spec, names

    for n in names():
        print(f"{n:12s} {get_spec(n).description}")
    return 0


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from fpctl.scenario import load_scenario, scenario_names

    for n in scenario_names():
        s = load_scenario(n).to_plain()
        print(f"{n:14s} {s['description']}")
        for key, value in s["fields"].items():
            print(f"{'':14s}   {key} = {value!r}")
    return 0


def add_parsers(sub: Any) -> None:
    """``model``, ``episode``, ``controllers`` and ``scenarios``."""
    p = sub.add_parser("model", help="print M, C, G, J, the EE pose and the forward dynamics at a state",
                       description="Print the arm's dynamics at a state (default: the paper's start pose "
                                   "EE (0.42, 0.64) m, elbow up, at rest).")
    p.add_argument("--q", help="joint angles q1,q2,... (rad), one per joint of the arm")
    p.add_argument("--v", help="joint velocities (rad/s), one per joint; default 0")
    p.add_argument("--tau", help="applied joint torques (N m), one per joint; default 0")
    p.add_argument("--f-ext", help="force on the EE Fx,Fy (N); default: the wall's force at the state")
    p.add_argument("--json", action="store_true", help="print JSON instead of tables")
    add_config_args(p)
    p.set_defaults(func=_cmd_model)

    p = sub.add_parser("episode", help="run one episode of the environment and print its metrics")
    p.add_argument("--seed", type=int, default=1000, help="reset seed (default 1000, the first evaluation start)")
    p.add_argument("--policy", choices=("random", "zero"), default="random", help="actions (default random)")
    add_config_args(p)
    add_plant_args(p)
    p.set_defaults(func=_cmd_episode)

    p = sub.add_parser("controllers", help="list the registered controllers")
    p.set_defaults(func=_cmd_controllers)

    p = sub.add_parser("scenarios", help="list the shipped scenarios: how a simulated plant may differ from the task")
    p.set_defaults(func=_cmd_scenarios)
