"""The keys of kept results follow what a job actually loads for its task's arm (``fpctl robustness``, ``sweep``).

Every test edits a temporary copy of the shipped ``baselines/`` and ``rl/``
(:func:`shipped_copy`), never the shipped files.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest

import fpctl.controllers.sac  # imported before its reference to shipped is replaced
from fpctl import controllers, resources, robustness, sweep
from fpctl.compare import evaluate
from fpctl.config import Config
from fpctl.controllers import Controller, ControllerSpec, fingerprint

THREE = Config().with_overrides(["arm.urdf=planar_3dof"])
UR5 = "ur5__shoulder_lift_elbow_wrist_1"


@pytest.fixture
def shipped_copy(tmp_path, monkeypatch):
    """A copy of the shipped ``baselines/`` and of ``rl/``'s policies and ``sac.toml``, which every fpctl
    module reads instead of the shipped ones; its top folder."""
    real = resources.shipped
    top = tmp_path / "shipped"
    shutil.copytree(real("baselines"), top / "baselines")
    shutil.copytree(real("rl", "policies"), top / "rl" / "policies")
    shutil.copy(real("rl", "sac.toml"), top / "rl" / "sac.toml")

    def copied(folder: str, *parts: str) -> Path:
        return top.joinpath(folder, *parts) if folder in ("baselines", "rl") else real(folder, *parts)

    for module in list(sys.modules.values()):
        if getattr(module, "__name__", "").startswith("fpctl") and getattr(module, "shipped", None) is real:
            monkeypatch.setattr(module, "shipped", copied)
    assert fpctl.config.shipped is copied and fpctl.controllers.sac.shipped is copied
    return top


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, f"{old!r} not in {path}"
    path.write_text(text.replace(old, new))


def test_an_edit_of_the_arms_settings_runs_its_point_again(shipped_copy, tmp_path, monkeypatch):
    """The probe of issue 26: ``k_x`` 1500 -> 300 in ``baselines/planar_3dof/impedance.toml`` and the same
    ``fpctl robustness`` again: the point is evaluated again, with the new gains (as a fresh folder has it)."""
    short = THREE.with_overrides(["task.duration=1.0"])

    def plan():
        return robustness.make_plan(["impedance"], short, {"payload": (0.0,)}, [], tmp_path / "out", episodes=1)

    first = robustness.run_plan(plan(), workers=1)
    ran = []
    real = robustness.evaluate
    monkeypatch.setattr(robustness, "evaluate", lambda *a, **k: ran.append(a[0]) or real(*a, **k))
    assert robustness.run_plan(plan(), workers=1) == first and ran == []  # nothing changed: reused
    _edit(shipped_copy / "baselines" / "planar_3dof" / "impedance.toml", "k_x = 1500.0", "k_x = 300.0")
    again = robustness.run_plan(plan(), workers=1)
    assert ran == ["impedance"]
    fresh = evaluate("impedance", short, episodes=1, seed=1000)
    assert fresh.episodes[0].force_error == pytest.approx(again[0]["metrics"]["force_error"]["mean"], rel=1e-12)
    assert again[0]["metrics"]["force_error"] != first[0]["metrics"]["force_error"]


def test_the_key_hashes_the_settings_file_loaded_for_the_arm(shipped_copy):
    base = shipped_copy / "baselines"
    before = {"impedance": fingerprint("impedance", THREE), "paper": fingerprint("impedance"),
              "pid": fingerprint("pid", THREE)}
    _edit(base / UR5 / "impedance.toml", "[settings]", "[settings]\n# retuned")  # another arm's file
    _edit(base / "impedance.toml", "[settings]", "[settings]\n# retuned")  # the paper's: planar_3dof has its own
    assert fingerprint("impedance", THREE) == before["impedance"]
    assert fingerprint("impedance") != before["paper"]
    _edit(base / "planar_3dof" / "impedance.toml", "[settings]", "[settings]\n# retuned")  # its bytes, not only
    assert fingerprint("impedance", THREE) != before["impedance"]  # its values
    # An arm without its own file designs its settings from the paper's: that one counts, and a file of its own,
    # even a copy, is another file loaded.
    (base / "planar_3dof" / "pid.toml").unlink()
    designed = fingerprint("pid", THREE)
    assert designed != before["pid"]
    _edit(base / "pid.toml", "[settings]", "[settings]\n# retuned")
    edited = fingerprint("pid", THREE)
    assert edited != designed
    shutil.copy(base / "pid.toml", base / "planar_3dof" / "pid.toml")
    assert fingerprint("pid", THREE) not in (edited, designed)


def test_the_key_hashes_the_policy_loaded_for_the_arm(shipped_copy):
    policies = shipped_copy / "rl" / "policies"
    three, paper = fingerprint("sac", THREE), fingerprint("sac")
    shutil.copy(policies / "sac_seed43.safetensors", policies / UR5 / "sac_seed42.safetensors")
    assert (fingerprint("sac", THREE), fingerprint("sac")) == (three, paper)  # another arm's policy
    shutil.copy(policies / "sac_seed43.safetensors", policies / "planar_3dof" / "sac_seed42.safetensors")
    assert fingerprint("sac", THREE) != three
    assert fingerprint("sac") == paper


class _PerArm(Controller):
    """A controller whose data files depend on the arm, and say so (``data_files(settings, arm)``)."""

    name = "per_arm_files"
    files: ClassVar[dict[str, Path]] = {}

    @classmethod
    def data_files(cls, settings, arm=""):  # type: ignore[no-untyped-def]
        return [cls.files[arm]]

    def _act(self, obs: np.ndarray) -> np.ndarray:
        return np.zeros(self.arm.nq)


def test_a_controller_that_names_its_files_per_arm_is_asked_for_the_arms(tmp_path, monkeypatch):
    monkeypatch.setitem(controllers._REGISTRY, _PerArm.name,
                        ControllerSpec(_PerArm.name, f"{__name__}:_PerArm", ""))
    monkeypatch.setattr(_PerArm, "files", {"": tmp_path / "paper.bin", "planar_3dof": tmp_path / "three.bin"})
    for path in _PerArm.files.values():
        path.write_bytes(b"weights")
    three, paper = fingerprint(_PerArm.name, THREE), fingerprint(_PerArm.name)
    (tmp_path / "paper.bin").write_bytes(b"retrained")
    assert fingerprint(_PerArm.name, THREE) == three and fingerprint(_PerArm.name) != paper
    (tmp_path / "three.bin").write_bytes(b"retrained")
    assert fingerprint(_PerArm.name, THREE) != three


def test_the_key_hashes_the_arms_description(tmp_path):
    urdf = tmp_path / "planar_3dof.urdf"
    shutil.copy(resources.shipped("urdf", "planar_3dof.urdf"), urdf)
    cfg = Config().with_overrides([f"arm.urdf={urdf}"])
    before = fingerprint("pid", cfg)
    assert before == fingerprint("pid", THREE)  # the same arm, the same settings, from another path
    _edit(urdf, "</robot>", "<!-- edited -->\n</robot>")
    assert fingerprint("pid", cfg) != before
    robot = Config().with_overrides(["arm.robot=ur5", "arm.joints=shoulder_lift_joint,elbow_joint,wrist_1_joint"])
    assert controllers._arm_description(robot).startswith(b"robot:ur5:example-robot-data ")


def test_robustness_and_sweep_key_their_jobs_for_the_tasks_arm(shipped_copy, tmp_path):
    plan = robustness.make_plan(["impedance", "pid"], THREE, {"payload": (0.0,)}, [], tmp_path)
    assert [p.fingerprint for p in plan.points] == [fingerprint("impedance", THREE), fingerprint("pid", THREE)]
    marks = [sweep.make_jobs("mpc", (0.5,), tmp_path, config=THREE, episodes=1)[0].fingerprint]
    # The sweep's MPC rescales the arm's own tuning: an edit of it runs its points again, the paper's or
    # another arm's does not.
    for path in (shipped_copy / "baselines" / "mpc.toml", shipped_copy / "baselines" / "planar_3dof" / "mpc.toml",
                 shipped_copy / "baselines" / UR5 / "mpc.toml"):
        _edit(path, "[settings]", "[settings]\n# retuned")
        marks.append(sweep.make_jobs("mpc", (0.5,), tmp_path, config=THREE, episodes=1)[0].fingerprint)
    assert marks[1] == marks[0] and marks[2] != marks[1] and marks[3] == marks[2]


@pytest.mark.parametrize("module", ["fpctl.controllers.mpc.estimators", "fpctl.controllers.mpc.problem"])
def test_a_controller_written_as_a_package_is_fingerprinted_with_every_module_of_it(monkeypatch, module):
    """The MPC's class lives in ``controller.py``, its problem and estimators beside it: editing either changes
    what the controller does, so it changes the digest too (a single-file controller's siblings do not)."""
    import inspect

    before = {"mpc": fingerprint("mpc"), "pid": fingerprint("pid")}
    real = inspect.getsource

    def edited(obj):  # type: ignore[no-untyped-def]
        text = real(obj)
        return text + "\n# edited\n" if getattr(obj, "__name__", "") == module else text

    monkeypatch.setattr(inspect, "getsource", edited)
    assert fingerprint("mpc") != before["mpc"]
    assert fingerprint("pid") == before["pid"]
