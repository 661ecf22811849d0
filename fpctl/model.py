r"""The arm's rigid-body model: Pinocchio for numbers, CasADi for symbols.

Everything fpctl knows about the arm comes from its URDF, loaded into
`Pinocchio <https://stack-of-tasks.github.io/pinocchio/>`_. :class:`ArmModel`
wraps one ``pin.Model`` and its own ``pin.Data`` and answers the questions of
the paper's equation of motion (Eq. 2),

.. math::

    M(q)\,\ddot q + C(q, \dot q) + G(q) = \tau + \tau_d + J(q)^\top F_{ext},
    \qquad \tau_d = -D\,\dot q ,

in SI units: angles in rad, lengths in m, torques in N m, forces in N.

Tutorial
--------
Load the paper's arm (``urdf/planar_2dof.urdf``) and look at it in the start
pose of the paper's figures:

>>> import numpy as np
>>> from fpctl.model import ArmModel
>>> arm = ArmModel()                      # the shipped URDF, gravity along -y
>>> q = arm.ik(0.42, 0.64)                # elbow up: q2 < 0
>>> bool(q[1] < 0)
True
>>> np.allclose(arm.fk(q), [0.42, 0.64])
True
>>> arm.M(q).shape, arm.C(q, np.zeros(2)).shape, arm.G(q).shape, arm.J(q).shape
((2, 2), (2,), (2,), (2, 2))
>>> arm.effort_limit                      # read from the URDF (N m)
array([40., 20.])

``C`` is the *vector* of Coriolis and centrifugal torques of Eq. 2 (not the
matrix), zero at rest. Forward dynamics takes the applied torque and an
optional force on the end effector, given in world axes (the wall pushes with
``F = (F_x, F_y)``); the URDF's joint damping is included:

>>> a = arm.forward_dynamics(q, np.zeros(2), np.zeros(2), f_ext=[-15.0, 0.0])
>>> a.shape
(2,)

The CasADi twin builds the same quantities as symbolic functions, generated
from the Pinocchio model's own joint placements, inertias and gravity (the PyPI
``pin`` wheel ships no ``pinocchio.casadi``); the MPC plans with it:

>>> sym = arm.casadi()
>>> np.allclose(np.array(sym.M(q)), arm.M(q), atol=1e-12)
True

Any serial chain of revolute joints with parallel axes along one of the world's
axes ``x``, ``y`` or ``z`` works (it moves in the plane orthogonal to them, its
height the in-plane axis gravity acts along: ``ArmModel.plane``), including the
``example-robot-data`` robots, e.g. ``ArmModel(robot="double_pendulum")``.
"""

from __future__ import annotations

import functools
import os
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
import pinocchio as pin

from fpctl._io import captured_fd
from fpctl.errors import FpctlError
from fpctl.resources import shipped

if TYPE_CHECKING:  # pragma: no cover
    import casadi

    from fpctl.config import Config

__all__ = ["ArmModel", "CasadiArm", "InertialLayout", "ModelError", "arm_from_config", "default_urdf",
           "inertial_parameters"]

_AXES = "xyz"


class ModelError(FpctlError, ValueError):
    """The robot description cannot be used by fpctl (bad file, joints, frame or input)."""


def default_urdf() -> Path:
    """Path of the shipped URDF of the paper's arm, ``urdf/planar_2dof.urdf``.

    Looks inside the installed package first (wheels carry a copy), then in the
    source checkout.
    """
    path = shipped("urdf", "planar_2dof.urdf")
    if path.is_file():
        return path
    raise ModelError("cannot find planar_2dof.urdf: neither in the package (fpctl/_urdf) nor in the checkout (urdf/)")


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


def _parse_urdf(path: Path) -> Any:
    """``pin.buildModelFromUrdf(path)``, with urdfdom's reason for a refusal in one :class:`ModelError` line.

    urdfdom, the C++ parser under Pinocchio, writes why it refuses a file to the
    process's stderr (``Error:`` lines, each followed by an ``at line N in
    file.cpp`` line, the first the cause, the later ones its consequences) and
    Pinocchio then raises only "does not contain a valid URDF model". The parse
    runs with file descriptor 2 captured (:func:`~fpctl._io.captured_fd`); none
    of it reaches the terminal, and the error names the first ``Error:`` line's
    text (:func:`_parser_reason`).
    """
    try:
        with captured_fd(2) as said:
            model = pin.buildModelFromUrdf(str(path))
    except (RuntimeError, ValueError) as exc:
        raise ModelError(f"cannot parse URDF {path}: {_parser_reason(said.getvalue()) or exc}") from None
    # A file that parses has left urdfdom silent in every case tried (the shipped arms, an undefined material,
    # a negative mass), but it logs warnings at its default level: what it says then is about this file, and
    # is passed on as a Python warning (one per message, filterable, an error under the tests' settings), not
    # dropped and not printed raw.
    for line in _parser_lines(said.getvalue()):
        warnings.warn(f"URDF {path}: {line}", stacklevel=3)
    return model


