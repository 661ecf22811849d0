"""Arms of any number of joints: the observation's layout, the environment, the controllers (issue: n joints)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from fpctl.cli import main
from fpctl.config import Config
from fpctl.controllers import ControllerError, make
from fpctl.env import ForcePositionEnv
from fpctl.observation import Layout, ObservationError
from fpctl.rollout import run_episode

THREE = Config().with_overrides(["arm.urdf=planar_3dof"])


def test_layout():
    two = Layout(2)
    assert (two.size, two.q, two.v, two.fx, two.fy, two.y_err, two.d_wall, two.contact) == (
        9, slice(0, 2), slice(2, 4), 4, 5, 6, 7, 8)  # the paper's 9 numbers, in its order
    assert Layout(3).size == 11 and Layout.of(11) == Layout(3)
    low, high = Layout(3).bounds()
    assert low.shape == high.shape == (11,) and np.all(low[6:] == [-1, -1, -1, 0, 0])
    for bad in (10, 4, 0):
        with pytest.raises(ObservationError, match="2 n \\+ 5"):
            Layout.of(bad)


def test_three_link_environment_passes_the_checkers():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check

    env = ForcePositionEnv(THREE)
    assert env.observation_space.shape == (11,) and env.action_space.shape == (3,)
    with pytest.warns(UserWarning, match="infinity"):  # the joint angles and speeds are unbounded, as with two
        check_env(ForcePositionEnv(THREE), skip_render_check=True)
    sb3_check(ForcePositionEnv(THREE), warn=True)
    obs, info = env.reset(seed=1000)
    lay = env.layout
    np.testing.assert_array_equal(obs[lay.q], env._stepper.q)
    assert env.arm.fk(obs[lay.q]) == pytest.approx([info["x"], info["y"]], abs=1e-12)
    obs, *_ = env.step(np.array([0.1, -0.2, 0.3]))
    np.testing.assert_allclose(obs[lay.v] * env.config.task.velocity_scale, env._stepper.v, rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match="3 numbers"):
        env.step(np.zeros(2))
    obs, _ = env.reset(options={"q": [1.2, -0.5, -0.4], "v": [0.0, 0.1, 0.0]})
    np.testing.assert_array_equal(obs[:3], [1.2, -0.5, -0.4])


def test_numerical_ik_of_the_redundant_arm():
    arm = ForcePositionEnv(THREE).arm
    rng = np.random.default_rng(3)
    for x, y in rng.uniform([0.3, 0.1], [0.7, 0.5], (20, 2)):  # within the 0.9 m reach
        for elbow in ("up", "down"):
            q = arm.ik(x, y, elbow)
            np.testing.assert_allclose(arm.fk(q), [x, y], rtol=0, atol=1e-9)
            assert np.all(np.sign(q[1:]) == (-1 if elbow == "up" else 1))  # every later joint bends that way
    assert np.all(arm.ik(0.5, 0.4) == arm.ik(0.5, 0.4))  # deterministic
    from fpctl.model import ModelError

    with pytest.raises(ModelError, match="out of reach"):
        arm.ik(1.0, 0.5)


def test_the_posture_task_does_not_move_the_end_effector():
    """The null-space torque changes the joint accelerations but not the end effector's: J M^-1 N^T tau_0 = 0."""
    from fpctl.controllers.base import State

    ctrl = make("hybrid", THREE, settings={"posture_damping": 0.0})
    arm = ctrl.arm
    q, v = arm.ik(0.6, 0.4), np.array([0.3, -0.2, 0.5])
    k = ctrl.kinematics(State(q, v, 0.0, 0.0, 0.1, 0.1, False))
    a, f = np.array([0.5, -1.0]), np.array([2.0, 0.0])
    ctrl._posture = q.copy()  # at the posture: no null-space torque
    without = ctrl.torque(k, a, f)
    ctrl._posture = q + np.array([0.2, -0.3, 0.4])  # away from it
    extra = ctrl.torque(k, a, f) - without
    assert np.linalg.norm(extra) > 0.05  # N m: not nothing
    np.testing.assert_allclose(k.J @ np.linalg.solve(k.M, extra), 0.0, atol=1e-10)  # no EE acceleration


