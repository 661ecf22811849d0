r"""Wall contact laws (task §2, paper Eq. 3).

The wall is the plane :math:`x = x_{wall}`; only the end effector touches it.
With penetration :math:`\delta = x_{ee} - x_{wall}` and normal velocity
:math:`v_n = \dot x_{ee}`:

* ``"paper"`` (default), the paper's spring–damper with a one-sided damper and
  a clip at :math:`F_{max}`:

  .. math:: F_x = -\min\left(k_c \delta + d_c \max(v_n, 0),\ F_{max}\right)
            \quad (\delta \ge 0), \qquad F_x = 0 \quad (\delta < 0).

* ``"hunt_crossley"``, the nonlinear Hunt–Crossley law with exponent
  :math:`n`, restitution parameter :math:`\alpha` (s/m), and the same clip; the
  force never pulls (it is floored at zero while the wall springs back):

  .. math:: F_x = -\min\left(\max\left(k \delta^n (1 + \tfrac32 \alpha v_n), 0\right),\ F_{max}\right).

Optional Coulomb friction along the wall, :math:`F_y = -\mu |F_x| \operatorname{sign}(\dot y_{ee})`
(zero at rest: no stiction), for either law.

Forces are what the wall exerts on the end effector, in N, world axes: ``F_x ≤ 0``.

>>> from fpctl.contact import ContactLaw
>>> law = ContactLaw()                    # the paper's law, the task's defaults
>>> law.force(0.72 - 0.01, 0.0, 0.0, 0.0)  # 1 cm short of the wall
(0.0, 0.0)
>>> fx, fy = law.force(0.72 + 0.005, 0.2, 0.0, 0.0)  # 5 mm in, at rest
>>> round(fx, 9), fy                        # -k_c * 0.005
(-10.0, 0.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

from fpctl.config import WallConfig, plant_fields

__all__ = ["WALL_PARAMETERS", "ContactLaw"]

#: The wall's numbers that the compiled physics takes as inputs: its plant fields but the law, ``model``, which
#: is compiled in (:func:`fpctl.config.plant_fields`).
WALL_PARAMETERS = tuple(name for name in plant_fields()["wall"] if name != "model")


class _FloatOps:
    """Scalar operations on Python floats (the simulator's reference path)."""

    @staticmethod
    def where(c: bool, a: float, b: float) -> float:
        return a if c else b

    fmax = staticmethod(max)
    fmin = staticmethod(min)

    @staticmethod
    def pow(a: float, n: float) -> float:
        return a**n

    @staticmethod
    def sign(a: float) -> float:
        return math.copysign(1.0, a) if a != 0.0 else 0.0


class CasadiOps:
    """The same operations on CasADi expressions (compiled simulator, MPC), and those the drives need
    (:func:`fpctl.physics.drive`)."""

    def __init__(self) -> None:
        import casadi as ca

        self.where = ca.if_else
        self.fmax = ca.fmax
        self.fmin = ca.fmin
        self.pow = lambda a, n: a**n
        self.sign = ca.sign
        self.abs = ca.fabs
        self.logical_and = ca.logic_and


@dataclass(frozen=True)
class ContactLaw:
    """A wall contact law, configured by :class:`fpctl.config.WallConfig`.

    Parameters
    ----------
    wall : WallConfig, optional
        The wall's position, law and coefficients. Default: task §2.
    """

    wall: WallConfig = WallConfig()

    def force(self, x: float, y: float, vx: float, vy: float) -> tuple[float, float]:
        """Force of the wall on the end effector (N), world axes.

        Parameters
        ----------
        x, y : float
            End-effector position (m). ``y`` is unused (the wall is infinite in y).
        vx, vy : float
            End-effector velocity (m/s).

        Returns
        -------
        (float, float)
            ``(F_x, F_y)``; ``F_x <= 0``, ``|F_x| <= F_max``.
        """
        if x < self.wall.x:  # the common case in free space, without the general path
            return 0.0, 0.0
        return self._law(x, vx, vy, _FloatOps)

    def symbolic(self, x: Any, vx: Any, vy: Any, parameters: Any = None) -> tuple[Any, Any]:
        """The same law on CasADi expressions: ``(F_x, F_y)`` as ``casadi.SX``/``MX``.

        With ``parameters`` (a CasADi vector in the order of :data:`WALL_PARAMETERS`),
        the wall's numbers are those symbols instead of this law's values: one
        expression serves every wall of the same law (:meth:`parameters` gives the values).
        """
        wall = self.wall
        if parameters is not None:
            # A wall whose numbers are CasADi symbols (the law is fixed).
            wall = SimpleNamespace(model=self.wall.model,
                                   **{name: parameters[i] for i, name in enumerate(WALL_PARAMETERS)})
        return self._law(x, vx, vy, CasadiOps(), wall)

    def parameters(self) -> list[float]:
        """This wall's numbers in the order of :data:`WALL_PARAMETERS`."""
        return [float(getattr(self.wall, name)) for name in WALL_PARAMETERS]

    def _law(self, x: Any, vx: Any, vy: Any, ops: Any, w: Any = None) -> tuple[Any, Any]:
        """The one definition of the law, for floats and for CasADi expressions alike."""
        w = self.wall if w is None else w
        delta = x - w.x
        pen = ops.fmax(delta, 0.0)
        if w.model == "paper":
            mag = w.stiffness * pen + w.damping * ops.fmax(vx, 0.0)
        else:
            mag = ops.fmax(w.hc_stiffness * ops.pow(pen, w.hc_exponent) * (1.0 + 1.5 * w.hc_alpha * vx), 0.0)
        mag = ops.where(delta >= 0.0, ops.fmin(mag, w.f_max), 0.0)
        frictionless = isinstance(w.friction, (int, float)) and w.friction <= 0.0
        fy = 0.0 * mag if frictionless else -w.friction * mag * ops.sign(vy)
        return -mag, fy
