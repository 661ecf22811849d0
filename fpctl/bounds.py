r"""Physical limits of the task: how early can any controller touch the wall?

The contact ratio of an episode cannot exceed the fraction of the episode left
after the earliest possible arrival at the wall. That arrival time is the answer
of a *minimum-time* optimal control problem from the episode's start, at rest,
with the arm's torque limits and its free-space dynamics (the same CasADi twin of
the Pinocchio model that the MPC uses)::

    min T   s.t.   q̇ = v,  M(q) v̇ + C(q, v) + G(q) = τ − d v,   |τ_i| ≤ τ_max,i,
                   x_ee(T) = x_wall,  q(0) = q0,  v(0) = 0.

The torque is free to change at any instant (the environment holds it for 10 ms),
and no impact or safety limit is imposed, so ``T*`` is a lower bound on the first
contact time of *every* controller, and

    contact_ratio ≤ 1 − (ceil(T* / dt) − 1) / n_steps

(the step during which the wall is reached can at best already count as in
contact). On an arm with drives (``actuator.speed_limit``) the joint speeds are
bounded too, :math:`|v_i| \le \rho\,\bar v_i` with the URDF's velocity limits
:math:`\bar v_i`: by default :math:`\rho = 1.1`, where the drives brake with
the full effort limit, so the bound stays above what a controller reaches with
the speeds the drives let through (a joint dragged past 110 % by the others'
reactions is not covered: the bound is then one on controllers that keep
within it). :func:`contact_ratio_bound` evaluates this bound over the evaluation
protocol's starts (task §7).

>>> from fpctl.bounds import min_time_to_wall
>>> round(min_time_to_wall(seed=1000), 3)  # doctest: +SKIP
0.13
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from fpctl.config import Config
from fpctl.physics import DRIVE_BAND

__all__ = ["DRIVES_SPEED_FRACTION", "ContactBound", "contact_ratio_bound", "min_time_to_wall"]


@dataclass(frozen=True)
class ContactBound:
    """The earliest-contact bound over a set of episode starts.

    Attributes
    ----------
    seeds : tuple of int
        The reset seeds of the starts.
    min_time : numpy.ndarray
        ``T*`` per start (s), the minimum time to reach the wall.
    contact_ratio : numpy.ndarray
        The upper bound on each episode's contact ratio.
    """

    seeds: tuple[int, ...]
    min_time: np.ndarray
    contact_ratio: np.ndarray

    @property
    def mean_contact_ratio(self) -> float:
        """The bound on the protocol's mean contact ratio."""
        return float(np.mean(self.contact_ratio))


def _start(config: Config, seed: int) -> np.ndarray:
    from fpctl.env import ForcePositionEnv

    env = ForcePositionEnv(config=config, backend="pinocchio")
    obs, _ = env.reset(seed=seed)
    return np.array(obs[env.layout.q], dtype=float)


#: Joint speeds of the bound on an arm with drives, as a fraction of the URDF's velocity limits: where the
#: drives' brake reaches the effort limit (:data:`fpctl.physics.DRIVE_BAND`).
DRIVES_SPEED_FRACTION = 1.0 + DRIVE_BAND


