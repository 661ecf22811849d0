"""The MPC's settings, and their design for an arm nobody tuned.

:class:`MPCSettings` holds the horizon, the cost weights, the solver and the
estimators' rates (``baselines/mpc.toml`` the paper arm's tuned values);
:meth:`MPCSettings.design` derives an untuned arm's from them, with
:func:`stable_substeps` choosing how finely the prediction integrates.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from fpctl.config import Config, Settings, param
from fpctl.controllers.mpc.problem import prediction_model
from fpctl.model import arm_from_config

__all__ = ["CODEGEN_MAX_WORK", "FINEST_SUBSTEPS", "REDUNDANT_W_QDOT", "SOLVERS", "STABLE_RADIUS", "MPCSettings",
           "prediction_radius", "stable_substeps"]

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
