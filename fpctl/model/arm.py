"""The arm's rigid-body model: :class:`ArmModel`, one Pinocchio model and its own data (see :mod:`fpctl.model`)."""

from __future__ import annotations

import functools
import os
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from fpctl.model.ik import inverse_kinematics, reference_posture
from fpctl.model.twin import CasadiArm
from fpctl.model.urdf import ModelError, _load_example_robot, _parse_urdf, _reduced, default_urdf

__all__ = ["ArmModel"]

_AXES = "xyz"


def _revolute_axis(joint: Any) -> np.ndarray:
    """Unit rotation axis of a revolute joint, in the joint frame, or raise ModelError."""
    short = joint.shortname()
    if short in ("JointModelRX", "JointModelRY", "JointModelRZ"):
        axis = np.zeros(3)
        axis[_AXES.index(short[-1].lower())] = 1.0
        return axis
    if short == "JointModelRevoluteUnaligned":
        axis = np.asarray(joint.extract().axis, dtype=float)
        return axis / np.linalg.norm(axis)
    raise ModelError(f"joint type {short} is not supported: fpctl handles serial chains of revolute joints")


def _position_limits(model: Any) -> tuple[np.ndarray, np.ndarray]:
    """The model's position limits (rad) as :attr:`ArmModel.position_limits` has them: ``±inf`` where none."""
    lower = np.array(model.lowerPositionLimit, dtype=float)
    upper = np.array(model.upperPositionLimit, dtype=float)
    big = np.finfo(float).max
    none = (lower == upper) | ~np.isfinite(lower) | ~np.isfinite(upper)
    lower[none | (lower <= -big)] = -np.inf
    upper[none | (upper >= big)] = np.inf
    return lower, upper


