"""The MPC's optimisation problem: prediction, transcription, Gauss–Newton SQP, QPs.

Everything here is built once per controller (and per delay it plans with) and
then only evaluated:

- :func:`prediction_model`: one control period of the arm against the smooth
  wall (:func:`smooth_wall_force`), the CasADi twin of :mod:`fpctl.model`;
- :class:`ParameterLayout`: what each solve is told, by name;
- :func:`transcribe`: multiple shooting over the horizon, a
  :class:`Transcription` (decision vector, residuals, constraints, bounds);
- :func:`solvers`: for each iteration count, a :class:`Iterate` of
  :class:`GaussNewton` steps (one linearisation and one QP each, :func:`qp_solver`)
  or IPOPT (:func:`ipopt_solver`).

The functions take the controller's ``settings`` (an
:class:`~fpctl.controllers.mpc.MPCSettings`), the arm (:class:`~fpctl.model.ArmModel`)
and the task (:class:`~fpctl.config.Config`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from fpctl._io import captured_fd
from fpctl.config import Config
from fpctl.physics import semi_implicit_euler

__all__ = ["GaussNewton", "Iterate", "ParameterLayout", "Transcription", "ipopt_solver", "joint_speed_limit",
           "prediction_model", "qp_solver", "smooth_wall_force", "solvers", "transcribe"]


@dataclass(frozen=True)
class ParameterLayout:
    """The MPC problem's parameter vector, by name: what each solve is told, in order.

    ``x0`` the state now (q, v); ``y_star`` the target height; ``u_prev`` the torque
    commanded last (normalised); ``x_wall``, ``k_wall`` the wall's estimates;
    ``older`` the ``max_delay`` commands before the last, newest first; ``disturbance``
    the estimated joint-torque disturbance (N m). :meth:`split` names the parts of a
    CasADi or NumPy vector, :meth:`pack` builds one from them: the one place the
    offsets are written.

    Examples
    --------
    >>> lay = ParameterLayout(n=2, max_delay=1)
    >>> p = lay.pack(x0=[1, 2, 3, 4], y_star=0.26, u_prev=[0, 0], x_wall=0.7, k_wall=5000.0, older=[0, 0],
    ...              disturbance=[0.1, 0.2])
    >>> lay.size, float(lay.split(p)["k_wall"][0])
    (13, 5000.0)
    """

    n: int
    max_delay: int

    def parts(self) -> list[tuple[str, int]]:
        """The parts' names and lengths, in order."""
        n = self.n
        return [("x0", 2 * n), ("y_star", 1), ("u_prev", n), ("x_wall", 1), ("k_wall", 1),
                ("older", n * self.max_delay), ("disturbance", n)]

    @property
    def size(self) -> int:
        return sum(k for _, k in self.parts())

    def split(self, p: Any) -> dict[str, Any]:
        """The named parts of ``p`` (CasADi or NumPy, of length :attr:`size`), as slices."""
        out, at = {}, 0
        for name, k in self.parts():
            out[name] = p[at:at + k]
            at += k
        return out

    def pack(self, **parts: Any) -> np.ndarray:
        """The vector of the named parts (every one of :meth:`parts`, each of its length)."""
        missing = [name for name, _ in self.parts() if name not in parts]
        extra = set(parts) - {name for name, _ in self.parts()}
        if missing or extra:
            raise ValueError(f"ParameterLayout.pack: missing {missing}, unknown {sorted(extra)}")
        chunks = []
        for name, k in self.parts():
            v = np.atleast_1d(np.asarray(parts[name], dtype=float)).ravel()
            if v.size != k:
                raise ValueError(f"ParameterLayout.pack: {name} has {v.size} values, the layout {k}")
            chunks.append(v)
        return np.concatenate(chunks)


def _softplus(z: Any) -> Any:
    """``log(1 + e^z)`` without overflow, with finite derivatives everywhere."""
    import casadi as ca

    return ca.log1p(ca.exp(-ca.fabs(z))) + ca.fmax(z, 0)


