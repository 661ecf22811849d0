r"""Nonlinear model-predictive control through the contact (CasADi).

The prediction model is the CasADi twin of :mod:`fpctl.model` (generated from
the same Pinocchio model, so the URDF stays the only source of the arm), with
a smooth version of the wall law so that the solver can plan the contact:

.. math::

    \delta_\beta = \tfrac{1}{\beta}\log(1 + e^{\beta\delta}), \qquad
    F_x = -\left(k_c\,\delta_\beta + d_c\,\sigma(\beta\delta)\,\tfrac{1}{\beta_v}\log(1 + e^{\beta_v v_n})\right),

a softplus of the penetration (width :math:`1/\beta`, 0.5 mm by default) and of
the normal velocity, gated by a sigmoid. Away from the kink it is the paper's
law: for :math:`|\delta| \ge 5/\beta` the two differ by less than
:math:`k_c e^{-5}/\beta \approx 0.007` N (spring part). The clip at
:math:`F_{max}` is left out of the model: the constraint :math:`|F_x| \le 0.92 F_{max}`
keeps every plan below it, where the clip is inactive.

Multiple shooting over ``horizon`` intervals of one control period, each
integrated with ``substeps`` semi-implicit Euler steps (as the simulator). The
cost is a sum of squared residuals,

.. math::

    w_y (y - y^*)^2 + w_F (F_x - F_x^*)^2 + w_d \max(d_{wall}, 0)^2
    + w_v \dot x_{ee}^2\,\sigma(\beta\delta) + w_\tau \|\Delta(\tau/\tau_{max})\|^2
    + w_{\dot q} \|\dot q\|^2 + w_s \|s\|^2 ,

at every node (:math:`w_{\dot q} = 0` on the shipped arms: it damps a redundant
arm's self-motion). The effort term penalises torque *changes*: a penalty on the
torque itself would bias the steady force away from the target. Torques are hard
bounds. :math:`F_x \ge -0.92 F_{max}` holds at every predicted sub-step, and the
speed towards the wall is bounded by an envelope
:math:`\dot x_{ee} \le v_{impact} + r\,d_{wall}`: the prediction's sub-steps are
too coarse to see an impact's damping spike (:math:`d_c v` alone exceeds the
safety limit above 1.1 m/s), so the impact speed is planned instead. With
``joint_speed`` :math:`\rho > 0` the joint speeds are bounded too,
:math:`|\dot q_i| \le \rho\,\bar v_i` at every node with the URDF's velocity
limits :math:`\bar v_i`: the model does not know an arm's drives
(``actuator.speed_limit``), and below 90 % of the limits they let every torque
through. All are constraints with slacks :math:`s \ge 0` of weight :math:`w_s`,
so that every QP is feasible.

Solvers (``solver``):

``rti_proxqp`` (default), ``rti_daqp``, ``rti_qpoases``, ``rti_qrqp``, ``rti_osqp``
    Gauss–Newton SQP: per iteration one call of the (code-generated, cached)
    linearisation and one QP; the Hessian :math:`J_r^\top J_r + \mu I` needs no
    convexification. ``max_iter = 1`` is a real-time iteration, as in acados.
``ipopt``
    The full NLP with IPOPT (exact Hessian), as a reference.

How much work a step does is a count, the same on every machine: ``max_iter``
Gauss–Newton iterations (``first_iter`` for the cold solve of an episode), each
with one QP bounded by its own iteration limit (``qp_max_iter``). So a rollout
does not depend on how fast or how busy the CPU is. With ``realtime = true`` the
iterations also stop once a CPU-time budget is spent (``time_budget``), as on a
real arm's controller; the rollout then depends on the machine, and the
``count_budget_hits`` counter says how often the budget acted.

Each control step warm-starts from the last good plan shifted by one interval:
an iterate that failed, or ended past the budget, is never a starting point. A
QP that fails goes to the backup solver (``backup_qp``, DAQP by default) within
the same iteration; if that fails too, the controller applies the shifted plan
(or, without one, gravity compensation) and counts the failure. It never raises
into the control loop.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from fpctl._io import captured_fd
from fpctl.config import Config, Settings, param
from fpctl.controllers.base import Controller, WallEstimate
from fpctl.model import arm_from_config

__all__ = ["MPC", "MPCSettings", "ParameterLayout", "prediction_model", "smooth_wall_force", "stable_substeps"]

SOLVERS = ("rti_qrqp", "rti_qpoases", "rti_osqp", "rti_proxqp", "rti_daqp", "ipopt")


@dataclass(frozen=True)
class MPCSettings(Settings):
    """Horizon, weights and solver of the NMPC (see ``baselines/mpc.toml``)."""

    _name = "mpc"
    horizon: int = param(10, "steps", "Prediction horizon, in control periods.", lo=2, hi=200)
    substeps: int = param(2, "", "Semi-implicit Euler steps per interval of the prediction model.", lo=1, hi=20)
    beta: float = param(2000.0, "1/m", "Sharpness of the smooth penetration (softplus width 1/beta).", lo=10.0)
    beta_v: float = param(2000.0, "s/m", "Sharpness of the smooth max(v_n, 0); its value at rest, "
                       "d_c log(2) / beta_v, is a force bias (0.017 N at the default).", lo=1.0)
    v_impact: float = param(0.6, "m/s", "Speed envelope towards the wall: allowed at contact.", lo=0.0, hi=1.1)
    envelope_rate: float = param(38.0, "1/s", "Speed envelope: allowed speed grows by this per metre of distance.",
                              lo=0.0)
    w_y: float = param(2400.0, "1/m²", "Weight of the height error.", lo=0.0)
    w_F: float = param(1.7, "1/N²", "Weight of the force error in contact.", lo=0.0)
    w_d: float = param(1000.0, "1/m²", "Weight of the distance to the wall (approach).", lo=0.0)
    w_v: float = param(5.0, "s²/m²", "Weight of the normal velocity in contact.", lo=0.0)
    w_tau: float = param(0.05, "", "Weight of the change of the normalised torque per step.", lo=0.0)
    w_qdot: float = param(0.0, "s²", "Weight of the joint speeds at every node: damps the self-motion of a "
                          "redundant arm, which the task's residuals leave free (0: none).", lo=0.0)
    joint_speed: float = param(0.0, "", "The plan keeps every joint's speed within this fraction of its URDF "
                               "velocity limit (a constraint with slack, weight w_slack; 0: no limit). For arms "
                               "whose drives hold their speed limits (actuator.speed_limit), which the "
                               "prediction model does not know.", lo=0.0, hi=1.0)
    backup_qp: str = param("daqp", "", "QP solver tried within the same iteration when the first one fails "
                        "('none': apply the shifted plan at once).", choices=("daqp", "proxqp", "qpoases", "qrqp", "none"))
    qp_max_iter: int = param(1000, "", "Iteration limit of each QP, in the solver's own iterations (ProxQP's and "
                          "OSQP's iterations, DAQP's and qrqp's active-set changes, qpOASES' working-set "
                          "recalculations); a QP that hits it has failed and goes to the backup.",
                          lo=1, hi=100000)
    levenberg: float = param(1e-2, "", "Levenberg–Marquardt regularisation mu of the Gauss–Newton Hessian.", lo=0.0)
    w_slack: float = param(1e6, "", "Weight of the squared slack of the force and envelope constraints.", lo=0.0)
    safety_fraction: float = param(0.92, "", "Constraint |F_x| <= safety_fraction F_max on the plan.", lo=0.1, hi=1.0)
    solver: str = param("rti_proxqp", "", "Gauss–Newton SQP (real-time iterations) with the ProxQP, DAQP, "
                     "qpOASES, qrqp or OSQP QP solver, or IPOPT on the full NLP.", choices=SOLVERS)
    max_iter: int = param(1, "", "SQP iterations per control step (1: real-time iteration).", lo=1, hi=1000)
    first_iter: int = param(30, "", "Iterations of the first, cold solve of an episode.", lo=1, hi=1000)
    max_cpu_time: float = param(0.05, "s", "Real-time mode: IPOPT's CPU-time limit per step.", lo=1e-4)
    realtime: bool = param(False, "", "Real-time mode: the iterations of a step also stop once the CPU-time "
                           "budgets below are spent. Off, a step does max_iter iterations (first_iter cold) on "
                           "any machine and a rollout is the same everywhere; on, it depends on the CPU's speed "
                           "and load.")
    time_budget: float = param(0.005, "s", "Real-time mode: the CPU time of the solving thread the iterations of "
                               "one control step may take. Iterations stop once it is spent, and an iterate "
                               "that ends after it is not used, except the step's first (a real-time iteration "
                               "is the least a step does; count_budget_hits counts the late ones).",
                               lo=1e-5, hi=10.0)
    cold_time_budget: float = param(0.5, "s", "Real-time mode: the same for a cold solve (the first of an "
                                    "episode, with the arm at rest, or the first after the planned delay "
                                    "changes).", lo=1e-5, hi=100.0)
    stiffness_observer: float = param(0.2, "", "In contact, the rate (per step, 0-1) at which the model's wall "
                                      "stiffness follows the one measured from force and penetration (0: the "
                                      "nominal stiffness).", lo=0.0, hi=1.0)
    max_delay: int = param(3, "steps", "Actuator delays (0 .. this many control steps) the controller tells apart "
                           "from the motion before contact, and then plans with (0: assume none).", lo=0, hi=3)
    delay_evidence: float = param(2.0, "", "A delay is assumed once its prediction error is this many times "
                                  "smaller than the next best's.", lo=1.0)
    disturbance_observer: float = param(0.0, "", "After the delay is known, the rate (per step, 0-1) at which "
                                        "an estimated joint-torque disturbance follows the model's prediction "
                                        "errors (0: none).", lo=0.0, hi=1.0)
    force_integral: float = param(10.0, "1/s", "In contact, the rate at which the force error is integrated into a "
                                  "force the model is told resists the push along x (a joint torque through "
                                  "J^T; integral action: offset-free force on an arm heavier or weaker than "
                                  "its model; 0: none).", lo=0.0)
    force_integral_max: float = param(10.0, "N", "Bound of that integrated force (anti-windup).", lo=0.0)
    force_integral_clip: float = param(3.0, "N", "Force error integrated per step at most (an impact's spike "
                                       "does not wind it up).", lo=0.0)
    min_penetration: float = param(1e-4, "m", "Penetration below which the stiffness is not measured.", lo=0.0)
    observer_speed: float = param(10.0, "m/s", "Normal speed above which the stiffness is not measured (the "
                                  "wall's damping, which the nominal law may not describe, dominates).", lo=0.0)
    codegen: bool = param(True, "", "Compile the linearisation to C (cached on disk; about 7 s the first time, "
                       "3x faster per call); falls back to CasADi's virtual machine without a C compiler.")

    @classmethod
    def design(cls, config: Config, paper: MPCSettings) -> tuple[MPCSettings, dict[str, Any]]:
        """The paper's arm's settings with a prediction, a QP solver and bounds that hold on any arm.

        The model is the arm's own (the prediction is its CasADi twin), and the
        weights are residuals' in SI units, so the paper's arm's are kept. What
        the paper's arm did not need:

        - what the UR5 sub-chain did (``baselines/ur5__shoulder_lift_elbow_wrist_1/mpc.toml``):
          DAQP (``rti_daqp``) and the plan's joint speeds within 95 % of the URDF's velocity
          limits (``joint_speed = 0.95``; 0 where a joint has none);
        - qpOASES as the backup QP solver (``backup_qp = "qpoases"``): on a four-link arm
          (random_12) DAQP, even with 10,000 iterations, and ProxQP both failed a QP just
          after the impact that qpOASES solved;
        - a prediction that is stable: the fewest ``substeps`` whose step grows a state
          no faster than the finest prediction's (:func:`stable_substeps`). Light distal
          links with joint damping have modes faster than the paper arm's two sub-steps
          integrate, and a prediction that diverges makes every QP fail;
        - for a redundant arm (more than two joints), a weight on the joint speeds
          (``w_qdot`` = :data:`REDUNDANT_W_QDOT`): the residuals of the task leave the
          self-motion free, and a four-link arm's joints moved at 2–7 rad/s along it
          while the end effector held the wall, until, two seconds on, the plan lost the
          wall (6 failed QPs, contact 0.84);
        - ``codegen`` only for a small linearisation (``nq * substeps`` at most
          :data:`CODEGEN_MAX_WORK`): compiling a five-link arm's took more than 7
          minutes, against 20 ms per step in CasADi's virtual machine.
        """
        arm = arm_from_config(config)
        limits = arm.velocity_limit
        bounded = bool(np.all(np.isfinite(limits) & (limits > 0.0)))
        substeps, radii = stable_substeps(arm, config, paper)
        codegen = paper.codegen and arm.nq * substeps <= CODEGEN_MAX_WORK
        w_qdot = REDUNDANT_W_QDOT if arm.nq > 2 else paper.w_qdot
        settings = replace(paper, solver="rti_daqp", backup_qp="qpoases", joint_speed=0.95 if bounded else 0.0,
                           substeps=substeps, codegen=codegen, w_qdot=w_qdot)
        designed = {"rule": "the paper arm's settings with the UR5 sub-chain's solver (rti_daqp, backed up by "
                            "qpoases), the plan's joint speeds within 0.95 of the URDF's velocity limits (none "
                            "where a joint has no limit), the fewest sub-steps whose prediction is as stable as "
                            f"{FINEST_SUBSTEPS} sub-steps' (spectral radius within {STABLE_RADIUS:g} of it at the "
                            "start region's centre and at the contact pose), the joint speeds weighted by "
                            f"{REDUNDANT_W_QDOT:g} s^2 on a redundant arm, and C code generation only where "
                            f"joints x sub-steps <= {CODEGEN_MAX_WORK}",
                    "velocity_limits": [float(v) for v in limits],
                    "substeps": substeps, "spectral_radius": radii, "codegen": codegen, "w_qdot": w_qdot}
        return settings, designed


#: The finest prediction the design compares with (the ``substeps`` setting's upper bound).
FINEST_SUBSTEPS = 20
#: A prediction is stable enough when its step's spectral radius is at most this factor of the finest's.
STABLE_RADIUS = 1.01
#: The joint speeds' weight the design gives a redundant arm (s^2): on a four-link arm (random_4) 0.01 and 0.1
#: both stopped the self-motion that had failed 6 QPs; 0.1 also met the wall without bouncing.
REDUNDANT_W_QDOT = 0.1
#: The design compiles the linearisation to C only up to this many joints times sub-steps (the paper arm's
#: 2 x 2 and a four-link arm's 4 x 2 compile in seconds to a minute; a five-link arm's took minutes).
CODEGEN_MAX_WORK = 8


def prediction_radius(arm: Any, config: Config, settings: MPCSettings, q: np.ndarray) -> float:
    """How fast the prediction model grows a small error: the spectral radius of its step's state Jacobian.

    At rest at the posture ``q``, no torque, against the nominal wall. Gravity alone makes an
    arm held up in the task's region drift away slowly (a radius of 1.03–1.04 on the shipped
    and random arms); an integration too coarse for the arm's fastest mode gives far more.
    """
    return _prediction_radii(arm, config, settings, [q])[0]


def _prediction_radii(arm: Any, config: Config, settings: MPCSettings, postures: list[np.ndarray]) -> list[float]:
    """:func:`prediction_radius` at each of ``postures``, from one prediction model and its Jacobian."""
    import casadi as ca

    step, _ = prediction_model(arm, config, settings)
    n = arm.nq
    x = ca.SX.sym("x", 2 * n)
    zero = ca.DM.zeros(n)
    A = ca.Function("A", [x], [ca.jacobian(step(x, zero, config.wall.x, config.wall.stiffness, zero)[0], x)])
    return [float(np.abs(np.linalg.eigvals(np.array(A(np.concatenate([q, np.zeros(n)]))))).max())
            for q in postures]


def stable_substeps(arm: Any, config: Config, settings: MPCSettings) -> tuple[int, dict[str, list[float]]]:
    """The fewest sub-steps, from ``settings.substeps`` up, whose prediction is as stable as the finest.

    Stable means: :func:`prediction_radius` within :data:`STABLE_RADIUS` of
    :data:`FINEST_SUBSTEPS` sub-steps', at the centre of the start region and at the
    contact pose pressing with the target force (the arm posed by its inverse
    kinematics with ``init.elbow``).

    Returns
    -------
    (int, dict)
        The sub-step count, and the radii (start, contact) it and the finest gave.
    """
    cfg = config
    press = cfg.wall.x + cfg.task.target_force / cfg.wall.stiffness  # the spring's penetration at the target force
    poses = [arm.ik(float(np.mean(cfg.init.x_range)), float(np.mean(cfg.init.y_range)), cfg.init.elbow),
             arm.ik(press, cfg.task.target_y, cfg.init.elbow)]

    def radii(substeps: int) -> list[float]:
        return _prediction_radii(arm, cfg, replace(settings, substeps=substeps), poses)

    finest = radii(FINEST_SUBSTEPS)
    for substeps in range(settings.substeps, FINEST_SUBSTEPS):
        r = radii(substeps)
        if all(a <= STABLE_RADIUS * b for a, b in zip(r, finest)):
            return substeps, {"chosen": [round(x, 4) for x in r], "finest": [round(x, 4) for x in finest]}
    return FINEST_SUBSTEPS, {"chosen": [round(x, 4) for x in finest], "finest": [round(x, 4) for x in finest]}


@dataclass(frozen=True)
class ParameterLayout:
    """The MPC problem's parameter vector, by name: what each solve is told, in order.

    ``x0`` the state now (q, v); ``y_star`` the target height; ``u_prev`` the torque
    commanded last (normalised); ``x_wall``, ``k_wall`` the wall's estimates;
    ``older`` the ``max_delay`` commands before the last, newest first; ``disturbance``
    the estimated joint-torque disturbance (N m). :meth:`split` names the parts of a
    CasADi or NumPy vector, :meth:`pack` builds one from them: the one place the
    offsets are written.

    Examples
    --------
    >>> lay = ParameterLayout(n=2, max_delay=1)
    >>> p = lay.pack(x0=[1, 2, 3, 4], y_star=0.26, u_prev=[0, 0], x_wall=0.7, k_wall=5000.0, older=[0, 0],
    ...              disturbance=[0.1, 0.2])
    >>> lay.size, float(lay.split(p)["k_wall"][0])
    (13, 5000.0)
    """

    n: int
    max_delay: int

    def parts(self) -> list[tuple[str, int]]:
        """The parts' names and lengths, in order."""
        n = self.n
        return [("x0", 2 * n), ("y_star", 1), ("u_prev", n), ("x_wall", 1), ("k_wall", 1),
                ("older", n * self.max_delay), ("disturbance", n)]

    @property
    def size(self) -> int:
        return sum(k for _, k in self.parts())

    def split(self, p: Any) -> dict[str, Any]:
        """The named parts of ``p`` (CasADi or NumPy, of length :attr:`size`), as slices."""
        out, at = {}, 0
        for name, k in self.parts():
            out[name] = p[at:at + k]
            at += k
        return out

    def pack(self, **parts: Any) -> np.ndarray:
        """The vector of the named parts (every one of :meth:`parts`, each of its length)."""
        missing = [name for name, _ in self.parts() if name not in parts]
        extra = set(parts) - {name for name, _ in self.parts()}
        if missing or extra:
            raise ValueError(f"ParameterLayout.pack: missing {missing}, unknown {sorted(extra)}")
        chunks = []
        for name, k in self.parts():
            v = np.atleast_1d(np.asarray(parts[name], dtype=float)).ravel()
            if v.size != k:
                raise ValueError(f"ParameterLayout.pack: {name} has {v.size} values, the layout {k}")
            chunks.append(v)
        return np.concatenate(chunks)


