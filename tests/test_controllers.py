"""Contract tests over every registered controller, their targets (loosened), the registry and settings."""

from __future__ import annotations

import numpy as np
import pytest

from fpctl.compare import evaluate
from fpctl.config import Config, ConfigError
from fpctl.controllers import Controller, ControllerError, make, names, register
from fpctl.env import ForcePositionEnv
from fpctl.rollout import run_episode

CLASSICAL = ["pid", "impedance", "hybrid"]


@pytest.fixture(params=names())
def name(request):
    return request.param


def test_registry_lists_the_classical_controllers():
    assert set(CLASSICAL) <= set(names())


def test_unknown_name_lists_known_ones():
    with pytest.raises(ControllerError, match="unknown controller 'lqr'; known: .*hybrid.*pid"):
        make("lqr")


def test_duplicate_registration_refused():
    with pytest.raises(ControllerError, match="already registered"):
        register("pid", "fpctl.controllers.pid:PID")


def test_contract_action_shape_and_range(name):
    env = ForcePositionEnv()
    ctrl = make(name)
    obs, _ = env.reset(seed=1000)
    ctrl.reset()
    for _ in range(50):
        a = ctrl.act(obs)
        assert a.shape == (2,) and np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1.0)
        obs, *_ = env.step(a)


def test_contract_bad_observation(name):
    ctrl = make(name)
    ctrl.reset()
    with pytest.raises(ControllerError, match="9 numbers"):
        ctrl.act(np.zeros(8))
    with pytest.raises(ControllerError, match="not finite"):
        ctrl.act(np.full(9, np.nan))


def test_contract_reset_clears_state_and_same_seed_same_rollout(name):
    env = ForcePositionEnv()
    ctrl = make(name)
    a = run_episode(env, ctrl, 1003)
    run_episode(env, ctrl, 1017)  # leaves integrators wound up
    b = run_episode(env, ctrl, 1003)
    fresh = run_episode(env, make(name), 1003)
    for r in (b, fresh):
        assert np.array_equal(a.x, r.x) and np.array_equal(a.F_x, r.F_x) and np.array_equal(a.tau, r.tau)


def test_saturation_to_effort_limits():
    class Wild(Controller):
        name = "wild"

        def _act(self, obs):
            return np.array([1e6, -1e6])

    assert np.array_equal(Wild(Config()).act(np.zeros(9)), [1.0, -1.0])

    class Broken(Controller):
        name = "broken"

        def _act(self, obs):
            return np.array([np.nan, 0.0])

    with pytest.raises(ControllerError, match="expected 2 finite numbers"):
        Broken(Config()).act(np.zeros(9))


def test_settings_validation(tmp_path):
    with pytest.raises(ConfigError, match="hybrid.k_fx: unknown setting"):
        make("hybrid", settings={"k_fx": 1.0})
    with pytest.raises(ConfigError, match="hybrid.v_impact: must be >= 0 and <= 1.1"):
        make("hybrid", settings={"v_impact": 3.0})
    bad = tmp_path / "h.toml"
    bad.write_text("[setings]\nv_impact = 0.2\n")
    with pytest.raises(ConfigError, match="unknown table"):
        make("hybrid", settings=bad)
    good = tmp_path / "g.toml"
    good.write_text("[provenance]\nmethod = 'by hand'\n[settings]\nv_impact = 0.2\n")
    c = make("hybrid", settings=good)
    assert c.settings.v_impact == 0.2 and c.provenance["method"] == "by hand"


def test_shipped_settings_load_with_provenance():
    for n in CLASSICAL:
        c = make(n)
        assert c.provenance.get("command") == f"fpctl tune {n}", n


def test_tune_searches_the_fields_it_is_given(tmp_path):
    """``--search`` adds a field to the differential evolution, and the provenance gives the command
    line that redoes it."""
    import tomllib

    from fpctl.cli import main
    from fpctl.tune import search_space

    assert "kp_y" not in search_space("hybrid")
    assert search_space("hybrid", {"kp_y": (100.0, 200.0)})["kp_y"] == (100.0, 200.0)
    out = tmp_path / "hybrid.toml"
    argv = ["tune", "hybrid", "--set", "task.duration=1.0", "--train-episodes", "1", "--maxiter", "1",
            "--search", "kp_y=100:200"]  # a second of the task is long enough to press the wall
    assert main([*argv, "--out", str(out)]) == 0
    written = tomllib.loads(out.read_text())
    kp_y = written["settings"]["kp_y"]
    assert 100.0 <= kp_y <= 200.0 and written["provenance"]["searched"]["kp_y"] == kp_y
    assert written["provenance"]["search_bounds"]["kp_y"] == [100, 200]
    assert written["provenance"]["command"] == "fpctl " + " ".join(argv)


def test_tune_penalises_missed_requirements_and_records_them(tmp_path):
    """``--require`` adds a steep penalty for each missed target to the search's objective (0 when met), and
    the provenance records the targets, whether the result meets them and the command line."""
    import shlex
    import tomllib

    from fpctl.cli import main
    from fpctl.tune import REQUIRE_WEIGHT, parse_require, penalty

    req = parse_require("contact_ratio>=0.95, force_error<=0.1")
    assert req == {"contact_ratio": (">=", 0.95), "force_error": ("<=", 0.1)}
    assert penalty({"contact_ratio": 0.96, "force_error": 0.05}, req) == 0.0
    # 0.01 short of the contact target (its scale 0.05) and 0.02 N over the force target (scale 0.2)
    assert penalty({"contact_ratio": 0.94, "force_error": 0.12}, req) == pytest.approx(REQUIRE_WEIGHT * 0.3)
    out = tmp_path / "hybrid.toml"
    argv = ["tune", "hybrid", "--set", "task.duration=1.0", "--train-episodes", "1", "--maxiter", "1",
            "--require", "safety_steps<=0"]
    assert main([*argv, "--out", str(out)]) == 0
    prov = tomllib.loads(out.read_text())["provenance"]
    assert prov["required"] == {"safety_steps": "<= 0"}
    assert prov["requirements_met"] is (prov["training_metrics"]["safety_steps"] <= 0)
    assert prov["command"] == shlex.join(["fpctl", *argv])  # quoted for a shell: '>' and '<' redirect


# Loosened versions of the targets on a few evaluation episodes.
@pytest.mark.parametrize("name_", ["impedance", "hybrid"])
def test_model_based_controllers_reach_their_targets(name_):
    agg = evaluate(name_, Config(), episodes=4).aggregates
    assert agg["pos_error"].mean <= 0.025
    assert agg["force_error"].mean <= 0.3
    assert agg["contact_ratio"].mean >= 0.93
    assert agg["safety_steps"].mean == 0
    assert agg["ss_y_error"].mean <= 0.003


def test_pid_shows_the_papers_failure_mode():
    agg = evaluate("pid", Config(), episodes=4).aggregates
    assert agg["contact_ratio"].mean < 0.05
    assert agg["pos_error"].mean > 0.2


def test_impedance_tracks_force_on_a_wall_stiffer_than_it_assumes():
    cfg = Config().with_overrides(["wall.stiffness=4000"])
    env = ForcePositionEnv(cfg)
    ro = run_episode(env, make("impedance", cfg), 1000)
    assert abs(ro.F_x[-100:].mean() - (-15.0)) < 0.1