class ArmModel:
    """A serial revolute arm loaded from URDF into Pinocchio, with its own ``pin.Data``.

    Parameters
    ----------
    urdf : str or pathlib.Path, optional
        Path of a URDF file. Default: the shipped paper arm (:func:`default_urdf`).
    robot : str, optional
        Instead of ``urdf``, the name of an ``example-robot-data`` robot (for example
        ``"double_pendulum"``), loaded through ``example-robot-data-loaders``.
    gravity : array_like of 3 floats, optional
        Gravity in world axes (m/s²). Default ``(0, -9.81, 0)`` for a URDF, as the
        paper's arm moves in a vertical x–y plane; Pinocchio's ``(0, 0, -9.81)``
        for an ``example-robot-data`` robot.
    ee_frame : str, optional
        Name of the end-effector frame. Default ``"ee"`` for a URDF, the last frame
        of the model for an ``example-robot-data`` robot.

    Attributes
    ----------
    model : pinocchio.Model
        The model; read it, do not change it.
    data : pinocchio.Data
        This instance's workspace. Every user of the model (the simulator, each
        controller) builds its own :class:`ArmModel` and so its own data.
    nq : int
        Number of joints.
    plane : tuple of int
        Indices of the two world axes spanning the plane of motion (``(0, 1)`` for
        x–y). :meth:`fk` and :meth:`J` report these two coordinates.
    effort_limit : numpy.ndarray
        Effort limits from the URDF (N m).
    velocity_limit : numpy.ndarray
        Velocity limits from the URDF (rad/s); :meth:`speed_limits` checks them.
    position_limits : tuple of numpy.ndarray
        The joints' position limits ``(lower, upper)`` (rad), ``-inf`` and ``inf`` where a joint has none.
    damping : numpy.ndarray
        Viscous joint damping from the URDF (N m s/rad); ``tau_d = -damping * v``.

    Raises
    ------
    ModelError
        If the file is missing or unreadable (the parser's reason in the message), a
        joint is not revolute, the axes are not parallel or not along a world axis,
        or the end-effector frame does not exist.
    """

    def __init__(
        self,
        urdf: str | os.PathLike[str] | None = None,
        *,
        robot: str | None = None,
        gravity: Any = None,
        ee_frame: str | None = None,
        joints: Any = None,
        posture: Any = None,
    ) -> None:
        if urdf is not None and robot is not None:
            raise ModelError("give either urdf= or robot=, not both")
        self._args = {"urdf": None if urdf is None else str(urdf), "robot": robot,
                      "joints": None if not joints else list(joints), "posture": dict(posture or {})}
        if robot is not None:
            self.source = f"example-robot-data:{robot}"
            model = _load_example_robot(robot)
            default_gravity = np.array(model.gravity.linear)
            default_frame = model.frames[len(model.frames) - 1].name
            if joints:
                self.full_model = model
                model, self.held = _reduced(model, list(joints), dict(posture or {}))
                self.source += f" ({', '.join(joints)} moving)"
        else:
            path = Path(urdf) if urdf is not None else default_urdf()
            if not path.is_file():
                raise ModelError(f"URDF file not found: {path}")
            model = _parse_urdf(path)
            self.source = str(path.resolve())
            default_gravity = np.array([0.0, -9.81, 0.0])
            default_frame = "ee"
        g = np.asarray(default_gravity if gravity is None else gravity, dtype=float)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise ModelError(f"gravity must be 3 finite numbers (m/s^2), got {gravity!r}")
        model.gravity.linear = g
        self.model = model
        self.data = model.createData()
        self.nq = model.nq
        if model.nq != model.nv or model.nq < 1:
            raise ModelError(f"expected nq == nv >= 1 (revolute joints only), got nq={model.nq}, nv={model.nv}")
        self._axes = [_revolute_axis(model.joints[i]) for i in range(1, model.njoints)]
        for i in range(2, model.njoints):
            if model.parents[i] != i - 1:
                raise ModelError("fpctl handles serial chains only (each joint's parent is the previous joint)")
        self.plane = self._plane_axes(g)
        name = ee_frame if ee_frame is not None else default_frame
        if not model.existFrame(name):
            raise ModelError(f"frame {name!r} not found; frames are {[f.name for f in model.frames]}")
        self.ee_frame = name
        self.ee_id = model.getFrameId(name)
        self.effort_limit = np.array(model.effortLimit, dtype=float)
        self.velocity_limit = np.array(model.velocityLimit, dtype=float)
        self._limits = _position_limits(model)
        self.damping = np.array(model.damping, dtype=float)
        self._rows = list(self.plane)

    @property
    def position_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """The joints' position limits from the URDF (rad): ``(lower, upper)``, copies, ``-inf`` and ``inf``
        where a joint has none.

        Pinocchio reads a revolute joint's ``<limit lower= upper=>``; urdfdom takes a bound that is not
        given as 0, so a joint with ``lower == upper`` (``double_pendulum``'s) has none: a joint that
        cannot move is not one fpctl moves. A bound that is not finite, or Pinocchio's default of the
        largest float for a model that sets none, is none too. A sub-chain of a robot (``joints=``)
        keeps its moving joints' limits.
        """
        return self._limits[0].copy(), self._limits[1].copy()

    def speed_limits(self, field: str) -> np.ndarray:
        """The URDF's velocity limits (rad/s) for ``field``, a setting that needs them: a copy, each checked
        positive and finite (else a ``ConfigError`` naming ``field``)."""
        if not np.all(np.isfinite(self.velocity_limit) & (self.velocity_limit > 0)):
            from fpctl.config import ConfigError

            raise ConfigError(f"{field}: every joint needs a positive URDF velocity limit, got {self.velocity_limit}")
        return self.velocity_limit.copy()

    def _plane_axes(self, gravity: np.ndarray) -> tuple[int, int]:
        """World axes of the plane of motion: the two orthogonal to the common joint axis, the one along
        gravity (if it lies in the plane) second, as the task's height."""
        pin.forwardKinematics(self.model, self.data, pin.neutral(self.model))
        world_axes = [self.data.oMi[i].rotation @ a for i, a in enumerate(self._axes, start=1)]
        first = world_axes[0]
        for w in world_axes[1:]:
            if np.linalg.norm(np.cross(first, w)) > 1e-9:
                raise ModelError("joint axes are not parallel: not a planar arm")
        k = int(np.argmax(np.abs(first)))
        if abs(abs(first[k]) - 1.0) > 1e-9:
            raise ModelError("the joint axis must be a world axis (x, y or z)")
        a, b = (k + 1) % 3, (k + 2) % 3
        swap = abs(gravity[a]) > abs(gravity[b])  # the height is the axis gravity acts along
        # +1 where a joint turns counter-clockwise in the plane's axes (horizontal, height), -1 where clockwise.
        self._turn = np.array([np.sign(w[k]) for w in world_axes]) * (-1.0 if swap else 1.0)
        return (b, a) if swap else (a, b)

    # -- dynamics ---------------------------------------------------------------

    def _check(self, x: Any, name: str) -> np.ndarray:
        a = np.asarray(x, dtype=float)
        if a.shape != (self.nq,):
            raise ModelError(f"{name} must have shape ({self.nq},), got {a.shape}")
        return a

    def M(self, q: Any) -> np.ndarray:
        """Joint-space inertia matrix ``M(q)`` (kg m²), symmetric positive definite.

        Parameters
        ----------
        q : array_like, shape (nq,)
            Joint angles (rad).

        Returns
        -------
        numpy.ndarray, shape (nq, nq)
        """
        q = self._check(q, "q")
        m = pin.crba(self.model, self.data, q)
        return np.triu(m) + np.triu(m, 1).T

    def G(self, q: Any) -> np.ndarray:
        """Gravity torque ``G(q)`` (N m): the torque that holds the arm still at ``q``."""
        return np.array(pin.computeGeneralizedGravity(self.model, self.data, self._check(q, "q")))

    def C(self, q: Any, v: Any) -> np.ndarray:
        """Coriolis and centrifugal torque *vector* ``C(q, v)`` of Eq. 2 (N m).

        Parameters
        ----------
        q : array_like, shape (nq,)
            Joint angles (rad).
        v : array_like, shape (nq,)
            Joint velocities (rad/s).

        Returns
        -------
        numpy.ndarray, shape (nq,)
            ``nle(q, v) - G(q)``, quadratic in ``v``.
        """
        q = self._check(q, "q")
        nle = np.array(pin.nonLinearEffects(self.model, self.data, q, self._check(v, "v")))
        return nle - self.G(q)

    def J(self, q: Any) -> np.ndarray:
        """Translational Jacobian of the end effector in world-aligned axes (m/rad).

        Returns
        -------
        numpy.ndarray, shape (2, nq)
            Rows: the two in-plane world axes (x and y for the paper's arm), so that
            ``p_dot = J(q) @ v``.
        """
        q = self._check(q, "q")
        j6 = pin.computeFrameJacobian(self.model, self.data, q, self.ee_id, pin.LOCAL_WORLD_ALIGNED)
        return np.array(j6[self._rows, :])

    def fk(self, q: Any) -> np.ndarray:
        """End-effector position in the plane (m): ``(x, y)`` for the paper's arm."""
        q = self._check(q, "q")
        pin.framesForwardKinematics(self.model, self.data, q)
        return np.array(self.data.oMf[self.ee_id].translation[self._rows])

    def ee_velocity(self, q: Any, v: Any) -> np.ndarray:
        """End-effector linear velocity in the plane (m/s), ``J(q) v``."""
        return self.J(q) @ self._check(v, "v")

    def forward_dynamics(self, q: Any, v: Any, tau: Any, f_ext: Any = None) -> np.ndarray:
        r"""Joint accelerations (rad/s²) under torque, joint damping and an EE force.

        .. math:: \ddot q = M^{-1}\left(\tau - D\dot q + J^\top F - C - G\right)

        computed with Pinocchio's ABA.

        Parameters
        ----------
        q, v : array_like, shape (nq,)
            Joint angles (rad) and velocities (rad/s).
        tau : array_like, shape (nq,)
            Applied joint torque (N m), not clipped here.
        f_ext : array_like, shape (2,), optional
            Force on the end effector in the plane's world axes (N). Default zero.
        """
        q, v = self._check(q, "q"), self._check(v, "v")
        total = self._check(tau, "tau") - self.damping * v
        if f_ext is not None:
            f = np.asarray(f_ext, dtype=float)
            if f.shape != (2,):
                raise ModelError(f"f_ext must have shape (2,), got {f.shape}")
            total = total + self.J(q).T @ f
        return np.array(pin.aba(self.model, self.data, q, v, total))

    def kinetic_energy(self, q: Any, v: Any) -> float:
        """Kinetic energy ``v^T M(q) v / 2`` (J)."""
        v = self._check(v, "v")
        return 0.5 * float(v @ self.M(q) @ v)

    def potential_energy(self, q: Any) -> float:
        """Gravitational potential energy (J), zero with every centre of mass at the origin."""
        return float(pin.computePotentialEnergy(self.model, self.data, self._check(q, "q")))

    # -- kinematics helpers -----------------------------------------------------

    def points(self, q: Any) -> np.ndarray:
        """In-plane positions (m) of every joint origin and then the end effector, shape (nq + 1, 2)."""
        pin.framesForwardKinematics(self.model, self.data, self._check(q, "q"))
        pts = [self.data.oMi[i].translation[self._rows] for i in range(1, self.model.njoints)]
        pts.append(self.data.oMf[self.ee_id].translation[self._rows])
        return np.array(pts)

    @functools.cached_property
    def link_lengths(self) -> np.ndarray:
        """In-plane distances joint→joint→end effector (m), from the model's placements."""
        return np.linalg.norm(np.diff(self.points(pin.neutral(self.model)), axis=0), axis=1)

    @functools.cached_property
    def reach(self) -> tuple[np.ndarray, float, float]:
        """Where the end effector can be, joint limits aside: the shoulder's in-plane position (m, the first
        joint's origin) and the nearest and farthest distances from it (m), ``max(0, 2 max(l) - sum(l))`` and
        ``sum(l)`` of :attr:`link_lengths` (for two links ``|l1 - l2|`` and ``l1 + l2``)."""
        lengths = self.link_lengths
        far = float(np.sum(lengths))
        return self.points(pin.neutral(self.model))[0], max(0.0, 2.0 * float(np.max(lengths)) - far), far

    def ik(self, x: float, y: float, elbow: str = "up", posture: Any = None) -> np.ndarray:
        """Inverse kinematics (rad): the posture within the joint limits nearest a reference posture.

        Closed form for two links: of the two elbows, the one within the limits nearest the reference
        posture (:meth:`reference_posture`; on a tie the ``elbow`` asked for). Numerical for more: damped
        least squares from the reference posture, the redundancy resolved towards it, no joint past its
        limits (:mod:`fpctl.model.ik`). Each angle is given in ``(-π, π]`` where that is within its limits,
        else whole turns from there to the nearest value within them. Deterministic.

        Parameters
        ----------
        x, y : float
            Wanted end-effector position in the plane (m).
        elbow : {"up", "down"}
            The elbow of the default reference posture: ``"up"`` gives ``q2 < 0`` (the elbow above the
            line base→EE for an arm reaching along +x), ``"down"`` gives ``q2 > 0``. With more than two
            joints, every joint after the first bends that way in it. A joint whose limits span less
            than a full turn has the middle of its limits instead.
        posture : array_like of nq floats, optional
            The reference posture (rad), instead of the elbow's; ``elbow`` then only breaks a tie.

        Raises
        ------
        ModelError
            If the arm does not have two joints with its links in the plane of the joint origins, the
            point is out of reach, or no posture within the joint limits reaches it (the message names
            the point and, for each elbow, a joint out of its limits).
        """
        return inverse_kinematics(self, x, y, elbow, posture)

    def reference_posture(self, x: float, y: float, elbow: str = "up") -> np.ndarray:
        """The default reference posture of :meth:`ik` for the point ``(x, y)`` (m), in rad.

        Each joint whose limits span less than a full turn (by more than 1 mrad) at the middle of its
        limits. Elsewhere the elbow's posture: the first link ``π/4`` above (elbow ``up``) or below the
        line from the shoulder to the point, each later joint bending ``π/2 / (n - 1)`` the elbow's way;
        for two joints, ``q2 = ∓π/2``. The first joint's angle there only starts the numerical solution:
        a two-link arm's shoulder has no preference of its own, as its angle follows from the elbow's.
        """
        return reference_posture(self, x, y, elbow)

    # -- symbolic twin ----------------------------------------------------------

    def casadi(self) -> CasadiArm:
        """The CasADi twin of this model (built once, then cached).

        Returns
        -------
        CasadiArm
            Symbolic ``casadi.Function`` objects generated from this model's joint
            placements, inertias, damping and gravity.
        """
        if not hasattr(self, "_casadi"):
            self._casadi = CasadiArm.from_model(self)
        return self._casadi

    # -- a real arm that differs from its description ------------------------------

    #: How this model differs from its URDF: ``(payload, mass_scale, damping_scale)``.
    perturbation: tuple[float, float, float] = (0.0, 1.0, 1.0)

    def perturbed(self, payload: float = 0.0, mass_scale: float = 1.0, damping_scale: float = 1.0) -> ArmModel:
        """A copy of this arm with a payload, scaled inertias and scaled damping (its own ``pin.Data``).

        Parameters
        ----------
        payload : float
            A point mass (kg) rigidly attached at the end-effector frame, added to
            the inertia of the joint that carries the frame.
        mass_scale : float
            Every link's mass and rotational inertia times this (the centres of mass stay).
        damping_scale : float
            Every joint's viscous damping times this.

        Returns
        -------
        ArmModel
            ``self`` when nothing changes, else a new model; the perturbation is
            applied to this model's current parameters.

        Examples
        --------
        >>> arm = ArmModel()
        >>> heavy = arm.perturbed(payload=1.0)
        >>> q = arm.ik(0.6, 0.3)
        >>> bool(np.all(np.abs(heavy.G(q)) > np.abs(arm.G(q))))
        True
        """
        if (payload, mass_scale, damping_scale) == (0.0, 1.0, 1.0):
            return self
        if not (payload >= 0.0 and mass_scale > 0.0 and damping_scale >= 0.0):
            raise ModelError(f"perturbation needs payload >= 0, mass_scale > 0 and damping_scale >= 0, got "
                             f"{payload!r}, {mass_scale!r}, {damping_scale!r}")
        out = object.__new__(ArmModel)
        out.__dict__.update({k: v for k, v in self.__dict__.items() if k != "_casadi"})
        model = pin.Model(self.model)
        for i in range(1, model.njoints):
            inertia = model.inertias[i]
            model.inertias[i] = pin.Inertia(inertia.mass * mass_scale, inertia.lever, inertia.inertia * mass_scale)
        if payload > 0.0:
            frame = model.frames[self.ee_id]
            point = pin.Inertia(payload, np.zeros(3), np.zeros((3, 3)))
            model.inertias[frame.parentJoint] = model.inertias[frame.parentJoint] + frame.placement.act(point)
        model.damping = np.asarray(model.damping) * damping_scale
        out.model, out.data = model, model.createData()
        out.damping = np.array(model.damping, dtype=float)
        p0, s0, d0 = self.perturbation
        out.perturbation = (p0 + payload, s0 * mass_scale, d0 * damping_scale)
        return out

    def __getstate__(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "args": self._args,
            "gravity": np.array(self.model.gravity.linear),
            "ee_frame": self.ee_frame,
            "perturbation": self.perturbation,
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        src = state["source"]
        if "args" in state:
            kw: dict[str, Any] = dict(state["args"])
        elif src.startswith("example-robot-data:"):
            kw = {"robot": src.split(":", 1)[1]}
        else:
            kw = {"urdf": src}
        self.__init__(**kw, gravity=state["gravity"], ee_frame=state["ee_frame"])  # type: ignore[misc]
        payload, mass_scale, damping_scale = state.get("perturbation", (0.0, 1.0, 1.0))
        if (payload, mass_scale, damping_scale) != (0.0, 1.0, 1.0):
            self.__dict__.update(self.perturbed(payload, mass_scale, damping_scale).__dict__)

    def __repr__(self) -> str:
        return f"ArmModel(source={self.source!r}, nq={self.nq}, ee_frame={self.ee_frame!r})"
