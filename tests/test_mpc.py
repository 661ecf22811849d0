"""The NMPC: its model against Pinocchio and the paper's law, its plans, its fallback."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from fpctl.config import Config
from fpctl.contact import ContactLaw
from fpctl.controllers import make
from fpctl.controllers.mpc import Iterate, smooth_wall_force
from fpctl.cpu import slow_clocks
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


# -- results that do not depend on the machine -----------------------------------------

def _episode_actions(ctrl, seed: int = 1000, steps: int = 150) -> np.ndarray:
    env = ForcePositionEnv(ctrl.config)
    obs, _ = env.reset(seed=seed)
    ctrl.reset()
    actions = []
    for _ in range(steps):
        a = ctrl.act(obs)
        actions.append(a)
        obs, *_ = env.step(a)
    return np.array(actions)


def test_the_default_rollout_does_not_depend_on_the_clock():
    """By default a step's work is a count: the same actions to the bit on a machine ten times slower."""
    real = _episode_actions(make("mpc"))
    with slow_clocks(10.0):
        slow = make("mpc")
        actions = _episode_actions(slow)
    np.testing.assert_array_equal(actions, real)
    assert slow.report()["count_budget_hits"] == 0


@pytest.fixture
def slow_machine():
    """This machine as one ten times slower (every clock of ``time`` ten times fast), for one test."""
    with slow_clocks(10.0):
        yield


def test_real_time_mode_on_a_slow_machine_holds_the_wall(slow_machine):
    """Real-time mode with every clock ten times fast (the shipped 5 ms budget then holds about one iteration):
    no failure cascade, every step within its iteration counts, the wall pressed at 15 N."""
    ctrl = make("mpc", settings={"realtime": True, "max_iter": 3})
    env = ForcePositionEnv(ctrl.config)
    obs, _ = env.reset(seed=1000)
    ctrl.reset()
    forces = []
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(ctrl.act(obs))
        forces.append(info["F_x"])
        done = terminated or truncated
    r = ctrl.report()
    assert r["count_solver_failures"] == 0 and r["count_qp_failures"] == 0
    assert r["count_budget_hits"] > 0  # the budget did act
    assert r["most_step_iterations"] <= max(ctrl.settings.first_iter, 3)
    assert r["count_iterations"] <= r["count_steps"] * 3 + ctrl.settings.first_iter
    assert abs(np.mean(forces[-100:]) - env.config.task.target_force) < 0.5


@pytest.mark.parametrize("solver", ["rti_proxqp", "rti_daqp", "rti_qpoases"])
def test_every_qp_solver_solves_the_first_steps(solver):
    """Each of the solvers that solve this problem's QPs, alone (no backup), on the first steps of an episode:
    its counters say it solved every QP, with one iteration a step after the cold solve."""
    ctrl = make("mpc", settings={"solver": solver, "backup_qp": "none"})
    steps = 25
    actions = _episode_actions(ctrl, steps=steps)
    r = ctrl.report()
    assert np.all(np.isfinite(actions))
    assert r["count_solver_failures"] == 0 and r["count_qp_failures"] == 0 and r["count_qp_backups"] == 0
    assert r["count_iterations"] == ctrl.settings.first_iter + (steps - 1) * ctrl.settings.max_iter


@pytest.mark.parametrize("solver", ["rti_qrqp", "rti_osqp"])
def test_the_weaker_qp_solvers_fail_some_qps_and_the_backup_solves_them(solver):
    """qrqp and OSQP alone fail some of this problem's QPs (the counters say so, and those steps fall back);
    with the DAQP backup no QP is left unsolved."""
    alone = make("mpc", settings={"solver": solver, "backup_qp": "none"})
    _episode_actions(alone, steps=25)
    r = alone.report()
    assert r["count_qp_failures"] > 0 and r["count_solver_failures"] > 0
    backed = make("mpc", settings={"solver": solver, "backup_qp": "daqp"})
    _episode_actions(backed, steps=25)
    r = backed.report()
    assert r["count_qp_failures"] == 0 and r["count_solver_failures"] == 0 and r["count_qp_backups"] > 0


