"""The Gymnasium environment against SPEC §3–6, the golden rollouts and the ecosystem's checkers."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import fpctl
from fpctl.config import Config, ConfigError
from fpctl.env import ForcePositionEnv, ResetOptionError

BACKENDS = ["compiled", "pinocchio"]


# -- golden rollouts (SPEC §11) ---------------------------------------------------------------


def _replay(env, r):
    obs, _ = env.reset(options={"q": r["q0"], "v": r["v0"], "target_y": r["target_y"]})
    np.testing.assert_allclose(obs, r["obs0"], atol=1e-12)
    out = []
    for a in r["actions"]:
        obs, rew, term, trunc, info = env.step(a)
        out.append((obs, rew, info["F_x"], term, trunc))
    return out


# The rollout that slams into the wall past the 60 N clip is chaotic: the arm is driven through
# the clip (where the wall no longer resists penetration) and through the stretched-out singular
# pose q2 = 0, and a difference at round-off level (1e-16 at step 0) grows about tenfold every
# 20 steps. Two correct implementations therefore agree only up to round-off times that growth:
# our own two backends, which agree to 1e-15 per step, drift apart from each other as much as from
# the reference. Open loop, it is compared over its first 200 steps (errors then ~1e-7); every one
# of its 500 steps is checked by the one-step replay below, which restarts each step from the
# reference's own state and so needs no predictability.
OPEN_LOOP_STEPS = {"free_space": 500, "press_and_track": 500, "slam_into_wall": 200}


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", list(OPEN_LOOP_STEPS))
def test_golden_rollouts_open_loop(golden, backend, name):
    r = next(x for x in golden["rollouts"] if x["name"] == name)
    env = ForcePositionEnv(backend=backend)
    out = _replay(env, r)
    n = OPEN_LOOP_STEPS[name]
    for k in range(n):
        obs, rew, fx, term, trunc = out[k]
        np.testing.assert_allclose(obs, r["obs"][k], atol=1e-5, rtol=0, err_msg=f"{name} step {k}")
        assert abs(rew - r["reward"][k]) <= 1e-4, (name, k, rew, r["reward"][k])
        assert not term
        assert trunc == (k == 499)
    if n == 500:
        assert sum(o[1] for o in out) == pytest.approx(r["return"], abs=1e-3)
        assert sum(o[0][8] for o in out) == r["contact_steps"]


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", list(OPEN_LOOP_STEPS))
def test_golden_rollouts_every_step_from_reference_state(golden, backend, name):
    """Each step k restarted from the reference's observation k-1 (q and v are in it, exactly)."""
    r = next(x for x in golden["rollouts"] if x["name"] == name)
    env = ForcePositionEnv(backend=backend)
    vs = env.config.task.velocity_scale
    prev = np.array(r["obs0"])
    for k, a in enumerate(r["actions"]):
        env.reset(options={"q": prev[:2], "v": prev[2:4] * vs, "target_y": r["target_y"]})
        obs, rew, *_ = env.step(a)
        np.testing.assert_allclose(obs, r["obs"][k], atol=1e-5, rtol=0, err_msg=f"{name} step {k}")
        assert abs(rew - r["reward"][k]) <= 1e-4, (name, k, rew, r["reward"][k])
        prev = np.array(r["obs"][k])


# -- the ecosystem's checkers, determinism, pickling ------------------------------------------


# q and q-dot are unbounded (joints may turn any number of times; SPEC §4 does not clip the
# velocities), so the space says so with infinite bounds; Gymnasium's checker warns about that.
@pytest.mark.filterwarnings("ignore:.*Box observation space (minimum|maximum) value is:UserWarning")
def test_gymnasium_env_checker():
    from gymnasium.utils.env_checker import check_env

    check_env(gym.make(fpctl.ENV_ID, render_mode="rgb_array").unwrapped, skip_render_check=False)


@pytest.mark.filterwarnings("ignore:.*Box observation space (minimum|maximum) value is:UserWarning")
def test_sb3_env_checker():
    from stable_baselines3.common.env_checker import check_env

    check_env(ForcePositionEnv(), warn=True)


@pytest.mark.parametrize(("overrides", "steps"), [([], 500), (["task.duration=10"], 1000),
                                                (["task.duration=1", "task.dt=0.02"], 50)])
def test_registered_env_truncates_after_the_configs_duration(overrides, steps):
    env = gym.make(fpctl.ENV_ID, config=Config().with_overrides(overrides))
    env.reset(seed=3)
    n, trunc = 0, False
    while not trunc:
        *_, term, trunc, _ = env.step(env.action_space.sample())
        n += 1
        assert not term
    assert n == steps
    capped = gym.make(fpctl.ENV_ID, max_episode_steps=7)  # a caller's own limit is gymnasium's TimeLimit
    capped.reset(seed=3)
    assert [capped.step(capped.action_space.sample())[3] for _ in range(7)][-1]