#: Sharpness of the smooth ``max(1 + 3/2 α v_n, 0)`` of the smooth Hunt–Crossley law (dimensionless).
HC_FACTOR_SHARPNESS = 50.0


def smooth_wall_force(law: Any, beta: float, beta_v: float, x: Any, vx: Any, x_wall: Any = None,
                      stiffness: Any = None, plant_law: bool = False) -> Any:
    """The smooth wall law of the MPC's model (CasADi expression of ``x``, ``vx``): ``F_x`` and the gate.

    ``x_wall`` and ``stiffness`` (numbers or CasADi symbols) are where the model
    puts the wall and how stiff it makes it; default the law's own. The law is
    the paper's spring–damper; with ``plant_law`` and a Hunt–Crossley wall it is
    Hunt–Crossley's, ``k pen^n max(1 + 3/2 alpha v_n, 0)`` with the same smooth
    penetration and a smooth max, ``stiffness`` its ``k``.
    """
    import casadi as ca

    w = law.wall
    delta = x - (w.x if x_wall is None else x_wall)
    pen = _softplus(beta * delta) / beta
    gate = ca.exp(-_softplus(-beta * delta))  # the sigmoid, written so that it never forms inf / inf
    if plant_law and w.model == "hunt_crossley":
        k = w.hc_stiffness if stiffness is None else stiffness
        s = HC_FACTOR_SHARPNESS
        factor = _softplus(s * (1.0 + 1.5 * w.hc_alpha * vx)) / s
        return -(k * pen ** w.hc_exponent * factor), gate
    vpos = _softplus(beta_v * vx) / beta_v
    k = w.stiffness if stiffness is None else stiffness
    return -(k * pen + w.damping * gate * vpos), gate


def prediction_model(arm: Any, config: Config, settings: Any, plant_law: bool = False) -> tuple[Any, Any]:
    """One control period of the arm against the smooth wall, and the outputs at a state.

    Returns ``mpc_step(x, u, x_wall, k_wall, d) -> (x_next, F_x at every sub-step)``
    (semi-implicit Euler, like the plant; ``d`` an estimated joint-torque
    disturbance) and ``mpc_out(x, x_wall, k_wall) -> (p, ṗ, F_x, gate)``, with
    the wall where the controller estimates it and as stiff as it estimates it.
    ``plant_law``: the smooth law of ``config.wall``'s own law (:func:`smooth_wall_force`).
    """
    import casadi as ca

    from fpctl.contact import ContactLaw

    g, cfg = settings, config
    sym = arm.casadi()
    law = ContactLaw(cfg.wall)
    n = arm.nq
    h = cfg.task.dt / g.substeps
    tau_max = arm.effort_limit.copy()
    x = ca.SX.sym("x", 2 * n)
    u = ca.SX.sym("u", n)
    x_w, k_w = ca.SX.sym("x_wall"), ca.SX.sym("k_wall")
    dist = ca.SX.sym("d", n)  # an estimated joint-torque disturbance (N m): what the model misses

    def ee(q: Any, v: Any) -> tuple[Any, Any, Any, Any]:
        p = sym.fk(q)
        pdot = sym.J(q) @ v
        fx, gate = smooth_wall_force(law, g.beta, g.beta_v, p[0], pdot[0], x_w, k_w, plant_law)
        return p, pdot, fx, gate

    q, v = x[:n], x[n:]
    forces = []
    for _ in range(g.substeps):
        _, _, fx, _ = ee(q, v)
        forces.append(fx)
        a = sym.fd(q, v, u * tau_max + dist, ca.vertcat(fx, 0))
        q, v = semi_implicit_euler(q, v, a, h)  # as the plant (fpctl.physics)
    # The wall force at every sub-step of the interval: the safety constraint holds on all of them,
    # since an impact's damping spike comes and goes within one control period.
    step = ca.Function("mpc_step", [x, u, x_w, k_w, dist], [ca.vertcat(q, v), ca.vertcat(*forces)])
    p_, pd_, fx_, gate_ = ee(x[:n], x[n:])
    out = ca.Function("mpc_out", [x, x_w, k_w], [p_, pd_, fx_, gate_])
    return step, out


