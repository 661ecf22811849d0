r"""Hybrid force/position control (Raibert & Craig) in operational space.

A selection matrix splits the task space: force along the wall normal ``x``,
position along the wall ``y``. With the model's :math:`\Lambda(q)` (Khatib's
operational-space formulation),

.. math::

    f = \Lambda\,(\Omega\, a^*_p - \dot J \dot q) + \bar\Omega\, f^*_F, \qquad
    \Omega = \mathrm{diag}(0, 1),\ \bar\Omega = I - \Omega,

    a^*_{p,y} = k_p (y^* - y) - k_d \dot y, \qquad
    f^*_{F} = -F_x^* + k_{fp} e_F + k_{fi} \int e_F\,dt - k_{fd} \dot x,
    \qquad e_F = F_x - F_x^*,

and :math:`\tau = J^\top f + C + G + D\dot q`. Before the first contact the
``x`` axis is position-controlled too, along a braking profile that meets the
wall at ``v_impact``; the switch to force control happens on contact (the
observation's contact flag) and is kept for the rest of the episode unless the
end effector leaves the wall by more than ``release_distance``. The wall's
position is the observed one (:class:`~fpctl.controllers.WallEstimate`),
not the nominal task's.

The force loop along the wall normal is the end effector's operational-space
mass :math:`m = \Lambda_{xx}` on the wall's spring–damper :math:`(k_c, d_c)`, with
the force integral as a third state; its closed-loop poles are the roots of

.. math:: m s^3 + \left((1 + k_{fp}) d_c + k_{fd}\right) s^2 + \left((1 + k_{fp}) k_c + k_{fi} d_c\right) s
          + k_{fi} k_c

(:func:`force_loop_poles`), and three poles give the three gains one to one
(:func:`force_loop_gains`). On an arm without tuned settings,
:meth:`HybridSettings.design` places the poles the paper's arm's gains have.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from fpctl.config import Config, param
from fpctl.controllers._taskspace import (
    APPROACH_SEARCH,
    PostureSettings,
    TaskSpaceController,
    contact_inertia,
    design_y_loop,
    paper_contact_inertia,
)
from fpctl.controllers.base import WallEstimate


@dataclass(frozen=True)
class HybridSettings(PostureSettings):
    """Gains of the hybrid controller (see ``baselines/hybrid.toml`` for how they were obtained)."""

    _name = "hybrid"
    v_max: float = param(2.0, "m/s", "Approach: top speed towards the wall.", lo=0.0, lo_open=True, hi=10.0)
    v_impact: float = param(0.3, "m/s", "Approach: speed at which the wall is met.", lo=0.0, hi=1.1)
    a_brake: float = param(8.0, "m/s²", "Approach: braking deceleration of the profile.", lo=0.0, lo_open=True)
    k_v: float = param(40.0, "1/s", "Approach: gain of the speed loop along x.", lo=0.0)
    kp_y: float = param(100.0, "1/s²", "Position loop along y: stiffness per unit mass.", lo=0.0)
    kd_y: float = param(20.0, "1/s", "Position loop along y: damping per unit mass.", lo=0.0)
    v_y_max: float = param(1.5, "m/s", "Speed limit of the y motion.", lo=0.0, lo_open=True)
    k_fp: float = param(0.5, "", "Force loop: proportional gain on the force error.", lo=0.0)
    k_fi: float = param(20.0, "1/s", "Force loop: integral gain on the force error.", lo=0.0)
    k_fd: float = param(60.0, "N s/m", "Force loop: active damping along x.", lo=0.0)
    release_distance: float = param(0.01, "m", "Back to approach if the EE is this far from the wall.", lo=0.0)

    @classmethod
    def design(cls, config: Config, paper: HybridSettings) -> tuple[HybridSettings, dict[str, Any]]:
        r"""The paper's arm's settings with the force loop's poles kept on this arm's :math:`\Lambda_{xx}`.

        The approach, the ``y`` loop and the posture task are accelerations, which
        the law multiplies by :math:`\Lambda`: they are the same closed loop on
        any arm and are kept. The force loop's gains are forces: they are placed
        (:func:`force_loop_gains`) at the closed-loop poles that the paper's gains
        have on the paper's arm and wall (:func:`force_loop_poles`) at the contact
        pose (:func:`~fpctl.controllers._taskspace.contact_inertia`), here on this
        arm's :math:`\Lambda_{xx}` and the task's nominal wall. On the paper's arm
        and task this gives the paper's gains.

        A light end effector on a stiff wall would need ``k_fp < 0`` (less than
        the wall's own feedback) to keep all three poles; ``k_fp`` is then 0 and
        :func:`force_loop_gains_without_k_fp` keeps the slowest pole, the force
        integral's, and the damping ratio of the other two: the force settles
        as on the paper's arm, the pair is faster.
        """
        m, m_paper = float(contact_inertia(config)[0, 0]), float(paper_contact_inertia()[0, 0])
        wall, wall_paper = config.wall, Config().wall
        poles = force_loop_poles(m_paper, wall_paper.stiffness, wall_paper.damping, paper.k_fp, paper.k_fi,
                                 paper.k_fd)
        gains = force_loop_gains(m, wall.stiffness, wall.damping, poles)
        placed = "all three poles"
        if gains["k_fp"] < 0.0:
            gains = force_loop_gains_without_k_fp(m, wall.stiffness, wall.damping, poles)
            placed = "k_fp = 0; the slowest pole and the others' damping ratio"
        if gains["k_fd"] < 0.0:
            gains["k_fd"], placed = 0.0, placed + "; k_fd < 0 clipped at 0"
        designed = {"rule": "force-loop gains placed at the closed-loop poles of the paper's arm's gains "
                            f"({placed}); the accelerations' gains, the approach and the posture task the paper "
                            "arm's", "Lambda_xx": m, "paper_Lambda_xx": m_paper, "wall_stiffness": wall.stiffness,
                    "wall_damping": wall.damping, "paper_wall_stiffness": wall_paper.stiffness,
                    "paper_wall_damping": wall_paper.damping,
                    "poles": [_pole_text(p) for p in poles],
                    "placed_poles": [_pole_text(p) for p in force_loop_poles(m, wall.stiffness, wall.damping,
                                                                             **gains)]}
        return replace(paper, **gains), designed


def force_loop_poles(m: float, k_c: float, d_c: float, k_fp: float, k_fi: float, k_fd: float) -> np.ndarray:
    """The closed-loop poles (rad/s) of the force loop with gains ``k_fp``, ``k_fi`` (1/s), ``k_fd`` (N s/m) on a
    mass ``m`` (kg) against a wall of stiffness ``k_c`` (N/m) and damping ``d_c`` (N s/m), slowest first.

    >>> np.abs(force_loop_poles(1.0, 100.0, 0.0, 0.0, 0.0, 20.0)).round(3).tolist()  # s (s + 10)^2
    [0.0, 10.0, 10.0]
    """
    poles = np.roots([m, (1.0 + k_fp) * d_c + k_fd, (1.0 + k_fp) * k_c + k_fi * d_c, k_fi * k_c])
    return poles[np.argsort(np.abs(poles), kind="stable")]


def force_loop_gains(m: float, k_c: float, d_c: float, poles: Any) -> dict[str, float]:
    """The gains ``k_fp``, ``k_fi``, ``k_fd`` that place the force loop's poles at ``poles`` (three, rad/s,
    closed under conjugation), on a mass ``m`` against the wall ``(k_c, d_c)``; ``k_fp`` may come out negative.

    The inverse of :func:`force_loop_poles`, matching the characteristic polynomial's coefficients.
    """
    a2, a1, a0 = np.real(np.poly(poles))[1:]
    k_fi = a0 * m / k_c
    k_fp = (a1 * m - k_fi * d_c) / k_c - 1.0
    k_fd = a2 * m - (1.0 + k_fp) * d_c
    return {"k_fp": float(k_fp), "k_fi": float(k_fi), "k_fd": float(k_fd)}


def force_loop_gains_without_k_fp(m: float, k_c: float, d_c: float, poles: Any) -> dict[str, float]:
    r"""With ``k_fp = 0``: ``k_fi`` and ``k_fd`` that keep the slowest real pole :math:`-p` of ``poles`` and the
    damping ratio :math:`\zeta` of the other two, on a mass ``m`` against the wall ``(k_c, d_c)``.

    The loop's polynomial is then :math:`m (s + p)(s^2 + 2\zeta\omega s + \omega^2)` with :math:`\omega` the
    positive root of :math:`m (1 - p d_c / k_c)\,\omega^2 + 2 m \zeta p\,\omega - k_c`. Where it has none (a
    wall whose damping is large against its stiffness) the pole placement's ``k_fi`` and ``k_fd`` are kept,
    ``k_fp`` cut to 0.
    """
    poles = np.asarray(poles, dtype=complex)
    real = poles[np.abs(poles.imag) <= 1e-9 * np.abs(poles)]
    i = int(np.argmin(np.abs(real.real)))
    p = -float(real[i].real)
    rest = np.delete(poles, int(np.flatnonzero(poles == real[i])[0]))
    omega0 = math.sqrt(abs(float(np.real(rest[0] * rest[1]))))
    zeta = -float(np.real(rest[0] + rest[1])) / (2.0 * omega0)
    a, b = m * (1.0 - p * d_c / k_c), 2.0 * m * zeta * p
    disc = b * b + 4.0 * a * k_c
    roots = [] if disc < 0.0 else [(-b + s * math.sqrt(disc)) / (2.0 * a) for s in (1.0, -1.0)] if a else [k_c / b]
    omega = min((w for w in roots if w > 0.0), default=None)
    if omega is None:
        return force_loop_gains(m, k_c, d_c, poles) | {"k_fp": 0.0}
    return {"k_fp": 0.0, "k_fi": m * p * omega * omega / k_c, "k_fd": m * (2.0 * zeta * omega + p) - d_c}


def design_force_loop(config: Config, omega: float = 30.0) -> dict[str, float]:
    r"""Pole placement of the hybrid controller's force loop.

    Along the wall normal, with penetration :math:`\delta` and :math:`z = \int e_F`,
    :math:`\Lambda_{xx}\ddot\delta = (1 + k_{fp}) e_F + k_{fi} z - k_{fd}\dot\delta`
    with :math:`e_F = 15 - k_c\delta - d_c\dot\delta` (deviations), a 3-state loop whose
    state feedback :math:`K` maps one to one onto :math:`(k_{fp}, k_{fd}, k_{fi})`
    (:func:`force_loop_gains`). The poles are a third-order Butterworth pattern of
    radius ``omega`` (rad/s), :math:`\Lambda_{xx}` the end effector's inertia at the
    nominal contact pose (:func:`~fpctl.controllers._taskspace.contact_inertia`).
    """
    m = float(contact_inertia(config)[0, 0])
    poles = omega * np.array([-1.0, np.exp(1j * 2 * np.pi / 3), np.exp(-1j * 2 * np.pi / 3)])
    gains = force_loop_gains(m, config.wall.stiffness, config.wall.damping, poles)  # the state feedback's, 1:1
    return {"k_fp": gains["k_fp"], "k_fd": gains["k_fd"], "k_fi": gains["k_fi"], "Lambda_xx": m, "omega": omega}


def _pole_text(p: complex) -> str:
    """A pole as the provenance records it (``-8.796`` or ``-24.98+13.81j``, rad/s)."""
    return f"{p.real:.4g}" if abs(p.imag) < 1e-9 * max(abs(p), 1.0) else f"{p.real:.4g}{p.imag:+.4g}j"


class Hybrid(TaskSpaceController):
    """Raibert–Craig hybrid force/position controller with a free-space approach phase."""

    name = "hybrid"
    Settings = HybridSettings
    tares_force = True

    @classmethod
    def search_space(cls) -> dict[str, tuple[float, float]]:
        """The approach profile: top and impact speeds, braking, the speed loop's gain."""
        return APPROACH_SEARCH | {"k_v": (10.0, 80.0), "v_max": (1.0, 3.0)}

    @classmethod
    def designed(cls, config: Config) -> tuple[dict[str, float], str]:
        """The ``y`` loop by LQR (:func:`~fpctl.controllers._taskspace.design_y_loop`), the force loop by pole
        placement (:func:`design_force_loop`)."""
        kp, kd = design_y_loop()
        f = design_force_loop(config)
        # A light end effector (small Lambda_xx) needs less force feedthrough than the 1 the law has built in:
        # the placement then asks for k_fp < 0, which the setting does not allow; it is clipped at 0.
        designed = {"kp_y": kp, "kd_y": kd, "k_fp": max(f["k_fp"], 0.0), "k_fi": f["k_fi"], "k_fd": f["k_fd"]}
        clipped = f" (k_fp {f['k_fp']:.4g} clipped at 0)" if f["k_fp"] < 0.0 else ""
        return designed, ("LQR on y (Q = diag(1e4, 0), R = 1); force loop pole placement, Butterworth radius "
                          f"{f['omega']} rad/s at Lambda_xx = {f['Lambda_xx']:.4f} kg{clipped}")

    def _reset(self) -> None:
        self._in_contact = False
        self._integral = 0.0
        self._wall = WallEstimate(self.config.wall.x)

    def _act(self, obs: np.ndarray) -> np.ndarray:
        g, cfg = self.settings, self.config
        s = self.state(obs)
        k = self.kinematics(s)
        y_star = k.p[1] + s.y_err
        d = self._wall.update(k.p[0], s.d_wall) - k.p[0]  # the observed distance, negative when pressing in
        if s.contact:
            self._in_contact = True
        elif d > g.release_distance:
            self._in_contact = False
        # Position along y, speed-limited.
        vy_des = float(np.clip(g.kp_y / max(g.kd_y, 1e-9) * (y_star - k.p[1]), -g.v_y_max, g.v_y_max))
        a_y = g.kd_y * (vy_des - k.pdot[1])
        if not self._in_contact:
            v_des = self.approach_speed(d, g.v_max, g.v_impact, g.a_brake)
            a = np.array([g.k_v * (v_des - k.pdot[0]), a_y])
            return self.torque(k, a, np.zeros(2))
        e = s.F_x - cfg.task.target_force
        self._integral += e * cfg.task.dt
        f_x = -cfg.task.target_force + g.k_fp * e + g.k_fi * self._integral - g.k_fd * k.pdot[0]
        # Omega a*: acceleration only along y; the force along x. Lambda (a - Jdot v) keeps x decoupled.
        return self.torque(k, np.array([0.0, a_y]), np.array([f_x, 0.0]))