def _episode(env, seed, n=120):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    traj = [obs]
    for _ in range(n):
        obs, rew, *_ = env.step(rng.uniform(-1, 1, 2))
        traj.append(np.append(obs, rew))
    return traj


@pytest.mark.parametrize("backend", BACKENDS)
def test_same_seed_same_episode_bit_identical(backend):
    a = _episode(ForcePositionEnv(backend=backend), 1234)
    b = _episode(ForcePositionEnv(backend=backend), 1234)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    c = _episode(ForcePositionEnv(backend=backend), 1235)
    assert not np.array_equal(a[0], c[0])


def test_pickle_round_trip_continues_identically():
    env = ForcePositionEnv(curriculum=True)
    env.reset(seed=7)
    for _ in range(30):
        env.step(np.array([0.3, -0.2]))
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(30):
        a = env.step(np.array([0.5, 0.1]))
        b = clone.step(np.array([0.5, 0.1]))
        assert np.array_equal(a[0], b[0]) and a[1] == b[1]
    assert np.array_equal(env.reset()[0], clone.reset()[0])  # the RNG travelled too


# -- starts, observation, reward, phases on hand-computed states --------------------------------


def test_random_starts_follow_spec():
    env = ForcePositionEnv()
    for s in range(200):
        obs, info = env.reset(seed=s)
        assert 0.35 <= info["x"] <= 0.50 and 0.55 <= info["y"] <= 0.70
        assert obs[1] < 0  # elbow up
        assert np.all(obs[2:4] == 0) and info["target_y"] == 0.26


def test_curriculum_starts_near_the_wall_only_when_on():
    env = ForcePositionEnv(curriculum=True)
    near = 0
    for s in range(400):
        _, info = env.reset(seed=s)
        d = 0.72 - info["x"]
        if 0.005 - 1e-12 <= d <= 0.03 + 1e-12:
            near += 1
            assert 0.20 <= info["y"] <= 0.50
        else:
            assert 0.35 <= info["x"] <= 0.50
    assert 0.33 < near / 400 < 0.47  # p = 0.4, 400 draws: about 4.5 standard deviations of slack
    off = ForcePositionEnv()
    assert all(off.reset(seed=s)[1]["x"] <= 0.50 for s in range(100))


def test_randomized_target():
    env = ForcePositionEnv(Config().with_overrides(["task.randomize_target=true"]))
    ys = [env.reset(seed=s)[1]["target_y"] for s in range(100)]
    assert min(ys) >= 0.15 and max(ys) <= 0.40 and len(set(ys)) == 100


def test_observation_and_free_space_reward_by_hand():
    env = ForcePositionEnv()
    arm = env.arm
    q = arm.ik(0.5, 0.6)
    v = np.array([0.7, -1.3])
    obs, info = env.reset(options={"q": q, "v": v, "target_y": 0.3})
    expected = [q[0], q[1], 0.07, -0.13, 0.0, 0.0, 0.3 - 0.6, 0.72 - 0.5, 0.0]
    np.testing.assert_allclose(obs, expected, atol=1e-12)
    # One step: the reward from the state reached, recomputed by hand.
    a = np.array([0.2, -0.4])
    obs, rew, _, _, info = env.step(a)
    x, y = info["x"], info["y"]
    d0, d1 = 0.72 - 0.5, 0.72 - x
    r_x = -30 * d1**2 + 80 * (d0 - d1)
    r_y = 0.5 * (-15 * (0.3 - y) ** 2)
    r_s = -0.005 * (0.04 + 0.16)
    assert info["phase"] == "free" and info["r_safe"] == 0.0
    assert info["r_x"] == pytest.approx(r_x, abs=1e-12) and info["r_y"] == pytest.approx(r_y, abs=1e-12)
    assert info["r_smooth"] == pytest.approx(r_s, abs=1e-15)
    assert rew == pytest.approx(r_x + r_y + r_s, abs=1e-12)
    np.testing.assert_allclose(info["tau"], [8.0, -8.0])
    np.testing.assert_allclose(obs[6:8], [0.3 - y, 0.72 - x], atol=1e-12)


def test_contact_reward_phase_and_safety_by_hand():
    env = ForcePositionEnv()
    q = env.arm.ik(0.72 + 0.02, 0.4)  # 2 cm into the wall
    obs, info = env.reset(options={"q": q})
    assert info["phase"] == "contact" and obs[8] == 1.0
    assert info["F_x"] == pytest.approx(-40.0) and obs[4] == pytest.approx(-40.0 / 60.0)
    obs, rew, _, _, info = env.step(np.zeros(2))
    fx = info["F_x"]
    assert info["phase"] == "contact"
    assert info["r_x"] == pytest.approx(0.5 * (-0.05 * (fx + 15.0) ** 2) + 8.0, abs=1e-12)
    assert obs[7] == 0.0  # clipped at 0 inside the wall
    # Deep in the wall: the clip, and the safety penalty.
    q = env.arm.ik(0.72 + 0.05, 0.4)
    env.reset(options={"q": q})
    _, _, _, _, info = env.step(np.zeros(2))
    assert info["F_x"] == -60.0 and info["r_safe"] == -10.0