@dataclass(frozen=True)
class Transcription:
    """The multiple-shooting problem over the horizon (:func:`transcribe`).

    ``w`` the decision vector: the states of nodes 0..N (``2 n`` each), then the
    normalised torques of intervals 0..N-1 (``n`` each), then the slacks; ``P``
    the parameters (:class:`ParameterLayout`); ``r`` the least-squares residuals
    whose sum of squares is the cost; ``g`` the constraints. ``lbw``, ``ubw``,
    ``lbg``, ``ubg`` their bounds.
    """

    w: Any
    P: Any
    r: Any
    g: Any
    lbw: np.ndarray
    ubw: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    horizon: int
    n: int

    @property
    def nx(self) -> int:
        """How many of ``w``'s numbers are states."""
        return 2 * self.n * (self.horizon + 1)

    @property
    def nu(self) -> int:
        """How many are torques."""
        return self.n * self.horizon

    @property
    def nw(self) -> int:
        """The decision vector's length."""
        return len(self.lbw)

    def torques(self, w: np.ndarray) -> np.ndarray:
        """The plan's normalised torques, one row per interval."""
        return w[self.nx: self.nx + self.nu].reshape(self.horizon, self.n)

    def cold_start(self, x0: np.ndarray) -> np.ndarray:
        """A first guess: every node at the state ``x0``, no torque, no slack."""
        return np.concatenate([np.tile(x0, self.horizon + 1), np.zeros(self.nw - self.nx)])

    def shift(self, w: np.ndarray) -> np.ndarray:
        """The plan ``w`` one interval on (the last node and torque repeated, the slacks zero)."""
        X = w[: self.nx].reshape(self.horizon + 1, 2 * self.n)
        U = self.torques(w)
        X = np.vstack([X[1:], X[-1:]])
        U = np.vstack([U[1:], U[-1:]])
        return np.concatenate([X.ravel(), U.ravel(), np.zeros(self.nw - self.nx - self.nu)])


def joint_speed_limit(arm: Any, settings: Any) -> np.ndarray | None:
    """The joint speeds the plan keeps within (rad/s): ``joint_speed`` times the URDF's velocity limits."""
    frac = settings.joint_speed
    return frac * arm.speed_limits("mpc.joint_speed") if frac > 0.0 else None


