"""``--ctrl-set NAME.FIELD=VALUE``: one field of a controller's settings from the command line, checked as
``--set`` checks the task's, recorded with the results, and part of every key that keeps a result."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import pytest
import tomllib
from _cli import one_line_error

from fpctl import robustness, sweep
from fpctl.cli import main
from fpctl.compare import checked_ctrl_set, evaluate, settings_fingerprint, settings_with
from fpctl.config import Config
from fpctl.controllers import fingerprint

ROOT = Path(__file__).resolve().parents[1]
SHORT = Config().with_overrides(["task.duration=1.0"])  # a second of the task presses the wall
#: The shipped impedance settings, read here from their file: what an override must leave alone.
IMPEDANCE = tomllib.loads((ROOT / "baselines" / "impedance.toml").read_text())["settings"]


def _compare(tmp_path, *extra: str, controllers: str = "pid,impedance", episodes: int = 2) -> dict:
    out = tmp_path / "cmp"
    assert main(["compare", "--controllers", controllers, "--episodes", str(episodes), "--quiet", "--workers", "1",
                 "--out", str(out), *extra]) == 0
    return json.loads((out / "summary.json").read_text())


def test_an_override_changes_that_field_and_no_other(tmp_path, capsys):
    got = _compare(tmp_path, "--ctrl-set", "impedance.k_x=800", "--ctrl-set", "impedance.v_max=1")
    settings = got["controllers"]["impedance"]["info"]["settings"]
    assert {k: v for k, v in settings.items() if k in IMPEDANCE} == IMPEDANCE | {"k_x": 800.0, "v_max": 1.0}
    # the same episodes as the shipped settings with those two fields changed, given whole
    ref = evaluate("impedance", Config(), episodes=2, seed=1000, settings=IMPEDANCE | {"k_x": 800, "v_max": 1})
    assert got["controllers"]["impedance"]["aggregates"]["force_error"]["mean"] == pytest.approx(
        ref.aggregates["force_error"].mean, rel=1e-12)
    plain = evaluate("impedance", Config(), episodes=2, seed=1000)
    assert ref.aggregates["force_error"].mean != plain.aggregates["force_error"].mean  # the override tells
    # recorded: the run's overrides, and the controller's provenance (its file's, and the overrides on top)
    assert got["ctrl_set"] == {"impedance": {"k_x": 800.0, "v_max": 1.0}}
    prov = got["controllers"]["impedance"]["info"]["provenance"]
    assert prov["ctrl_set"] == {"k_x": 800.0, "v_max": 1.0} and prov["file"].endswith("impedance.toml")
    assert got["controllers"]["pid"]["info"]["provenance"].get("ctrl_set") is None


def test_worker_processes_get_the_overrides(tmp_path):
    out = tmp_path / "pooled"
    assert main(["compare", "--controllers", "impedance", "--episodes", "2", "--quiet", "--workers", "2",
                 "--ctrl-set", "impedance.k_x=800", "--out", str(out)]) == 0
    pooled = json.loads((out / "summary.json").read_text())["controllers"]["impedance"]
    ref = evaluate("impedance", Config(), episodes=2, seed=1000, settings=IMPEDANCE | {"k_x": 800})
    assert pooled["aggregates"]["pos_error"]["mean"] == pytest.approx(ref.aggregates["pos_error"].mean, rel=1e-12)
    assert pooled["info"]["settings"]["k_x"] == 800.0


def test_values_are_taken_as_their_field_takes_them():
    assert checked_ctrl_set({"mpc": {"time_budget": 1, "horizon": 12, "realtime": True, "solver": "rti_daqp"}},
                            ["mpc"], Config()) == {"mpc": {"time_budget": 1.0, "horizon": 12, "realtime": True,
                                                           "solver": "rti_daqp"}}
    settings, prov = settings_with("impedance", Config(), {"k_x": 800}, source={"k_a": 0.0})
    assert (settings.k_x, settings.k_a, settings.v_max) == (800.0, 0.0, 2.0)  # on top of the source given
    assert "file" not in prov


@pytest.mark.parametrize(("argv", "needles"), [
    (["compare", "--controllers", "pid,impedance", "--ctrl-set", "impedance.k_x=-1"],
     ["--ctrl-set impedance.k_x: must be > 0 (N/m), got -1"]),
    (["compare", "--controllers", "impedance", "--ctrl-set", "impedance.kx=1"],
     ["--ctrl-set impedance.kx: unknown setting; impedance has:", "k_x, d_x"]),
    (["compare", "--controllers", "mpc", "--ctrl-set", "mpc.horizon=2.5"],
     ["--ctrl-set mpc.horizon: must be an integer, got 2.5"]),
    (["compare", "--controllers", "mpc", "--ctrl-set", "mpc.solver=fast"], ["--ctrl-set mpc.solver: must be one of"]),
    (["compare", "--controllers", "pid,hybrid", "--ctrl-set", "mpc.time_budget=0.01"],
     ["--ctrl-set mpc.time_budget: mpc is not in --controllers (pid, hybrid)"]),
    (["compare", "--controllers", "pid", "--ctrl-set", "lqr.k=1"], ["--ctrl-set lqr.k: lqr is not in --controllers"]),
    (["compare", "--controllers", "pid", "--ctrl-set", "pid=1"], ["--ctrl-set 'pid=1': expected NAME.FIELD=VALUE"]),
    (["compare", "--controllers", "pid", "--ctrl-set", "pid.kp_x"], ["--ctrl-set 'pid.kp_x': expected NAME.FIELD"]),
    (["compare", "--controllers", "pid", "--ctrl-set", "pid.kp_x=1\n2"], ["--ctrl-set pid.kp_x: must be one line"]),
    (["compare", "--controllers", "sac", "--sac-seeds", "42,43", "--ctrl-set", "sac.seed=44"],
     ["--ctrl-set sac.seed: --sac-seeds chooses sac's policies"]),
    (["rollout", "--controller", "pid", "--ctrl-set", "impedance.k_x=800"],
     ["--ctrl-set impedance.k_x: impedance is not in --controller (pid)"]),
    (["rollout", "--controller", "impedance", "--ctrl-set", "impedance.v_impact=2"],
     ["--ctrl-set impedance.v_impact: must be >= 0 and <= 1.1 (m/s), got 2"]),
    (["robustness", "--controllers", "pid", "--families", "delay", "--ctrl-set", "pid.kp_x=-3"],
     ["--ctrl-set pid.kp_x: must be >= 0 (N/m), got -3"]),
    (["robustness", "--controllers", "pid", "--families", "delay", "--ctrl-set", "hybrid.k_v=3"],
     ["--ctrl-set hybrid.k_v: hybrid is not in --controllers (pid)"]),
    (["sweep", "pareto", "--controller", "mpc", "--ctrl-set", "mpc.w_F=-1"], ["--ctrl-set mpc.w_F: must be >= 0"]),
    (["sweep", "pareto", "--controller", "mpc", "--ctrl-set", "hybrid.k_v=1"],
     ["--ctrl-set hybrid.k_v: hybrid is not in --controller (mpc)"]),
    (["sweep", "pareto", "--ctrl-set", "sac.w_p=0.3"], ["--ctrl-set: only with --controller NAME"]),
    (["tune", "hybrid", "--ctrl-set", "hybrid.v_impact=0.2"],
     ["--ctrl-set hybrid.v_impact: fpctl tune hybrid sets it", "v_impact, v_max"]),
    (["tune", "hybrid", "--ctrl-set", "impedance.k_x=800"], ["--ctrl-set impedance.k_x: fpctl tune hybrid tunes hybrid"]),
    (["tune", "hybrid", "--ctrl-set", "hybrid.v_y_max=0"], ["--ctrl-set hybrid.v_y_max: must be > 0 (m/s), got 0"]),
])
def test_bad_overrides_are_one_line_naming_the_flag_and_field(argv, needles, capsys, tmp_path):
    one_line_error(capsys, [*argv, "--out", str(tmp_path / "out")], *needles)
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())  # refused before any work


def test_rollout_runs_the_overridden_controller(tmp_path, capsys):
    assert main(["rollout", "--controller", "impedance", "--ctrl-set", "impedance.k_x=800", "--out",
                 str(tmp_path / "ro")]) == 0
    ref = evaluate("impedance", Config(), episodes=1, seed=1000, settings=IMPEDANCE | {"k_x": 800})
    assert f"pos err {ref.episodes[0].pos_error:.4f} m" in capsys.readouterr().out


# -- results that are kept: robustness points, sweep points -------------------------------------------------------


def test_a_robustness_point_with_overrides_is_its_own(tmp_path, monkeypatch):
    def plan(ctrl_set=None):
        return robustness.make_plan(["pid", "impedance"], SHORT, {"payload": (0.0, 0.5)}, [], tmp_path, episodes=1,
                                    ctrl_set=ctrl_set)

    plain = plan()
    assert all("ctrl_set" not in p.key() for p in plain.points)  # keys as they were before overrides existed
    first = robustness.run_plan(plain, workers=1)
    ran = []
    real = robustness.evaluate
    monkeypatch.setattr(robustness, "evaluate", lambda *a, **k: ran.append((a[0], k.get("overrides"))) or real(*a, **k))
    changed = plan({"impedance": {"k_x": 800}})
    second = robustness.run_plan(changed, workers=1)
    assert ran == [("impedance", {"k_x": 800.0})] * 2  # both impedance points again, not the PID's
    by = {(p.controller, p.slug): r for p, r in zip(changed.points, second)}
    ref = evaluate("impedance", SHORT, episodes=1, seed=1000, settings=IMPEDANCE | {"k_x": 800})
    assert by[("impedance", "nominal")]["metrics"]["force_error"]["mean"] == pytest.approx(
        ref.episodes[0].force_error, rel=1e-12)
    assert second[0] == first[0]
    ran.clear()
    assert robustness.run_plan(changed, workers=1) == second and ran == []  # kept with its overrides
    robustness.run_plan(plain, workers=1)
    assert [r[0] for r in ran] == ["impedance"] * 2  # and the plain points are not the overridden ones
    report = robustness.collect(changed, second)
    assert report["ctrl_set"] == {"impedance": {"k_x": 800.0}}
    assert "impedance.k_x=800.0" in robustness.markdown(report)


def test_the_fingerprint_covers_the_overrides_and_the_files_they_name(tmp_path):
    from fpctl.controllers.sac import shipped_policy
    from fpctl.learn.policy import policy_paths

    assert settings_fingerprint("impedance", Config()) == fingerprint("impedance", Config())
    assert settings_fingerprint("impedance", Config(), {"k_x": 800}) != fingerprint("impedance", Config())
    assert settings_fingerprint("impedance", Config(), {"k_x": 800}) == settings_fingerprint(
        "impedance", Config(), {"k_x": 800.0})  # the value as taken
    for path in policy_paths(shipped_policy(42)):
        shutil.copy(path, tmp_path / path.name)
    policy = str(tmp_path / "sac_seed42")
    before = settings_fingerprint("sac", Config(), {"policy": policy})
    weights = tmp_path / "sac_seed42.safetensors"
    weights.write_bytes(weights.read_bytes()[:-1] + b"\0")  # retrained at the same path
    assert settings_fingerprint("sac", Config(), {"policy": policy}) != before


def test_a_sweep_of_the_mpc_with_overrides_is_its_own(tmp_path):
    plain = sweep.make_jobs("mpc", (0.5,), tmp_path, config=SHORT, episodes=1)
    changed = sweep.make_jobs("mpc", (0.5,), tmp_path, config=SHORT, episodes=1, ctrl_set={"mpc": {"w_y": 1200}})
    assert changed[0].ctrl_set == {"w_y": 1200.0} and changed[0].fingerprint != plain[0].fingerprint
    old_key = plain[0].key()
    del old_key["ctrl_set"]  # a result written before overrides existed is still this job's
    assert sweep.jobs._normalised(old_key) == sweep.jobs._normalised(plain[0].key())
    first, second = sweep.run_jobs(plain, workers=1)[0], sweep.run_jobs(changed, workers=1)[0]
    shipped = tomllib.loads((ROOT / "baselines" / "mpc.toml").read_text())["settings"]["w_y"]
    assert (first["w_y"], second["w_y"]) == (pytest.approx(shipped), pytest.approx(1200.0))  # w_p = 0.5 keeps them
    assert second["job"]["ctrl_set"] == {"w_y": 1200.0}
    assert sweep.collect(tmp_path)["mpc"][0]["ctrl_set"] == {"w_y": 1200.0}
    assert "Settings changed (--ctrl-set): w_y=1200.0" in (sweep.markdown(sweep.collect(tmp_path)))


def test_tune_holds_an_overridden_setting_and_records_it(tmp_path):
    out = tmp_path / "hybrid.toml"
    argv = ["tune", "hybrid", "--set", "task.duration=1.0", "--ctrl-set", "hybrid.v_y_max=0.5", "--train-episodes",
            "1", "--maxiter", "1"]
    assert main([*argv, "--out", str(out)]) == 0
    written = tomllib.loads(out.read_text())
    assert written["settings"]["v_y_max"] == 0.5
    assert written["provenance"]["ctrl_set"] == {"v_y_max": 0.5}
    assert written["provenance"]["command"] == "fpctl " + " ".join(argv)


# -- controllers from outside fpctl ------------------------------------------------------------------------------

#: A controller a user would write, with settings of its own (tests/data/joint_pd_plugin.py).
PLUGIN = (Path(__file__).parent / "data" / "joint_pd_plugin.py").read_text()


def test_a_plugin_controllers_settings_take_overrides(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", list(sys.path))
    (tmp_path / "my_pd.py").write_text(PLUGIN)
    got = _compare(tmp_path, "--ctrl-set", "my_pd:JointPD.gain=30", controllers="my_pd:JointPD")
    assert got["ctrl_set"] == {"my_pd:JointPD": {"gain": 30.0}}
    assert got["controllers"]["my_pd:JointPD"]["info"]["settings"] == {"gain": 30.0}
    ref = evaluate("my_pd:JointPD", Config(), episodes=2, seed=1000, settings={"gain": 30})
    assert got["controllers"]["my_pd:JointPD"]["aggregates"]["pos_error"]["mean"] == pytest.approx(
        ref.aggregates["pos_error"].mean, rel=1e-12)
    one_line_error(capsys, ["compare", "--controllers", "my_pd:JointPD", "--ctrl-set", "my_pd:JointPD.gain=0"],
                   "--ctrl-set my_pd:JointPD.gain: must be > 0 (N m/rad), got 0")
    one_line_error(capsys, ["compare", "--controllers", "my_pd:Bare", "--ctrl-set", "my_pd:Bare.gain=1"],
                   "--ctrl-set my_pd:Bare.gain: my_pd:Bare has no settings to override")