def test_a_failed_qp_goes_to_the_backup_within_the_step():
    """A primary QP solver that fails every QP: DAQP answers in the same iteration, and no step falls back."""
    ctrl = make("mpc", settings={"solver": "rti_proxqp", "backup_qp": "daqp"})
    step = ctrl._solvers[ctrl.settings.max_iter].step

    class Refusing:  # a primary QP solver that fails every QP
        def __call__(self, **kwargs):
            return {"x": np.full(ctrl.transcription.nw, np.nan)}

        def stats(self):
            return {"success": False}

    real_qps = step.make_qps
    step.make_qps = lambda: [Refusing(), *real_qps()[1:]]
    _episode_actions(ctrl, steps=10)  # reset() renews the QP solvers: the refusing one comes first
    r = ctrl.report()
    assert r["count_solver_failures"] == 0 and r["count_qp_failures"] == 0
    assert r["count_qp_backups"] == r["count_iterations"] > 0


def test_a_failed_step_warm_starts_the_next_from_the_last_good_plan_shifted():
    """The step after a failure starts from the last good plan shifted twice (once per step), never from the
    failed iterate."""
    ctrl = make("mpc")
    env = ForcePositionEnv()
    obs, _ = env.reset(seed=1002)
    ctrl.reset()
    for _ in range(5):
        obs, *_ = env.step(ctrl.act(obs))
    good = ctrl._w.copy()
    solvers = ctrl._solvers
    seen = []

    class Failing(Iterate):
        def __call__(self, w, p, budget=math.inf):
            return None, False, 1

    class Spy(Iterate):
        def __call__(self, w, p, budget=math.inf):
            seen.append(w.copy())
            return super().__call__(w, p, budget)

    ctrl._solvers = {k: Failing(s.step, s.n) for k, s in solvers.items()}
    obs, *_ = env.step(ctrl.act(obs))
    assert ctrl.failures == 1
    ctrl._solvers = {k: Spy(s.step, s.n) for k, s in solvers.items()}
    ctrl.act(obs)
    assert ctrl.failures == 1
    np.testing.assert_array_equal(seen[0], ctrl.transcription.shift(ctrl.transcription.shift(good)))


_ARMS = {
    "planar_2dof": lambda: Config(),
    "planar_3dof": lambda: Config().with_overrides({"arm.urdf": "planar_3dof"}),
    "ur5": lambda: Config.from_toml(Path(__file__).resolve().parent.parent / "fpctl" / "tasks" / "ur5.toml"),
}


def _nominal_episodes(arm: str, episodes: int):
    from fpctl.compare import evaluate

    cfg = _ARMS[arm]()
    res = evaluate("mpc", cfg, episodes=episodes)
    s = res.info["settings"]
    assert res.info["count_solver_failures"] == 0 and res.info["count_qp_failures"] == 0, res.info
    assert res.info["count_budget_hits"] == 0
    assert res.info["most_step_iterations"] <= max(s["first_iter"], s["max_iter"])
    assert res.info["count_iterations"] <= res.info["count_steps"] * s["max_iter"] + episodes * s["first_iter"]
    return res


@pytest.mark.parametrize("arm", sorted(_ARMS))
def test_nominal_episodes_on_every_shipped_arm_solve_every_qp(arm):
    """Two nominal episodes per shipped arm with its shipped settings: no QP failed, every step within its
    iteration counts."""
    res = _nominal_episodes(arm, 2)
    assert res.aggregates["contact_ratio"].mean >= 0.9


@pytest.mark.slow
@pytest.mark.parametrize("arm", sorted(_ARMS))
def test_the_evaluation_protocol_on_every_shipped_arm_solves_every_qp(arm):
    """The 30 evaluation episodes per shipped arm: no QP failed, and the arm's targets are met."""
    a = _nominal_episodes(arm, 30).aggregates
    assert a["contact_ratio"].mean >= 0.95 and a["force_error"].mean <= 0.1 and a["safety_steps"].mean == 0


