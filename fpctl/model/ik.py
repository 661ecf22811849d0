"""Inverse kinematics in the plane of an :class:`~fpctl.model.ArmModel`: closed form for two links, damped
least squares for more, every joint within its limits (what :meth:`ArmModel.ik` and
:meth:`ArmModel.reference_posture` run)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin

from fpctl.model.urdf import ModelError

__all__ = ["into_limits", "inverse_kinematics", "reference_posture"]


def inverse_kinematics(arm: Any, x: float, y: float, elbow: str = "up", posture: Any = None) -> np.ndarray:
    """:meth:`fpctl.model.ArmModel.ik` of ``arm`` (see there)."""
    if elbow not in ("up", "down"):
        raise ModelError(f"elbow must be 'up' or 'down', got {elbow!r}")
    if arm.nq < 2:
        raise ModelError(f"inverse kinematics in the plane needs at least two joints, got {arm.nq}")
    ref, counts = _reference(arm, float(x), float(y), elbow, posture)
    if arm.nq != 2:
        return _numerical(arm, float(x), float(y), ref)
    l1, l2 = arm.link_lengths
    if min(l1, l2) < 1e-9:
        raise ModelError(f"closed-form IK needs two links of non-zero length in the plane, got {l1:g} and "
                         f"{l2:g} m (is ee_frame={arm.ee_frame!r} at the tip?)")
    # Offsets of the arm's zero pose (angle of each link at q = 0).
    p0, p1, p2 = arm.points(pin.neutral(arm.model))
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
        q = arm._turn * np.array([t1 - phi1, t2 - phi2])
        sols.append(np.arctan2(np.sin(q), np.cos(q)) if arm._turn.min() < 0 else q)
    up = min(sols, key=lambda q: np.arctan2(np.sin(q[1]), np.cos(q[1])))
    down = max(sols, key=lambda q: np.arctan2(np.sin(q[1]), np.cos(q[1])))
    elbows = {"up": up, "down": down} if elbow == "up" else {"down": down, "up": up}
    within = {e: into_limits(arm, q) for e, q in elbows.items()}
    fits = [q for q in within.values() if not np.isnan(q).any()]
    if not fits:
        raise ModelError(f"point ({x}, {y}) is out of the joint limits: " + "; ".join(
            f"elbow {e} needs {_out_of_limits(arm, q)}" for e, q in elbows.items()))
    return min(fits, key=lambda q: _distance(q, ref, counts))  # on a tie the elbow asked for


def reference_posture(arm: Any, x: float, y: float, elbow: str = "up") -> np.ndarray:
    """:meth:`fpctl.model.ArmModel.reference_posture` of ``arm`` (see there)."""
    return _reference(arm, float(x), float(y), elbow, None)[0]


def _reference(arm: Any, x: float, y: float, elbow: str, posture: Any) -> tuple[np.ndarray, np.ndarray]:
    """The reference posture (rad) and which of its angles count in the choice of an elbow."""
    n = arm.nq
    if posture is not None:
        ref = np.asarray(posture, dtype=float)
        if ref.shape != (n,) or not np.all(np.isfinite(ref)):
            raise ModelError(f"posture must be {n} finite angles (rad), got {posture!r}")
        return ref, np.ones(n, dtype=bool)
    s = -1.0 if elbow == "up" else 1.0
    base = arm.points(pin.neutral(arm.model))[0]
    theta = float(np.arctan2(y - base[1], x - base[0]))
    if n == 2:  # as the closed form's elbows: "up" is q2 < 0 whichever way the joint turns
        rest = np.array([(theta - s * np.pi / 4) * arm._turn[0], s * np.pi / 2])
    else:
        rest = np.concatenate([[theta - s * np.pi / 4], np.full(n - 1, s * np.pi / 2 / (n - 1))]) * arm._turn
    lo, hi = arm._limits
    narrow = hi - lo < 2.0 * np.pi - 1e-3
    middle = 0.5 * (np.where(narrow, lo, 0.0) + np.where(narrow, hi, 0.0))  # no inf - inf where unbounded
    return np.where(narrow, middle, rest), narrow | (np.arange(n) > 0)


def into_limits(arm: Any, q: np.ndarray) -> np.ndarray:
    """``q`` with each angle turned by whole turns into ``(-π, π]`` where that is within its limits, else
    to the value within them nearest there; NaN for an angle that no whole turn brings within them."""
    lo, hi = arm._limits
    turn = 2.0 * np.pi
    first, last = np.ceil((lo - q) / turn), np.floor((hi - q) / turn)  # the turns that keep it within
    k = np.minimum(np.maximum(np.floor((np.pi - q) / turn), first), last)
    out = np.where(k == 0, q, np.clip(q + turn * k, lo, hi))  # clip: rounding at a limit
    return np.where(first <= last, out, np.nan)


def _out_of_limits(arm: Any, q: np.ndarray) -> str:
    """The first joint of ``q`` that no whole turn brings within its limits, in words."""
    lo, hi = arm._limits
    i = int(np.flatnonzero(np.isnan(into_limits(arm, q)))[0])
    angle = float(np.arctan2(np.sin(q[i]), np.cos(q[i])))
    return f"{arm.model.names[i + 1]} = {angle:.4g} rad, outside [{lo[i]:.4g}, {hi[i]:.4g}]"


def _distance(q: np.ndarray, ref: np.ndarray, counts: np.ndarray) -> float:
    """How far ``q`` is from ``ref`` (rad): the norm of their differences modulo whole turns, where counted."""
    d = np.arctan2(np.sin(q - ref), np.cos(q - ref))
    return float(np.linalg.norm(d[counts]))


def _numerical(arm: Any, x: float, y: float, ref: np.ndarray) -> np.ndarray:
    """Damped least squares towards ``(x, y)``, from the reference posture ``ref`` and the redundancy
    resolved towards it, no joint past its limits.

    The iteration starts at ``ref`` (its angles whole turns into the limits, or clipped to them); each
    iteration moves the end effector by the damped pseudo-inverse and, for the first 100, the posture
    towards ``ref`` by the Jacobian's null-space projector, then Newton alone. A joint that a step
    would take past a limit stops at it, and the others take up its share of the step
    (:func:`_limited_step`). Deterministic.
    """
    base = arm.points(pin.neutral(arm.model))[0]
    target = np.array([x, y])
    reach = float(np.sum(arm.link_lengths))
    if np.linalg.norm(target - base) > reach:
        raise ModelError(f"point ({x}, {y}) is out of reach (link lengths "
                         f"{', '.join(f'{v:.4g}' for v in arm.link_lengths)} m)")
    lo, hi = arm._limits
    turned = into_limits(arm, ref)
    rest = np.where((lo <= ref) & (ref <= hi), ref, np.where(np.isnan(turned), np.clip(ref, lo, hi), turned))
    q = rest.copy()
    for k in range(300):  # towards the target, the posture pulled towards rest in the null space ...
        err = target - arm.fk(q)
        q = _limited_step(arm, q, arm.J(q), err, 0.1 * (rest - q) if k < 100 else None)  # ... then Newton
        if k >= 100 and np.linalg.norm(err) < 1e-13:
            break
    miss = float(np.linalg.norm(target - arm.fk(q)))
    if miss > 1e-9:
        held = [arm.model.names[int(i) + 1] for i in np.flatnonzero((q <= lo) | (q >= hi))]
        if held:
            raise ModelError(f"point ({x}, {y}) is out of the joint limits: within them the end effector "
                             f"stops {miss:.3g} m from it ({', '.join(held)} at "
                             f"{'its limit' if len(held) == 1 else 'their limits'})")
        raise ModelError(f"point ({x}, {y}): inverse kinematics did not converge (at the edge of the "
                         "workspace?)")
    return into_limits(arm, q)


def _limited_step(arm: Any, q: np.ndarray, J: np.ndarray, err: np.ndarray, pull: np.ndarray | None) -> np.ndarray:
    """``q`` plus the damped pseudo-inverse step towards ``err`` (m) and ``pull`` (rad) projected into the
    null space, no joint past its limits: a joint that would pass one is held at it and the step solved
    again with the others (at most ``nq`` times)."""
    n = arm.nq
    lo, hi = arm._limits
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