def smooth_wall_force(law: Any, beta: float, beta_v: float, x: Any, vx: Any, x_wall: Any = None,
                      stiffness: Any = None) -> Any:
    """The smooth wall law of the MPC's model (CasADi expression of ``x``, ``vx``): ``F_x`` and the gate.

    ``x_wall`` and ``stiffness`` (numbers or CasADi symbols) are where the model
    puts the wall and how stiff it makes it; default the law's own.
    """
    import casadi as ca

    def softplus(z: Any) -> Any:  # log(1 + e^z) without overflow, with finite derivatives everywhere
        return ca.log1p(ca.exp(-ca.fabs(z))) + ca.fmax(z, 0)

    w = law.wall
    delta = x - (w.x if x_wall is None else x_wall)
    pen = softplus(beta * delta) / beta
    gate = ca.exp(-softplus(-beta * delta))  # the sigmoid, written so that it never forms inf / inf
    vpos = softplus(beta_v * vx) / beta_v
    k = w.stiffness if stiffness is None else stiffness
    return -(k * pen + w.damping * gate * vpos), gate


def prediction_model(arm: Any, config: Config, settings: MPCSettings) -> tuple[Any, Any]:
    """One control period of the arm against the smooth wall, and the outputs at a state.

    Returns ``mpc_step(x, u, x_wall, k_wall, d) -> (x_next, F_x at every sub-step)``
    (semi-implicit Euler, like the plant; ``d`` an estimated joint-torque
    disturbance) and ``mpc_out(x, x_wall, k_wall) -> (p, ṗ, F_x, gate)``, with
    the wall where the controller estimates it and as stiff as it estimates it.
    """
    import casadi as ca

    from fpctl.contact import ContactLaw

    g, cfg = settings, config
    sym = arm.casadi()
    law = ContactLaw(cfg.wall)
    n = arm.nq
    h = cfg.task.dt / g.substeps
    tau_max = arm.effort_limit.copy()
    x = ca.SX.sym("x", 2 * n)
    u = ca.SX.sym("u", n)
    x_w, k_w = ca.SX.sym("x_wall"), ca.SX.sym("k_wall")
    dist = ca.SX.sym("d", n)  # an estimated joint-torque disturbance (N m): what the model misses

    def ee(q: Any, v: Any) -> tuple[Any, Any, Any, Any]:
        p = sym.fk(q)
        pdot = sym.J(q) @ v
        fx, gate = smooth_wall_force(law, g.beta, g.beta_v, p[0], pdot[0], x_w, k_w)
        return p, pdot, fx, gate

    q, v = x[:n], x[n:]
    forces = []
    for _ in range(g.substeps):
        _, _, fx, _ = ee(q, v)
        forces.append(fx)
        a = sym.fd(q, v, u * tau_max + dist, ca.vertcat(fx, 0))
        v = v + h * a
        q = q + h * v
    # The wall force at every sub-step of the interval: the safety constraint holds on all of them,
    # since an impact's damping spike comes and goes within one control period.
    step = ca.Function("mpc_step", [x, u, x_w, k_w, dist], [ca.vertcat(q, v), ca.vertcat(*forces)])
    p_, pd_, fx_, gate_ = ee(x[:n], x[n:])
    out = ca.Function("mpc_out", [x, x_w, k_w], [p_, pd_, fx_, gate_])
    return step, out