def _parser_lines(text: str) -> list[str]:
    """urdfdom's messages as lines: ``at line N in file.cpp`` left out, spaces collapsed, ``Error:`` kept."""
    lines = (" ".join(line.split()) for line in text.splitlines())
    return [line for line in lines if line and not re.fullmatch(r"at line \d+ in \S+", line)]


def _parser_reason(text: str) -> str:
    """The reason in urdfdom's stderr: its first ``Error:`` line, without the prefix; empty if there is none.

    tinyxml2's messages for a file that is not XML (``Error=XML_ERROR_PARSING_ELEMENT ErrorID=6 (0x6) Line
    number=1: ...``) become ``not well-formed XML (XML_ERROR_PARSING_ELEMENT at line 1: ...)``.
    """
    errors = [line.removeprefix("Error:").strip() for line in _parser_lines(text) if line.startswith("Error:")]
    if not errors:
        return ""
    xml = re.fullmatch(r"Error=(\w+) ErrorID=\d+ \(0x[0-9a-fA-F]+\) Line number=(\d+)(?::\s*(.*))?", errors[0])
    if xml:
        where = f" at line {xml[2]}" if xml[2] != "0" else ""
        return f"not well-formed XML ({xml[1]}{where}" + (f": {xml[3]})" if xml[3] else ")")
    return errors[0]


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
        limits (:meth:`_ik_numerical`). Each angle is given in ``(-π, π]`` where that is within its limits,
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
        if elbow not in ("up", "down"):
            raise ModelError(f"elbow must be 'up' or 'down', got {elbow!r}")
        if self.nq < 2:
            raise ModelError(f"inverse kinematics in the plane needs at least two joints, got {self.nq}")
        ref, counts = self._reference(float(x), float(y), elbow, posture)
        if self.nq != 2:
            return self._ik_numerical(float(x), float(y), ref)
        l1, l2 = self.link_lengths
        if min(l1, l2) < 1e-9:
            raise ModelError(f"closed-form IK needs two links of non-zero length in the plane, got {l1:g} and "
                             f"{l2:g} m (is ee_frame={self.ee_frame!r} at the tip?)")
        # Offsets of the arm's zero pose (angle of each link at q = 0).
        p0, p1, p2 = self.points(pin.neutral(self.model))
        phi1 = np.arctan2(*(p1 - p0)[::-1])
        phi2 = np.arctan2(*(p2 - p1)[::-1]) - phi1
        dx, dy = x - p0[0], y - p0[1]
        r2 = dx * dx + dy * dy
        c2 = (r2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
        if not -1.0 <= c2 <= 1.0:
            raise ModelError(f"point ({x}, {y}) is out of reach (link lengths {l1:.4g}, {l2:.4g} m)")
        # Both geometric solutions (angles counter-clockwise in the plane), mapped to joint angles
        # through each joint's sense of rotation; "up" is the one with q2 < 0.
        sols = []
        for sign in (-1.0, 1.0):
            s2 = sign * np.sqrt(1.0 - c2 * c2)
            t2 = np.arctan2(s2, c2)
            t1 = np.arctan2(dy, dx) - np.arctan2(l2 * s2, l1 + l2 * c2)
            q = self._turn * np.array([t1 - phi1, t2 - phi2])
            sols.append(np.arctan2(np.sin(q), np.cos(q)) if self._turn.min() < 0 else q)
        up = min(sols, key=lambda q: np.arctan2(np.sin(q[1]), np.cos(q[1])))
        down = max(sols, key=lambda q: np.arctan2(np.sin(q[1]), np.cos(q[1])))
        elbows = {"up": up, "down": down} if elbow == "up" else {"down": down, "up": up}
        within = {e: self._into_limits(q) for e, q in elbows.items()}
        fits = [q for q in within.values() if not np.isnan(q).any()]
        if not fits:
            raise ModelError(f"point ({x}, {y}) is out of the joint limits: " + "; ".join(
                f"elbow {e} needs {self._out_of_limits(q)}" for e, q in elbows.items()))
        return min(fits, key=lambda q: self._distance(q, ref, counts))  # on a tie the elbow asked for

    def reference_posture(self, x: float, y: float, elbow: str = "up") -> np.ndarray:
        """The default reference posture of :meth:`ik` for the point ``(x, y)`` (m), in rad.

        Each joint whose limits span less than a full turn (by more than 1 mrad) at the middle of its
        limits. Elsewhere the elbow's posture: the first link ``π/4`` above (elbow ``up``) or below the
        line from the shoulder to the point, each later joint bending ``π/2 / (n - 1)`` the elbow's way;
        for two joints, ``q2 = ∓π/2``. The first joint's angle there only starts the numerical solution:
        a two-link arm's shoulder has no preference of its own, as its angle follows from the elbow's.
        """
        return self._reference(float(x), float(y), elbow, None)[0]

    def _reference(self, x: float, y: float, elbow: str, posture: Any) -> tuple[np.ndarray, np.ndarray]:
        """The reference posture (rad) and which of its angles count in the choice of an elbow."""
        n = self.nq
        if posture is not None:
            ref = np.asarray(posture, dtype=float)
            if ref.shape != (n,) or not np.all(np.isfinite(ref)):
                raise ModelError(f"posture must be {n} finite angles (rad), got {posture!r}")
            return ref, np.ones(n, dtype=bool)
        s = -1.0 if elbow == "up" else 1.0
        base = self.points(pin.neutral(self.model))[0]
        theta = float(np.arctan2(y - base[1], x - base[0]))
        if n == 2:  # as the closed form's elbows: "up" is q2 < 0 whichever way the joint turns
            rest = np.array([(theta - s * np.pi / 4) * self._turn[0], s * np.pi / 2])
        else:
            rest = np.concatenate([[theta - s * np.pi / 4], np.full(n - 1, s * np.pi / 2 / (n - 1))]) * self._turn
        lo, hi = self._limits
        narrow = hi - lo < 2.0 * np.pi - 1e-3
        middle = 0.5 * (np.where(narrow, lo, 0.0) + np.where(narrow, hi, 0.0))  # no inf - inf where unbounded
        return np.where(narrow, middle, rest), narrow | (np.arange(n) > 0)

    def _into_limits(self, q: np.ndarray) -> np.ndarray:
        """``q`` with each angle turned by whole turns into ``(-π, π]`` where that is within its limits, else
        to the value within them nearest there; NaN for an angle that no whole turn brings within them."""
        lo, hi = self._limits
        turn = 2.0 * np.pi
        first, last = np.ceil((lo - q) / turn), np.floor((hi - q) / turn)  # the turns that keep it within
        k = np.minimum(np.maximum(np.floor((np.pi - q) / turn), first), last)
        out = np.where(k == 0, q, np.clip(q + turn * k, lo, hi))  # clip: rounding at a limit
        return np.where(first <= last, out, np.nan)

    def _out_of_limits(self, q: np.ndarray) -> str:
        """The first joint of ``q`` that no whole turn brings within its limits, in words."""
        lo, hi = self._limits
        i = int(np.flatnonzero(np.isnan(self._into_limits(q)))[0])
        angle = float(np.arctan2(np.sin(q[i]), np.cos(q[i])))
        return f"{self.model.names[i + 1]} = {angle:.4g} rad, outside [{lo[i]:.4g}, {hi[i]:.4g}]"

    @staticmethod
    def _distance(q: np.ndarray, ref: np.ndarray, counts: np.ndarray) -> float:
        """How far ``q`` is from ``ref`` (rad): the norm of their differences modulo whole turns, where counted."""
        d = np.arctan2(np.sin(q - ref), np.cos(q - ref))
        return float(np.linalg.norm(d[counts]))

    def _ik_numerical(self, x: float, y: float, ref: np.ndarray) -> np.ndarray:
        """Damped least squares towards ``(x, y)``, from the reference posture ``ref`` and the redundancy
        resolved towards it, no joint past its limits.

        The iteration starts at ``ref`` (its angles whole turns into the limits, or clipped to them); each
        iteration moves the end effector by the damped pseudo-inverse and, for the first 100, the posture
        towards ``ref`` by the Jacobian's null-space projector, then Newton alone. A joint that a step
        would take past a limit stops at it, and the others take up its share of the step
        (:meth:`_limited_step`). Deterministic.
        """
        base = self.points(pin.neutral(self.model))[0]
        target = np.array([x, y])
        reach = float(np.sum(self.link_lengths))
        if np.linalg.norm(target - base) > reach:
            raise ModelError(f"point ({x}, {y}) is out of reach (link lengths "
                             f"{', '.join(f'{v:.4g}' for v in self.link_lengths)} m)")
        lo, hi = self._limits
        turned = self._into_limits(ref)
        rest = np.where((lo <= ref) & (ref <= hi), ref, np.where(np.isnan(turned), np.clip(ref, lo, hi), turned))
        q = rest.copy()
        for k in range(300):  # towards the target, the posture pulled towards rest in the null space ...
            err = target - self.fk(q)
            q = self._limited_step(q, self.J(q), err, 0.1 * (rest - q) if k < 100 else None)  # ... then Newton
            if k >= 100 and np.linalg.norm(err) < 1e-13:
                break
        miss = float(np.linalg.norm(target - self.fk(q)))
        if miss > 1e-9:
            held = [self.model.names[int(i) + 1] for i in np.flatnonzero((q <= lo) | (q >= hi))]
            if held:
                raise ModelError(f"point ({x}, {y}) is out of the joint limits: within them the end effector "
                                 f"stops {miss:.3g} m from it ({', '.join(held)} at "
                                 f"{'its limit' if len(held) == 1 else 'their limits'})")
            raise ModelError(f"point ({x}, {y}): inverse kinematics did not converge (at the edge of the "
                             "workspace?)")
        return self._into_limits(q)

    def _limited_step(self, q: np.ndarray, J: np.ndarray, err: np.ndarray, pull: np.ndarray | None) -> np.ndarray:
        """``q`` plus the damped pseudo-inverse step towards ``err`` (m) and ``pull`` (rad) projected into the
        null space, no joint past its limits: a joint that would pass one is held at it and the step solved
        again with the others (at most ``nq`` times)."""
        n = self.nq
        lo, hi = self._limits
        held = np.zeros(n, dtype=bool)
        start = q
        for _ in range(n):
            Jf = np.where(held, 0.0, J) if held.any() else J
            e = err - J[:, held] @ (start - q)[held] if held.any() else err
            pinv = Jf.T @ np.linalg.inv(Jf @ Jf.T + 1e-6 * np.eye(2))
            toward = 0.0 if pull is None else np.where(held, 0.0, (np.eye(n) - pinv @ Jf) @ pull)
            new = start + pinv @ e + toward
            past = ~held & ((new < lo) | (new > hi))
            if not past.any():
                return new
            held |= past
            start = np.where(past, np.clip(new, lo, hi), start)
        return np.clip(new, lo, hi)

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


def resolve_urdf(urdf: str) -> Path:
    """The URDF that ``arm.urdf`` names: a path, or the name of a shipped arm (``planar_3dof``).

    Empty: the paper's arm (:func:`default_urdf`).
    """
    if not urdf:
        return default_urdf()
    path = Path(urdf)
    if path.is_file():
        return path
    name = urdf if urdf.endswith(".urdf") else f"{urdf}.urdf"
    if "/" not in urdf and shipped("urdf", name).is_file():
        return shipped("urdf", name)
    known = ", ".join(sorted(p.stem for p in shipped("urdf").glob("*.urdf")))
    raise ModelError(f"arm.urdf: URDF file not found: {urdf} (a path, or a shipped arm: {known})")


def arm_name(config: Config) -> str:
    """The name of the task's arm, its URDF's file name without ``.urdf``; empty for the paper's arm.

    Tuned controller settings are kept per arm under this name (``baselines/<arm>/``; the paper's arm's
    in ``baselines/`` itself).
    """
    a = config.arm
    if a.robot:  # a robot, or a sub-chain of one: ur5__shoulder_lift_elbow_wrist_1
        joints = [j.removesuffix("_joint") for j in _moving_joints(a.joints)]
        return a.robot + ("__" + "_".join(joints) if joints else "")
    path = resolve_urdf(a.urdf)
    return "" if path.resolve() == default_urdf().resolve() else path.stem


def arm_from_config(config: Config) -> ArmModel:
    """A fresh :class:`ArmModel` (its own ``pin.Data``) for ``config.arm``, checked for the task.

    The URDF (:func:`resolve_urdf`), end-effector frame and gravity, with the configured
    payload and mass and damping scales (:meth:`ArmModel.perturbed`). Every user of the task's
    arm (the environment, ``fpctl model``, the controllers) loads it here, so here it is checked
    once for what the task needs of any arm: a positive, finite effort limit on every joint (the
    action is the torque over it). ``ArmModel`` itself takes an arm without them (``double_pendulum``).

    Raises
    ------
    ModelError
        The file or robot cannot be used (:class:`ArmModel`).
    ConfigError
        A joint without a positive effort limit, or a malformed ``arm.posture``.
    """
    from fpctl.config import ConfigError

    a = config.arm
    if a.robot:
        joints = _moving_joints(a.joints) or None
        posture = {}
        for item in (t.strip() for t in a.posture.split(",") if t.strip()):
            name, sep, value = item.partition("=")
            try:
                posture[name.strip()] = float(value)
            except ValueError:
                sep = ""
            if not sep or not np.isfinite(posture.get(name.strip(), np.nan)):
                raise ConfigError(f"arm.posture: expected name=angle pairs (rad), got {item!r}")
        g = np.array(_example_robot(a.robot).gravity.linear)  # its own gravity's direction, the config's magnitude
        g = g / np.linalg.norm(g) * abs(a.gravity) if np.linalg.norm(g) > 0 else g
        frame = a.ee_frame if a.ee_frame not in ("", "ee") else None
        arm = ArmModel(robot=a.robot, gravity=g, ee_frame=frame, joints=joints, posture=posture)
    else:
        arm = ArmModel(resolve_urdf(a.urdf), gravity=(0.0, a.gravity, 0.0), ee_frame=a.ee_frame)
    if not np.all(np.isfinite(arm.effort_limit) & (arm.effort_limit > 0)):
        field = "arm.robot" if a.robot else "arm.urdf"
        raise ConfigError(f"{field}: every joint needs a positive effort limit, got {_effort_limits(arm)} N m")
    return arm.perturbed(a.payload, a.mass_scale, a.damping_scale)


def _effort_limits(arm: ArmModel) -> str:
    """The effort limits as ``joint1=0, joint2=20`` (the joints' names from the model)."""
    names = list(arm.model.names)[1:]
    return ", ".join(f"{n}={v:g}" for n, v in zip(names, arm.effort_limit))


def _moving_joints(text: str) -> list[str]:
    """``arm.joints`` as a list of names (empty: all of the robot's joints move)."""
    return [j.strip() for j in text.split(",") if j.strip()]


def _reduced(model: Any, joints: list[str], posture: dict[str, float]) -> tuple[Any, dict[str, float]]:
    """``model`` with only ``joints`` moving, the others locked at ``posture`` (0 where not given):
    Pinocchio's ``buildReducedModel``. Returns the reduced model and every held joint's angle."""
    names = list(model.names)[1:]
    unknown = [j for j in [*joints, *posture] if j not in names]
    if unknown:
        raise ModelError(f"arm.joints/arm.posture: no joint {unknown[0]!r}; the robot's joints are {', '.join(names)}")
    moving_held = [j for j in posture if j in joints]
    if moving_held:
        raise ModelError(f"arm.posture: {moving_held[0]!r} moves (it is in arm.joints); give only held joints")
    q_ref = pin.neutral(model)
    held = {}
    for name in names:
        if name not in joints:
            jid = model.getJointId(name)
            if model.joints[jid].nq != 1:
                raise ModelError(f"arm.joints: the held joint {name!r} is not a one-angle joint")
            q_ref[model.joints[jid].idx_q] = held[name] = float(posture.get(name, 0.0))
    lock = [model.getJointId(n) for n in held]
    return pin.buildReducedModel(model, lock, q_ref), held


def _load_example_robot(name: str) -> Any:
    """A fresh copy of the ``example-robot-data`` robot's kinematic and inertial model."""
    return pin.Model(_example_robot(name))


@functools.lru_cache(maxsize=8)
def _example_robot(name: str) -> Any:
    # Loading parses the URDF and its meshes (about 0.3 s for the UR5); the model is read once per process.
    try:
        import example_robot_data as erd
    except ImportError as exc:  # pragma: no cover - dependency of fpctl
        raise ModelError("robot= needs the package example-robot-data-loaders") from exc
    try:
        return erd.load(name).model
    except (ValueError, KeyError, RuntimeError, OSError) as exc:
        raise ModelError(f"example-robot-data has no robot {name!r}: {exc}") from exc


# -- CasADi twin ------------------------------------------------------------------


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
    def from_model(cls, arm: ArmModel) -> CasadiArm:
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
    def parametric_fd(cls, arm: ArmModel, implicit: bool = False) -> Any:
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
    def _build(cls, arm: ArmModel, inertias: list, damping: Any, extra_inputs: Any = None,
               implicit: bool = False) -> Any:
        """The twin for ``inertias`` (``(m, c, I_c)`` per link, numbers or symbols) and ``damping``.

        With ``extra_inputs`` (the symbols the inertias and damping are made of), only
        the forward dynamics, as a function of them too.
        """
        import casadi as ca

        model, n = arm.model, arm.nq
        q, v, a = ca.SX.sym("q", n), ca.SX.sym("v", n), ca.SX.sym("a", n)
        tau, f = ca.SX.sym("tau", n), ca.SX.sym("f", 2)
        placements = [model.jointPlacements[i] for i in range(1, model.njoints)]
        g = np.array(model.gravity.linear)
        frame = model.frames[arm.ee_id]
        ee_joint = int(frame.parentJoint)
        ee_offset = np.array(frame.placement.translation)
        axes = arm._axes
        rows = list(arm.plane)

        def rot(axis: np.ndarray, angle: Any) -> Any:
            # Rodrigues' formula, symbolic in the angle.
            k = ca.DM(axis)
            kx = ca.skew(k)
            return ca.DM.eye(3) + ca.sin(angle) * kx + (1 - ca.cos(angle)) * (kx @ kx)

        def rnea(qs: Any, vs: Any, as_: Any, with_gravity: bool = True) -> tuple[Any, list]:
            # Forward pass: body-frame velocity (lin, ang) and acceleration of each link.
            v_lin, v_ang = ca.DM.zeros(3), ca.DM.zeros(3)
            a_lin = ca.DM(-g) if with_gravity else ca.DM.zeros(3)
            a_ang = ca.DM.zeros(3)
            local, kin, world = [], [], []
            for i in range(n):
                Rp = ca.DM(np.array(placements[i].rotation))
                pp = ca.DM(np.array(placements[i].translation))
                R = Rp @ rot(axes[i], qs[i])  # parent -> child rotation
                Rt = R.T
                # Transform the parent's motion into the child frame.
                cv_ang = Rt @ v_ang
                cv_lin = Rt @ (v_lin + ca.cross(v_ang, pp))
                ca_ang = Rt @ a_ang
                ca_lin = Rt @ (a_lin + ca.cross(a_ang, pp))
                s = ca.DM(axes[i])
                w = cv_ang + s * vs[i]
                vl = cv_lin
                # a = X a_parent + S qdd + v x (S qd)
                acc_ang = ca_ang + s * as_[i] + ca.cross(w, s * vs[i])
                acc_lin = ca_lin + ca.cross(vl, s * vs[i])
                v_lin, v_ang, a_lin, a_ang = vl, w, acc_lin, acc_ang
                local.append((R, pp))
                kin.append((vl, w, acc_lin, acc_ang))
            # World placements (for kinematics).
            Rw, pw = ca.DM.eye(3), ca.DM.zeros(3)
            for R, pp in local:
                pw = pw + Rw @ pp
                Rw = Rw @ R
                world.append((Rw, pw))
            # Backward pass: spatial forces.
            taus = [None] * n
            f_lin_next, f_ang_next = None, None
            for i in reversed(range(n)):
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
                taus[i] = ca.dot(ca.DM(axes[i]), fw)
                R, pp = local[i]
                f_lin_next = R @ fl
                f_ang_next = R @ fw + ca.cross(pp, R @ fl)
            return ca.vertcat(*taus), world

        tau_rnea, world = rnea(q, v, a)
        Rw, pw = world[ee_joint - 1]
        p_ee = pw + Rw @ ca.DM(ee_offset)
        p_plane = ca.vertcat(p_ee[rows[0]], p_ee[rows[1]])
        zero = ca.DM.zeros(n)
        G_expr, _ = rnea(q, zero, zero)
        nle_expr, _ = rnea(q, v, zero)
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


def inertial_parameters(arm: ArmModel) -> np.ndarray:
    """``theta`` of :meth:`CasadiArm.parametric_fd`, laid out by :class:`InertialLayout`: per link
    ``m, c, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz`` (kg, m, kg m²; ``I`` about the centre of mass, in the link
    frame), then the joints' damping."""
    rows = []
    for j in range(1, arm.model.njoints):
        inertia = arm.model.inertias[j]
        I = np.array(inertia.inertia)
        rows.append([inertia.mass, *np.array(inertia.lever), I[0, 0], I[0, 1], I[1, 1], I[0, 2], I[1, 2], I[2, 2]])
    return np.concatenate([np.ravel(rows), arm.damping])