@given(fx=st.floats(-70.0, 5.0), d=st.floats(0.0, 0.3), d_prev=st.floats(0.0, 0.3), y_err=st.floats(-0.6, 0.6),
       a=st.lists(st.floats(-1.0, 1.0), min_size=2, max_size=2), w_p=st.floats(0.0, 1.0), w=st.floats(0.0, 1.0))
@settings(max_examples=60, deadline=None)
def test_the_reward_function_is_task_5s_and_affine_in_the_position_weight(fx, d, d_prev, y_err, a, w_p, w):
    """``fpctl.env.reward`` term by term against task §5 as written, and ``R(w) = R(w_p) + (w - w_p) dR/dw_p``."""
    from fpctl.env.force_position import reward

    env = ForcePositionEnv()
    r, t, wall = env.config.reward, env.config.task, env.config.wall
    env._set_weight(w_p)
    value, terms = reward(env._c, fx, d, d_prev, y_err, a)
    if abs(fx) > t.contact_threshold:
        r_x = -(1 - w_p) * r.force * (fx - t.target_force) ** 2 + r.contact_bonus
    else:
        r_x = -r.distance * d**2 + r.progress * (d_prev - d)
    expected = (r_x, -w_p * r.height * y_err**2, -r.safety_penalty if abs(fx) > r.safety_fraction * wall.f_max else 0.0,
                -r.smooth * (a[0] ** 2 + a[1] ** 2))
    assert terms[:4] == pytest.approx(expected, rel=1e-12, abs=1e-9) and value == pytest.approx(sum(expected))
    env._set_weight(w)
    other, _ = reward(env._c, fx, d, d_prev, y_err, a)
    assert other == pytest.approx(value + (w - w_p) * terms.dR_dw_p, rel=1e-9, abs=1e-7)


def test_phase_switches_when_force_crosses_threshold():
    env = ForcePositionEnv()
    # 0.2 mm in at rest: 0.4 N, below the 0.5 N contact threshold; 0.3 mm: 0.6 N, above.
    for depth, phase in ((0.0002, "free"), (0.0003, "contact")):
        _, info = env.reset(options={"q": env.arm.ik(0.72 + depth, 0.4)})
        assert info["phase"] == phase, depth


def test_render_rgb_array():
    env = ForcePositionEnv(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 0  # something is drawn
    assert ForcePositionEnv().render() is None


# -- bad input -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("options", "needle"),
    [
        ({"qq": [0, 0]}, "unknown reset option"),
        ({"q": [0.0]}, "q must be 2 finite numbers"),
        ({"q": [0.0, float("nan")]}, "q must be 2 finite numbers"),
        ({"v": "fast"}, "v must be 2"),
        ({"target_y": "high"}, "target_y must be a number"),
        ({"target_y": float("inf")}, "target_y must be finite"),
        ({"ee": [2.0, 2.0]}, "out of reach"),
        ({"q": [0, 0], "ee": [0.5, 0.5]}, "either q or ee"),
    ],
)
def test_bad_reset_options(options, needle):
    with pytest.raises(ResetOptionError, match=needle):
        ForcePositionEnv().reset(options=options)


def test_bad_constructor_arguments():
    with pytest.raises(ConfigError):
        ForcePositionEnv(config=3.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="render_mode"):
        ForcePositionEnv(render_mode="human")
    with pytest.raises(ValueError, match="backend"):
        ForcePositionEnv(backend="gpu")
    env = ForcePositionEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step([np.nan, 0.0])


# -- property-based ------------------------------------------------------------------------------

_ENV = ForcePositionEnv()
_actions = st.lists(
    st.tuples(st.floats(-3, 3, allow_nan=False), st.floats(-3, 3, allow_nan=False)), min_size=1, max_size=120
)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), actions=_actions, near=st.booleans())
def test_any_actions_keep_state_finite_and_force_bounded(seed, actions, near):
    env = _ENV
    opts = {"ee": [0.71, 0.4]} if near else None
    obs, _ = env.reset(seed=seed, options=opts)
    for a in actions:
        obs, rew, term, trunc, info = env.step(np.array(a))
        assert np.all(np.isfinite(obs)) and np.isfinite(rew)
        assert abs(info["F_x"]) <= 60.0 and env.observation_space.contains(obs)


@settings(max_examples=60, deadline=None)
@given(
    section=st.sampled_from(["wall", "task", "reward", "init"]),
    value=st.one_of(st.floats(allow_nan=True), st.text(max_size=5), st.booleans()),
)
def test_any_bad_config_value_is_a_config_error_or_valid(section, value):
    from dataclasses import fields

    cfg = Config()
    sec = getattr(cfg, section)
    for f in fields(sec):
        try:
            new = Config.from_dict({section: {f.name: value}})
        except ConfigError as exc:
            assert f"{section}.{f.name}" in str(exc)
        else:
            assert getattr(getattr(new, section), f.name) is not None
