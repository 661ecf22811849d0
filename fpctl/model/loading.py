"""The task's arm: from the config's ``arm`` section to a checked :class:`~fpctl.model.ArmModel`."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from fpctl.model.arm import ArmModel
from fpctl.model.urdf import ModelError, _example_robot, default_urdf
from fpctl.resources import shipped

if TYPE_CHECKING:  # pragma: no cover
    from fpctl.config import Config

__all__ = ["arm_from_config", "arm_name", "resolve_urdf"]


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
