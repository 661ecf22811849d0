"""The MPC as a controller: one solve per control step, warm-started, with a safe fallback.

:class:`MPC` builds its problem once (:mod:`~fpctl.controllers.mpc.problem`), runs
its estimators (:mod:`~fpctl.controllers.mpc.estimators`) on every observation,
packs what they found into the problem's parameters, solves, and applies the
plan's first torque. A step whose solve fails applies the last good plan shifted
by one interval (or gravity compensation without one).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from fpctl.controllers.base import Controller
from fpctl.controllers.mpc.estimators import DelayDetector, DisturbanceObserver, ForceIntegral, WallObserver
from fpctl.controllers.mpc.problem import Iterate, ParameterLayout, prediction_model, solvers, transcribe
from fpctl.controllers.mpc.settings import MPCSettings

__all__ = ["MPC"]


class MPC(Controller):
    """Multiple-shooting NMPC with a smooth contact model, warm-started, with a safe fallback."""

    name = "mpc"
    Settings = MPCSettings
    returns_torque = True
    optimises = True
    tares_force = True
    search_method = ("cost weights and the approach envelope searched by differential evolution (scipy, seed 0) on "
                     "training starts; horizon, sub-steps, smoothing and solver as set in "
                     "fpctl.controllers.mpc.MPCSettings")
    weighted_settings = ("w_y", "w_F")
    #: Whether the prediction uses the contact law of the wall it plans against (else the paper's, whatever
    #: the wall: what the controller is told of is the paper's task).
    plans_plant_law = False

    @classmethod
    def search_space(cls) -> dict[str, tuple[float, float]]:
        """The cost weights of height, force and distance, and the approach envelope."""
        return {"w_y": (100.0, 3000.0), "w_d": (100.0, 3000.0), "w_F": (0.1, 2.0), "v_impact": (0.2, 0.7),
                "envelope_rate": (10.0, 40.0)}

    @classmethod
    def settings_for_weight(cls, settings: MPCSettings, w_p: float) -> MPCSettings:
        """The tuned cost weights rescaled: ``w_y · w_p / 0.5`` and ``w_F · (1 - w_p) / 0.5``, so that
        ``w_p = 0.5`` (the task's) is the tuning itself."""
        return replace(settings, w_y=settings.w_y * w_p / 0.5, w_F=settings.w_F * (1.0 - w_p) / 0.5)

    def _setup(self) -> None:
        """The counters over all episodes, the problem and the estimators. On a wall of another law
        (``wall.model``) the prediction still uses the paper's: a model mismatch, not an error."""
        self.failures = 0
        self.steps = 0
        self.budget_hits = 0  # solves stopped by their time budget (time_budget, cold_time_budget, max_cpu_time)
        self.iterations = 0  # Gauss-Newton iterations (QP solves) over all steps
        self.most_step_iterations = 0  # the most iterations one step took
        self.delay = 0  # the delay the plan assumes (control steps); reset per episode
        #: The task the problem is built for: the nominal one (an oracle's is the plant's wall).
        self.model_config = getattr(self, "model_config", self.config)
        self._build()
        g, cfg, n = self.settings, self.model_config, self.arm.nq
        self.wall_observer = WallObserver(cfg.wall, g)
        self.delay_detector = DelayDetector(self.step_fn, n, g)
        self.disturbance = DisturbanceObserver(n, g.disturbance_observer, cfg.task.dt)
        self.force_integral = ForceIntegral(n, cfg.task.target_force, cfg.task.dt, g)

    # -- the optimisation problem, built once ---------------------------------

    def _build(self) -> None:
        """The problem, once: the prediction model, its transcription over the horizon, the solvers."""
        import casadi as ca

        #: The parameter vector's layout (:class:`~fpctl.controllers.mpc.ParameterLayout`).
        self.parameter_layout = ParameterLayout(self.arm.nq, self.settings.max_delay)
        self._model = prediction_model(self.arm, self.model_config, self.settings, plant_law=self.plans_plant_law)
        step, out = self._model
        # The prediction model with the nominal wall, for inspection, tests and the delay detector.
        x, u = ca.SX.sym("x", 2 * self.arm.nq), ca.SX.sym("u", self.arm.nq)
        x_w, k_w = self.model_config.wall.x, self.model_config.wall.stiffness
        self.step_fn = ca.Function("mpc_step_nominal", [x, u], list(step(x, u, x_w, k_w, ca.DM.zeros(self.arm.nq))))
        self.out_fn = ca.Function("mpc_out_nominal", [x], list(out(x, x_w, k_w)))
        self._problems: dict[int, dict[int, Any]] = {}
        self._solvers = self._problem(0)

    def _problem(self, delay: int) -> dict[int, Any]:
        """The solvers (by iteration count) of the problem that assumes ``delay`` steps of actuator delay.

        Built on first use: one per delay the controller meets, each compiled once and cached.
        """
        if delay not in self._problems:
            tr = transcribe(self.arm, self.model_config, self.settings, self.parameter_layout, self._model, delay)
            #: The problem's decision vector and bounds (:class:`~fpctl.controllers.mpc.Transcription`; every
            #: delay's has the same layout).
            self.transcription = tr
            self._problems[delay] = solvers(tr, self.settings)
        return self._problems[delay]

    # -- per episode and per step ------------------------------------------------

    def _reset(self) -> None:
        for problem in self._problems.values():
            for solver in problem.values():
                if isinstance(solver, Iterate):
                    solver.step.renew()
        if self.delay != 0:  # the last episode switched to a delayed problem
            self._solvers = self._problem(0)
        self._u_prev = np.zeros(self.arm.nq)
        D = self.settings.max_delay
        self._commands = [np.zeros(self.arm.nq) for _ in range(D + 1)]  # newest first, normalised
        self.delay = 0  # the delay the plan assumes (control steps)
        self._x_last: np.ndarray | None = None
        for estimator in (self.wall_observer, self.delay_detector, self.disturbance, self.force_integral):
            estimator.reset()
        self._plan_wall: tuple[float, float] | None = None
        self._w = None
        self._lam_g = None
        self._lam_w = None

    def report(self) -> dict[str, Any]:
        """Counters for ``fpctl compare``, over all steps: steps whose solve failed (the fallback acted), QPs
        that no solver solved, QPs the backup solved, solves stopped by their time budget (real-time mode),
        steps, Gauss–Newton iterations, and the most iterations of one step."""
        # Each problem's iteration counts share one Gauss-Newton step: count each step once.
        steps = list({id(s.step): s.step for p in self._problems.values() for s in p.values()
                      if isinstance(s, Iterate)}.values())
        return {"count_solver_failures": self.failures, "count_qp_failures": sum(s.failures for s in steps),
                "count_qp_backups": sum(s.backups for s in steps),
                "count_budget_hits": self.budget_hits, "count_steps": self.steps,
                "count_iterations": self.iterations, "most_step_iterations": self.most_step_iterations}

    def _fallback(self, x0: np.ndarray) -> np.ndarray:
        """The shifted previous plan's next torque, or gravity compensation without one."""
        if self._w is not None:
            U = self.transcription.torques(self._w)
            u = U[1] if len(U) > 1 else U[0]
            self._w = self.transcription.shift(self._w)
            return u * self.tau_max
        return self.arm.G(x0[: self.arm.nq])

    def solve(self, x0: np.ndarray, y_star: float, x_wall: float | None = None,
              k_wall: float | None = None) -> tuple[np.ndarray | None, bool]:
        """One NMPC solve from state ``x0`` = (q, v), the wall at ``x_wall`` with stiffness ``k_wall``
        (default: the nominal ones); returns (w, success)."""
        tr = self.transcription
        first = self._w is None
        w0 = tr.cold_start(x0) if first else tr.shift(self._w)
        solver = self._solvers[self.settings.first_iter if first else self.settings.max_iter]
        budget = math.inf
        if self.settings.realtime:
            budget = self.settings.cold_time_budget if first else self.settings.time_budget
        x_wall = self.model_config.wall.x if x_wall is None else x_wall
        k_wall = self.model_config.wall.stiffness if k_wall is None else k_wall
        D = self.settings.max_delay
        p = self.parameter_layout.pack(x0=x0, y_star=y_star, u_prev=self._u_prev, x_wall=x_wall, k_wall=k_wall,
                                       older=np.concatenate([np.zeros(0), *self._commands[1:D + 1]]),
                                       disturbance=self.disturbance.value + self.force_integral.tau)
        try:
            if isinstance(solver, Iterate):
                w, over, done = solver(w0, p, budget)
                self.budget_hits += over
                self.iterations += done
                self.most_step_iterations = max(self.most_step_iterations, done)
                ok = w is not None
                if w is None:
                    return None, False
            else:
                args = {"x0": w0, "p": p, "lbx": tr.lbw, "ubx": tr.ubw, "lbg": tr.lbg, "ubg": tr.ubg}
                if self._lam_g is not None and not first:
                    args["lam_g0"], args["lam_x0"] = self._lam_g, self._lam_w
                sol = solver(**args)
                w = np.array(sol["x"]).ravel()
                stats = solver.stats()
                ok = bool(stats.get("success")) or stats.get("return_status") in (
                    "Maximum_Iterations_Exceeded", "Maximum_CpuTime_Exceeded")
                self.budget_hits += stats.get("return_status") == "Maximum_CpuTime_Exceeded"
                self._lam_g, self._lam_w = np.array(sol["lam_g"]).ravel(), np.array(sol["lam_x"]).ravel()
        except RuntimeError:
            return None, False
        if not np.all(np.isfinite(w)):
            return None, False
        return w, ok

    def _act(self, obs: np.ndarray) -> np.ndarray:
        s = self.state(obs)
        n = self.arm.nq
        x0 = np.concatenate([s.q, s.v])
        p = self.arm.fk(s.q)
        y_star = float(p[1] + s.y_err)
        self.steps += 1
        if self.delay_detector.detecting:
            delay = self.delay_detector.update(self._x_last, x0, self._commands, s.d_wall, self.delay)
            if delay is not None:
                self.delay = delay
                self._solvers = self._problem(delay)
                self._w = None  # the new problem starts cold (its first solve iterates first_iter times)
        elif self.settings.disturbance_observer > 0.0 and self._x_last is not None and self._plan_wall is not None:
            self.disturbance.update(self._model[0], self.arm.M(x0[:n]), self._x_last, self._commands[self.delay],
                                    self._plan_wall, self.disturbance.value + self.force_integral.tau, x0)
        J = self.arm.J(s.q)
        wall = self.wall_observer.update(s, float(p[0]), float(J[0] @ s.v))
        if s.contact and self.settings.force_integral > 0.0:
            self.force_integral.update(s.F_x, J)
        self._plan_wall = wall
        w, ok = self.solve(x0, y_star, *wall)
        if w is None or not ok:
            self.failures += 1
            tau = self._fallback(x0)
        else:
            self._w = w
            tau = self.transcription.torques(w)[0] * self.tau_max
        self._u_prev = np.clip(tau / self.tau_max, -1.0, 1.0)
        self._commands = [self._u_prev.copy(), *self._commands[:-1]]
        self._x_last = x0
        return tau
