"""The CasADi twin of an arm: its dynamics as symbolic functions, generated from the Pinocchio model.

The PyPI ``pin`` wheel ships no ``pinocchio.casadi``, so :class:`CasadiArm` builds
them from the model's own joint placements, inertias, damping and gravity;
:class:`InertialLayout` names the inertial parameters the compiled physics takes
as inputs. The functions take an :class:`~fpctl.model.ArmModel` (``arm``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    import casadi

__all__ = ["CasadiArm", "InertialLayout", "inertial_parameters"]



@dataclass(frozen=True)
class CasadiArm:
    """Symbolic twin of an :class:`ArmModel` as named ``casadi.Function`` objects.

    All functions take and return column vectors/matrices in SI units, with the
    same meaning as the :class:`ArmModel` methods of the same name.

    Attributes
    ----------
    M : casadi.Function
        ``M(q) -> (nq, nq)``.
    C : casadi.Function
        ``C(q, v) -> (nq,)``, the Coriolis/centrifugal vector.
    G : casadi.Function
        ``G(q) -> (nq,)``.
    J : casadi.Function
        ``J(q) -> (2, nq)``, in-plane world-aligned translational Jacobian.
    fk : casadi.Function
        ``fk(q) -> (2,)``, end-effector position in the plane.
    fd : casadi.Function
        ``fd(q, v, tau, f) -> (nq,)``, forward dynamics with damping and EE force ``f``.
    rnea : casadi.Function
        ``rnea(q, v, a) -> (nq,)``, inverse dynamics (no damping, no external force).
    """

    M: casadi.Function
    C: casadi.Function
    G: casadi.Function
    J: casadi.Function
    fk: casadi.Function
    fd: casadi.Function
    rnea: casadi.Function
    nq: int

    @classmethod
    def from_model(cls, arm: Any) -> CasadiArm:
        """Generate the twin from the Pinocchio model's own parameters.

        Implements the recursive Newton–Euler algorithm on spatial vectors with the
        joint placements (``model.jointPlacements``), the spatial inertias
        (``model.inertias``), the joint axes and ``model.gravity``; ``M`` is the
        Jacobian of RNEA in the acceleration (exact, RNEA is linear in it).
        """
        import casadi as ca

        inertias = [(float(i.mass), ca.DM(np.array(i.lever)), ca.DM(np.array(i.inertia)))
                    for i in (arm.model.inertias[j] for j in range(1, arm.model.njoints))]
        return cls._build(arm, inertias, ca.DM(arm.damping))

    @classmethod
    def parametric_fd(cls, arm: Any, implicit: bool = False) -> Any:
        """Forward dynamics with the inertial parameters and the damping as inputs.

        Returns ``fd(q, v, tau, f, theta) -> a`` (a ``casadi.Function``): the
        kinematics are ``arm``'s, the dynamics those of any arm with the same joint
        placements whose :func:`inertial_parameters` are ``theta``. The physics
        compiles this once and runs any payload or mass and damping scale.
        With ``implicit``, ``fd(q, v, tau, f, theta, hd)`` solves
        ``(M + diag(hd)) a = ...`` instead: a damping ``hd / h`` integrated
        implicitly over a step ``h`` (the drives' speed limit, in the physics).
        """
        import casadi as ca

        n = arm.nq
        layout = InertialLayout(n)
        theta = ca.SX.sym("theta", layout.size)
        inertias = []
        for i in range(n):
            m, c, six = layout.link(theta, i)
            xx, xy, yy, xz, yz, zz = ca.vertsplit(six)
            inertias.append((m, c, ca.blockcat([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])))
        return cls._build(arm, inertias, layout.damping(theta), extra_inputs=theta, implicit=implicit)

    @classmethod
    def _build(cls, arm: Any, inertias: list, damping: Any, extra_inputs: Any = None,
               implicit: bool = False) -> Any:
        """The twin for ``inertias`` (``(m, c, I_c)`` per link, numbers or symbols) and ``damping``.

        With ``extra_inputs`` (the symbols the inertias and damping are made of), only
        the forward dynamics, as a function of them too.
        """
        import casadi as ca

        model, n = arm.model, arm.nq
        q, v, a = ca.SX.sym("q", n), ca.SX.sym("v", n), ca.SX.sym("a", n)
        tau, f = ca.SX.sym("tau", n), ca.SX.sym("f", 2)
        chain = _Chain.of(arm)
        frame = model.frames[arm.ee_id]
        rows = list(arm.plane)
        tau_rnea, world = _rnea(chain, inertias, q, v, a)
        Rw, pw = world[int(frame.parentJoint) - 1]
        p_ee = pw + Rw @ ca.DM(np.array(frame.placement.translation))
        p_plane = ca.vertcat(p_ee[rows[0]], p_ee[rows[1]])
        zero = ca.DM.zeros(n)
        G_expr, _ = _rnea(chain, inertias, q, zero, zero)
        nle_expr, _ = _rnea(chain, inertias, q, v, zero)
        M_expr = ca.jacobian(tau_rnea, a)
        J_expr = ca.jacobian(p_plane, q)
        hd = ca.SX.sym("hd", n)
        fd_expr = ca.solve(M_expr + ca.diag(hd) if implicit else M_expr, tau - damping * v + J_expr.T @ f - nle_expr)
        # M was taken with v and gravity present; it does not depend on them, but
        # substitute zeros so the function's inputs are q only.
        M_q = ca.substitute(M_expr, ca.vertcat(v, a), ca.DM.zeros(2 * n))
        fd_expr = ca.substitute(fd_expr, a, ca.DM.zeros(n))
        if extra_inputs is not None:  # parametric: only fd, with the parameters as a further input
            if implicit:
                return ca.Function("fd_p", [q, v, tau, f, extra_inputs, hd], [fd_expr],
                                   ["q", "v", "tau", "f", "theta", "hd"], ["a"])
            return ca.Function("fd_p", [q, v, tau, f, extra_inputs], [fd_expr], ["q", "v", "tau", "f", "theta"],
                               ["a"])
        return cls(
            M=ca.Function("M", [q], [M_q], ["q"], ["M"]),
            C=ca.Function("C", [q, v], [nle_expr - G_expr], ["q", "v"], ["C"]),
            G=ca.Function("G", [q], [G_expr], ["q"], ["G"]),
            J=ca.Function("J", [q], [J_expr], ["q"], ["J"]),
            fk=ca.Function("fk", [q], [p_plane], ["q"], ["p"]),
            fd=ca.Function("fd", [q, v, tau, f], [fd_expr], ["q", "v", "tau", "f"], ["a"]),
            rnea=ca.Function("rnea", [q, v, a], [tau_rnea], ["q", "v", "a"], ["tau"]),
            nq=n,
        )


@dataclass(frozen=True)
class _Chain:
    """What the recursive Newton–Euler passes read of an arm: each joint's placement in its parent
    (rotation, translation), its axis, and gravity."""

    rotations: list[np.ndarray]
    translations: list[np.ndarray]
    axes: list[np.ndarray]
    gravity: np.ndarray

    @classmethod
    def of(cls, arm: Any) -> _Chain:
        placements = [arm.model.jointPlacements[i] for i in range(1, arm.model.njoints)]
        return cls([np.array(p.rotation) for p in placements], [np.array(p.translation) for p in placements],
                   list(arm._axes), np.array(arm.model.gravity.linear))


def _rotation(axis: np.ndarray, angle: Any) -> Any:
    """Rodrigues' formula, symbolic in the angle."""
    import casadi as ca

    k = ca.DM(axis)
    kx = ca.skew(k)
    return ca.DM.eye(3) + ca.sin(angle) * kx + (1 - ca.cos(angle)) * (kx @ kx)


def _forward_pass(chain: _Chain, qs: Any, vs: Any, as_: Any, with_gravity: bool) -> tuple[list, list]:
    """Each link's placement in its parent ``(R, p)`` and its body-frame velocity and acceleration
    ``(v_lin, v_ang, a_lin, a_ang)``; gravity enters as the base's acceleration."""
    import casadi as ca

    v_lin, v_ang = ca.DM.zeros(3), ca.DM.zeros(3)
    a_lin = ca.DM(-chain.gravity) if with_gravity else ca.DM.zeros(3)
    a_ang = ca.DM.zeros(3)
    local, kin = [], []
    for i, axis in enumerate(chain.axes):
        pp = ca.DM(chain.translations[i])
        R = ca.DM(chain.rotations[i]) @ _rotation(axis, qs[i])  # parent -> child rotation
        Rt = R.T
        # Transform the parent's motion into the child frame.
        cv_ang = Rt @ v_ang
        cv_lin = Rt @ (v_lin + ca.cross(v_ang, pp))
        ca_ang = Rt @ a_ang
        ca_lin = Rt @ (a_lin + ca.cross(a_ang, pp))
        s = ca.DM(axis)
        w = cv_ang + s * vs[i]
        vl = cv_lin
        # a = X a_parent + S qdd + v x (S qd)
        acc_ang = ca_ang + s * as_[i] + ca.cross(w, s * vs[i])
        acc_lin = ca_lin + ca.cross(vl, s * vs[i])
        v_lin, v_ang, a_lin, a_ang = vl, w, acc_lin, acc_ang
        local.append((R, pp))
        kin.append((vl, w, acc_lin, acc_ang))
    return local, kin


def _backward_pass(chain: _Chain, inertias: list, local: list, kin: list) -> list:
    """Each joint's torque: the spatial forces summed from the last link back to the first."""
    import casadi as ca

    taus: list[Any] = [None] * len(kin)
    f_lin_next, f_ang_next = None, None
    for i in reversed(range(len(kin))):
        vl, w, al, aw = kin[i]
        m, c, Ic = inertias[i]
        # h = I v : linear m (v - c x w), angular Ic w + c x lin
        h_lin = m * (vl - ca.cross(c, w))
        h_ang = Ic @ w + ca.cross(c, h_lin)
        fa_lin = m * (al - ca.cross(c, aw))
        fa_ang = Ic @ aw + ca.cross(c, fa_lin)
        # f = I a + v x* (I v)
        fl = fa_lin + ca.cross(w, h_lin)
        fw = fa_ang + ca.cross(w, h_ang) + ca.cross(vl, h_lin)
        if f_lin_next is not None:
            fl = fl + f_lin_next
            fw = fw + f_ang_next
        taus[i] = ca.dot(ca.DM(chain.axes[i]), fw)
        R, pp = local[i]
        f_lin_next = R @ fl
        f_ang_next = R @ fw + ca.cross(pp, R @ fl)
    return taus


def _rnea(chain: _Chain, inertias: list, qs: Any, vs: Any, as_: Any, with_gravity: bool = True) -> tuple[Any, list]:
    """Inverse dynamics by the recursive Newton–Euler algorithm, symbolic: the joint torques, and each
    link's world placement ``(R, p)`` (for the kinematics)."""
    import casadi as ca

    local, kin = _forward_pass(chain, qs, vs, as_, with_gravity)
    world, Rw, pw = [], ca.DM.eye(3), ca.DM.zeros(3)
    for R, pp in local:
        pw = pw + Rw @ pp
        Rw = Rw @ R
        world.append((Rw, pw))
    return ca.vertcat(*_backward_pass(chain, inertias, local, kin)), world


@dataclass(frozen=True)
class InertialLayout:
    """The inertial parameters ``theta`` of an ``n``-joint arm, by name (:func:`inertial_parameters`).

    Per link :data:`PER_LINK` numbers, ``m, c_x, c_y, c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz`` (kg, m,
    kg m²; ``I`` about the centre of mass, in the link frame), then one damping per joint (N m s/rad).

    >>> InertialLayout(2).size
    22
    """

    n: int
    #: Numbers of one link: its mass, centre of mass and inertia.
    PER_LINK: ClassVar[int] = 10

    @property
    def size(self) -> int:
        return (self.PER_LINK + 1) * self.n

    def link(self, theta: Any, i: int) -> tuple[Any, Any, Any]:
        """Link ``i``'s mass, centre of mass (3) and inertia (6, in the order above) in ``theta``."""
        at = self.PER_LINK * i
        return theta[at], theta[at + 1:at + 4], theta[at + 4:at + self.PER_LINK]

    def damping(self, theta: Any) -> Any:
        """The joints' damping in ``theta``."""
        return theta[self.PER_LINK * self.n:]


def inertial_parameters(arm: Any) -> np.ndarray:
    """``theta`` of :meth:`CasadiArm.parametric_fd`, laid out by :class:`InertialLayout`: per link
    ``m, c, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz`` (kg, m, kg m²; ``I`` about the centre of mass, in the link
    frame), then the joints' damping."""
    rows = []
    for j in range(1, arm.model.njoints):
        inertia = arm.model.inertias[j]
        I = np.array(inertia.inertia)
        rows.append([inertia.mass, *np.array(inertia.lever), I[0, 0], I[0, 1], I[1, 1], I[0, 2], I[1, 2], I[2, 2]])
    return np.concatenate([np.ravel(rows), arm.damping])
