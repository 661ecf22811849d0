"""The plant is not the model: scenarios, plant-only changes, sensors and actuators."""

from __future__ import annotations

import csv
import io
import json
import pickle
from dataclasses import fields, is_dataclass

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from fpctl.cli import main
from fpctl.compare import compare, evaluate
from fpctl.config import Config, ConfigError
from fpctl.controllers import get_spec, make, names
from fpctl.env import ForcePositionEnv
from fpctl.model import ArmModel
from fpctl.rollout import record
from fpctl.scenario import PLANT_FIELDS, Distribution, Scenario, load_scenario, plant_overrides, scenario_names

SHIPPED = ["nominal", "wall_shift", "stiffness", "hunt_crossley", "payload", "sensor_noise", "delay", "randomized"]


def test_the_shipped_scenarios_load_and_draw_valid_plants():
    assert set(SHIPPED) <= set(scenario_names())
    for name in scenario_names():
        s = load_scenario(name)
        assert s.description
        for key, value in s.fields.items():
            section, _, field_ = key.partition(".")
            assert field_ in PLANT_FIELDS[section]
        for seed in range(1000, 1010):
            plant, drawn = s.draw(Config(), seed)
            assert isinstance(plant, Config) and set(drawn) == set(s.fields)
            for key, value in drawn.items():
                section, _, field_ = key.partition(".")
                assert getattr(getattr(plant, section), field_) == value
                d = s.fields[key]
                if isinstance(d, Distribution) and d.kind != "choice":
                    assert d.args[0] <= value <= d.args[1]
            assert plant.task == Config().task and plant.reward == Config().reward  # only the plant changes


def test_draws_depend_on_the_seed_alone():
    s = load_scenario("randomized")
    a, b = s.draw(Config(), 1003)[1], s.draw(Config(), 1003)[1]
    assert a == b
    assert s.draw(Config(), 1004)[1] != a
    assert load_scenario("wall_shift").draw(Config(), 1003)[1]["wall.x"] != pytest.approx(0.72, abs=1e-6)


@pytest.mark.parametrize("text, match", [
    ('[task]\ndt = 0.02\n', "task: not a plant section"),
    ('[wall]\nstifness = 3\n', "wall.stifness: unknown plant field; wall has: model, x"),
    ('[wall]\nx = {normal = [0.7, 0.01]}\n', "wall.x: a distribution is one of"),
    ('[wall]\nx = {uniform = [0.75, 0.70]}\n', "wall.x: uniform needs \\[low, high\\] with low <= high"),
    ('[wall]\nx = {uniform = [0.5, 20.0]}\n', "wall.x: must be > 0 and <= 10 \\(m\\), got 20"),
    ('[wall]\nstiffness = {log_uniform = [0.0, 10.0]}\n', "wall.stiffness: log_uniform needs low > 0"),
    ('[actuator]\ndelay = {uniform = [0.5, 2]}\n', "actuator.delay: an integer field's uniform needs whole ends"),
    ('[actuator]\ndelay = 7\n', "actuator.delay: must be >= 0 and <= 3"),
    ('[wall]\nmodel = {choice = ["paper", "rubber"]}\n', "wall.model: must be one of 'paper', 'hunt_crossley'"),
    ('description = 3\n', "description must be a string"),
    ('[wall]\nx = {choice = [' + ', '.join(['0.7'] * 1001) + ']}\n', "wall.x: choice lists at most 1000 values, got 1001"),
    (f'[actuator]\ndelay = {{uniform = [0, {10**400}]}}\n', "actuator.delay: must be >= 0 and <= 3 \\(steps\\), got <an"),
])
def test_a_bad_scenario_file_names_the_field(tmp_path, text, match):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match) as exc:
        load_scenario(path)
    assert str(path) in str(exc.value)


