r"""The simulator's inner loop: one control step of sub-stepped physics.

task §3: the action (a joint torque) is held for the control period, split into
``substeps`` semi-implicit Euler steps of ``h = dt / substeps``; in each, the
wall force and the acceleration come from the sub-step's starting state:

.. math::

    F_k &= F_{wall}(p_{ee}(q_k), \dot p_{ee}(q_k, v_k)) \\
    a_k &= M(q_k)^{-1}\left(\tau - D v_k + J(q_k)^\top F_k - C(q_k, v_k) - G(q_k)\right) \\
    v_{k+1} &= v_k + h\,a_k, \qquad q_{k+1} = q_k + h\,v_{k+1}.

With drives (:meth:`PinocchioStepper.set_drives`, the environment's
``actuator.speed_limit``), each sub-step's torque first passes through them:
the torque along a joint's motion is capped, from the effort limit at 90 % of
the joint's speed limit :math:`\bar v_i` down to none at the limit, and beyond
it becomes a brake that reaches the effort limit at 110 %,

.. math::

    \tau_i \leftarrow s_i \min\left(s_i \tau_i,\; c_i(v_i)\right), \qquad
    c_i(v) = \tau_{max,i}\,\mathrm{clip}\!\left(\frac{\bar v_i - |v|}{0.1\,\bar v_i}, -1, 1\right),
    \qquad s_i = \operatorname{sign}(v_i) \ (+1 \text{ at } 0),

which leaves a torque within the effort limits unchanged while
:math:`|v_i| \le 0.9\,\bar v_i`. On the cap's slope (between 90 % and 110 %)
the capped torque is :math:`K_i (s_i \bar v_i - v_i)` with
:math:`K_i = \tau_{max,i} / (0.1\,\bar v_i)`, a stiff damping (for the UR5's
elbow at its first evaluation start :math:`h K_i (M^{-1})_{ii} = 2.15`, and
explicit sub-steps chatter above 2); it is integrated implicitly, at the
sub-step's end speed:
:math:`(M + h\,\mathrm{diag}(K_i [\text{on the slope}]))\,a = \ldots +
K_i (s_i \bar v_i - v_i)`. Which joints are capped is decided at the
sub-step's start.

After the last sub-step the stepper reports the end-effector position and
velocity and the wall force *at the state reached* (what a 100 Hz force sensor
reads, task §3).

Two interchangeable backends compute exactly this:

``"pinocchio"``
    Pinocchio's ABA and frame Jacobian on preallocated arrays, sub-step by
    sub-step. The reference.
``"compiled"``
    The same sub-step loop written once as a CasADi expression from the CasADi
    twin of the model (:class:`fpctl.model.CasadiArm`, generated from the same
    Pinocchio model) and the same contact law (:meth:`ContactLaw.symbolic`),
    compiled to C once and cached on disk, then called through ``ctypes`` with
    no allocation per step. A test holds it to the reference (1e-9).

``"auto"`` (the default) takes ``"compiled"`` when a C compiler is found and
falls back to ``"pinocchio"`` otherwise.
"""

from __future__ import annotations

import ctypes
import warnings
from typing import Any

import numpy as np
import pinocchio as pin

from fpctl._codegen import load_compiled
from fpctl.contact import WALL_PARAMETERS, CasadiOps, ContactLaw
from fpctl.model import ArmModel, CasadiArm, InertialLayout, inertial_parameters

__all__ = ["BACKENDS", "DRIVE_BAND", "CompiledStepper", "PinocchioStepper", "drive", "make_stepper",
           "semi_implicit_euler"]

#: The drives' band around each joint's speed limit, as a fraction of it: the cap falls from the effort limit
#: at ``1 - DRIVE_BAND`` of the limit to none at it, and the brake reaches the effort limit at ``1 + DRIVE_BAND``.
DRIVE_BAND = 0.1


