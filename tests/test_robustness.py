"""``fpctl robustness``: perturbation families, the plan of points, resume, the report's files."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from fpctl import robustness
from fpctl.cli import main
from fpctl.compare import evaluate
from fpctl.controllers import fingerprint
from fpctl.config import Config, ConfigError
from fpctl.scenario import FAMILIES, Scenario, load_scenario, plant_overrides

# -- families ----------------------------------------------------------------------


@pytest.mark.parametrize("name", list(FAMILIES))
def test_every_family_has_the_nominal_plant_among_its_magnitudes(name):
    fam = FAMILIES[name]
    cfg = Config()
    assert fam.nominal(cfg) in fam.values
    nominal = fam.scenario(cfg, fam.nominal(cfg))
    plant, _ = nominal.draw(cfg, seed=0)
    assert plant == cfg  # at its nominal magnitude a family changes nothing
    for m in fam.values:  # every default magnitude is a valid plant
        plant, drawn = fam.scenario(cfg, m).draw(cfg, seed=0)
        assert drawn == {fam.field: fam.value(cfg, m)}


def test_wall_shift_is_relative_to_the_told_wall():
    cfg = Config().with_overrides(["wall.x=0.75"])
    plant, _ = FAMILIES["wall_shift"].scenario(cfg, -0.02).draw(cfg, seed=0)
    assert plant.wall.x == pytest.approx(0.73)
    assert FAMILIES["wall_shift"].nominal(cfg) == 0.0


def test_parse_families_and_values():
    assert list(robustness.parse_families("all")) == list(FAMILIES)
    fams = robustness.parse_families("delay,payload", ["payload=0,0.4"])
    assert fams == {"delay": (0, 1, 2, 3), "payload": (0.0, 0.4)}
    assert isinstance(robustness.parse_families("delay", ["delay=0,2"])["delay"][1], int)


@pytest.mark.parametrize(("families", "values", "message"), [
    ("payload,wind", [], r"--families: unknown family 'wind'; known: wall_shift"),
    ("payload", ["delay=0,1"], r"--values delay: the family is not in --families"),
    ("payload", ["payload=0,heavy"], r"--values payload: 'heavy' is not a number"),
    ("delay", ["delay=0,1.5"], r"--values delay: '1.5' is not an integer"),
    ("payload", ["payload=0,0"], r"--values payload: duplicate"),
    ("payload", ["0,1"], r"--values: expected FAMILY=a,b,c"),
])
def test_parse_families_refuses_bad_input(families, values, message):
    with pytest.raises(ConfigError, match=message):
        robustness.parse_families(families, values)


def test_a_magnitude_outside_its_fields_range_names_the_field(tmp_path):
    with pytest.raises(ConfigError, match=r"--values delay: .*actuator.delay"):
        robustness.make_plan(["pid"], Config(), {"delay": (0, 7)}, [], tmp_path)
    with pytest.raises(ConfigError, match=r"--episodes: must be >= 1"):
        robustness.make_plan(["pid"], Config(), {"delay": (0,)}, [], tmp_path, episodes=0)
    with pytest.raises(ConfigError, match=r"--seed: must be >= 0"):
        robustness.make_plan(["pid"], Config(), {"delay": (0,)}, [], tmp_path, seed=-1)


# -- the plan ----------------------------------------------------------------------


def test_the_nominal_plant_is_one_point_shared_by_every_family(tmp_path):
    fams = {"wall_shift": (-0.01, 0.0), "contact_law": ("paper", "hunt_crossley"), "delay": (0, 2)}
    plan = robustness.make_plan(["pid", "impedance"], Config(), fams, [load_scenario("payload")], tmp_path)
    slugs = {(p.controller, p.slug) for p in plan.points}
    assert len(plan.points) == len(slugs) == 2 * 5  # nominal, 3 perturbed, 1 scenario
    assert ("pid", "nominal") in slugs and ("pid", "wall.model=hunt_crossley") in slugs
    assert ("impedance", "scenario=payload") in slugs and ("pid", "actuator.delay=2") in slugs
    nominal_rows = [r for r in plan.rows if plan.points[r.point].slug == "nominal" and r.controller == "pid"]
    assert [(r.family, r.magnitude) for r in nominal_rows] == [("wall_shift", 0.0), ("contact_law", "paper"),
                                                               ("delay", 0)]


def test_plant_set_changes_every_point_under_the_swept_field(tmp_path):
    base = plant_overrides(["wall.model=hunt_crossley", "arm.payload=0.3"])
    plan = robustness.make_plan(["pid"], Config(), {"payload": (0.0, 0.6)}, [load_scenario("wall_shift")],
                                tmp_path, base=base)
    slugs = [p.slug for p in plan.points]
    # A plant is named by the fields in which it differs from the told task (payload 0 is the told one).
    assert slugs == ["wall.model=hunt_crossley", "arm.payload=0.6,wall.model=hunt_crossley",
                     "scenario=wall_shift+plant-set"]
    whole = Scenario.from_plain(plan.points[2].plant)
    assert whole.fields["wall.model"] == "hunt_crossley" and whole.fields["arm.payload"] == 0.3
    assert robustness.collect(plan, [{"metrics": {}}] * 3)["plant_set"] == base.to_plain()["fields"]


# -- running, resuming ----------------------------------------------------------------


def _plan(tmp_path, episodes=2):
    return robustness.make_plan(["pid", "impedance"], Config(), {"payload": (0.0, 0.6)}, [load_scenario("wall_shift")],
                                tmp_path, episodes=episodes, seed=1000)


def test_a_point_is_the_evaluation_protocol_on_its_plant(tmp_path):
    plan = _plan(tmp_path)
    results = robustness.run_plan(plan, workers=1)
    by = {(p.controller, p.slug): r for p, r in zip(plan.points, results)}
    ref = evaluate("impedance", Config(), episodes=2, seed=1000, scenario=plant_overrides(["arm.payload=0.6"]))
    got = by[("impedance", "arm.payload=0.6")]["metrics"]
    for m in robustness.METRICS:
        values = [getattr(e, m) for e in ref.episodes]
        assert got[m]["mean"] == pytest.approx(np.mean(values), rel=1e-12)
        assert got[m]["low"] <= got[m]["mean"] <= got[m]["high"]
        assert got[m]["n"] == 2
    ref = evaluate("pid", Config(), episodes=2, seed=1000, scenario=load_scenario("wall_shift"))
    got = by[("pid", "scenario=wall_shift")]["metrics"]
    assert got["pos_error"]["mean"] == pytest.approx(np.mean([e.pos_error for e in ref.episodes]), rel=1e-12)


def test_a_half_finished_sweep_resumes_and_a_changed_job_runs_again(tmp_path, monkeypatch):
    plan = _plan(tmp_path)
    first = robustness.run_point(plan.points[0])
    (tmp_path / "points" / "impedance").mkdir(parents=True, exist_ok=True)
    (tmp_path / "points" / "impedance" / "nominal.json").write_text("{not json")  # a torn file from a crash
    ran = []
    real = robustness.evaluate
    monkeypatch.setattr(robustness, "evaluate", lambda *a, **k: ran.append(a[0]) or real(*a, **k))
    results = robustness.run_plan(plan, workers=1)
    assert len(ran) == len(plan.points) - 1  # every point but the finished one
    assert results[0] == first
    ran.clear()
    assert robustness.run_plan(plan, workers=1) == results and ran == []
    assert len(robustness.run_plan(_plan(tmp_path, episodes=3), workers=1)) == len(ran) == len(plan.points)


def test_local_processes_give_the_serial_results(tmp_path):
    serial = robustness.run_plan(_plan(tmp_path / "a"), workers=1)
    pooled = robustness.run_plan(_plan(tmp_path / "b"), workers=2)
    strip = [{k: v for k, v in r.items() if k not in ("seconds", "job")} for r in serial]
    assert strip == [{k: v for k, v in r.items() if k not in ("seconds", "job")} for r in pooled]


def test_fingerprint_follows_the_files_a_controller_loads():
    from fpctl.controllers.sac import SACController, SACControllerSettings

    files = SACController.data_files(SACControllerSettings())
    assert [p.suffix for p in files] == [".safetensors", ".json"] and all(p.is_file() for p in files)
    assert fingerprint("sac") == fingerprint("sac")
    assert fingerprint("sac") != fingerprint("pid")


def test_fingerprint_follows_the_controllers_code(monkeypatch):
    import inspect

    before = fingerprint("hybrid")
    real = inspect.getsource
    monkeypatch.setattr(inspect, "getsource", lambda m: real(m) + ("# edited" if m.__name__.endswith("base") else ""))
    assert fingerprint("hybrid") != before  # an edit of the base class it derives from
    assert fingerprint("pid") != fingerprint("impedance")


# -- the report -------------------------------------------------------------------------


def test_report_files_hold_every_row(tmp_path):
    plan = _plan(tmp_path)
    report = robustness.collect(plan, robustness.run_plan(plan, workers=1))
    paths = robustness.write_report(report, tmp_path)
    assert {p.name for p in paths} >= {"robustness.json", "robustness.csv", "robustness.md",
                                       "robustness_force_error.png"}
    assert json.loads((tmp_path / "robustness.json").read_text()) == report
    rows = list(csv.DictReader((tmp_path / "robustness.csv").read_text().splitlines()))
    assert len(rows) == len(plan.rows) == 2 * 3
    r = next(r for r in rows if r["controller"] == "impedance" and r["magnitude"] == "0.6")
    assert r["plant"] == "arm.payload=0.6" and float(r["plant_value"]) == 0.6
    md = (tmp_path / "robustness.md").read_text()
    assert "### payload: payload (kg)" in md and "| **0.0** |" in md and "### scenario wall_shift" in md
    for p in paths:
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_runs_a_small_sweep_and_refuses_bad_input(tmp_path, capsys):
    out = tmp_path / "rb"
    assert main(["robustness", "--controllers", "pid", "--families", "delay", "--values", "delay=0,1",
                 "--scenarios", "none", "--episodes", "1", "--workers", "1", "--quiet", "--out", str(out)]) == 0
    assert "2 points (2 rows)" in capsys.readouterr().out
    assert (out / "robustness_ret.png").is_file()
    for argv, message in [
        (["--families", "wind"], "--families: unknown family 'wind'"),
        (["--values", "payload=-1", "--families", "payload"], "--values payload: arm.payload"),
        (["--scenarios", "nowhere"], "--scenario: unknown scenario 'nowhere'"),
        (["--controllers", "lqr"], "unknown controller 'lqr'"),
        (["--workers", "0"], "--workers: must be >= 1"),
    ]:
        assert main(["robustness", "--out", str(out), *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and message in err, err


def test_the_shipped_sweep_is_the_report_of_every_family_and_controller():
    from pathlib import Path

    from fpctl.controllers import get_spec, names

    folder = Path(__file__).resolve().parent.parent / "docs" / "robustness_run"
    report = json.loads((folder / "robustness.json").read_text())
    assert list(report["families"]) == list(FAMILIES)
    # Every controller; the bound (mpc_oracle, told the plant) is not in the shipped run yet.
    assert set(report["controllers"]) == {n for n in names() if not get_spec(n).load().oracle}
    # the task it ran on is the default one (fields added since, with their defaults, filled in)
    assert Config.from_dict(report["config"]).to_dict() == Config().to_dict() and report["protocol"]["episodes"] == 30
    for name, fam in report["families"].items():  # every magnitude of every family, for every controller
        assert fam["magnitudes"] == list(FAMILIES[name].values)
    per = len(report["rows"]) // len(report["controllers"])
    assert per == sum(len(f.values) for f in FAMILIES.values()) + len(report["scenarios"])
    assert (folder / "robustness.md").read_text() == robustness.markdown(report)


def test_the_shipped_bound_is_every_shipped_scenario_for_the_model_based_controllers():
    """``docs/robustness_oracle``: ``--families none``, the eight shipped scenarios, the four model-based
    controllers and the bound, on the task's defaults, 30 episodes; on the nominal plant the bound is the MPC."""
    from pathlib import Path

    from fpctl.compare import is_bound
    from fpctl.scenario import scenario_names

    folder = Path(__file__).resolve().parent.parent / "docs" / "robustness_oracle"
    report = json.loads((folder / "robustness.json").read_text())
    assert report["families"] == {} and {s["name"] for s in report["scenarios"]} == set(scenario_names())
    assert report["controllers"] == ["pid", "impedance", "hybrid", "mpc", "mpc_oracle"]
    assert [c for c in report["controllers"] if is_bound(c)] == ["mpc_oracle"]
    assert Config.from_dict(report["config"]).to_dict() == Config().to_dict() and report["protocol"]["episodes"] == 30
    by = {(r["controller"], r["magnitude"]): r["metrics"] for r in report["rows"]}
    assert by[("mpc", "nominal")]["force_error"]["mean"] == pytest.approx(
        by[("mpc_oracle", "nominal")]["force_error"]["mean"], rel=1e-9)
    assert robustness.parse_families("none") == {}