@pytest.mark.parametrize("name", ["pid", "impedance", "hybrid", "mpc"])
def test_every_controller_runs_the_three_link_arm(name):
    settings = {"codegen": False} if name == "mpc" else None
    ctrl = make(name, THREE, settings=settings)
    ro = run_episode(ForcePositionEnv(THREE), ctrl, 1000)
    assert ro.tau.shape == (500, 3) and np.all(np.isfinite(ro.tau))
    if name in ("hybrid", "mpc"):  # they reach the wall and press it (measured: contact 0.96 and 0.93)
        contact = np.abs(ro.F_x) > 0.5
        assert contact.mean() > 0.9


def test_sac_refuses_a_policy_of_another_arm():
    from fpctl.controllers.sac import shipped_policy

    paper = {"policy": str(shipped_policy(42))}
    with pytest.raises(ControllerError, match=r"9 observations and 2 actions; on this 3-joint arm the task has 11"):
        make("sac", THREE, settings=paper)
    own = make("sac", THREE)  # the arm's own shipped policy
    assert own.policy_path.endswith("rl/policies/planar_3dof/sac_seed42") and own.net.obs_dim == 11


def test_each_arm_has_its_own_tuned_settings():
    from fpctl.model import arm_name

    assert arm_name(Config()) == "" and arm_name(THREE) == "planar_3dof"
    hybrid = make("hybrid", THREE)
    assert hybrid.provenance["file"].endswith("baselines/planar_3dof/hybrid.toml")
    assert "arm.urdf=planar_3dof" in hybrid.provenance["command"]
    assert hybrid.settings != make("hybrid").settings
    from fpctl.config import load_settings
    from fpctl.controllers.mpc import MPCSettings

    _, mpc = load_settings(MPCSettings, None, "mpc", arm="planar_3dof")  # without compiling its solver
    assert mpc["file"].endswith("baselines/planar_3dof/mpc.toml") and "by hand" in mpc["method"]
    pid = make("pid", THREE)  # the paper's gains, copied to the arm's own file, and it says so
    assert pid.provenance["file"].endswith("baselines/planar_3dof/pid.toml")
    assert "copied unchanged" in pid.provenance["method"] and pid.settings == make("pid").settings
    assert "arm" not in make("pid").provenance


#: The shipped UR5 task (its sub-chain, wall and drives), wherever the tests run from.
UR5_TASK = Config.from_toml(Path(__file__).resolve().parents[1] / "fpctl" / "tasks" / "ur5.toml")
UR5 = Config().with_overrides(["arm.robot=ur5", "arm.joints=shoulder_lift_joint,elbow_joint,wrist_1_joint",
                               "arm.posture=wrist_2_joint=0.3"])


def test_ur5_sub_chain_is_the_full_robot_at_its_held_posture():
    """The moving joints' block of the full UR5's mass matrix, and their bias forces, at the held posture."""
    import pinocchio as pin

    from fpctl.model import arm_from_config

    arm = arm_from_config(UR5)
    assert arm.nq == 3 and arm.plane == (0, 2)  # the robot's x-z plane, height along z (gravity -z)
    full = arm.full_model
    data = full.createData()
    moving = [full.joints[full.getJointId(n)].idx_q for n in ("shoulder_lift_joint", "elbow_joint", "wrist_1_joint")]
    rng = np.random.default_rng(5)
    for _ in range(20):
        q, v = rng.uniform(-2, 2, 3), rng.uniform(-3, 3, 3)
        qf, vf = pin.neutral(full), np.zeros(full.nv)
        qf[moving], vf[moving] = q, v
        qf[full.joints[full.getJointId("wrist_2_joint")].idx_q] = 0.3
        M = pin.crba(full, data, qf)
        M = np.triu(M) + np.triu(M, 1).T
        np.testing.assert_allclose(arm.M(q), M[np.ix_(moving, moving)], rtol=0, atol=1e-9)
        nle = pin.nonLinearEffects(full, data, qf, vf)[moving]
        np.testing.assert_allclose(arm.C(q, v) + arm.G(q), nle, rtol=0, atol=1e-9)
    np.testing.assert_allclose(arm.effort_limit, [150.0, 150.0, 28.0])