class _ArrayOps:
    """Element-wise operations on NumPy arrays (the reference stepper's drives; the CasADi ones are
    :class:`fpctl.contact.CasadiOps`)."""

    where = staticmethod(np.where)
    abs = staticmethod(np.abs)
    fmax = staticmethod(np.maximum)
    fmin = staticmethod(np.minimum)
    logical_and = staticmethod(np.logical_and)


def semi_implicit_euler(q: Any, v: Any, a: Any, h: float) -> tuple[Any, Any]:
    """One sub-step of task §3's integration: ``v + h a``, then ``q + h v`` with the new ``v`` (arrays or
    CasADi expressions; the reference stepper does the same in place)."""
    v = v + h * a
    return q + h * v, v


def drive(tau: Any, v: Any, limit: Any, tau_max: Any, ops: Any = _ArrayOps, stiffness_scale: Any = 1.0
          ) -> tuple[Any, Any]:
    """The drives at joint speeds ``v`` (module docstring), written once for arrays and CasADi expressions.

    Returns the torque they let through of ``tau``, evaluated at ``v``, and
    ``stiffness_scale`` times ``K_i`` of the joints on the cap's slope (0
    elsewhere), whose part ``-K_i h a_i`` is integrated implicitly. ``ops`` is
    ``_ArrayOps`` (NumPy) or :class:`fpctl.contact.CasadiOps`.

    A joint whose speed limit is 1 rad/s and effort limit 10 N m, pushed with 8 N m
    along its motion: at rest, at 95 % of the limit (on the slope), at 120 % (braking):

    >>> tau, limit, tau_max = np.full(3, 8.0), np.ones(3), np.full(3, 10.0)
    >>> driven, K = drive(tau, np.array([0.0, 0.95, 1.2]), limit, tau_max)
    >>> driven.round(9).tolist(), K.tolist()
    ([8.0, 5.0, -10.0], [0.0, 100.0, 0.0])
    """
    band = DRIVE_BAND * limit
    s = ops.where(v >= 0.0, 1.0, -1.0)
    speed = ops.abs(v)
    cap = tau_max * ops.fmin(ops.fmax((limit - speed) / band, -1.0), 1.0)
    capped = s * tau > cap
    slope = ops.logical_and(capped, speed < (1.0 + DRIVE_BAND) * limit)
    return ops.where(capped, s * cap, tau), ops.where(slope, stiffness_scale * tau_max / band, 0.0)

BACKENDS = ("auto", "compiled", "pinocchio")


