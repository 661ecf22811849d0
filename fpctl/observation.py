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

from dataclasses import dataclass

import numpy as np

from fpctl.errors import FpctlError

__all__ = ["Layout", "ObservationError"]


class ObservationError(FpctlError, ValueError):
    """An observation whose size fits no arm (``2 n + 5`` numbers, ``n >= 1``)."""


@dataclass(frozen=True)
class Layout:
    """The observation of an ``n``-joint arm: index of every quantity."""

    n: int

    def __post_init__(self) -> None:
        if not isinstance(self.n, int) or self.n < 1:
            raise ObservationError(f"an arm has at least one joint, got n = {self.n!r}")

    @classmethod
    def of(cls, size: int) -> Layout:
        """The layout of an observation of ``size`` numbers."""
        if size < 7 or (size - 5) % 2:
            raise ObservationError(f"an observation has 2 n + 5 numbers (9 for two joints), got {size}")
        return cls((size - 5) // 2)

    @property
    def size(self) -> int:
        return 2 * self.n + 5

    @property
    def q(self) -> slice:
        """Joint angles (rad)."""
        return slice(0, self.n)

    @property
    def v(self) -> slice:
        """Joint velocities over ``task.velocity_scale``."""
        return slice(self.n, 2 * self.n)

    @property
    def fx(self) -> int:
        """``F_x / F_max``."""
        return 2 * self.n

    @property
    def fy(self) -> int:
        """``F_y / F_max``."""
        return 2 * self.n + 1

    @property
    def y_err(self) -> int:
        """``clip(y* - y_ee, -1, 1)`` (m)."""
        return 2 * self.n + 2

    @property
    def d_wall(self) -> int:
        """``clip(x_wall - x_ee, 0, 1)`` (m)."""
        return 2 * self.n + 3

    @property
    def contact(self) -> int:
        """1 in contact, else 0."""
        return 2 * self.n + 4

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The observation space's lower and upper bounds."""
        inf = np.inf
        tail_low, tail_high = [-1.0, -1.0, -1.0, 0.0, 0.0], [1.0, 1.0, 1.0, 1.0, 1.0]
        return (np.array([-inf] * (2 * self.n) + tail_low), np.array([inf] * (2 * self.n) + tail_high))
