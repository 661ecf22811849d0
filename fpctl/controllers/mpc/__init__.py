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
from fpctl.controllers.mpc.controller import MPC
from fpctl.controllers.mpc.estimators import DelayDetector, DisturbanceObserver, ForceIntegral, WallObserver
from fpctl.controllers.mpc.oracle import MPCOracle
from fpctl.controllers.mpc.problem import (
    GaussNewton,
    Iterate,
    ParameterLayout,
    Transcription,
    prediction_model,
    smooth_wall_force,
    transcribe,
)
from fpctl.controllers.mpc.settings import (
    CODEGEN_MAX_WORK,
    FINEST_SUBSTEPS,
    REDUNDANT_W_QDOT,
    SOLVERS,
    STABLE_RADIUS,
    MPCSettings,
    prediction_radius,
    stable_substeps,
)

__all__ = ["CODEGEN_MAX_WORK", "FINEST_SUBSTEPS", "MPC", "REDUNDANT_W_QDOT", "SOLVERS", "STABLE_RADIUS",
           "DelayDetector", "DisturbanceObserver", "ForceIntegral", "GaussNewton", "Iterate", "MPCOracle", "MPCSettings",
           "ParameterLayout", "Transcription", "WallObserver", "prediction_model", "prediction_radius",
           "smooth_wall_force", "stable_substeps", "transcribe"]