class MPC(Controller):
    """Multiple-shooting NMPC with a smooth contact model, warm-started, with a safe fallback."""

    name = "mpc"
    Settings = MPCSettings
    returns_torque = True
    optimises = True
    tares_force = True

    def _setup(self) -> None:
        """The counters over all episodes, and the problem (:meth:`_build`). On a wall of another law
        (``wall.model``) the prediction still uses the paper's: a model mismatch, not an error."""
        self.failures = 0
        self.steps = 0
        self.budget_hits = 0  # solves stopped by their time budget (time_budget, cold_time_budget, max_cpu_time)
        self.iterations = 0  # Gauss-Newton iterations (QP solves) over all steps
        self.most_step_iterations = 0  # the most iterations one step took
        self.delay = 0  # the delay the plan assumes (control steps); reset per episode
        self._build()

    # -- the optimisation problem, built once ---------------------------------

    def _build(self) -> None:
        """The problem, once: the prediction model, its transcription over the horizon, the solvers."""
        import casadi as ca

        #: The parameter vector's layout (:class:`ParameterLayout`).
        self.parameter_layout = ParameterLayout(self.arm.nq, self.settings.max_delay)
        step, out = self._prediction_model()
        # The prediction model with the nominal wall, for inspection and tests.
        x, u = ca.SX.sym("x", 2 * self.arm.nq), ca.SX.sym("u", self.arm.nq)
        x_w, k_w = self.config.wall.x, self.config.wall.stiffness
        self.step_fn = ca.Function("mpc_step_nominal", [x, u], list(step(x, u, x_w, k_w, ca.DM.zeros(self.arm.nq))))
        self.out_fn = ca.Function("mpc_out_nominal", [x], list(out(x, x_w, k_w)))
        self._model = (step, out)
        self._problems: dict[int, dict[int, Any]] = {}
        self._solvers = self._problem(0)

    def _problem(self, delay: int) -> dict[int, Any]:
        """The solvers (by iteration count) of the problem that assumes ``delay`` steps of actuator delay.

        Built on first use: one per delay the controller meets, each compiled once and cached.
        """
        if delay not in self._problems:
            w, P, r, gg = self._transcription(*self._model, delay)
            g = self.settings
            if g.solver == "ipopt":
                import casadi as ca

                nlp = {"x": w, "p": P, "f": ca.sumsqr(r), "g": gg}
                self._problems[delay] = {it: self._ipopt(nlp, it) for it in sorted({g.max_iter, g.first_iter})}
            else:
                rti = self._gauss_newton_step(w, P, r, gg, g.solver[4:])
                self._problems[delay] = {it: _Iterate(rti, it) for it in sorted({g.max_iter, g.first_iter})}
        return self._problems[delay]

    def _prediction_model(self) -> tuple[Any, Any]:
        """:func:`prediction_model` of this controller's arm, task and settings."""
        return prediction_model(self.arm, self.config, self.settings)

    def _transcription(self, step: Any, out: Any, delay: int = 0) -> tuple[Any, Any, Any, Any]:
        """Multiple shooting over the horizon: decision variables, parameters, residuals, constraints.

        Returns ``(w, P, r, g)``: the decision vector (states, torques, slacks), the
        parameters (state now, target height, last commands, the wall's estimates),
        the least-squares residuals whose sum of squares is the cost, and the
        constraint vector; the bounds of ``w`` and ``g`` are stored on the
        controller. With ``delay`` steps of actuator delay the torque acting in
        interval ``j`` is the command of ``delay`` steps before: the commands
        already sent for the first intervals, then the plan's.
        """
        import casadi as ca

        g, cfg = self.settings, self.config
        n, N = self.arm.nq, g.horizon
        X = ca.SX.sym("X", 2 * n, N + 1)
        U = ca.SX.sym("U", n, N)
        # Slacks of the inequality constraints (force at each sub-step, speed envelope at each node): the
        # QP of every iteration stays feasible, whatever the linearisation point; violations cost w_slack.
        v_lim = self._joint_speed_limit()
        n_v = n * N if v_lim is not None else 0  # slacks of the joint speed limits, at nodes 1..N
        S = ca.SX.sym("S", N * g.substeps + N + n_v)
        slack_f, slack_e = S[: N * g.substeps], S[N * g.substeps:N * g.substeps + N]
        slack_v = S[N * g.substeps + N:]
        D = g.max_delay
        layout = self.parameter_layout
        P = ca.SX.sym("P", layout.size)
        part = layout.split(P)
        disturbance, y_star, u_prev = part["disturbance"], part["y_star"], part["u_prev"]
        x_wall, k_wall = part["x_wall"], part["k_wall"]
        older = [part["older"][n * i:n * (i + 1)] for i in range(D)]
        history = [u_prev, *older]  # history[i]: the command of i + 1 steps ago

        def applied(j: int) -> Any:
            """The torque acting in interval j: the command of ``delay`` steps before."""
            return U[:, j - delay] if j >= delay else history[delay - j - 1]

        f_star = cfg.task.target_force
        f_lim = -g.safety_fraction * cfg.wall.f_max
        res = []  # least-squares residuals: the cost is their sum of squares
        cons = [X[:, 0] - part["x0"]]
        lbg, ubg = [0.0] * (2 * n), [0.0] * (2 * n)
        for k in range(N):
            x_next, f_sub = step(X[:, k], applied(k), x_wall, k_wall, disturbance)
            cons += [x_next - X[:, k + 1], f_sub + slack_f[k * g.substeps:(k + 1) * g.substeps]]
            lbg += [0.0] * (2 * n) + [f_lim] * g.substeps
            ubg += [0.0] * (2 * n) + [ca.inf] * g.substeps
            # Effort as change of torque: a penalty on the torque itself would bias the steady force.
            res.append(np.sqrt(g.w_tau) * (U[:, k] - (u_prev if k == 0 else U[:, k - 1])))
        for k in range(1, N + 1):
            p, pd, fx, gate = out(X[:, k], x_wall, k_wall)
            d = ca.fmax(x_wall - p[0], 0)
            root_gate = ca.exp(-0.5 * ca.log1p(ca.exp(-ca.fabs(g.beta * (p[0] - x_wall))))
                               - 0.5 * ca.fmax(-g.beta * (p[0] - x_wall), 0))  # sqrt(gate), stably
            res += [np.sqrt(g.w_y) * (p[1] - y_star), np.sqrt(g.w_F) * (fx - f_star), np.sqrt(g.w_d) * d,
                    np.sqrt(g.w_v) * root_gate * pd[0]]
            if g.w_qdot > 0.0:  # (not built at 0, so that a shipped arm's problem is the same expression)
                res.append(np.sqrt(g.w_qdot) * X[n:, k])
            # The approach speed envelope: the solver's sub-steps are too coarse to see an impact's damping
            # spike, so the speed at which the wall can be met is bounded instead (d_c v <= 0.92 F_max
            # needs v <= 1.1 m/s).
            cons.append(pd[0] - g.envelope_rate * d - slack_e[k - 1])
            lbg.append(-ca.inf)
            ubg.append(g.v_impact)
            if v_lim is not None:  # -v_lim <= v <= v_lim, each side loosened by the same slack
                s_v = slack_v[(k - 1) * n:k * n]
                cons += [X[n:, k] - s_v, X[n:, k] + s_v]
                lbg += [-ca.inf] * n + list(-v_lim)
                ubg += list(v_lim) + [ca.inf] * n
        res.append(np.sqrt(g.w_slack) * S)
        w = ca.vertcat(ca.vec(X), ca.vec(U), S)
        self._nx, self._nu, self._nw = X.numel(), U.numel(), w.numel()
        self._lbg, self._ubg = np.array(lbg), np.array(ubg)
        self._lbw = np.concatenate([np.full(self._nx, -np.inf), np.full(U.numel(), -1.0), np.zeros(S.numel())])
        self._ubw = np.concatenate([np.full(self._nx, np.inf), np.full(U.numel(), 1.0), np.full(S.numel(), np.inf)])
        self._N, self._n = N, n
        return w, P, ca.vertcat(*res), ca.vertcat(*cons)

    def _joint_speed_limit(self) -> np.ndarray | None:
        """The joint speeds the plan keeps within (rad/s): ``joint_speed`` times the URDF's velocity limits."""
        frac = self.settings.joint_speed
        return frac * self.arm.speed_limits("mpc.joint_speed") if frac > 0.0 else None

    def _gauss_newton_step(self, w: Any, P: Any, r: Any, gg: Any, qp_plugin: str) -> Any:
        """One Gauss–Newton SQP iteration as one CasADi function: linearise, solve the QP, take the step.

        The Hessian is ``Jr^T Jr`` (positive semi-definite by construction) plus a
        Levenberg–Marquardt term ``mu I``, so no convexification is needed, as in acados'
        real-time iterations; ``mu`` also keeps the QP well conditioned and damps the step.
        """
        import casadi as ca

        Jr = ca.jacobian(r, w)
        H = Jr.T @ Jr + self.settings.levenberg * ca.SX.eye(w.numel())
        grad = Jr.T @ r
        A = ca.jacobian(gg, w)
        lin = ca.Function("mpc_lin", [w, P], [H, grad, A, gg, ca.sumsqr(r)])
        if self.settings.codegen:
            from fpctl._codegen import load_compiled

            try:
                lin = load_compiled(lin, "mpc_lin", lambda path: ca.external("mpc_lin", str(path)))
            except (RuntimeError, OSError) as exc:
                import warnings

                warnings.warn(f"fpctl mpc: code generation unavailable ({exc}); using CasADi's VM", stacklevel=2)
        plugins = [qp_plugin]
        if self.settings.backup_qp != "none" and self.settings.backup_qp != qp_plugin:
            plugins.append(self.settings.backup_qp)
        Hs, As = H.sparsity(), A.sparsity()
        return _GaussNewton(lin, lambda: [self._qp(pl, Hs, As) for pl in plugins], self._lbg, self._ubg,
                            self._lbw, self._ubw)

    def _qp(self, plugin: str, Hs: Any, As: Any) -> Any:
        import casadi as ca

        g = self.settings
        cap = g.qp_max_iter  # every QP call is bounded by a count of its own iterations
        if plugin == "qrqp":
            opts = {"print_iter": False, "print_header": False, "error_on_fail": False, "max_iter": cap}
        elif plugin == "qpoases":
            opts = {"printLevel": "none", "error_on_fail": False, "nWSR": cap, "sparse": True}
        elif plugin == "proxqp":  # its default tolerance (1e-3) lets the torque bounds slip by 1e-5
            opts = {"error_on_fail": False, "proxqp": {"eps_abs": 1e-9, "eps_rel": 0.0, "verbose": False,
                                                       "max_iter": cap}}
        elif plugin == "daqp":
            opts = {"error_on_fail": False, "daqp": {"iter_limit": cap}}
        else:
            opts = {"error_on_fail": False, "warm_start_primal": True,
                    "osqp": {"verbose": False, "eps_abs": 1e-7, "eps_rel": 1e-7, "max_iter": cap, "polish": True}}
        with captured_fd(1):  # qpOASES prints its licence banner to stdout for every solver it builds
            return ca.conic(f"mpc_qp_{plugin}", plugin, {"h": Hs, "a": As}, opts)

    def _ipopt(self, nlp: dict, max_iter: int) -> Any:
        import casadi as ca

        g = self.settings
        ipopt = {"print_level": 0, "max_iter": max_iter, "warm_start_init_point": "yes", "tol": 1e-6, "sb": "yes"}
        if g.realtime:  # a time limit makes the result the machine's: real-time mode only
            ipopt["max_cpu_time"] = g.max_cpu_time
        opts = {"print_time": False, "error_on_fail": False, "ipopt": ipopt}
        return ca.nlpsol("mpc", "ipopt", nlp, opts)

    # -- per episode and per step ------------------------------------------------

    def _reset(self) -> None:
        for problem in self._problems.values():
            for solver in problem.values():
                if isinstance(solver, _Iterate):
                    solver.step.renew()
        if self.delay != 0:  # the last episode switched to a delayed problem
            self._solvers = self._problem(0)
        self._u_prev = np.zeros(self.arm.nq)
        D = self.settings.max_delay
        self._commands = [np.zeros(self.arm.nq) for _ in range(D + 1)]  # newest first, normalised
        self._delay_error = np.zeros(D + 1)  # squared prediction error of each delay hypothesis
        self._delay_samples = 0
        self.delay = 0  # the delay the plan assumes (control steps)
        self._x_last: np.ndarray | None = None
        self._detecting = D > 0
        self._wall = WallEstimate(self.config.wall.x)
        self._k_wall = self.config.wall.stiffness
        self._k_first = True
        self._d_hat = np.zeros(self.arm.nq)
        self._f_int = 0.0  # the integrated force error (N), told to the model as a resisting force
        self._tau_int = np.zeros(self.arm.nq)
        self._plan_wall: tuple[float, float] | None = None
        self._w = None
        self._lam_g = None
        self._lam_w = None

    def report(self) -> dict[str, Any]:
        """Counters for ``fpctl compare``, over all steps: steps whose solve failed (the fallback acted), QPs
        that no solver solved, QPs the backup solved, solves stopped by their time budget (real-time mode),
        steps, Gauss–Newton iterations, and the most iterations of one step."""
        # Each problem's iteration counts share one Gauss-Newton step: count each step once.
        steps = list({id(s.step): s.step for p in self._problems.values() for s in p.values()
                      if isinstance(s, _Iterate)}.values())
        return {"count_solver_failures": self.failures, "count_qp_failures": sum(s.failures for s in steps),
                "count_qp_backups": sum(s.backups for s in steps),
                "count_budget_hits": self.budget_hits, "count_steps": self.steps,
                "count_iterations": self.iterations, "most_step_iterations": self.most_step_iterations}

    def _wall_for_model(self, s: Any, x: float, vx: float) -> tuple[float, float]:
        """The wall the model plans against: its surface and stiffness, as the arm observes them.

        The surface is the observed one (:class:`~fpctl.controllers.WallEstimate`:
        the distance to the wall before contact). In contact the penetration
        ``x - surface`` and the measured force give the wall's secant stiffness,
        ``(|F_x| - d_c max(ẋ, 0)) / (x - surface)`` (the nominal law's damping
        taken out), measured while the normal speed is below ``observer_speed``,
        which the model's stiffness approaches at the rate ``stiffness_observer``
        per step. At the target force the model then
        predicts the force measured, on any wall stiffness or law: offset-free.
        On the nominal wall the estimate is the nominal stiffness.
        """
        surface = self._wall.update(x, s.d_wall)
        g, w = self.settings, self.config.wall
        pen = x - surface
        if s.contact and g.stiffness_observer > 0.0 and pen > g.min_penetration and abs(vx) < g.observer_speed:
            k_meas = max(abs(s.F_x) - w.damping * max(vx, 0.0), 0.0) / pen
            k_meas = min(max(k_meas, 0.05 * w.stiffness), 50.0 * w.stiffness)
            rate = 1.0 if self._k_first else g.stiffness_observer  # the first measurement replaces the prior
            self._k_wall += rate * (k_meas - self._k_wall)
            self._k_first = False
        return surface, self._k_wall

    def _fallback(self, x0: np.ndarray) -> np.ndarray:
        """The shifted previous plan's next torque, or gravity compensation without one."""
        if self._w is not None:
            U = self._w[self._nx: self._nx + self._nu].reshape(self._N, self._n)
            u = U[1] if len(U) > 1 else U[0]
            self._w = self._shift(self._w)
            return u * self.tau_max
        return self.arm.G(x0[: self._n])

    def _shift(self, w: np.ndarray) -> np.ndarray:
        n2 = 2 * self._n
        X = w[: self._nx].reshape(self._N + 1, n2)
        U = w[self._nx: self._nx + self._nu].reshape(self._N, self._n)
        X = np.vstack([X[1:], X[-1:]])
        U = np.vstack([U[1:], U[-1:]])
        return np.concatenate([X.ravel(), U.ravel(), np.zeros(self._nw - self._nx - self._nu)])

    def solve(self, x0: np.ndarray, y_star: float, x_wall: float | None = None,
              k_wall: float | None = None) -> tuple[np.ndarray | None, bool]:
        """One NMPC solve from state ``x0`` = (q, v), the wall at ``x_wall`` with stiffness ``k_wall``
        (default: the nominal ones); returns (w, success)."""
        first = self._w is None
        if first:
            w0 = np.concatenate([np.tile(x0, self._N + 1), np.zeros(self._nw - self._nx)])
        else:
            w0 = self._shift(self._w)
        solver = self._solvers[self.settings.first_iter if first else self.settings.max_iter]
        budget = math.inf
        if self.settings.realtime:
            budget = self.settings.cold_time_budget if first else self.settings.time_budget
        x_wall = self.config.wall.x if x_wall is None else x_wall
        k_wall = self.config.wall.stiffness if k_wall is None else k_wall
        D = self.settings.max_delay
        p = self.parameter_layout.pack(x0=x0, y_star=y_star, u_prev=self._u_prev, x_wall=x_wall, k_wall=k_wall,
                             older=np.concatenate([np.zeros(0), *self._commands[1:D + 1]]),
                             disturbance=self._d_hat + self._tau_int)
        try:
            if isinstance(solver, _Iterate):
                w, over, done = solver(w0, p, budget)
                self.budget_hits += over
                self.iterations += done
                self.most_step_iterations = max(self.most_step_iterations, done)
                ok = w is not None
                if w is None:
                    return None, False
            else:
                args = {"x0": w0, "p": p, "lbx": self._lbw, "ubx": self._ubw, "lbg": self._lbg, "ubg": self._ubg}
                if self._lam_g is not None and not first:
                    args["lam_g0"], args["lam_x0"] = self._lam_g, self._lam_w
                sol = solver(**args)
                w = np.array(sol["x"]).ravel()
                stats = solver.stats()
                ok = bool(stats.get("success")) or stats.get("return_status") in (
                    "Maximum_Iterations_Exceeded", "Maximum_CpuTime_Exceeded")
                self.budget_hits += stats.get("return_status") == "Maximum_CpuTime_Exceeded"
                self._lam_g, self._lam_w = np.array(sol["lam_g"]).ravel(), np.array(sol["lam_x"]).ravel()
        except RuntimeError:
            return None, False
        if not np.all(np.isfinite(w)):
            return None, False
        return w, ok

    def _act(self, obs: np.ndarray) -> np.ndarray:
        s = self.state(obs)
        x0 = np.concatenate([s.q, s.v])
        p = self.arm.fk(s.q)
        y_star = float(p[1] + s.y_err)
        self.steps += 1
        if self._detecting:
            self._detect_delay(x0, s)
        elif self.settings.disturbance_observer > 0.0:
            self._observe_disturbance(x0)
        J = self.arm.J(s.q)
        wall = self._wall_for_model(s, float(p[0]), float(J[0] @ s.v))
        if s.contact and self.settings.force_integral > 0.0:
            self._integrate_force(s, J)
        self._plan_wall = wall
        w, ok = self.solve(x0, y_star, *wall)
        if w is None or not ok:
            self.failures += 1
            tau = self._fallback(x0)
        else:
            self._w = w
            tau = w[self._nx: self._nx + self._n] * self.tau_max
        self._u_prev = np.clip(tau / self.tau_max, -1.0, 1.0)
        self._commands = [self._u_prev.copy(), *self._commands[:-1]]
        self._x_last = x0
        return tau

    def _integrate_force(self, s: Any, J: np.ndarray) -> None:
        """Integral action on the measured force: the model is told of a force ``f_int`` resisting the push
        (along -x, joint torque ``J^T (-f_int, 0)``) that grows while the arm presses too little, so the plan
        pushes harder until the measured force is the target, whatever the model's masses."""
        g = self.settings
        # F_x and its target are the wall's force on the arm (negative): e > 0 while pressing too little.
        e = float(np.clip(s.F_x - self.config.task.target_force, -g.force_integral_clip, g.force_integral_clip))
        self._f_int = float(np.clip(self._f_int + g.force_integral * e * self.config.task.dt,
                                    -g.force_integral_max, g.force_integral_max))
        self._tau_int = J.T @ np.array([-self._f_int, 0.0])

    def _observe_disturbance(self, x0: np.ndarray) -> None:
        """The joint torque the model misses (an unmodelled load, other masses, another wall), from the
        last control period's prediction error: ``d ← d + rate · M(q) (v - v̂) / dt`` (offset-free MPC)."""
        if self._x_last is None or self._plan_wall is None:
            return
        n = self._n
        u = self._commands[self.delay]
        step = self._model[0]
        x_pred = np.asarray(step(self._x_last, u, *self._plan_wall, self._d_hat + self._tau_int)[0]).ravel()
        err = self.arm.M(x0[:n]) @ (x0[n:] - x_pred[n:]) / self.config.task.dt
        self._d_hat = self._d_hat + self.settings.disturbance_observer * err

    def _detect_delay(self, x0: np.ndarray, s: Any) -> None:
        """Which actuator delay explains the motion: each hypothesis (0..``max_delay`` steps) predicts the
        last control period from the command it says was acting, and their squared velocity errors are
        summed over the free-space steps. The plan moves from the delay it assumes to the shortest one
        whose error is within 10 % of the smallest once that error is ``delay_evidence`` times smaller
        than the assumed one's (longer delays explain the same steps whenever the command was steady).
        Detection stops when the observed distance to the wall reaches zero (the wall model would blur
        it); the contact flag alone does not stop it, since a biased force sensor may raise it in free
        space."""
        if s.d_wall <= 0.0:
            self._detecting = False
            return
        if self._x_last is None:
            return
        for i, u in enumerate(self._commands):
            x_pred = np.asarray(self.step_fn(self._x_last, u)[0]).ravel()
            self._delay_error[i] += float(np.sum((x_pred[self._n:] - x0[self._n:]) ** 2))
        self._delay_samples += 1
        err = self._delay_error
        shortest = int(np.flatnonzero(err <= 1.1 * err.min())[0])
        if self._delay_samples >= 3 and err[self.delay] > self.settings.delay_evidence * err[shortest]:
            self.delay = shortest
            self._solvers = self._problem(shortest)
            self._w = None  # the new problem starts cold (its first solve iterates first_iter times)