def test_unknown_names_and_plant_set_are_refused(capsys):
    with pytest.raises(ConfigError, match="unknown scenario 'nope'; shipped: delay, hunt_crossley"):
        load_scenario("nope")
    with pytest.raises(ConfigError, match="task.dt: not a plant field"):
        plant_overrides(["task.dt=0.02"])
    assert plant_overrides(["wall.x=0.74", "arm.payload=0.5"]).fields == {"wall.x": 0.74, "arm.payload": 0.5}
    assert main(["compare", "--controllers", "pid", "--episodes", "1", "--scenario", "nope"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown scenario 'nope'" in err
    assert main(["episode", "--plant-set", "reward.w_p=0.2"]) == 2
    assert "reward.w_p: not a plant field" in capsys.readouterr().err


def _config_like(obj, seen=None, path="ctrl"):
    """Every Config, section, ArmModel or ContactLaw reachable from ``obj``'s attributes, with its path."""
    seen = set() if seen is None else seen
    if id(obj) in seen or isinstance(obj, (str, bytes, int, float, bool, type(None), np.ndarray)):
        return []
    seen.add(id(obj))
    found = []
    if isinstance(obj, (Config, ArmModel)) or type(obj).__name__ in ("ContactLaw", "WallConfig", "ArmConfig"):
        found.append((path, obj))
    if isinstance(obj, dict):
        items = list(obj.items())
    elif isinstance(obj, (list, tuple, set)):
        items = list(enumerate(obj))
    elif is_dataclass(obj) and not isinstance(obj, type):
        items = [(f.name, getattr(obj, f.name)) for f in fields(obj)]
    elif hasattr(obj, "__dict__") and type(obj).__module__.startswith("fpctl"):
        items = list(vars(obj).items())
    else:
        items = []
    for k, v in items:
        found += _config_like(v, seen, f"{path}.{k}")
    return found


@pytest.mark.parametrize("name", [n for n in names() if not get_spec(n).load().oracle])
def test_a_plant_only_change_never_reaches_a_controller(name):
    """Each controller is built for the nominal task and evaluated on a plant that differs in every
    section a scenario can touch; nothing the controller holds is the plant's, and its config is the
    nominal one."""
    nominal = Config()
    plant = plant_overrides(["wall.x=0.7345", "wall.stiffness=4321", "arm.payload=0.37", "arm.mass_scale=1.07",
                             "sensor.force_bias=0.3", "actuator.delay=1"])
    ctrl = make(name, nominal)
    res = evaluate(name, nominal, episodes=1, seed=1000, controller=ctrl, scenario=plant)
    assert res.plants == [dict(sorted(plant.fields.items()))]
    assert ctrl.config is nominal
    found = _config_like(ctrl)
    assert found, "the walk finds the controller's config"
    for path, obj in found:
        if isinstance(obj, Config):
            assert obj == nominal, path
        elif isinstance(obj, ArmModel):
            assert obj.perturbation == (0.0, 1.0, 1.0), path
        elif type(obj).__name__ == "ContactLaw":
            assert obj.wall == nominal.wall, path
        elif type(obj).__name__ == "WallConfig":
            assert obj == nominal.wall, path


def test_scenario_starts_are_the_nominal_starts():
    """The scenario's draws use a stream of their own: the start states are those of the nominal task."""
    a = ForcePositionEnv()
    b = ForcePositionEnv(scenario=load_scenario("randomized"))
    for seed in (1000, 1001, 1007):
        oa, _ = a.reset(seed=seed)
        ob, info = b.reset(seed=seed)
        np.testing.assert_allclose(b._stepper.q, a._stepper.q, atol=0)
        assert info["plant"] == load_scenario("randomized").draw(Config(), seed)[1]


def test_sensor_noise_and_bias_touch_the_observation_only():
    """Open-loop actions: the true trajectory (info, reward) is the nominal one; the observation is not."""
    actions = np.random.default_rng(0).uniform(-1, 1, (200, 2)) * 0.3 + [0.6, 0.3]
    sensed = plant_overrides(["sensor.force_bias=0.4", "sensor.q_noise=0.001", "sensor.v_noise=0.01"])
    a, b = ForcePositionEnv(), ForcePositionEnv(scenario=sensed)
    a.reset(seed=1000)
    b.reset(seed=1000)
    differs = 0
    for act in actions:
        oa, ra, *_, ia = a.step(act)
        ob, rb, *_, ib = b.step(act)
        assert ra == rb and ia["F_x"] == ib["F_x"] and ia["x"] == ib["x"]
        np.testing.assert_allclose(ob[4] * 60.0 - oa[4] * 60.0, 0.4, atol=1e-9)  # the bias, exactly
        differs += not np.allclose(oa[:4], ob[:4])
    assert differs == len(actions)


def test_actuator_delay_and_torque_noise():
    actions = np.random.default_rng(1).uniform(-1, 1, (50, 2))
    env = ForcePositionEnv(scenario=plant_overrides(["actuator.delay=2"]))
    env.reset(seed=1000)
    applied = [env.step(a)[-1]["tau"] for a in actions]
    np.testing.assert_array_equal(applied[0], 0.0)
    np.testing.assert_array_equal(applied[1], 0.0)
    for k in range(2, len(actions)):
        np.testing.assert_allclose(applied[k], actions[k - 2] * env.tau_max)
    env = ForcePositionEnv(scenario=plant_overrides(["actuator.torque_noise=0.05"]))
    env.reset(seed=1000)
    commanded = np.array([0.2, -0.1])
    taus = np.array([env.step(commanded)[-1]["tau"] for _ in range(400)])
    err = taus - commanded * env.tau_max
    np.testing.assert_allclose(err.std(axis=0), 0.05 * env.tau_max, rtol=0.15)
    assert np.all(np.abs(taus) <= env.tau_max)


@pytest.mark.parametrize("scenario", ["randomized", "payload"])
def test_backends_agree_on_drawn_plants(scenario):
    """The compiled physics on drawn plants (its parameters switched per reset) matches Pinocchio's."""
    s = load_scenario(scenario)
    fast = ForcePositionEnv(backend="compiled", scenario=s)
    ref = ForcePositionEnv(backend="pinocchio", scenario=s)
    rng = np.random.default_rng(2)
    for seed in (1000, 1001):
        fast.reset(seed=seed)
        ref.reset(seed=seed)
        for _ in range(150):
            act = rng.uniform(-1, 1, 2) * 0.3 + [0.5, 0.3]
            of, *_, inf_ = fast.step(act)
            orf, *_, inr = ref.step(act)
            np.testing.assert_allclose(of, orf, rtol=0, atol=1e-7)
            assert inf_["F_x"] == pytest.approx(inr["F_x"], abs=1e-6)


def test_a_payload_changes_the_motion():
    actions = np.tile([0.5, 0.2], (500, 1))
    a = record(ForcePositionEnv(), lambda o, it=iter(actions): next(it), seed=1000)
    b = record(ForcePositionEnv(scenario=plant_overrides(["arm.payload=1.0"])), lambda o, it=iter(actions): next(it),
               seed=1000)
    assert b.extra["plant"].arm.payload == 1.0 and a.extra["plant"] == Config()
    assert np.max(np.abs(a.y[:100] - b.y[:100])) > 0.01  # the heavier arm sags


@pytest.mark.filterwarnings("ignore:.*Box observation space (minimum|maximum) value is:UserWarning")
def test_checker_and_pickling_with_a_scenario():
    env = ForcePositionEnv(scenario=load_scenario("randomized"))
    check_env(env, skip_render_check=True)
    env.reset(seed=1005)
    for _ in range(30):
        env.step(np.array([0.4, 0.1]))
    twin = pickle.loads(pickle.dumps(env))
    assert twin.plant == env.plant and twin.drawn == env.drawn
    for _ in range(30):
        o1, r1, *_ = env.step(np.array([0.3, 0.2]))
        o2, r2, *_ = twin.step(np.array([0.3, 0.2]))
        assert r1 == r2
        np.testing.assert_array_equal(o1, o2)


def test_compare_records_each_episodes_plant_and_every_controller_meets_it(tmp_path):
    out = tmp_path / "cmp"
    compare(["pid", "hybrid"], Config(), episodes=3, out=out,
            scenario=load_scenario("wall_shift"))
    rows = list(csv.DictReader(io.StringIO((out / "episodes.csv").read_text())))
    by_seed: dict[str, set] = {}
    for r in rows:
        by_seed.setdefault(r["seed"], set()).add(r["plant.wall.x"])
    assert len(by_seed) == 3 and all(len(v) == 1 for v in by_seed.values())  # common random numbers
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenario"]["name"] == "wall_shift"
    assert [e["seed"] for e in summary["scenario"]["episodes"]] == [1000, 1001, 1002]
    assert summary["config"]["wall"]["x"] == 0.72  # the nominal task, as the controllers were told
    xs = {float(e["plant"]["wall.x"]) for e in summary["scenario"]["episodes"]}
    assert xs == {float(v.pop()) for v in by_seed.values()}


def test_nominal_scenario_changes_nothing():
    a = evaluate("hybrid", Config(), episodes=2)
    b = evaluate("hybrid", Config(), episodes=2, scenario=load_scenario("nominal"))
    assert a.episodes == b.episodes


def test_plant_set_on_the_command_line(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["rollout", "--controller", "hybrid", "--seed", "1000", "--plant-set", "wall.x=0.74",
                 "--out", str(out)]) == 0
    assert "contact" in capsys.readouterr().out
    assert main(["episode", "--policy", "zero", "--scenario", "payload"]) == 0
    assert "500 steps" in capsys.readouterr().out
    assert main(["scenarios"]) == 0
    listing = capsys.readouterr().out
    assert all(n in listing for n in SHIPPED)


def test_scenario_with_plant_set_on_top():
    s = load_scenario("wall_shift").with_fields(Scenario("fixed", {"wall.x": 0.73}))
    assert s.draw(Config(), 1000)[0].wall.x == 0.73


@pytest.mark.parametrize("delay", [0, 1, 2])
def test_mpc_tells_the_actuator_delay_from_the_motion(delay):
    """The MPC is not told the delay: it finds it before contact and plans with it, and holds the force."""
    ctrl = make("mpc", Config())
    res = evaluate("mpc", Config(), episodes=1, seed=1001, controller=ctrl,
                   scenario=plant_overrides([f"actuator.delay={delay}"]))
    assert ctrl.delay == delay
    assert res.episodes[0].contact_ratio > 0.95 and res.episodes[0].force_error < 0.2
    assert res.episodes[0].safety_steps == 0


def test_shipped_results_were_made_with_the_shipped_scenarios():
    """docs/scenario_runs holds one run per shipped scenario, made from the scenario as it is now."""
    from pathlib import Path

    folder = Path(__file__).resolve().parent.parent / "docs" / "scenario_runs"
    for name in scenario_names():
        run = json.loads((folder / f"{name}.json").read_text())
        assert run["scenario"]["fields"] == load_scenario(name).to_plain()["fields"], name
        assert Config.from_dict(run["config"]).to_dict() == Config().to_dict()  # told the nominal task (fields
        # added since, with their defaults, filled in)
        assert len(run["scenario"]["episodes"]) == run["protocol"]["episodes"] == 30


@pytest.mark.parametrize("estimator", ["force_integral", "disturbance_observer"])
def test_mpc_estimators_take_out_an_unmodelled_payload(estimator):
    """Without either estimator an 0.8 kg payload leaves a force offset; the force integral (on by default)
    or the joint-torque observer (off by default) removes most of it."""
    from dataclasses import asdict

    from fpctl.config import load_settings
    from fpctl.controllers.mpc import MPCSettings

    base, _ = load_settings(MPCSettings, None, "mpc")
    assert base.disturbance_observer == 0.0 and base.force_integral > 0.0
    plant = plant_overrides(["arm.payload=0.8"])

    def run(**over):
        ctrl = make("mpc", Config(), settings=asdict(base) | over)
        return evaluate("mpc", Config(), episodes=1, seed=1003, controller=ctrl, scenario=plant).episodes[0]

    plain = run(force_integral=0.0)
    on = run(force_integral=0.0, disturbance_observer=0.1) if estimator == "disturbance_observer" else run()
    assert plain.ss_force_rms > 0.5 and on.ss_force_rms < 0.5 * plain.ss_force_rms


def test_force_tare_reads_the_offset_away_from_the_wall():
    from fpctl.controllers import ForceTare

    tare = ForceTare(clearance=0.005)
    assert tare.update(0.3, -0.2, 0.002) == (0.3, -0.2)  # touching: not counted, no offset yet
    for f in (0.2, 0.4):
        tare.update(f, -0.2, 0.1)
    assert tare.offset == pytest.approx([0.3, -0.2])
    assert tare.update(-14.7, 0.0, 0.0) == pytest.approx((-15.0, 0.2))  # in contact, the offset taken out
    tare.reset()
    assert tare.update(1.0, 1.0, 0.0) == (1.0, 1.0)


def test_controllers_that_tare_hold_the_true_force_with_a_biased_sensor():
    plant = plant_overrides(["sensor.force_bias=0.5"])
    for name in ("hybrid", "mpc"):
        ep = evaluate(name, Config(), episodes=1, seed=1000, scenario=plant).episodes[0]
        assert ep.ss_force_rms < 0.2, (name, ep.ss_force_rms)  # without the tare: about 0.5 N


def test_the_frame_draws_the_plants_wall():
    nominal = ForcePositionEnv(render_mode="rgb_array")
    shifted = ForcePositionEnv(render_mode="rgb_array", scenario=plant_overrides(["wall.x=0.80"]))
    for env in (nominal, shifted):
        env.reset(seed=1000)
    a, b = nominal.render(), shifted.render()
    column = lambda x: int(round((x + 1.0) * 240))  # noqa: E731 - the frame spans [-1, 1] m in 480 px
    assert not np.array_equal(a, b)
    assert tuple(b[200, column(0.76)]) == tuple(a[200, column(0.60)])  # background before the moved wall
    assert tuple(a[200, column(0.76)]) != tuple(b[200, column(0.76)])  # nominal wall there, not the plant's