def _rk4(f: Any, x: Any, u: Any, h: Any, steps: int = 4) -> Any:
    """The state after ``h`` of ``x' = f(x, u)``, ``u`` held: ``steps`` classical Runge–Kutta steps."""
    hs = h / steps
    for _ in range(steps):
        k1 = f(x, u)
        k2 = f(x + hs / 2 * k1, u)
        k3 = f(x + hs / 2 * k2, u)
        k4 = f(x + hs * k3, u)
        x = x + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def min_time_to_wall(seed: int | None = None, config: Config | None = None, q0: np.ndarray | None = None,
                     intervals: int = 60, max_impact_speed: float | None = None,
                     joint_speed: float | None = None) -> float:
    """Minimum time (s) for the end effector to reach the wall from rest.

    Parameters
    ----------
    seed : int, optional
        Start of ``env.reset(seed=seed)`` (curriculum off). Exactly one of
        ``seed`` and ``q0`` is given.
    config : Config, optional
        Task configuration (default: the task's defaults).
    q0 : array_like, optional
        Joint angles (rad) of the start, at rest.
    intervals : int
        Multiple-shooting intervals (each integrated with 4 RK4 steps).
    max_impact_speed : float, optional
        If given (m/s), the end effector must arrive no faster than this (e.g.
        ``0.92 F_max / d_c`` for an arrival whose damping force alone stays
        under the safety limit).
    joint_speed : float, optional
        Bound the joint speeds by this fraction of the URDF's velocity limits
        (0: no bound). Default: :data:`DRIVES_SPEED_FRACTION` on an arm with
        ``actuator.speed_limit``, else no bound.

    Notes
    -----
    The problem is non-convex; it is solved from several initial guesses
    (durations 0.1, 0.2 and 0.4 s) and the best local optimum is returned.

    Returns
    -------
    float
        ``T*`` in seconds.

    Raises
    ------
    RuntimeError
        If IPOPT does not converge.
    """
    import casadi as ca

    from fpctl.model import arm_from_config

    cfg = config or Config()
    if (seed is None) == (q0 is None):
        raise ValueError("min_time_to_wall: give exactly one of seed and q0")
    q_start = _start(cfg, seed) if q0 is None else np.asarray(q0, dtype=float)
    arm = arm_from_config(cfg)
    tw = arm.casadi()
    n, tau_max = arm.nq, arm.effort_limit
    x_wall = cfg.wall.x

    opti = ca.Opti()
    X = opti.variable(2 * n, intervals + 1)
    U = opti.variable(n, intervals)
    T = opti.variable()
    h = T / intervals

    def f(x, u):
        return ca.vertcat(x[n:], tw.fd(x[:n], x[n:], u, ca.DM.zeros(2)))

    for k in range(intervals):
        opti.subject_to(X[:, k + 1] == _rk4(f, X[:, k], U[:, k], h))
        opti.subject_to(opti.bounded(-tau_max, U[:, k], tau_max))
    rho = (DRIVES_SPEED_FRACTION if cfg.actuator.speed_limit else 0.0) if joint_speed is None else joint_speed
    if rho > 0.0:
        v_max = rho * arm.speed_limits("joint_speed")
        for k in range(1, intervals + 1):
            opti.subject_to(opti.bounded(-v_max, X[n:, k], v_max))
    opti.subject_to(X[:, 0] == ca.vertcat(q_start, np.zeros(n)))
    opti.subject_to(tw.fk(X[:n, -1])[0] == x_wall)
    opti.subject_to(opti.bounded(0.01, T, 5.0))
    if max_impact_speed is not None:
        xdot = (tw.J(X[:n, -1]) @ X[n:, -1])[0]
        opti.subject_to(xdot <= max_impact_speed)
    opti.minimize(T)

    # Initial guess: a straight-line joint interpolation to the IK of the wall
    # point at the start's height.
    p0 = np.asarray(arm.fk(q_start))
    try:
        q_end = arm.ik(x_wall, float(p0[1]), elbow="up")
    except Exception:  # noqa: BLE001 - any reachable guess will do
        q_end = q_start
    s = np.linspace(0, 1, intervals + 1)
    opti.set_initial(X[:n, :], np.outer(q_start, 1 - s) + np.outer(q_end, s))
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", "max_iter": 500, "tol": 1e-10})
    best = math.inf
    for t_guess in (0.1, 0.2, 0.4):
        opti.set_initial(T, t_guess)
        opti.set_initial(U, 0.0)
        try:
            best = min(best, float(opti.solve().value(T)))
        except RuntimeError:
            continue
    if not math.isfinite(best):
        raise RuntimeError(f"min_time_to_wall: IPOPT did not converge from q0={q_start} from any initial guess")
    return best


def contact_ratio_bound(seeds: range | list[int] | None = None, config: Config | None = None,
                        max_impact_speed: float | None = None, intervals: int = 60,
                        joint_speed: float | None = None) -> ContactBound:
    """Upper bound on the contact ratio of any controller, per evaluation start.

    Parameters
    ----------
    seeds : iterable of int, optional
        Reset seeds (default: task §7's, ``1000 … 1029``).
    config : Config, optional
        Task configuration (default: the task's defaults).
    max_impact_speed, intervals, joint_speed
        Passed to :func:`min_time_to_wall`.

    Returns
    -------
    ContactBound
    """
    cfg = config or Config()
    seeds = tuple(range(1000, 1030) if seeds is None else seeds)
    dt = cfg.task.dt
    n_steps = cfg.task.n_steps
    times = np.array([min_time_to_wall(seed=s, config=cfg, max_impact_speed=max_impact_speed, intervals=intervals,
                                       joint_speed=joint_speed) for s in seeds])
    ratio = np.array([1.0 - (max(math.ceil(t / dt - 1e-9), 1) - 1) / n_steps for t in times])
    return ContactBound(seeds, times, ratio)
