"""Policies that say what they are (issue 26): every policy's description records the SHA-256 of its weights and
the arm it was trained on, and a pair of files that do not belong together, or a policy of another arm, is refused
in one line naming both."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import pytest
from _cli import one_line_error

from fpctl.config import Config
from fpctl.controllers import ControllerError, make
from fpctl.controllers.sac import shipped_policy
from fpctl.learn.policy import PolicyError, check_arm, export_policy, load_policy, policy_paths
from fpctl.model import arm_name, default_urdf
from fpctl.resources import shipped

ROOT = shipped("rl", "policies")
#: Every shipped policy description, wherever it lies under rl/policies: a new one is covered without a change here.
SHIPPED = sorted(ROOT.rglob("*.json"))
THREE = Config().with_overrides(["arm.urdf=planar_3dof"])
UR5_TASK = Config.from_toml(Path(__file__).resolve().parents[1] / "fpctl" / "tasks" / "ur5.toml")
UR5_ARM = "ur5__shoulder_lift_elbow_wrist_1"
TINY = {"hidden1": 16, "hidden2": 16, "hidden3": 8, "learning_starts": 100, "buffer_size": 500,
        "eval_every": 10**6, "eval_episodes": 1, "checkpoint_every": 10**6}


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _one_line(exc: pytest.ExceptionInfo, *needles: str) -> str:
    """The error's message is one line holding every needle."""
    msg = str(exc.value)
    assert "\n" not in msg and "Traceback" not in msg, msg
    for n in needles:
        assert n in msg, msg
    return msg


def _pair(tmp_path: Path, name: str, description: Path, weights: Path, **changes) -> Path:
    """A policy ``tmp_path/name`` from the description of one policy (with ``changes``) and the weights of another."""
    desc = json.loads(description.read_text()) | changes
    (tmp_path / f"{name}.json").write_text(json.dumps(desc, indent=2))
    shutil.copyfile(weights, tmp_path / f"{name}.safetensors")
    return tmp_path / name


# -- the shipped policies ------------------------------------------------------------------------


def test_every_shipped_policy_file_has_its_pair():
    weights = sorted(ROOT.rglob("*.safetensors"))
    assert [p.with_suffix(".json") for p in weights] == SHIPPED
    # the paper's arm's nine (sac, sac_dr, sac_conditioned; seeds 42-44) and one for each other shipped arm
    assert len([p for p in SHIPPED if p.parent == ROOT]) == 9
    assert {p.parent.name for p in SHIPPED if p.parent != ROOT} == {"planar_3dof", UR5_ARM}