class PinocchioStepper:
    """Sub-stepped semi-implicit Euler with Pinocchio's ABA (reference backend).

    Parameters
    ----------
    arm : ArmModel
        The arm; this stepper uses its ``pin.Data`` (give it an arm of its own).
    law : ContactLaw
        The wall.
    dt : float
        Control period (s).
    substeps : int
        Sub-steps per control period.

    Attributes
    ----------
    q, v : numpy.ndarray
        The state (rad, rad/s), updated in place by :meth:`step`.
    p, pdot, force : numpy.ndarray
        End-effector position (m), velocity (m/s) and wall force (N) in the plane,
        at the current state (after :meth:`set_state` or :meth:`step`).
    """

    name = "pinocchio"

    def __init__(self, arm: ArmModel, law: ContactLaw, dt: float, substeps: int) -> None:
        self.arm, self.law = arm, law
        self.h = dt / substeps
        self.substeps = substeps
        n = arm.nq
        self.q, self.v = np.zeros(n), np.zeros(n)
        self.p, self.pdot, self.force = np.zeros(2), np.zeros(2), np.zeros(2)
        self._tau = np.zeros(n)
        self._tt, self._tmp = np.zeros(n), np.zeros(n)
        self._x_view = arm.data.oMf[arm.ee_id].translation  # a view into data, refreshed by FK
        self._r0, self._r1 = arm.plane
        self.drives: tuple[np.ndarray, np.ndarray] | None = None
        self._driven = np.zeros(n)

    def set_drives(self, speed_limit: np.ndarray | None, tau_max: np.ndarray | None = None) -> None:
        """Drives that hold each joint within ``speed_limit`` (rad/s) at every sub-step, with the torques
        ``tau_max`` (N m, the effort limits) at most (module docstring); ``None``: no drives."""
        if speed_limit is None:
            self.drives = None
            return
        limit = np.array(speed_limit, dtype=float)
        tau_max = np.array(self.arm.effort_limit if tau_max is None else tau_max, dtype=float)
        if limit.shape != (self.arm.nq,) or not np.all(limit > 0) or not np.all(np.isfinite(limit)):
            raise ValueError(f"speed_limit must be {self.arm.nq} positive finite numbers, got {speed_limit!r}")
        self.drives = (limit, tau_max)

    def _drive(self, tau: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The drives at joint speeds ``v`` (module docstring): the torque they let through, evaluated at ``v``,
        and ``K_i`` of the joints on the cap's slope (0 elsewhere), whose part ``-K_i h a_i`` is implicit."""
        limit, tau_max = self.drives
        driven, stiffness = drive(tau, v, limit, tau_max)
        np.copyto(self._driven, driven)
        return self._driven, stiffness

    def set_state(self, q: np.ndarray, v: np.ndarray) -> None:
        """Set ``q`` and ``v`` and refresh the end-effector quantities."""
        self.q[:] = q
        self.v[:] = v
        self._measure()

    def set_plant(self, arm: ArmModel, law: ContactLaw) -> None:
        """Simulate another arm of the same kinematics (a payload, other masses or damping) and wall.

        The state is kept; call :meth:`set_state` next.
        """
        self.arm, self.law = arm, law
        self._x_view = arm.data.oMf[arm.ee_id].translation

    def step(self, tau: np.ndarray) -> None:
        """Advance one control period under the joint torque ``tau`` (N m), held constant."""
        m, d, fid = self.arm.model, self.arm.data, self.arm.ee_id
        q, v, tt, tmp, h = self.q, self.v, self._tt, self._tmp, self.h
        damping, x_wall, view, r0, r1 = self.arm.damping, self.law.wall.x, self._x_view, self._r0, self._r1
        lwa = pin.LOCAL_WORLD_ALIGNED
        drives = self.drives is not None
        for _ in range(self.substeps):
            np.multiply(damping, v, out=tmp)
            if drives:
                driven, stiff = self._drive(tau, v)
                np.subtract(driven, tmp, out=tt)
            else:
                np.subtract(tau, tmp, out=tt)
            pin.framesForwardKinematics(m, d, q)
            if view[r0] >= x_wall:  # touching: the force needs the velocity, J^T F the Jacobian
                j = pin.computeFrameJacobian(m, d, q, fid, lwa)
                fx, fy = self.law.force(view[r0], view[r1], float(j[r0] @ v), float(j[r1] @ v))
                tt += j[r0] * fx
                tt += j[r1] * fy
            if drives and stiff.any():  # (M + h diag(K)) a = tt - nle: the capped torques at the end speed
                a = np.linalg.solve(pin.crba(m, d, q) + np.diag(h * stiff), tt - pin.nonLinearEffects(m, d, q, v))
            else:
                a = pin.aba(m, d, q, v, tt)
            a *= h
            v += a
            np.multiply(v, h, out=tmp)
            q += tmp
        self._measure()

    def _measure(self) -> None:
        m, d = self.arm.model, self.arm.data
        j = pin.computeFrameJacobian(m, d, self.q, self.arm.ee_id, pin.LOCAL_WORLD_ALIGNED)
        r0, r1 = self._r0, self._r1
        self.p[0], self.p[1] = self._x_view[r0], self._x_view[r1]
        self.pdot[0], self.pdot[1] = j[r0] @ self.v, j[r1] @ self.v
        self.force[:] = self.law.force(self.p[0], self.p[1], self.pdot[0], self.pdot[1])


#: The compiled steps this process has loaded, by :func:`_step_key`.
_LOADED: dict[bytes, Any] = {}


def _step_key(arm: ArmModel, law: ContactLaw, h: float, substeps: int,
              drives: tuple[np.ndarray, np.ndarray] | None = None) -> bytes:
    """Everything :meth:`CompiledStepper._symbolic_step` builds into its code, as bytes.

    The inertias, damping and wall numbers are inputs of the step, not part of the code: the joint
    placements and axes, the end-effector frame, the plane, the gravity, the contact law's model, the
    sub-step and the sub-step count are, and the drives' limits.
    """
    model = arm.model
    frame = model.frames[arm.ee_id]
    parts = [np.array([model.jointPlacements[i].homogeneous for i in range(1, model.njoints)]),
             np.array(arm._axes, dtype=float), np.array(model.gravity.linear, dtype=float),
             np.array(frame.placement.homogeneous), np.array([frame.parentJoint, *arm.plane, substeps], float),
             np.array([h]), *(drives or ())]
    return law.wall.model.encode() + b"|" + b"".join(np.ascontiguousarray(a, dtype=float).tobytes() for a in parts)


class CompiledStepper(PinocchioStepper):
    """The same control step, compiled to C from the CasADi twin (fast backend).

    Same interface and state as :class:`PinocchioStepper`. The arm's inertial
    parameters and damping and the wall's numbers are inputs of the compiled
    step, so one library serves every plant of the same kinematics and contact
    law (:meth:`set_plant` costs nothing). The library is built on first use and
    cached (:func:`fpctl._codegen.cache_dir`); each contact law has its own.
    """

    name = "compiled"

    def __init__(self, arm: ArmModel, law: ContactLaw, dt: float, substeps: int) -> None:
        super().__init__(arm, law, dt, substeps)
        n = arm.nq
        self._libs: dict[str, Any] = {}
        self._keep: list[Any] = []  # the loaded libraries and their work arrays live as long as self
        # Ping-pong state buffers: inputs from one, outputs into the other, then swap.
        self._bufs = [np.zeros(2 * n), np.zeros(2 * n)]
        self._out = np.zeros(6)  # p (2), pdot (2), force (2) at the end state
        self._tau_in = np.zeros(n)
        self._theta = np.zeros(InertialLayout(n).size)
        self._wall = np.zeros(len(WALL_PARAMETERS))
        self._cur = 0
        self._n = n
        self.set_plant(arm, law)
        self._bind()

    def set_plant(self, arm: ArmModel, law: ContactLaw) -> None:
        super().set_plant(arm, law)
        self._theta[:] = inertial_parameters(arm)
        self._wall[:] = law.parameters()
        self._select()

    def set_drives(self, speed_limit: np.ndarray | None, tau_max: np.ndarray | None = None) -> None:
        super().set_drives(speed_limit, tau_max)
        self._select()

    def _select(self) -> None:
        """Use the compiled step of the current contact law and drives (each built once, on first use)."""
        which = (self.law.wall.model, None if self.drives is None else b"".join(a.tobytes() for a in self.drives))
        if which not in self._libs:
            self._libs[which] = self._load(self.law)
        self._fn, self._calls, self._iw_p, self._w_p = self._libs[which]

    def _load(self, law: ContactLaw) -> tuple[Any, list, Any, Any]:
        """The compiled step of ``law``'s contact model, with its work arrays and argument pointers."""
        key = _step_key(self.arm, law, self.h, self.substeps, self.drives)
        lib = _LOADED.get(key)
        if lib is None:  # building the symbolic step (about 0.4 s) is done once a process per kinematics
            fn = self._symbolic_step(self.arm, law, self.h, self.substeps, self.drives)
            lib = _LOADED[key] = load_compiled(fn, "fpctl_step", lambda path: ctypes.CDLL(str(path)))
        call = lib.fpctl_step
        call.restype = ctypes.c_int
        sz = [ctypes.c_longlong() for _ in range(4)]
        lib.fpctl_step_work(*(ctypes.byref(s) for s in sz))
        iw = np.zeros(max(sz[2].value, 1), dtype=np.int64)
        w = np.zeros(max(sz[3].value, 1))
        dp = ctypes.POINTER(ctypes.c_double)

        def ptr(a: np.ndarray) -> Any:
            return a.ctypes.data_as(dp)

        calls = []
        for i in (0, 1):
            args = (dp * 4)(ptr(self._bufs[i]), ptr(self._tau_in), ptr(self._theta), ptr(self._wall))
            res = (dp * 2)(ptr(self._bufs[1 - i]), ptr(self._out))
            calls.append((args, res))
        self._keep += [lib, iw, w]
        return call, calls, iw.ctypes.data_as(ctypes.POINTER(ctypes.c_longlong)), ptr(w)

    @staticmethod
    def _symbolic_step(arm: ArmModel, law: ContactLaw, h: float, substeps: int,
                       drives: tuple[np.ndarray, np.ndarray] | None = None) -> Any:
        import casadi as ca

        sym = arm.casadi()
        fd = CasadiArm.parametric_fd(arm, implicit=drives is not None)
        n = arm.nq
        s = ca.SX.sym("s", 2 * n)
        tau = ca.SX.sym("tau", n)
        theta = ca.SX.sym("theta", InertialLayout(n).size)
        wall = ca.SX.sym("wall", len(WALL_PARAMETERS))

        def ee(q: Any, v: Any) -> tuple[Any, Any, Any]:
            p = sym.fk(q)
            pdot = sym.J(q) @ v
            fx, fy = law.symbolic(p[0], pdot[0], pdot[1], wall)
            return p, pdot, ca.vertcat(fx, fy)

        def drives_at(v: Any) -> tuple[Any, Any]:  # the same kernel as PinocchioStepper._drive
            limit, tau_max = (ca.DM(a) for a in drives)
            return drive(tau, v, limit, tau_max, CasadiOps(), stiffness_scale=h)

        q, v = s[:n], s[n:]
        for _ in range(substeps):
            _, _, f = ee(q, v)
            if drives is None:
                a = fd(q, v, tau, f, theta)
            else:
                driven, hd = drives_at(v)
                a = fd(q, v, driven, f, theta, hd)
            q, v = semi_implicit_euler(q, v, a, h)
        p, pdot, f = ee(q, v)
        return ca.Function("fpctl_step", [s, tau, theta, wall], [ca.vertcat(q, v), ca.vertcat(p, pdot, f)],
                           ["s", "tau", "theta", "wall"], ["s_next", "ee"])

    def _bind(self) -> None:
        """Point q, v, p, pdot, force at the current buffers (views, no copies)."""
        n, buf = self._n, self._bufs[self._cur]
        self.q, self.v = buf[:n], buf[n:]
        self.p, self.pdot, self.force = self._out[0:2], self._out[2:4], self._out[4:6]

    def set_state(self, q: np.ndarray, v: np.ndarray) -> None:
        self._bufs[self._cur][: self._n] = q
        self._bufs[self._cur][self._n :] = v
        self._bind()
        PinocchioStepper._measure(self)

    def step(self, tau: np.ndarray) -> None:
        self._tau_in[:] = tau
        args, res = self._calls[self._cur]
        self._fn(args, res, self._iw_p, self._w_p, 0)
        self._cur = 1 - self._cur
        n, buf = self._n, self._bufs[self._cur]
        self.q, self.v = buf[:n], buf[n:]

    def __getstate__(self) -> dict[str, Any]:  # pragma: no cover - the env pickles its config, not this
        raise TypeError("CompiledStepper holds a loaded library; pickle the environment instead")


def make_stepper(backend: str, arm: ArmModel, law: ContactLaw, dt: float, substeps: int) -> PinocchioStepper:
    """Build the stepper for ``backend`` (one of :data:`BACKENDS`).

    ``"auto"`` compiles when it can and otherwise warns once and uses Pinocchio.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if backend == "pinocchio":
        return PinocchioStepper(arm, law, dt, substeps)
    try:
        return CompiledStepper(arm, law, dt, substeps)
    except (RuntimeError, OSError) as exc:
        if backend == "compiled":
            raise
        warnings.warn(f"fpctl: compiled physics unavailable ({exc}); using the Pinocchio backend", stacklevel=2)
        return PinocchioStepper(arm, law, dt, substeps)