def test_fpctl_compare_on_a_simulated_slow_machine_writes_the_same_summary(tmp_path):
    """``fpctl compare --controllers mpc`` in processes (two workers) whose clocks all run ten times fast:
    the same summary.json metrics as on the real clock, and no QP failed."""
    import json
    import os
    import subprocess
    import sys

    root = Path(__file__).resolve().parent.parent
    summaries = []
    for label, extra in (("real", {}), ("slow", {"PYTHONPATH": str(root / "benchmarks" / "slow_machine"),
                                                 "FPCTL_SLOW_CLOCK": "10"})):
        out = tmp_path / label
        env = os.environ | extra
        subprocess.run([sys.executable, "-m", "fpctl.cli", "compare", "--controllers", "mpc", "--episodes", "2",
                        "--workers", "2", "--quiet", "--out", str(out)], check=True, env=env, capture_output=True)
        summaries.append(json.loads((out / "summary.json").read_text())["controllers"]["mpc"])
    real, slow = summaries
    for metric, agg in real["aggregates"].items():
        if not metric.startswith("solve_time"):  # the one thing a clock measures
            assert slow["aggregates"][metric] == agg, metric
    assert real["aggregates"]["solve_time_median"]["mean"] < slow["aggregates"]["solve_time_median"]["mean"]
    for info in (real["info"], slow["info"]):
        assert info["count_qp_failures"] == 0 and info["count_solver_failures"] == 0
        assert info["most_step_iterations"] == real["info"]["settings"]["first_iter"]  # a maximum, not a sum


def test_each_solve_is_told_its_state_wall_commands_and_disturbance_by_one_named_layout():
    """The parameter vector of every solve, read back by the layout that the problem was built with: the state
    the step starts from, the nominal wall, the commands already sent (newest first) and the disturbance
    estimate, each where the transcription reads it."""
    from fpctl.controllers.mpc import ParameterLayout

    ctrl = make("mpc", settings={"max_delay": 2})
    lay = ctrl.parameter_layout
    assert lay == ParameterLayout(2, 2) and lay.size == 2 * 2 + 1 + 2 + 2 + 2 * 2 + 2
    env = ForcePositionEnv()
    obs, _ = env.reset(seed=1001)
    ctrl.reset()
    for _ in range(4):
        obs, *_ = env.step(ctrl.act(obs))
    seen = []

    class Spy(Iterate):
        def __call__(self, w, p, budget=math.inf):
            seen.append(p.copy())
            return super().__call__(w, p, budget)

    ctrl._solvers = {k: Spy(s.step, s.n) for k, s in ctrl._solvers.items()}
    q, v = np.array(env.unwrapped._stepper.q), np.array(env.unwrapped._stepper.v)  # sensed without noise
    commands = [c.copy() for c in ctrl._commands]
    d = ctrl.disturbance.value + ctrl.force_integral.tau
    ctrl.act(obs)
    part = lay.split(seen[-1])
    np.testing.assert_allclose(part["x0"], np.concatenate([q, v]), rtol=0, atol=1e-12)
    assert part["y_star"][0] == pytest.approx(ctrl.config.task.target_y)
    assert part["x_wall"][0] == ctrl.config.wall.x and part["k_wall"][0] == ctrl.config.wall.stiffness
    np.testing.assert_array_equal(part["u_prev"], commands[0])
    np.testing.assert_array_equal(part["older"], np.concatenate(commands[1:3]))
    np.testing.assert_array_equal(part["disturbance"], d)
    with pytest.raises(ValueError, match="missing \\['disturbance'\\]"):
        lay.pack(x0=np.zeros(4), y_star=0.2, u_prev=np.zeros(2), x_wall=0.7, k_wall=1.0, older=np.zeros(4))
    with pytest.raises(ValueError, match="older has 2 values, the layout 4"):
        lay.pack(x0=np.zeros(4), y_star=0.2, u_prev=np.zeros(2), x_wall=0.7, k_wall=1.0, older=np.zeros(2),
                 disturbance=np.zeros(2))


# -- the oracle: the MPC told each episode's plant --------------------------------------------------------------