class _GaussNewton:
    """One Gauss–Newton SQP iteration: linearise (one CasADi call), check, solve the QP, step.

    The QP goes to the first solver; if it fails, to the backup (``backups`` counts those);
    ``failures`` counts the iterations whose QP no solver solved (or whose linearisation
    was not finite).
    :meth:`renew` builds fresh QP solvers: active-set solvers keep their working set from
    call to call, so a new episode starts from none, and the same start gives the same rollout.
    """

    def __init__(self, lin: Any, make_qps: Any, lbg: np.ndarray, ubg: np.ndarray, lbw: np.ndarray,
                 ubw: np.ndarray) -> None:
        self.lin, self.make_qps = lin, make_qps
        self.lbg, self.ubg, self.lbw, self.ubw = lbg, ubg, lbw, ubw
        self.backups = 0
        self.failures = 0
        self.renew()

    def renew(self) -> None:
        self.qps = self.make_qps()

    def __call__(self, w: np.ndarray, p: np.ndarray) -> np.ndarray | None:
        H, grad, A, gv, _ = self.lin(w, p)
        gv = np.array(gv).ravel()
        if not (np.all(np.isfinite(gv)) and np.all(np.isfinite(np.array(grad)))
                and np.all(np.isfinite(H.nonzeros())) and np.all(np.isfinite(A.nonzeros()))):
            self.failures += 1
            return None
        for i, qp in enumerate(self.qps):
            try:
                sol = qp(h=H, g=grad, a=A, lba=self.lbg - gv, uba=self.ubg - gv, lbx=self.lbw - w, ubx=self.ubw - w)
            except RuntimeError:  # some plugins raise on a QP they cannot solve: the next solver tries it
                continue
            dw = np.array(sol["x"]).ravel()
            if qp.stats().get("success", False) and np.all(np.isfinite(dw)):  # qrqp can claim success on NaN
                self.backups += i > 0
                return w + dw
        self.failures += 1
        return None