def transcribe(arm: Any, config: Config, settings: Any, layout: ParameterLayout, model: tuple[Any, Any],
               delay: int = 0) -> Transcription:
    """Multiple shooting over the horizon of ``model`` (:func:`prediction_model`'s step and outputs).

    The parameters are laid out by ``layout``: the state now, the target height,
    the last commands, the wall's estimates and the disturbance. With ``delay``
    steps of actuator delay the torque acting in interval ``j`` is the command of
    ``delay`` steps before: the commands already sent for the first intervals,
    then the plan's.
    """
    import casadi as ca

    step, out = model
    g, cfg = settings, config
    n, N = arm.nq, g.horizon
    X = ca.SX.sym("X", 2 * n, N + 1)
    U = ca.SX.sym("U", n, N)
    # Slacks of the inequality constraints (force at each sub-step, speed envelope at each node): the
    # QP of every iteration stays feasible, whatever the linearisation point; violations cost w_slack.
    v_lim = joint_speed_limit(arm, g)
    n_v = n * N if v_lim is not None else 0  # slacks of the joint speed limits, at nodes 1..N
    S = ca.SX.sym("S", N * g.substeps + N + n_v)
    slack_f, slack_e = S[: N * g.substeps], S[N * g.substeps:N * g.substeps + N]
    slack_v = S[N * g.substeps + N:]
    D = g.max_delay
    P = ca.SX.sym("P", layout.size)
    part = layout.split(P)
    disturbance, y_star, u_prev = part["disturbance"], part["y_star"], part["u_prev"]
    x_wall, k_wall = part["x_wall"], part["k_wall"]
    older = [part["older"][n * i:n * (i + 1)] for i in range(D)]
    history = [u_prev, *older]  # history[i]: the command of i + 1 steps ago

    def applied(j: int) -> Any:
        """The torque acting in interval j: the command of ``delay`` steps before."""
        return U[:, j - delay] if j >= delay else history[delay - j - 1]

    f_star = cfg.task.target_force
    f_lim = -g.safety_fraction * cfg.wall.f_max
    res = []  # least-squares residuals: the cost is their sum of squares
    cons = [X[:, 0] - part["x0"]]
    lbg, ubg = [0.0] * (2 * n), [0.0] * (2 * n)
    for k in range(N):
        x_next, f_sub = step(X[:, k], applied(k), x_wall, k_wall, disturbance)
        cons += [x_next - X[:, k + 1], f_sub + slack_f[k * g.substeps:(k + 1) * g.substeps]]
        lbg += [0.0] * (2 * n) + [f_lim] * g.substeps
        ubg += [0.0] * (2 * n) + [ca.inf] * g.substeps
        # Effort as change of torque: a penalty on the torque itself would bias the steady force.
        res.append(np.sqrt(g.w_tau) * (U[:, k] - (u_prev if k == 0 else U[:, k - 1])))
    for k in range(1, N + 1):
        p, pd, fx, _gate = out(X[:, k], x_wall, k_wall)
        d = ca.fmax(x_wall - p[0], 0)
        root_gate = ca.exp(-0.5 * ca.log1p(ca.exp(-ca.fabs(g.beta * (p[0] - x_wall))))
                           - 0.5 * ca.fmax(-g.beta * (p[0] - x_wall), 0))  # sqrt(gate), stably
        res += [np.sqrt(g.w_y) * (p[1] - y_star), np.sqrt(g.w_F) * (fx - f_star), np.sqrt(g.w_d) * d,
                np.sqrt(g.w_v) * root_gate * pd[0]]
        if g.w_qdot > 0.0:  # (not built at 0, so that a shipped arm's problem is the same expression)
            res.append(np.sqrt(g.w_qdot) * X[n:, k])
        # The approach speed envelope: the solver's sub-steps are too coarse to see an impact's damping
        # spike, so the speed at which the wall can be met is bounded instead (d_c v <= 0.92 F_max
        # needs v <= 1.1 m/s).
        cons.append(pd[0] - g.envelope_rate * d - slack_e[k - 1])
        lbg.append(-ca.inf)
        ubg.append(g.v_impact)
        if v_lim is not None:  # -v_lim <= v <= v_lim, each side loosened by the same slack
            s_v = slack_v[(k - 1) * n:k * n]
            cons += [X[n:, k] - s_v, X[n:, k] + s_v]
            lbg += [-ca.inf] * n + list(-v_lim)
            ubg += list(v_lim) + [ca.inf] * n
    res.append(np.sqrt(g.w_slack) * S)
    w = ca.vertcat(ca.vec(X), ca.vec(U), S)
    nx, nu = X.numel(), U.numel()
    lbw = np.concatenate([np.full(nx, -np.inf), np.full(nu, -1.0), np.zeros(S.numel())])
    ubw = np.concatenate([np.full(nx, np.inf), np.full(nu, 1.0), np.full(S.numel(), np.inf)])
    return Transcription(w, P, ca.vertcat(*res), ca.vertcat(*cons), lbw, ubw, np.array(lbg), np.array(ubg), N, n)


