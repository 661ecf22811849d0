r"""Shared operational-space machinery of the model-based controllers.

From the observation each controller rebuilds the joint state, evaluates its own
model (``M``, ``C``, ``G``, ``J``, :math:`\dot J \dot q`) and maps a wanted
end-effector acceleration and force to joint torque,

.. math:: \tau = J^\top\!\left(\Lambda\,(a^* - \dot J\dot q) + f^*\right) + C + G + D\dot q,
          \qquad \Lambda = (J M^{-1} J^\top)^{-1},

which cancels the arm's own dynamics (gravity, Coriolis, joint damping) so that
the end effector behaves like a unit mass driven by :math:`a^*` plus the force
:math:`f^*`. The approach to the wall follows a braking profile: the wanted
speed towards the wall is :math:`\min(v_{max}, \sqrt{v_{impact}^2 + 2 a_{brake} d})`
at distance :math:`d`, so the end effector arrives at :math:`v_{impact}`.

An arm of more than two joints has a null space: joint motions that leave the end
effector where it is. There a posture task holds the posture the episode started
in, projected through the dynamically consistent null-space projector so that it
does not disturb the end effector,

.. math:: \tau \mathrel{+}= N^\top M \left(K_q (q_0 - q) - D_q \dot q\right), \qquad
          N^\top = I - J^\top \Lambda J M^{-1}.

The designs of settings for an arm without tuned ones (:meth:`fpctl.config.Settings.design`) read
:math:`\Lambda` at the task's contact pose, :func:`contact_inertia`, on that arm and on the paper's.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from fpctl.config import Config, Settings, param
from fpctl.controllers.base import Controller, State
from fpctl.model import arm_from_config


@dataclass(frozen=True)
class PostureSettings(Settings):
    """The null-space posture task of a redundant arm (more than two joints; unused with two)."""

    posture_stiffness: float = param(25.0, "1/s²", "Redundant arm: stiffness of the posture task in the end "
                                     "effector's null space (it holds the episode's starting posture).", lo=0.0)
    posture_damping: float = param(10.0, "1/s", "Redundant arm: damping of the posture task.", lo=0.0)


def operational_inertia(J: np.ndarray, M: np.ndarray) -> np.ndarray:
    r"""The end effector's operational-space inertia :math:`\Lambda = (J M^{-1} J^\top)^{-1}` (kg)."""
    return np.linalg.inv(J @ np.linalg.solve(M, J.T))


@dataclass(frozen=True)
class Kinematics:
    """End-effector quantities at a state (SI units, world x–y)."""

    p: np.ndarray
    pdot: np.ndarray
    J: np.ndarray
    Jdot_v: np.ndarray
    M: np.ndarray
    h: np.ndarray  # C + G + D v
    q: np.ndarray
    v: np.ndarray

    @property
    def Lambda(self) -> np.ndarray:
        return operational_inertia(self.J, self.M)


def contact_inertia(config: Config) -> np.ndarray:
    r"""The end effector's operational-space inertia :math:`\Lambda = (J M^{-1} J^\top)^{-1}` (kg, 2 × 2) at the
    task's contact pose, at rest: on the nominal wall (``wall.x``) at the target height (``task.target_y``),
    the arm posed by its inverse kinematics with ``init.elbow``.

    Raises
    ------
    ModelError
        The contact point is out of the arm's reach.
    """
    arm = arm_from_config(config)
    q = arm.ik(config.wall.x, config.task.target_y, config.init.elbow)
    return operational_inertia(arm.J(q), arm.M(q))


def design_y_loop(q_weight: float = 1e4, r_weight: float = 1.0, v_weight: float = 0.0) -> tuple[float, float]:
    """LQR gains ``(kp, kd)`` of the double integrator ``ÿ = u`` (per unit mass, 1/s², 1/s): the ``y`` position
    loop once the model's dynamics are cancelled (:func:`control.lqr`)."""
    import control

    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    K, _, _ = control.lqr(A, B, np.diag([q_weight, v_weight]), np.array([[r_weight]]))
    return float(K[0, 0]), float(K[0, 1])


@functools.cache
def _paper_contact_inertia() -> np.ndarray:
    return contact_inertia(Config())


def paper_contact_inertia() -> np.ndarray:
    """:func:`contact_inertia` of the paper's arm on the paper's task (the defaults, on which its settings were
    tuned): the reference of every design (kg, 2 × 2)."""
    return _paper_contact_inertia().copy()


#: The search bounds of the approach profile both task-space controllers share (``fpctl tune``): the reference's
#: speed into the wall (m/s) and its braking (m/s²).
APPROACH_SEARCH: dict[str, tuple[float, float]] = {"v_impact": (0.05, 0.6), "a_brake": (3.0, 15.0)}


def inertia_ratios(config: Config) -> tuple[float, float, dict[str, float]]:
    r""":math:`\Lambda_{xx}` and :math:`\Lambda_{yy}` of this arm at the contact pose over the paper arm's
    (:func:`contact_inertia`, :func:`paper_contact_inertia`), and the four values as a design records them."""
    lam, ref = contact_inertia(config), paper_contact_inertia()
    record = {"Lambda_xx": float(lam[0, 0]), "Lambda_yy": float(lam[1, 1]),
              "paper_Lambda_xx": float(ref[0, 0]), "paper_Lambda_yy": float(ref[1, 1])}
    return float(lam[0, 0] / ref[0, 0]), float(lam[1, 1] / ref[1, 1]), record


class TaskSpaceController(Controller):
    """Base of the impedance and hybrid controllers (their settings derive from :class:`PostureSettings`)."""

    _posture: np.ndarray | None = None  # a redundant arm's posture at the episode's start

    def reset(self) -> None:
        self._posture = None
        super().reset()

    def kinematics(self, s: State) -> Kinematics:
        arm = self.arm
        m, d = arm.model, arm.data
        J = arm.J(s.q)
        pin.forwardKinematics(m, d, s.q, s.v, np.zeros(arm.nq))
        acc = pin.getFrameClassicalAcceleration(m, d, arm.ee_id, pin.LOCAL_WORLD_ALIGNED).linear
        p = np.array(arm.fk(s.q))
        h = np.array(pin.nonLinearEffects(m, d, s.q, s.v)) + arm.damping * s.v
        return Kinematics(p=p, pdot=J @ s.v, J=J, Jdot_v=np.array(acc[list(arm.plane)]), M=arm.M(s.q), h=h,
                          q=s.q, v=s.v)

    def torque(self, k: Kinematics, a: np.ndarray, f: np.ndarray) -> np.ndarray:
        """Joint torque giving EE acceleration ``a`` (m/s²) plus EE force ``f`` (N) (and, on a redundant arm,
        the posture task in the null space)."""
        Lambda = k.Lambda
        tau = k.J.T @ (Lambda @ (a - k.Jdot_v) + f) + k.h
        if k.q.size > 2:  # two joints: no null space (and the projector would add only round-off)
            if self._posture is None:
                self._posture = k.q.copy()
            g = self.settings
            acc = g.posture_stiffness * (self._posture - k.q) - g.posture_damping * k.v
            n_t = np.eye(k.q.size) - k.J.T @ Lambda @ k.J @ np.linalg.inv(k.M)
            tau = tau + n_t @ (k.M @ acc)
        return tau

    @staticmethod
    def approach_speed(d: float, v_max: float, v_impact: float, a_brake: float) -> float:
        """Wanted speed towards the wall at distance ``d`` (m/s)."""
        return min(v_max, math.sqrt(v_impact * v_impact + 2.0 * a_brake * max(d, 0.0)))