class _Iterate:
    """Up to ``n`` Gauss–Newton iterations, optionally within a time budget.

    Returns ``(w, over, done)``: the last good iterate, whether the budget stopped
    the iterations, and how many iterations ran. Without a budget (``math.inf``,
    the default mode) the ``n`` iterations always run, and the result depends on
    nothing but the inputs. An iteration whose QP fails ends the loop with the
    iterate before it (``None`` if it was the first).

    With a finite ``budget`` (real-time mode) the iterations also stop once
    ``budget`` seconds of the solving thread's CPU time are spent, and an iterate
    that ends after that is not used, except the first: one real-time iteration
    is the least work a step does, and a plan computed from the state now is a
    better answer than the last step's shifted (a machine that cannot do one
    within the control period is too slow for it, and ``over`` says so). CPU
    time rather than the wall clock, so that other processes on the machine
    change less; a slower or busier CPU still changes the rollout.
    """

    def __init__(self, step: _GaussNewton, n: int) -> None:
        self.step, self.n = step, n

    def __call__(self, w: np.ndarray, p: np.ndarray,
                 budget: float = math.inf) -> tuple[np.ndarray | None, bool, int]:
        timed = math.isfinite(budget)
        start = time.thread_time() if timed else 0.0
        best = None
        for i in range(self.n):
            w = self.step(w, p)
            if w is None:
                return best, False, i + 1
            if timed and time.thread_time() - start > budget:
                return (w if best is None else best), True, i + 1
            best = w
        return best, False, self.n