def test_ur5_environment_and_controllers():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check

    env = ForcePositionEnv(UR5_TASK)
    assert env.observation_space.shape == (11,) and env.action_space.shape == (3,)
    with pytest.warns(UserWarning, match="infinity"):
        check_env(ForcePositionEnv(UR5_TASK), skip_render_check=True)
    sb3_check(env, warn=True)
    ro = run_episode(env, make("hybrid", env.config), 1000)
    assert (np.abs(ro.F_x) > 0.5).mean() > 0.94  # measured 0.954
    # The MPC's model does not know the drives; its shipped settings keep the plan's joint speeds within 95 %
    # of the URDF's limits (mpc.joint_speed), short of where the drives act.
    from dataclasses import replace

    from fpctl.config import load_settings
    from fpctl.controllers.mpc import MPCSettings
    from fpctl.model import arm_name

    shipped, _ = load_settings(MPCSettings, None, "mpc", arm=arm_name(UR5_TASK))
    assert shipped.joint_speed == 0.95
    ro = run_episode(env, make("mpc", env.config, settings=replace(shipped, codegen=False)), 1000)
    assert (np.abs(ro.F_x) > 0.5).mean() > 0.94  # measured 0.956
    # within the URDF's limits (measured: 95-99 % of them, the impact's reactions past the plan's 95 %)
    assert np.all(np.abs(np.asarray(ro.v)).max(axis=0) < env.arm.model.velocityLimit)


def test_robot_sub_chain_errors_name_the_field():
    from fpctl.config import ConfigError
    from fpctl.model import ModelError, arm_from_config

    for overrides, match in [(["arm.joints=no_such_joint"], "no joint 'no_such_joint'"),
                             (["arm.joints=elbow_joint", "arm.posture=elbow_joint=1"], "moves"),
                             (["arm.joints=shoulder_pan_joint,elbow_joint"], "not parallel")]:
        with pytest.raises(ModelError, match=match):
            arm_from_config(Config().with_overrides(["arm.robot=ur5", *overrides]))
    with pytest.raises(ConfigError, match="arm.posture: expected name=angle"):
        arm_from_config(Config().with_overrides(["arm.robot=ur5", "arm.joints=elbow_joint", "arm.posture=x"]))


def test_a_robot_sub_chain_has_its_own_settings_name():
    from fpctl.model import arm_name

    assert arm_name(UR5_TASK) == "ur5__shoulder_lift_elbow_wrist_1"
    assert arm_name(Config().with_overrides(["arm.robot=ur5"])) == "ur5"


def test_ur5_sub_chain_against_mujoco():
    """MuJoCo reads the UR5's URDF (its meshes left out); at the held posture its mass matrix and bias forces,
    restricted to the moving joints, equal fpctl.model's sub-chain."""
    import re

    mujoco = pytest.importorskip("mujoco")
    from pathlib import Path

    import example_robot_data as erd

    from fpctl.model import arm_from_config

    xml = Path(erd.load("ur5").urdf).read_text()
    for tag in ("visual", "collision"):
        xml = re.sub(rf"<{tag}>.*?</{tag}>", "", xml, flags=re.DOTALL)
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    arm = arm_from_config(UR5)
    names = [m.joint(i).name for i in range(m.njnt)]
    moving = [names.index(n) for n in ("shoulder_lift_joint", "elbow_joint", "wrist_1_joint")]
    full = np.zeros((m.nv, m.nv))
    rng = np.random.default_rng(6)
    for _ in range(10):
        q, v = rng.uniform(-2, 2, 3), rng.uniform(-3, 3, 3)
        d.qpos[:], d.qvel[:] = 0.0, 0.0
        d.qpos[moving], d.qvel[moving] = q, v
        d.qpos[names.index("wrist_2_joint")] = 0.3
        mujoco.mj_forward(m, d)
        if hasattr(d, "qM"):
            mujoco.mj_fullM(m, full, d.qM)
        else:
            mujoco.mj_fullM(m, d, full)
        np.testing.assert_allclose(full[np.ix_(moving, moving)], arm.M(q), rtol=0, atol=1e-9)
        np.testing.assert_allclose(d.qfrc_bias[moving], arm.C(q, v) + arm.G(q), rtol=0, atol=1e-9)


def test_ur5_drives_hold_random_torques_within_bounds():
    """Full torques of random sign, each held for half a second (what a saturated policy commands). On the
    UR5, whose model has no joint damping, they spin the joints up until the simulation diverges; the task's
    drives (actuator.speed_limit) keep it bounded. They act at every physics sub-step but brake with the
    effort limit at most, and the other joints' reactions still drag a joint past its 3.15 rad/s (measured: up
    to 8.8 rad/s)."""
    from fpctl.env import SimulationDiverged

    task = UR5_TASK
    assert task.actuator.speed_limit

    def fastest(cfg, episodes):
        env, top = ForcePositionEnv(cfg), 0.0
        for ep in range(episodes):
            env.reset(seed=ep)
            rng = np.random.default_rng(ep)
            for i in range(500):
                if i % 50 == 0:
                    a = rng.choice([-1.0, 1.0], 3)
                env.step(a)
                top = max(top, float(np.abs(env._stepper.v).max()))
        return top

    assert fastest(task, 10) < 12.0
    with pytest.raises(SimulationDiverged):
        fastest(task.with_overrides(["actuator.speed_limit=false"]), 10)


