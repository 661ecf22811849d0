"""``gymnasium.make(ENV_ID, config=..., scenario=...)`` in every form the command line takes, and ``make_vec``."""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import fpctl
from fpctl.cli._common import config_from, scenario_from
from fpctl.config import Config, ConfigError
from fpctl.env import ForcePositionEnv
from fpctl.scenario import load_scenario

STIFF = {"wall": {"stiffness": 5000.0}, "task": {"duration": 1.0}}


def _rollout(env: gym.Env, seed: int = 1003, n: int = 100) -> list[tuple]:
    """Observations, rewards and contact forces of ``n`` seeded random steps."""
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [(obs, 0.0, 0.0)]
    for _ in range(n):
        obs, rew, _term, _trunc, info = env.step(rng.uniform(-1, 1, env.action_space.shape))
        out.append((obs, rew, info["F_x"]))
    return out


def _same(a: list[tuple], b: list[tuple]) -> bool:
    return all(np.array_equal(x[0], y[0]) and x[1] == y[1] and x[2] == y[2] for x, y in zip(a, b))


def _cli(**kw) -> argparse.Namespace:
    return argparse.Namespace(**({"config": None, "set": [], "scenario": None, "plant_set": []} | kw))


def test_a_dict_config_is_the_defaults_with_those_fields_as_set_makes_them():
    env = gym.make(fpctl.ENV_ID, config=STIFF)
    by_set = Config().with_overrides(["wall.stiffness=5000", "task.duration=1"])
    assert env.unwrapped.config == by_set
    assert env.unwrapped.config.wall.stiffness == 5000.0 and Config().wall.stiffness != 5000.0
    assert _same(_rollout(env), _rollout(ForcePositionEnv(by_set)))
    assert env.spec.kwargs["config"] == STIFF  # the registry records what the user wrote


@pytest.mark.parametrize(("config", "as_set"), [
    ({"wall": {"stiffness": -1}}, ["wall.stiffness=-1"]),
    ({"wall": {"stiffnes": 5}}, ["wall.stiffnes=5"]),
    ({"reward": {"w_p": 2}}, ["reward.w_p=2"]),
])
def test_a_bad_dict_gets_the_one_line_error_of_set(config, as_set):
    with pytest.raises(ConfigError) as by_set:
        Config().with_overrides(as_set)
    with pytest.raises(ConfigError) as got:
        gym.make(fpctl.ENV_ID, config=config)
    assert str(got.value) == str(by_set.value) and "\n" not in str(got.value)
    assert as_set[0].partition("=")[0] in str(got.value)  # it names the field


@pytest.mark.parametrize(("config", "needle"), [
    ({"wal": {"stiffness": 5}}, "wal: unknown section; sections are: arm, wall"),
    ({"wall": 5}, "wall: must be a table of fields"),
    (5, "config must be an fpctl.config.Config, a dict of sections or the path of a TOML file, got int"),
])
def test_what_is_not_a_config_is_refused_in_one_line(config, needle):
    with pytest.raises(ConfigError, match=needle) as got:
        gym.make(fpctl.ENV_ID, config=config)
    assert "\n" not in str(got.value)


@pytest.mark.parametrize("as_path", [str, Path])
def test_a_toml_path_is_read_as_config_reads_it(tmp_path, as_path):
    path = tmp_path / "task.toml"
    path.write_text("[wall]\nstiffness = 5000\n[task]\nduration = 1.0\n")
    env = gym.make(fpctl.ENV_ID, config=as_path(path))
    assert env.unwrapped.config == config_from(_cli(config=str(path))) == Config.from_dict(STIFF)
    missing = tmp_path / "none.toml"
    with pytest.raises(ConfigError) as got:
        gym.make(fpctl.ENV_ID, config=str(missing))
    with pytest.raises(ConfigError) as by_cli:
        config_from(_cli(config=str(missing)))
    assert str(got.value) == str(by_cli.value) and str(missing) in str(got.value)


