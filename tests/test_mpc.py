"""The NMPC: its model against Pinocchio and the paper's law, its plans, its fallback."""

from __future__ import annotations

import numpy as np
import pytest

from fpctl.config import Config
from fpctl.contact import ContactLaw
from fpctl.controllers import make
from fpctl.controllers.mpc import smooth_wall_force
from fpctl.env import ForcePositionEnv
from fpctl.physics import PinocchioStepper


@pytest.fixture(scope="module")
def mpc():
    return make("mpc")


def test_prediction_model_is_the_simulator_in_free_space():
    """With the simulator's sub-steps, one interval of the MPC model equals Pinocchio's step (no contact)."""
    cfg = Config()
    ctrl = make("mpc", cfg, settings={"substeps": cfg.task.substeps})
    env = ForcePositionEnv(cfg)
    ref = PinocchioStepper(env.arm, ContactLaw(cfg.wall), cfg.task.dt, cfg.task.substeps)
    rng = np.random.default_rng(0)
    for _ in range(50):
        q = env.arm.ik(rng.uniform(0.3, 0.6), rng.uniform(0.2, 0.7))
        v = rng.uniform(-2, 2, 2)
        u = rng.uniform(-1, 1, 2)
        ref.set_state(q, v)
        ref.step(u * ctrl.tau_max)
        x_next, _ = ctrl.step_fn(np.concatenate([q, v]), u)
        np.testing.assert_allclose(np.array(x_next).ravel(), np.concatenate([ref.q, ref.v]), atol=1e-9)


def test_smooth_law_matches_the_paper_away_from_the_kink():
    import casadi as ca

    law = ContactLaw()
    beta, beta_v = 2000.0, 2000.0
    x, vx = ca.SX.sym("x"), ca.SX.sym("vx")
    f = ca.Function("f", [x, vx], [smooth_wall_force(law, beta, beta_v, x, vx)[0]])
    rng = np.random.default_rng(1)
    for _ in range(500):
        # At least 5/beta from the kink, and below the 60 N clip, which the model leaves out (its
        # constraint keeps plans under 0.92 F_max): k 0.02 + d 0.3 = 55 N.
        delta = rng.choice([-1, 1]) * rng.uniform(5 / beta, 0.02)
        v = rng.choice([-1, 1]) * rng.uniform(5 / beta_v, 0.3)
        exact = law.force(0.72 + delta, 0.0, v, 0.0)[0]
        # Spring: k e^-5 / beta; damper: d e^-5 / beta_v, and the gate's e^-5 on d |v|.
        bound = 2000 * np.exp(-5) / beta + 50 * np.exp(-5) / beta_v + 50 * abs(v) * np.exp(-5) + 1e-12
        assert abs(float(f(0.72 + delta, v)) - exact) <= bound, (delta, v)


def test_one_solve_gives_a_feasible_plan(mpc):
    mpc.reset()
    env = ForcePositionEnv()
    obs, _ = env.reset(seed=1000)
    s = mpc.state(obs)
    x0 = np.concatenate([s.q, s.v])
    w, ok = mpc.solve(x0, 0.26)
    assert ok and w is not None
    n2, N = 4, mpc.settings.horizon
    X = w[: n2 * (N + 1)].reshape(N + 1, n2)
    U = w[n2 * (N + 1): n2 * (N + 1) + 2 * N].reshape(N, 2)
    slack = w[n2 * (N + 1) + 2 * N:]
    assert np.all(slack >= -1e-9)
    assert np.all(np.abs(U) <= 1 + 1e-9)
    np.testing.assert_allclose(X[0], x0, atol=1e-8)
    for k in range(N):
        x_next, f_sub = mpc.step_fn(X[k], U[k])
        np.testing.assert_allclose(np.array(x_next).ravel(), X[k + 1], atol=1e-5)  # dynamics hold
        assert np.all(np.array(f_sub) >= -0.92 * 60 - 1e-3)  # the safety constraint holds (slack ~ 0)


def test_forced_solver_failure_falls_back_without_raising():
    ctrl = make("mpc")
    env = ForcePositionEnv()
    obs, _ = env.reset(seed=1001)
    ctrl.reset()
    for _ in range(5):  # a normal start: there is a previous plan
        obs, *_ = env.step(ctrl.act(obs))

    def broken(*args, **kwargs):
        raise RuntimeError("forced failure")

    ctrl._solvers = {k: broken for k in ctrl._solvers}
    before = ctrl.failures
    for _ in range(3):
        a = ctrl.act(obs)
        assert np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1)
        obs, *_ = env.step(a)
    assert ctrl.failures == before + 3
    ctrl.reset()  # without a previous plan: gravity compensation
    a = ctrl.act(obs)
    np.testing.assert_allclose(a * ctrl.tau_max, ctrl.arm.G(ctrl.state(obs).q), atol=1e-9)
    assert ctrl.report()["count_solver_failures"] == before + 4


def test_mpc_reaches_loosened_targets():
    from fpctl.compare import evaluate

    res = evaluate("mpc", Config(), episodes=3)
    agg = res.aggregates
    assert agg["pos_error"].mean <= 0.02 and agg["force_error"].mean <= 0.15
    assert agg["contact_ratio"].mean >= 0.95 and agg["safety_steps"].mean == 0
    assert agg["solve_time_median"].n == 3  # solve times are recorded
    assert res.info["count_solver_failures"] >= 0