def solvers(tr: Transcription, settings: Any) -> dict[int, Any]:
    """The problem's solvers, by iteration count (``max_iter`` and ``first_iter``).

    Each is an :class:`Iterate` of one shared :class:`GaussNewton` step, or, with
    ``solver = "ipopt"``, IPOPT on the whole NLP.
    """
    g = settings
    counts = sorted({g.max_iter, g.first_iter})
    if g.solver == "ipopt":
        import casadi as ca

        nlp = {"x": tr.w, "p": tr.P, "f": ca.sumsqr(tr.r), "g": tr.g}
        return {it: ipopt_solver(nlp, g, it) for it in counts}
    rti = gauss_newton(tr, g, g.solver[4:])
    return {it: Iterate(rti, it) for it in counts}


def gauss_newton(tr: Transcription, settings: Any, qp_plugin: str) -> GaussNewton:
    """One Gauss–Newton SQP iteration as one CasADi function: linearise, solve the QP, take the step.

    The Hessian is ``Jr^T Jr`` (positive semi-definite by construction) plus a
    Levenberg–Marquardt term ``mu I``, so no convexification is needed, as in acados'
    real-time iterations; ``mu`` also keeps the QP well conditioned and damps the step.
    """
    import casadi as ca

    w, r, gg = tr.w, tr.r, tr.g
    Jr = ca.jacobian(r, w)
    H = Jr.T @ Jr + settings.levenberg * ca.SX.eye(w.numel())
    grad = Jr.T @ r
    A = ca.jacobian(gg, w)
    lin = ca.Function("mpc_lin", [w, tr.P], [H, grad, A, gg, ca.sumsqr(r)])
    if settings.codegen:
        from fpctl._codegen import load_compiled

        try:
            lin = load_compiled(lin, "mpc_lin", lambda path: ca.external("mpc_lin", str(path)))
        except (RuntimeError, OSError) as exc:
            import warnings

            warnings.warn(f"fpctl mpc: code generation unavailable ({exc}); using CasADi's VM", stacklevel=2)
    plugins = [qp_plugin]
    if settings.backup_qp != "none" and settings.backup_qp != qp_plugin:
        plugins.append(settings.backup_qp)
    Hs, As = H.sparsity(), A.sparsity()
    return GaussNewton(lin, lambda: [qp_solver(pl, settings, Hs, As) for pl in plugins], tr.lbg, tr.ubg,
                       tr.lbw, tr.ubw)


def qp_solver(plugin: str, settings: Any, Hs: Any, As: Any) -> Any:
    """A CasADi ``conic`` solver of the QPs of sparsity ``Hs``, ``As``, each call bounded by ``qp_max_iter``."""
    import casadi as ca

    cap = settings.qp_max_iter  # every QP call is bounded by a count of its own iterations
    if plugin == "qrqp":
        opts = {"print_iter": False, "print_header": False, "error_on_fail": False, "max_iter": cap}
    elif plugin == "qpoases":
        opts = {"printLevel": "none", "error_on_fail": False, "nWSR": cap, "sparse": True}
    elif plugin == "proxqp":  # its default tolerance (1e-3) lets the torque bounds slip by 1e-5
        opts = {"error_on_fail": False, "proxqp": {"eps_abs": 1e-9, "eps_rel": 0.0, "verbose": False,
                                                   "max_iter": cap}}
    elif plugin == "daqp":
        opts = {"error_on_fail": False, "daqp": {"iter_limit": cap}}
    else:
        opts = {"error_on_fail": False, "warm_start_primal": True,
                "osqp": {"verbose": False, "eps_abs": 1e-7, "eps_rel": 1e-7, "max_iter": cap, "polish": True}}
    with captured_fd(1):  # qpOASES prints its licence banner to stdout for every solver it builds
        return ca.conic(f"mpc_qp_{plugin}", plugin, {"h": Hs, "a": As}, opts)