def test_the_shipped_task_file_by_path():
    ur5 = Path(fpctl.__file__).parent / "tasks" / "ur5.toml"
    env = gym.make(fpctl.ENV_ID, config=ur5, backend="pinocchio")  # no compile of the UR5's physics
    assert env.unwrapped.config == Config.from_toml(ur5) and env.unwrapped.arm.nq == 3


def test_a_scenario_by_name_by_path_or_as_an_object_is_the_same_plant(tmp_path):
    path = tmp_path / "heavy.toml"
    path.write_text('description = "a payload"\n[arm]\npayload = {uniform = [0.0, 1.0]}\n')
    shipped = load_scenario("payload")
    envs = [gym.make(fpctl.ENV_ID, scenario=s) for s in ("payload", shipped, str(path), path)]
    assert envs[0].unwrapped.scenario == shipped == scenario_from(_cli(scenario="payload"))
    assert envs[2].unwrapped.scenario == scenario_from(_cli(scenario=str(path)))
    plants = []
    for env in envs:
        _obs, info = env.reset(seed=1000)
        plants.append(info["plant"])
    assert plants[0]["arm.payload"] > 0.0 and all(p == plants[0] for p in plants)
    assert _same(_rollout(envs[0]), _rollout(ForcePositionEnv(scenario=shipped)))


def test_an_unknown_scenario_lists_the_shipped_ones():
    with pytest.raises(ConfigError, match="unknown scenario 'windy'; shipped: delay, hunt_crossley") as got:
        gym.make(fpctl.ENV_ID, scenario="windy")
    assert "\n" not in str(got.value)
    with pytest.raises(ConfigError, match="scenario must be an fpctl.scenario.Scenario.*got dict"):
        gym.make(fpctl.ENV_ID, scenario={"arm": {"payload": 1.0}})


# q and q-dot are unbounded (task §4), so the space says so with infinite bounds; Gymnasium's checker warns.
@pytest.mark.filterwarnings("ignore:.*Box observation space (minimum|maximum) value is:UserWarning")
def test_gymnasiums_checker_passes_a_dict_configured_env_with_a_named_scenario():
    from gymnasium.utils.env_checker import check_env

    env = gym.make(fpctl.ENV_ID, config=STIFF, scenario="randomized", render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=False)


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec_passes_the_config_dict_to_every_copy(mode):
    envs = gym.make_vec(fpctl.ENV_ID, num_envs=2, vectorization_mode=mode, config=STIFF)
    try:
        obs, _ = envs.reset(seed=[1000, 1001])
        assert obs.shape == (2, 9)
        actions = np.zeros((2, 2), dtype=np.float32)
        for _ in range(3):
            obs, rew, *_ = envs.step(actions)
        one = ForcePositionEnv(Config.from_dict(STIFF))
        one.reset(seed=1001)
        for _ in range(3):
            ref, ref_rew, *_ = one.step(actions[1])
        np.testing.assert_array_equal(obs[1], ref)
        assert rew[1] == ref_rew
        stiffness = envs.get_attr("config") if mode == "sync" else envs.call("get_wrapper_attr", "config")
        assert [c.wall.stiffness for c in stiffness] == [5000.0, 5000.0]
    finally:
        envs.close()


def test_the_task_pages_example_runs_and_prints_what_its_comments_say(capsys):
    import re
    import textwrap

    page = (Path(__file__).resolve().parents[1] / "docs" / "task.rst").read_text()
    section = page.split("With ``gymnasium.make`` and ``make_vec``", 1)[1]
    block = re.search(r"\.\. code-block:: python\n\n((?:   .*\n|\n)+)", section).group(1)
    exec(compile(textwrap.dedent(block), "docs/task.rst", "exec"), {"__name__": "__docs__"})  # noqa: S102
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "5000.0" and lines[1].startswith("{'arm.payload': 0.165") and lines[2] == "(4, 9) (4,) (4,)"