def test_speed_limits_need_the_urdf_velocity_limits(tmp_path):
    """The drives, the MPC's joint speed limit and the bound read the URDF's velocity limits; an arm without
    them is refused in one line naming the setting that needs them."""
    import xml.etree.ElementTree as ET

    from fpctl.bounds import min_time_to_wall
    from fpctl.config import ConfigError
    from fpctl.model import arm_from_config, default_urdf

    tree = ET.parse(default_urdf())
    for limit in tree.iter("limit"):
        limit.set("velocity", "0")
    path = tmp_path / "no_velocity_limits.urdf"
    tree.write(path)
    cfg = Config().with_overrides([f'arm.urdf="{path}"'])
    ForcePositionEnv(cfg)  # without drives the limits are not needed
    with pytest.raises(ConfigError, match="actuator.speed_limit: every joint needs a positive URDF velocity limit"):
        ForcePositionEnv(cfg.with_overrides(["actuator.speed_limit=true"]))
    with pytest.raises(ConfigError, match="mpc.joint_speed: every joint needs a positive URDF velocity limit"):
        make("mpc", cfg, settings={"joint_speed": 0.9, "codegen": False})
    with pytest.raises(ConfigError, match="joint_speed: every joint needs"):
        min_time_to_wall(seed=1000, config=cfg, intervals=5, joint_speed=1.0)
    np.testing.assert_array_equal(arm_from_config(Config()).speed_limits("x"), [30.0, 30.0])


# -- an arm fpctl cannot use: one line, exit status 2, before any output -------------------------------------


def _paper_urdf_with(tmp_path: Path, name: str, change) -> Path:
    """A copy of the paper's URDF, ``change(tree)`` applied, written to ``tmp_path / name``."""
    import xml.etree.ElementTree as ET

    from fpctl.model import default_urdf

    tree = ET.parse(default_urdf())
    change(tree)
    tree.write(tmp_path / name)
    return tmp_path / name


def _first_joint(tree):
    return next(j for j in tree.iter("joint") if j.get("type") == "revolute")


def _broken_urdf(tmp_path: Path, kind: str) -> Path:
    if kind == "not_xml":
        (tmp_path / "not_xml.urdf").write_text("this is not XML <robot\n")
        return tmp_path / "not_xml.urdf"
    if kind == "no_limit":
        return _paper_urdf_with(tmp_path, "no_limit.urdf", 
                                lambda t: _first_joint(t).remove(_first_joint(t).find("limit")))
    return _paper_urdf_with(tmp_path, "no_effort.urdf", lambda t: _first_joint(t).find("limit").attrib.pop("effort"))


@pytest.mark.parametrize(("kind", "reason"), [
    ("no_limit", "Joint [joint1] is of type REVOLUTE but it does not specify limits"),
    ("no_effort", "joint [joint1]: limit has no effort"),
    ("not_xml", "not well-formed XML (XML_ERROR_PARSING_ELEMENT at line 1: XMLElement name=robot)"),
])
@pytest.mark.parametrize("command", [["model"], ["compare", "--controllers", "pid", "--episodes", "1"]],
                         ids=["model", "compare"])