@pytest.mark.parametrize("description", SHIPPED, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_shipped_policy_verifies(description):
    """Its digest is its weights', its arm is its folder's (rl/policies/<arm>/, the paper's arm at the top) and
    the training config's, and the sac controller loads it for a task on that arm."""
    desc = json.loads(description.read_text())
    arm = "" if description.parent == ROOT else description.parent.name
    trained_on = Config.from_dict(desc["training"]["config"])
    assert desc["arm"] == arm == arm_name(trained_on)
    assert desc["weights"] == description.with_suffix(".safetensors").name
    assert desc["weights_sha256"] == _sha256(description.with_suffix(".safetensors"))
    net, loaded = load_policy(description, arm=arm)
    assert loaded == desc and net.obs_dim == desc["architecture"]["obs_dim"]
    ctrl = make("sac", trained_on, settings={"policy": str(description.with_suffix(""))})
    assert ctrl.net.act_dim == ctrl.arm.nq and ctrl.description == desc


def test_each_arm_runs_its_own_shipped_policy():
    for cfg, arm in ((Config(), ""), (THREE, "planar_3dof"), (UR5_TASK, UR5_ARM)):
        ctrl = make("sac", cfg)
        assert ctrl.description["arm"] == arm and ctrl.policy_path == str(shipped_policy(42, arm=arm))


# -- what export writes --------------------------------------------------------------------------


def test_export_records_the_weights_digest_and_the_arm(tmp_path):
    from fpctl.env import ForcePositionEnv
    from fpctl.learn.sac import PaperSAC
    from fpctl.learn.settings import SACSettings

    model = PaperSAC(ForcePositionEnv(THREE), SACSettings(**TINY), seed=0)
    # meta cannot say otherwise: what the weights are and their arm are export_policy's own
    w, j = export_policy(model, tmp_path / "p", {"arm": "", "weights_sha256": "0" * 64}, arm="planar_3dof")
    desc = json.loads(j.read_text())
    assert desc["weights_sha256"] == _sha256(w) and desc["arm"] == "planar_3dof"
    assert load_policy(tmp_path / "p", arm="planar_3dof")[1] == desc
    with pytest.raises(TypeError, match="arm must be an arm's name"):
        export_policy(model, tmp_path / "q", {}, arm=None)


def test_training_records_the_arm_it_trained_on(tmp_path):
    from fpctl.learn.settings import SACSettings
    from fpctl.train import train

    train(tmp_path / "run", seed=1, steps=120, config=THREE, settings=SACSettings(**TINY))
    _, desc = load_policy(tmp_path / "run" / "policy", arm="planar_3dof")
    assert desc["arm"] == "planar_3dof" and desc["weights_sha256"] == _sha256(tmp_path / "run" / "policy.safetensors")
    with pytest.raises(PolicyError) as exc:
        load_policy(tmp_path / "run" / "policy", arm="")
    _one_line(exc, "trained on the arm 'planar_3dof'", "the task's arm is the paper's arm")


# -- parts that do not belong together -------------------------------------------------------------


def test_another_seeds_weights_under_a_description_are_refused(tmp_path):
    w43, _ = policy_paths(shipped_policy(43))
    p = _pair(tmp_path, "p", policy_paths(shipped_policy(42))[1], w43)
    w, j = policy_paths(p)
    with pytest.raises(PolicyError) as exc:
        load_policy(p)
    _one_line(exc, str(w), str(j), "not the weights", _sha256(w43)[:16], "keep each policy's two files together")
    with pytest.raises(ControllerError) as exc:
        make("sac", settings={"policy": str(p)})
    _one_line(exc, "sac: ", str(w), "not the weights")


def test_cli_refuses_swapped_weights(tmp_path, capsys):
    """``fpctl sweep pareto --conditioned`` loads the policies it is given: one line, exit status 2."""
    p = _pair(tmp_path, "p", policy_paths(shipped_policy(42, conditioned=True))[1],
              policy_paths(shipped_policy(43, conditioned=True))[0])
    w, j = policy_paths(p)
    one_line_error(capsys, ["sweep", "pareto", "--conditioned", str(p), "--weights", "0.5", "--episodes", "1",
                        "--out", str(tmp_path / "sweep"), "--quiet"], str(w), str(j), "not the weights")


def test_a_description_naming_another_arm_is_refused(tmp_path):
    ur5_w, ur5_j = policy_paths(shipped_policy(42, arm=UR5_ARM))
    p = _pair(tmp_path, "ur5_says_three", ur5_j, ur5_w, arm="planar_3dof")
    with pytest.raises(ControllerError) as exc:
        make("sac", UR5_TASK, settings={"policy": str(p)})
    _one_line(exc, str(policy_paths(p)[1]), "trained on the arm 'planar_3dof'", f"the task's arm is the arm '{UR5_ARM}'")
    with pytest.raises(PolicyError) as exc:
        load_policy(p, arm=UR5_ARM)
    _one_line(exc, "'planar_3dof'", f"'{UR5_ARM}'")
    paper_w, paper_j = policy_paths(shipped_policy(42))
    p = _pair(tmp_path, "paper_says_three", paper_j, paper_w, arm="planar_3dof")
    with pytest.raises(ControllerError) as exc:
        make("sac", settings={"policy": str(p)})
    _one_line(exc, "trained on the arm 'planar_3dof'", "the task's arm is the paper's arm ('')")


@pytest.mark.parametrize(("policy_arm", "task", "task_arm"), [("planar_3dof", UR5_TASK, UR5_ARM),
                                                               (UR5_ARM, THREE, "planar_3dof")],
                         ids=["three-link policy on the UR5 sub-chain", "UR5 policy on the three-link arm"])
def test_a_policy_of_another_arm_with_the_same_sizes_is_refused(policy_arm, task, task_arm):
    """The three-link arm and the UR5's three-joint sub-chain both have 11 observations and 3 joints: the sizes
    agree, the arms do not."""
    policy = shipped_policy(42, arm=policy_arm)
    with pytest.raises(ControllerError) as exc:
        make("sac", task, settings={"policy": str(policy)})
    _one_line(exc, str(policy_paths(policy)[1]), f"trained on the arm '{policy_arm}'",
              f"the task's arm is the arm '{task_arm}'")
    with pytest.raises(PolicyError) as exc:
        check_arm(load_policy(policy)[1], task_arm, policy)
    _one_line(exc, policy_arm, task_arm)


def test_cli_refuses_the_papers_policy_on_another_two_joint_arm(tmp_path, capsys):
    """An arm with no policy of its own used to get the paper's when the sizes agreed; now it is refused."""
    urdf = tmp_path / "my_arm.urdf"
    shutil.copyfile(default_urdf(), urdf)
    one_line_error(capsys, ["compare", "--controllers", "sac", "--episodes", "1", "--workers", "1", "--quiet",
                        "--out", str(tmp_path / "out"), "--set", f'arm.urdf="{urdf}"'],
               "fpctl compare: error: sac: ", str(policy_paths(shipped_policy(42))[1]),
               "trained on the paper's arm ('')", "the task's arm is the arm 'my_arm'")
    assert not (tmp_path / "out").exists()


# -- descriptions that do not say ------------------------------------------------------------------


def test_a_description_without_digest_or_arm_is_refused(tmp_path):
    """A policy exported before the digest and the arm were recorded is refused, saying how to mend it."""
    w, j = policy_paths(shipped_policy(42))
    desc = json.loads(j.read_text())
    for field, needle in (("weights_sha256", "no weights_sha256"), ("arm", "no arm")):
        p = _pair(tmp_path, f"no_{field}", j, w)
        p.with_suffix(".json").write_text(json.dumps({k: v for k, v in desc.items() if k != field}))
        with pytest.raises(PolicyError) as exc:
            load_policy(p)
        _one_line(exc, str(p.with_suffix(".json")), needle, "export it again (fpctl export)")
    for change, needle in (({"weights_sha256": "abc"}, "weights_sha256 must be the 64 hexadecimal digits"),
                           ({"weights_sha256": None}, "weights_sha256 must be"),
                           ({"weights_sha256": "g" * 64}, "weights_sha256 must be"),
                           ({"arm": 3}, "arm must be an arm's name"),
                           ({"arm": "x" * 201}, "at most 200 characters")):
        with pytest.raises(PolicyError) as exc:
            load_policy(_pair(tmp_path, "bad", j, w, **change))
        _one_line(exc, needle)
    # hexadecimal digits in either case are the same digest
    net, loaded = load_policy(_pair(tmp_path, "upper", j, w, weights_sha256=desc["weights_sha256"].upper()), arm="")
    assert loaded["seed"] == 42 and net.obs_dim == 9
