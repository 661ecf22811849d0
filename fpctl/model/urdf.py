"""Where an arm's model comes from: a URDF file parsed by Pinocchio, or an ``example-robot-data`` robot.

A parse that fails is one :class:`ModelError` line with the parser's own reason; a
robot's model is read once per process and reduced to the joints that move.
"""

from __future__ import annotations

import functools
import re
import warnings
from pathlib import Path
from typing import Any

import pinocchio as pin

from fpctl._io import captured_fd
from fpctl.errors import FpctlError
from fpctl.resources import shipped

__all__ = ["ModelError", "default_urdf"]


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
