"""Where each quantity sits in the task's observation (task §4), for an arm of ``n`` joints.

``[q (n), q̇ / velocity_scale (n), F_x / F_max, F_y / F_max, clip(y_err, -1, 1), clip(d_wall, 0, 1),
contact]``: ``2 n + 5`` numbers, the paper's 9 for its two joints. The environment writes it, the
controllers, the recorder and the policies read it; this is the one place that knows the order.

>>> from fpctl.observation import Layout
>>> lay = Layout(2)
>>> lay.size, lay.q, lay.v, lay.fx, lay.contact
(9, slice(0, 2, None), slice(2, 4, None), 4, 8)
>>> Layout.of(11).n
3
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fpctl.errors import FpctlError

__all__ = ["Layout", "ObservationError"]


class ObservationError(FpctlError, ValueError):
    """An observation whose size fits no arm (``2 n + 5`` numbers, ``n >= 1``)."""


#: The task's five numbers after the joints' ``2 n``, in the observation's order, with their bounds.
_TASK = (("fx", -1.0, 1.0), ("fy", -1.0, 1.0), ("y_err", -1.0, 1.0), ("d_wall", 0.0, 1.0), ("contact", 0.0, 1.0))


@dataclass(frozen=True)
class Layout:
    """The observation of an ``n``-joint arm: index of every quantity.

    Attributes
    ----------
    size : int
        ``2 n + 5``.
    q, v : slice
        Joint angles (rad); joint velocities over ``task.velocity_scale``.
    fx, fy : int
        ``F_x / F_max``, ``F_y / F_max``.
    y_err : int
        ``clip(y* - y_ee, -1, 1)`` (m).
    d_wall : int
        ``clip(x_wall - x_ee, 0, 1)`` (m).
    contact : int
        1 in contact, else 0.
    """

    n: int
    # Derived from n once (plain attributes: the environment reads them every step).
    size: int = field(init=False, repr=False)
    q: slice = field(init=False, repr=False)
    v: slice = field(init=False, repr=False)
    fx: int = field(init=False, repr=False)
    fy: int = field(init=False, repr=False)
    y_err: int = field(init=False, repr=False)
    d_wall: int = field(init=False, repr=False)
    contact: int = field(init=False, repr=False)

    def __post_init__(self) -> None:
        n = self.n
        if not isinstance(n, int) or n < 1:
            raise ObservationError(f"an arm has at least one joint, got n = {n!r}")
        derived = {"size": 2 * n + len(_TASK), "q": slice(0, n), "v": slice(n, 2 * n)}
        derived |= {name: 2 * n + k for k, (name, _, _) in enumerate(_TASK)}
        for name, value in derived.items():
            object.__setattr__(self, name, value)

    @classmethod
    def of(cls, size: int) -> Layout:
        """The layout of an observation of ``size`` numbers."""
        if size < 7 or (size - 5) % 2:
            raise ObservationError(f"an observation has 2 n + 5 numbers (9 for two joints), got {size}")
        return cls((size - 5) // 2)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The observation space's lower and upper bounds."""
        joints = [np.inf] * (2 * self.n)
        return (np.array([-x for x in joints] + [lo for _, lo, _ in _TASK]),
                np.array(joints + [hi for _, _, hi in _TASK]))
