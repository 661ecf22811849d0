"""Controllers from outside fpctl: ``--controllers module:Class`` and an installed package's entry point."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from fpctl.cli import main
from fpctl.controllers import ControllerError, get_spec, names

#: A controller a user would write, as source (its gain a setting, 60 N m/rad by default).
CONTROLLER = (Path(__file__).parent / "data" / "joint_pd_plugin.py").read_text()


def _compare(capsys, tmp_path, name: str) -> dict:
    out = tmp_path / "cmp"
    assert main(["compare", "--controllers", f"{name},pid", "--episodes", "2", "--quiet", "--out", str(out),
                 "--workers", "1"]) == 0, capsys.readouterr().err
    capsys.readouterr()
    return json.loads((out / "summary.json").read_text())["controllers"]


def test_module_colon_class_from_the_current_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", list(sys.path))
    (tmp_path / "my_ctl.py").write_text(CONTROLLER)
    got = _compare(capsys, tmp_path, "my_ctl:JointPD")
    assert set(got) == {"my_ctl:JointPD", "pid"}
    assert got["my_ctl:JointPD"]["aggregates"]["contact_ratio"]["mean"] > 0.5  # it reaches the wall; PID does not
    for bad, message in [("my_ctl:NotAController", "is not a subclass of fpctl.controllers.Controller"),
                         ("my_ctl:Missing", "has no 'Missing'"), ("no_such_module:X", "cannot import 'no_such_module'")]:
        assert main(["compare", "--controllers", bad, "--episodes", "1"]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1


def _wheel(tmp_path):
    """A real wheel of a one-module package that declares a ``fpctl.controllers`` entry point."""
    whl = tmp_path / "fpctl_joint_pd-0.1-py3-none-any.whl"
    info = "fpctl_joint_pd-0.1.dist-info"
    files = {
        "fpctl_joint_pd.py": CONTROLLER,
        f"{info}/METADATA": "Metadata-Version: 2.1\nName: fpctl-joint-pd\nVersion: 0.1\n",
        f"{info}/WHEEL": "Wheel-Version: 1.0\nGenerator: hand\nRoot-Is-Purelib: true\nTag: py3-none-any\n",
        f"{info}/entry_points.txt": "[fpctl.controllers]\njoint_pd = fpctl_joint_pd:JointPD\n",
    }
    files[f"{info}/RECORD"] = "".join(f"{k},,\n" for k in files) + f"{info}/RECORD,,\n"
    with zipfile.ZipFile(whl, "w") as z:
        for k, v in files.items():
            z.writestr(k, v)
    return whl


def test_an_installed_entry_point_is_a_controller_name(tmp_path, monkeypatch, capsys):
    site = tmp_path / "site"
    pip = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-index",
                          "--target", str(site), str(_wheel(tmp_path))], capture_output=True, text=True, check=False)
    if pip.returncode != 0:
        pytest.skip(f"pip cannot install a wheel here: {pip.stderr.strip()[:200]}")
    monkeypatch.setattr(sys, "path", [str(site), *sys.path])
    importlib.invalidate_caches()
    assert "joint_pd" in names()
    assert get_spec("joint_pd").entry_point == "fpctl_joint_pd:JointPD"
    assert "fpctl_joint_pd" not in sys.modules  # listed, not imported
    got = _compare(capsys, tmp_path, "joint_pd")
    assert got["joint_pd"]["aggregates"]["contact_ratio"]["mean"] > 0.5
    assert main(["controllers"]) == 0
    assert "joint_pd" in capsys.readouterr().out
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p != str(site)])
    with pytest.raises(ControllerError, match="unknown controller 'joint_pd'"):
        get_spec("joint_pd")


# -- a plug-in controller that is tuned and swept like a shipped one ------------------------------------------

from dataclasses import dataclass, replace

from fpctl.config import Settings, param
from fpctl.controllers import Controller


@dataclass(frozen=True)
class WeightedPDSettings(Settings):
    _name = "weighted_pd"
    kp: float = param(60.0, "N m/rad", "Joint stiffness towards the goal.", lo=0.0)
    kd: float = param(6.0, "N m s/rad", "Joint damping.", lo=0.0)


class WeightedPD(Controller):
    """A joint PD towards a point behind the wall, which says how to tune it and how to weight it."""

    name = "weighted_pd"
    Settings = WeightedPDSettings

    @classmethod
    def search_space(cls):  # type: ignore[no-untyped-def]
        return {"kp": (30.0, 90.0)}

    @classmethod
    def designed(cls, config):  # type: ignore[no-untyped-def]
        return {"kd": 5.0}, "kd set by hand"

    @classmethod
    def settings_for_weight(cls, settings, w_p):  # type: ignore[no-untyped-def]
        return replace(settings, kp=settings.kp * w_p / 0.5)

    def _reset(self):  # type: ignore[no-untyped-def]
        self.q_goal = None

    def _act(self, obs):  # type: ignore[no-untyped-def]
        s = self.state(obs)
        if self.q_goal is None:
            self.q_goal = self.arm.ik(self.config.wall.x + 0.01, self.arm.fk(s.q)[1] + s.y_err)
        g = self.settings
        return self.arm.G(s.q) + g.kp * (self.q_goal - s.q) - g.kd * s.v


@pytest.fixture
def weighted_pd(monkeypatch):
    from fpctl import controllers

    monkeypatch.setitem(controllers._REGISTRY, "weighted_pd",
                        controllers.ControllerSpec("weighted_pd", f"{__name__}:WeightedPD", ""))
    return "weighted_pd"


def test_a_plug_in_controller_declares_its_tuning_and_is_tuned_like_a_shipped_one(tmp_path, weighted_pd):
    from fpctl.tune import search_space, tune

    assert search_space(weighted_pd) == {"kp": (30.0, 90.0)}
    totals, done = [], []
    settings, prov = tune(weighted_pd, n_train=1, maxiter=0, out=tmp_path / "weighted_pd.toml",
                          on_start=totals.append, on_done=done.append)
    assert totals == [sum(done)] == [8]  # the progress total is the candidates evaluated: 5 x 1 field, Sobol' 8
    assert 30.0 <= settings.kp <= 90.0 and settings.kd == 5.0
    assert prov["designed"] == {"kd": 5.0, "method": "kd set by hand"} and set(prov["searched"]) == {"kp"}
    assert "kp = " in (tmp_path / "weighted_pd.toml").read_text()
    with pytest.raises(ControllerError, match="pid has no searched space .*fixed grid"):
        search_space("pid", {"kp_x": (1.0, 2.0)})


def test_a_plug_in_controller_with_settings_for_a_weight_is_swept_like_the_mpc(tmp_path, weighted_pd):
    from fpctl import sweep

    jobs = sweep.make_jobs(weighted_pd, (0.2, 0.8), tmp_path / "s", episodes=1)
    results = sweep.run_jobs(jobs, workers=1)
    assert [r["kp"] for r in results] == [pytest.approx(60.0 * 0.4), pytest.approx(60.0 * 1.6)]
    fronts = sweep.write_report(tmp_path / "s")
    assert [r["w_p"] for r in fronts[weighted_pd]] == [0.2, 0.8]
    assert "### weighted_pd (settings for each weight)" in (tmp_path / "s" / "pareto.md").read_text()
    with pytest.raises(sweep.SweepError, match="pid has no weighted front"):
        sweep.make_jobs("pid", (0.5,), tmp_path / "p")