def ipopt_solver(nlp: dict, settings: Any, max_iter: int) -> Any:
    """IPOPT on the whole NLP, at most ``max_iter`` iterations (and ``max_cpu_time`` in real-time mode)."""
    import casadi as ca

    ipopt = {"print_level": 0, "max_iter": max_iter, "warm_start_init_point": "yes", "tol": 1e-6, "sb": "yes"}
    if settings.realtime:  # a time limit makes the result the machine's: real-time mode only
        ipopt["max_cpu_time"] = settings.max_cpu_time
    opts = {"print_time": False, "error_on_fail": False, "ipopt": ipopt}
    return ca.nlpsol("mpc", "ipopt", nlp, opts)


class GaussNewton:
    """One Gauss–Newton SQP iteration: linearise (one CasADi call), check, solve the QP, step.

    The QP goes to the first solver; if it fails, to the backup (``backups`` counts those);
    ``failures`` counts the iterations whose QP no solver solved (or whose linearisation
    was not finite).
    :meth:`renew` builds fresh QP solvers: active-set solvers keep their working set from
    call to call, so a new episode starts from none, and the same start gives the same rollout.
    """

    def __init__(self, lin: Any, make_qps: Any, lbg: np.ndarray, ubg: np.ndarray, lbw: np.ndarray,
                 ubw: np.ndarray) -> None:
        self.lin, self.make_qps = lin, make_qps
        self.lbg, self.ubg, self.lbw, self.ubw = lbg, ubg, lbw, ubw
        self.backups = 0
        self.failures = 0
        self.renew()

    def renew(self) -> None:
        self.qps = self.make_qps()

    def __call__(self, w: np.ndarray, p: np.ndarray) -> np.ndarray | None:
        H, grad, A, gv, _ = self.lin(w, p)
        gv = np.array(gv).ravel()
        if not (np.all(np.isfinite(gv)) and np.all(np.isfinite(np.array(grad)))
                and np.all(np.isfinite(H.nonzeros())) and np.all(np.isfinite(A.nonzeros()))):
            self.failures += 1
            return None
        for i, qp in enumerate(self.qps):
            try:
                sol = qp(h=H, g=grad, a=A, lba=self.lbg - gv, uba=self.ubg - gv, lbx=self.lbw - w, ubx=self.ubw - w)
            except RuntimeError:  # some plugins raise on a QP they cannot solve: the next solver tries it
                continue
            dw = np.array(sol["x"]).ravel()
            if qp.stats().get("success", False) and np.all(np.isfinite(dw)):  # qrqp can claim success on NaN
                self.backups += i > 0
                return w + dw
        self.failures += 1
        return None


class Iterate:
    """Up to ``n`` Gauss–Newton iterations, optionally within a time budget.

    Returns ``(w, over, done)``: the last good iterate, whether the budget stopped
    the iterations, and how many iterations ran. Without a budget (``math.inf``,
    the default mode) the ``n`` iterations always run, and the result depends on
    nothing but the inputs. An iteration whose QP fails ends the loop with the
    iterate before it (``None`` if it was the first).

    With a finite ``budget`` (real-time mode) the iterations also stop once
    ``budget`` seconds of the solving thread's CPU time are spent, and an iterate
    that ends after that is not used, except the first: one real-time iteration
    is the least work a step does, and a plan computed from the state now is a
    better answer than the last step's shifted (a machine that cannot do one
    within the control period is too slow for it, and ``over`` says so). CPU
    time rather than the wall clock, so that other processes on the machine
    change less; a slower or busier CPU still changes the rollout.
    """

    def __init__(self, step: GaussNewton, n: int) -> None:
        self.step, self.n = step, n

    def __call__(self, w: np.ndarray, p: np.ndarray,
                 budget: float = math.inf) -> tuple[np.ndarray | None, bool, int]:
        timed = math.isfinite(budget)
        start = time.thread_time() if timed else 0.0
        best = None
        for i in range(self.n):
            w = self.step(w, p)
            if w is None:
                return best, False, i + 1
            if timed and time.thread_time() - start > budget:
                return (w if best is None else best), True, i + 1
            best = w
        return best, False, self.n