def test_a_broken_urdf_is_one_line_with_the_parsers_reason(tmp_path, kind, reason, command):
    """urdfdom, the C++ parser, writes its reasons to the process's stderr: in a fresh process (so that what
    reaches file descriptors 1 and 2 is checked), only fpctl's one line, with the reason, reaches them."""
    import subprocess
    import sys

    path = _broken_urdf(tmp_path, kind)
    proc = subprocess.run([sys.executable, "-m", "fpctl.cli", *command, "--set", f'arm.urdf="{path}"',
                           *(["--out", str(tmp_path / "out")] if command[0] == "compare" else [])],
                          check=False, capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == ""
    assert proc.stderr == f"fpctl {command[0]}: error: cannot parse URDF {path}: {reason}\n"


def test_effort_limits_are_checked_by_model_as_by_compare(tmp_path, capsys):
    def no_effort(tree):
        _first_joint(tree).find("limit").set("effort", "0")

    path = _paper_urdf_with(tmp_path, "zero_effort.urdf", no_effort)
    for command in (["model"], ["compare", "--controllers", "pid", "--episodes", "1", "--out", str(tmp_path / "o")]):
        assert main([*command, "--set", f'arm.urdf="{path}"']) == 2
        out, err = capsys.readouterr()
        assert out == ""
        assert err == f"fpctl {command[0]}: error: arm.urdf: every joint needs a positive effort limit, got joint1=0, " \
                      "joint2=20 N m\n"


def test_a_wall_out_of_reach_is_refused_before_any_output(tmp_path, capsys):
    """A 0.95 m arm and its wall 1.02 m from the shoulder: one line naming both distances, no progress bar."""
    def shorter(tree):
        next(j for j in tree.iter("joint") if j.get("name") == "ee_fixed").find("origin").set("xyz", "0.45 0 0")

    path = _paper_urdf_with(tmp_path, "short.urdf", shorter)
    argv = ["compare", "--controllers", "pid", "--episodes", "1", "--out", str(tmp_path / "o"),
            "--set", f'arm.urdf="{path}"', "--set", "wall.x=1.0", "--set", "task.target_y=0.2"]
    assert main(argv) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err == ("fpctl compare: error: wall.x, task.target_y: the wall's contact point (1, 0.2) m cannot be "
                   "reached: 1.02 m from the shoulder, beyond the arm's reach of 0.95 m\n")
    assert not (tmp_path / "o").exists()


def test_the_task_is_checked_against_the_arms_reach():
    from fpctl.config import ConfigError
    from fpctl.env import task_arm

    for cfg in (Config(), THREE, UR5_TASK):  # the shipped arms reach all of their tasks' points
        for rand in ("false", "true"):
            for curriculum in (False, True):
                task_arm(cfg.with_overrides([f"task.randomize_target={rand}"]), curriculum)
    for overrides, curriculum, message in [
        (["init.x_range=[0.6, 0.7]"], False,
         ("init.x_range, init.y_range: the start position (0.7, 0.7) m cannot be reached: 0.9899 m from the "
          "shoulder, beyond the arm's reach of 0.9 m")),
        (["init.x_range=[-0.05, 0.05]", "init.y_range=[0.02, 0.05]"], False,
         ("init.x_range, init.y_range: the start position (0, 0.02) m cannot be reached: 0.02 m from the shoulder, "
          "nearer than the arm can fold (0.1 m)")),
        (["task.randomize_target=true", "task.target_y_range=[0.1, 0.6]"], False,
         "wall.x, task.target_y_range: the wall's contact point (0.72, 0.6) m cannot be reached: 0.9372 m"),
        (["init.near_wall_y_range=[0.2, 0.6]"], True,
         "wall.x, init.near_wall_d_range, init.near_wall_y_range: the near-wall start position (0.715, 0.6) m"),
    ]:
        with pytest.raises(ConfigError, match="^" + re.escape(message)):
            task_arm(Config().with_overrides(overrides), curriculum)
    task_arm(Config().with_overrides(["init.near_wall_y_range=[0.2, 0.6]"]))  # no curriculum, no near-wall starts
    with pytest.raises(ConfigError, match="the wall's contact point"):
        ForcePositionEnv(Config().with_overrides(["wall.x=0.95"]))  # the environment loads its arm there


# -- the arm's position limits (issue 29) -------------------------------------------------------------------------

#: ``ArmModel.ik`` as it was before the limits were read, on each shipped arm's start and near-wall regions.
STARTS = Path(__file__).resolve().parent / "data" / "ik_starts.json"


@pytest.mark.parametrize("name, config", [("planar_2dof", Config()), ("planar_3dof", THREE),
                                          ("ur5__shoulder_lift_elbow_wrist_1", UR5_TASK)])
def test_the_shipped_arms_start_where_they_did(name, config):
    """Every recorded start of the shipped arms was within their limits and in (-pi, pi]: the same now, to the
    CPU's rounding: 1e-13 rad (NumPy's float64 trigonometry is SVML's on AVX-512 and libm's elsewhere; the
    starts were recorded on AVX-512, and an AVX2-only AMD EPYC gives them to 1e-15 rad, not to the bit)."""
    import json

    from fpctl.model import arm_from_config

    arm = arm_from_config(config)
    lower, upper = (np.asarray(b) for b in (arm.model.lowerPositionLimit, arm.model.upperPositionLimit))
    for elbow, rows in json.loads(STARTS.read_text())[name].items():
        for x, y, q in rows:
            assert np.all((lower <= q) & (q <= upper)) and np.all(np.abs(q) <= np.pi)
            np.testing.assert_allclose(arm.ik(x, y, elbow), q, rtol=0.0, atol=1e-13,
                                       err_msg=f"{name}, elbow {elbow}, ({x}, {y})")


PANDA = Config().with_overrides(["arm.robot=panda", "arm.joints=panda_joint2,panda_joint4,panda_joint6"])


def test_a_seven_joint_robots_sub_chain_starts_within_its_limits():
    """The panda's joints 2, 4 and 6 (parallel at rest): its limits leave each less than a turn (joint 4 only
    negative, joint 6 only positive). Before they were read, 37 of the start region's 7 x 7 points had an angle
    beyond pi, 39 broke a limit (one of them three), and the later joints' signs took three patterns."""
    from fpctl.model import arm_from_config

    arm = arm_from_config(PANDA)
    lower, upper = arm.position_limits
    np.testing.assert_allclose(arm.reference_posture(0.42, 0.64), (lower + upper) / 2)  # every joint narrow
    init = PANDA.init
    starts = [(x, y) for x in np.linspace(*init.x_range, 7) for y in np.linspace(*init.y_range, 7)]
    qs = np.array([arm.ik(x, y) for x, y in starts])
    assert np.all((lower <= qs) & (qs <= upper)) and np.all(np.abs(qs) <= np.pi)
    assert len({tuple(np.sign(q[1:])) for q in qs}) == 1  # one branch
    for (x, y), q in zip(starts, qs):
        np.testing.assert_allclose(arm.fk(q), [x, y], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(arm.ik(0.42, 0.64), arm.ik(0.42, 0.64))  # deterministic
    held = arm.ik(-0.5, 0.5)  # the shoulder at its limit, the others take up the rest
    assert held[0] == lower[0] and np.all((lower <= held) & (held <= upper))
    np.testing.assert_allclose(arm.fk(held), [-0.5, 0.5], rtol=0, atol=1e-9)


def test_the_reference_posture_is_the_configs():
    env = ForcePositionEnv(PANDA.with_overrides(["init.posture=[0.0, -1.2, 1.5]"]))
    obs, info = env.reset(seed=1)
    q = obs[env.layout.q]
    np.testing.assert_allclose(q, env.arm.ik(info["x"], info["y"], posture=[0.0, -1.2, 1.5]), rtol=0, atol=1e-9)
    assert np.max(np.abs(q - env.arm.ik(info["x"], info["y"]))) > 0.1  # not the default's
    from fpctl.config import ConfigError

    for posture, message in [("[0.0, -1.2]", "init.posture: expected 3 angles, one per joint of the arm, got 2"),
                             ("[0.0, 1.2, 1.5]", ("init.posture: panda_joint4 = 1.2 rad is outside its limits "
                                                  "[-3.072, -0.0698] rad"))]:
        with pytest.raises(ConfigError, match="^" + re.escape(message)):
            ForcePositionEnv(PANDA.with_overrides([f"init.posture={posture}"]))
    with pytest.raises(ConfigError, match=r"^init.posture: must be a list of numbers \(rad\), got 1.0$"):
        Config().with_overrides(["init.posture=1.0"])


def test_a_start_out_of_the_limits_is_refused_in_one_line(capsys, tmp_path):
    from fpctl.env import ResetOptionError

    env = ForcePositionEnv(PANDA)
    message = ("ee: the start position (-0.6, 0.1) m cannot be reached: point (-0.6, 0.1) is out of the joint "
               "limits: within them the end effector stops 0.531 m from it (panda_joint2, panda_joint4, "
               "panda_joint6 at their limits)")
    with pytest.raises(ResetOptionError, match="^" + re.escape(message) + "$"):
        env.reset(options={"ee": [-0.6, 0.1]})
    argv = ["compare", "--controllers", "pid", "--episodes", "1", "--out", str(tmp_path / "o"),
            "--set", "arm.robot=panda", "--set", "arm.joints=panda_joint2,panda_joint4,panda_joint6",
            "--set", "init.x_range=[-0.61, -0.6]", "--set", "init.y_range=[0.1, 0.11]"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("fpctl compare: error: init.x_range, init.y_range: the start position (-0.6")
    assert "is out of the joint limits: within them the end effector stops" in err
