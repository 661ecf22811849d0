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

from fpctl.model.arm import ArmModel
from fpctl.model.loading import arm_from_config, arm_name, resolve_urdf
from fpctl.model.twin import CasadiArm, InertialLayout, inertial_parameters
from fpctl.model.urdf import ModelError, default_urdf

__all__ = ["ArmModel", "CasadiArm", "InertialLayout", "ModelError", "arm_from_config", "arm_name", "default_urdf",
           "inertial_parameters", "resolve_urdf"]