def test_the_smooth_hunt_crossley_law_matches_the_plants_away_from_the_kink():
    """What the oracle plans with on a Hunt–Crossley wall: the plant's law, smoothed at the contact."""
    import casadi as ca

    from fpctl.config import WallConfig

    law = ContactLaw(WallConfig(model="hunt_crossley", hc_stiffness=3000.0))
    beta = 2000.0
    x, vx = ca.SX.sym("x"), ca.SX.sym("vx")
    f = ca.Function("f", [x, vx], [smooth_wall_force(law, beta, beta, x, vx, plant_law=True)[0]])
    rng = np.random.default_rng(2)
    for _ in range(300):
        delta, v = rng.uniform(5 / beta, 0.02), rng.uniform(-0.5, 0.5)
        exact = law.force(0.72 + delta, 0.0, v, 0.0)[0]
        # The smooth penetration differs by at most e^-5 / beta (relative to delta: n times that), the
        # factor's smooth max by e^-5 / 50 of one, where 1 + 1.5 alpha v >= 0.85 here.
        rel = 1.5 * np.exp(-5) / (beta * delta) + np.exp(-42.5) / 50 + 1e-12
        assert abs(float(f(0.72 + delta, v)) - exact) <= abs(exact) * rel * 1.01 + 1e-9, (delta, v)
    assert abs(float(f(0.72 - 5 / beta, 0.1))) < 3000.0 * (np.exp(-5) / beta) ** 1.5 * 1.2  # off the wall: ~0
    paper = ContactLaw(WallConfig(model="hunt_crossley"))  # without plant_law, the paper's law, as the MPC plans
    g = ca.Function("g", [x, vx], [smooth_wall_force(paper, beta, beta, x, vx)[0]])
    assert float(g(0.73, 0.0)) == pytest.approx(-2000.0 * 0.01 - 50.0 * np.log(2) / beta, rel=1e-6)  # spring + bias


def test_the_oracle_is_told_each_episodes_plant_and_plans_against_it():
    from dataclasses import replace

    from fpctl.compare import evaluate, markdown_table
    from fpctl.scenario import Scenario

    oracle = make("mpc_oracle")
    assert oracle.settings.codegen is False and oracle.settings.w_y == make("mpc").settings.w_y
    plant = Config().with_overrides(["wall.x=0.735", "wall.model=hunt_crossley", "wall.hc_stiffness=5000",
                                     "arm.payload=0.4", "arm.damping_scale=1.5", "actuator.delay=2"])
    oracle.tell_plant(plant)
    oracle.reset()
    assert oracle.model_config.wall == plant.wall and oracle.config == Config()  # told, not its task
    assert oracle.arm.perturbation == (0.4, 1.0, 1.5) and oracle.delay == 2 and not oracle.delay_detector.detecting
    assert oracle.wall_observer.update(None, 0.0, 0.0) == (0.735, 5000.0)
    # Told in evaluate, before each episode, the plant that episode simulates (a mismatch raises).
    told = []
    spy = type("Spy", (type(oracle),), {"tell_plant": lambda self, p: (told.append(p), super(type(self), self)
                                                                       .tell_plant(p))[1]})
    scenario = Scenario("drawn", {"wall.x": 0.73, "arm.payload": 0.3})
    res = evaluate("mpc_oracle", Config(), episodes=2, seed=1000, scenario=scenario, controller=spy())
    assert [p.wall.x for p in told] == [0.73, 0.73] and [p.arm.payload for p in told] == [0.3, 0.3]
    assert res.info["count_qp_failures"] == 0 and min(e.contact_ratio for e in res.episodes) > 0.9
    md = markdown_table({"mpc_oracle": res})
    assert "| mpc_oracle (bound) |" in md and "not a controller a robot could run" in md
    mpc = make("mpc").settings  # the MPC's tuning, told the stiffness and planned without C code
    assert replace(oracle.settings, codegen=mpc.codegen, stiffness_observer=mpc.stiffness_observer) == mpc


def test_the_oracle_is_not_tuned_or_swept_on_its_own():
    from fpctl import sweep
    from fpctl.controllers import ControllerError
    from fpctl.tune import tune

    with pytest.raises(ControllerError, match="mpc_oracle declares no settings to search"):
        tune("mpc_oracle", n_train=1, maxiter=0)
    with pytest.raises(sweep.SweepError, match="mpc_oracle has no weighted front"):
        sweep.make_jobs("mpc_oracle", (0.5,), "unused")
