"""The command line, end to end."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from fpctl.cli import build_parser, main
from fpctl.config import Config
from fpctl.model import ArmModel, arm_from_config

THREE = ["--set", "arm.urdf=planar_3dof"]


def _choices(command: str, option: str) -> tuple[str, ...]:
    """The choices ``fpctl COMMAND OPTION`` offers, as the parser lists them."""
    sub = next(a for a in build_parser()._actions if a.choices and command in a.choices)
    return tuple(next(a for a in sub.choices[command]._actions if option in a.option_strings).choices)


def test_model_json_matches_the_model(capsys):
    assert main(["model", "--json", "--q", "0.3,-0.5", "--v", "1,2", "--tau", "1,1"]) == 0
    rep = json.loads(capsys.readouterr().out)
    arm = ArmModel()
    q, v = np.array([0.3, -0.5]), np.array([1.0, 2.0])
    np.testing.assert_allclose(rep["M"], arm.M(q))
    np.testing.assert_allclose(rep["C"], arm.C(q, v))
    np.testing.assert_allclose(rep["J"], arm.J(q))
    np.testing.assert_allclose(rep["qdd"], arm.forward_dynamics(q, v, [1, 1], rep["f_ext"]))


def test_model_default_pose_is_the_paper_start(capsys):
    assert main(["model", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose(rep["ee_position"], [0.42, 0.64], atol=1e-12)


def test_model_json_on_the_three_link_arm(capsys):
    argv = ["model", "--json", *THREE, "--q", "0.3,-0.5,0.4", "--v", "1,2,-1", "--tau", "1,1,0.5"]
    assert main(argv) == 0
    rep = json.loads(capsys.readouterr().out)
    arm = arm_from_config(Config().with_overrides(["arm.urdf=planar_3dof"]))
    q, v, tau = np.array([0.3, -0.5, 0.4]), np.array([1.0, 2.0, -1.0]), np.array([1.0, 1.0, 0.5])
    assert rep["urdf"].endswith("planar_3dof.urdf") and len(rep["link_lengths"]) == 3
    np.testing.assert_allclose(rep["q"], q)
    np.testing.assert_allclose(rep["M"], arm.M(q))
    np.testing.assert_allclose(rep["C"], arm.C(q, v))
    np.testing.assert_allclose(rep["G"], arm.G(q))
    np.testing.assert_allclose(rep["J"], arm.J(q))  # 2 x 3
    np.testing.assert_allclose(rep["qdd"], arm.forward_dynamics(q, v, tau, rep["f_ext"]))


def test_model_on_the_three_link_arm_defaults_to_the_paper_start(capsys):
    assert main(["model", "--json", *THREE]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert len(rep["q"]) == 3 and rep["v"] == [0.0, 0.0, 0.0] and rep["tau"] == [0.0, 0.0, 0.0]
    np.testing.assert_allclose(rep["ee_position"], [0.42, 0.64], atol=1e-12)
    assert main(["model", *THREE, "--q", "0.1,0.2,0.3"]) == 0
    assert "M(q)" in capsys.readouterr().out


def test_model_tables(capsys):
    assert main(["model"]) == 0
    out = capsys.readouterr().out
    for word in ("M(q)", "C(q, v)", "G(q)", "J(q)", "ee_position", "kg m^2"):
        assert word in out


def test_bad_input_is_one_line_and_exit_2(capsys):
    assert main(["model", "--q", "1,x"]) == 2
    err = capsys.readouterr().err
    assert "--q" in err and "Traceback" not in err
    assert main(["episode", "--set", "wall.stifness=3"]) == 2
    assert "wall.stifness: unknown key" in capsys.readouterr().err
    assert main(["model", "--set", "arm.urdf=/nope.urdf"]) == 2
    assert "URDF file not found" in capsys.readouterr().err
    for command in (["compare"], ["robustness"], ["rollout", "--controller", "pid"], ["episode"], ["train"]):
        assert main([*command, "--seed", "-5"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "--seed: must be >= 0, got -5" in err, err


def test_episode(capsys):
    assert main(["episode", "--seed", "1001", "--policy", "zero"]) == 0
    out = capsys.readouterr().out
    assert "contact_ratio" in out and "500 steps" in out


@pytest.mark.parametrize("policy", _choices("episode", "--policy"))
def test_episode_on_the_three_link_arm(policy, capsys):
    assert main(["episode", *THREE, "--seed", "1001", "--policy", policy]) == 0
    out = capsys.readouterr().out
    assert f"{policy} actions, 500 steps" in out and "contact_ratio" in out
    torque = float(next(line for line in out.splitlines() if "mean_torque" in line).split()[1])
    assert (torque == 0.0) == (policy == "zero")


def test_console_script_runs():
    proc = subprocess.run([sys.executable, "-m", "fpctl.cli", "--version"], capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stdout.startswith("fpctl ")


def test_compare_end_to_end(tmp_path, capsys):
    import csv
    import io

    out = tmp_path / "cmp"
    assert main(["compare", "--controllers", "pid,hybrid", "--episodes", "2", "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    # 2 episodes are not the paper's protocol: no paper rows, and a line that says why.
    assert "hybrid" in printed and "No pid (paper) row:" in printed
    assert [line for line in printed.splitlines() if "(paper)" in line and "No pid (paper) row:" not in line] == []
    rows = list(csv.DictReader(io.StringIO((out / "episodes.csv").read_text())))
    assert [(r["controller"], r["seed"]) for r in rows] == [("pid", "1000"), ("pid", "1001"), ("hybrid", "1000"),
                                                            ("hybrid", "1001")]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["protocol"]["seeds"] == [1000, 1001] and summary["config"]["wall"]["x"] == 0.72
    agg = summary["controllers"]["hybrid"]["aggregates"]["contact_ratio"]
    mean = np.mean([float(r["contact_ratio"]) for r in rows if r["controller"] == "hybrid"])
    assert agg["mean"] == mean
    md = (out / "table1.md").read_text()
    assert "| pid (paper) |" not in md and "No pid (paper) row:" in md
    assert (out / "fig8.png").stat().st_size > 10_000
    # The same arguments give the same numbers.
    out2 = tmp_path / "cmp2"
    assert main(["compare", "--controllers", "pid,hybrid", "--episodes", "2", "--out", str(out2), "--quiet"]) == 0
    assert (out / "episodes.csv").read_text() == (out2 / "episodes.csv").read_text()


def test_compare_bad_input(capsys):
    assert main(["compare", "--controllers", "pid,lqr", "--episodes", "1"]) == 2
    assert "unknown controller 'lqr'; known:" in capsys.readouterr().err
    assert main(["compare", "--episodes", "0"]) == 2
    assert "--episodes must be >= 1" in capsys.readouterr().err
    assert main(["compare", "--set", "reward.w_p=2", "--episodes", "1"]) == 2
    assert "reward.w_p: must be >= 0 and <= 1" in capsys.readouterr().err


def test_a_controller_that_cannot_be_built_fails_before_any_episode_or_progress_bar(tmp_path, capsys):
    """Every controller is built before the first episode: the two-joint arm's policy on the three-joint arm
    stops the run before the PID's episode, and the command prints one line, no bar."""
    from fpctl.compare import compare

    cfg = Config().with_overrides(["arm.urdf=planar_3dof"])
    for workers in (1, 2):  # in this process, and before a pool of workers is started
        calls = []
        with pytest.raises(Exception, match="is for 9 observations and 2 actions; on this 3-joint arm the task"):
            compare(["pid", "sac"], cfg, episodes=1, ctrl_set={"sac": {"policy": "rl/policies/sac_seed42"}},
                    workers=workers, on_start=calls.append, on_done=lambda n, k, calls=calls: calls.append((n, k)))
        assert calls == []
    out = tmp_path / "cmp"
    assert main(["compare", "--controllers", "pid,sac", "--episodes", "1", "--set", "arm.urdf=planar_3dof",
                 "--ctrl-set", "sac.policy=rl/policies/sac_seed42", "--out", str(out)]) == 2
    captured = capsys.readouterr()
    assert captured.err.count("\n") == 1 and "is for 9 observations" in captured.err
    assert captured.out == "" and not out.exists()


def test_compare_reports_its_work_to_whoever_draws_the_progress(tmp_path):
    """``on_start`` gets each controller's episodes (the training seeds' together), ``on_done`` each episode
    finished; serial and in a pool alike."""
    from fpctl.compare import compare

    for workers in (1, 2):
        started, done = [], {}
        compare(["pid", "sac"], Config(), episodes=2, sac_seeds=[42, 43], workers=workers, on_start=started.append,
                on_done=lambda n, k, done=done: done.__setitem__(n, done.get(n, 0) + k))
        assert started == [{"pid": 2, "sac": 4}] and done == {"pid": 2, "sac": 4}


def test_rollout_figures(tmp_path, capsys):
    out = tmp_path / "ro"
    assert main(["rollout", "--controller", "hybrid", "--seed", "1001", "--out", str(out), "--gif"]) == 0
    for f in ("fig6.png", "fig7.png", "rollout.gif"):
        assert (out / f).stat().st_size > 5_000, f
