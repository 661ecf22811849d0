"""Settings designed from the arm's own model, for an arm without tuned ones (issue 29, item 1).

Each shipped controller's settings class designs itself (``Settings.design``) from
the paper's arm's settings: the same closed loops on the new arm's
operational-space inertia at the contact pose. ``load_settings`` takes the design
only where ``baselines/<arm>/<name>.toml`` is missing.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np
import pytest

from fpctl.cli import main
from fpctl.config import Config, Settings, load_settings, param
from fpctl.controllers import get_spec, make
from fpctl.controllers._taskspace import contact_inertia, paper_contact_inertia
from fpctl.controllers.hybrid import force_loop_poles
from fpctl.env import ForcePositionEnv
from fpctl.model import arm_name, default_urdf
from fpctl.rollout import run_episode

DESIGNED = ("pid", "impedance", "hybrid", "mpc")

#: A four-link arm with a light end effector (uniform rods; length m, mass kg, effort limit N m, damping N m s):
#: reach 0.9 m as the paper's arm, Lambda_xx 0.83 kg at the contact pose against the paper's 2.23 kg.
FOUR_LINKS = ((0.30, 1.2, 40.0, 0.5), (0.25, 0.9, 25.0, 0.3), (0.20, 0.6, 15.0, 0.2), (0.15, 0.3, 8.0, 0.1))


def _four_link_urdf(path: Path) -> Path:
    """Write the arm :data:`FOUR_LINKS` to ``path`` (joints about z, the frame ``ee`` at the tip)."""
    parts = ['<?xml version="1.0"?>', '<robot name="arm4">', '  <link name="base_link"/>']
    parent, offset = "base_link", 0.0
    for i, (length, mass, effort, damping) in enumerate(FOUR_LINKS, start=1):
        inertia = mass * length**2 / 12
        link = (f'  <link name="link{i}"><inertial><origin xyz="{length / 2} 0 0"/><mass value="{mass}"/>'
                f'<inertia ixx="1e-6" ixy="0" ixz="0" iyy="{inertia}" iyz="0" izz="{inertia}"/></inertial></link>')
        joint = (f'  <joint name="joint{i}" type="revolute"><parent link="{parent}"/><child link="link{i}"/>'
                 f'<origin xyz="{offset} 0 0"/><axis xyz="0 0 1"/><limit lower="-6.2832" upper="6.2832" '
                 f'effort="{effort}" velocity="30.0"/><dynamics damping="{damping}" friction="0.0"/></joint>')
        parts += [link, joint]
        parent, offset = f"link{i}", length
    tip = (f'  <joint name="ee_fixed" type="fixed"><parent link="{parent}"/><child link="ee"/>'
           f'<origin xyz="{offset} 0 0"/></joint>')
    parts += ['  <link name="ee"/>', tip, '</robot>']
    path.write_text("\n".join(parts) + "\n")
    return path


@pytest.fixture(scope="module")
def four(tmp_path_factory: pytest.TempPathFactory) -> Config:
    """The task on the four-link arm (no settings of its own: every shipped controller designs them)."""
    path = _four_link_urdf(tmp_path_factory.mktemp("urdf") / "arm4.urdf")
    return Config().with_overrides([f'arm.urdf="{path}"'])


def _paper(name: str) -> Settings:
    return load_settings(get_spec(name).load().Settings, None, name)[0]


def _close(a: Settings, b: Settings) -> None:
    assert type(a) is type(b)
    for key, x in asdict(a).items():
        y = getattr(b, key)
        assert x == pytest.approx(y, rel=1e-12, abs=1e-12) if isinstance(x, float) else x == y, key


@pytest.mark.parametrize("name", ["pid", "impedance", "hybrid"])
def test_the_design_on_the_papers_arm_gives_its_shipped_gains(name):
    cls = get_spec(name).load().Settings
    settings, designed = cls.design(Config(), _paper(name))
    _close(settings, _paper(name))  # to round-off: every ratio to the paper's arm is 1, its poles its own
    assert designed["Lambda_xx"] == designed["paper_Lambda_xx"] == pytest.approx(2.2327, abs=1e-4)


def test_the_mpcs_design_keeps_the_papers_weights_with_a_solver_and_bounds_for_any_arm():
    paper = _paper("mpc")
    settings, designed = get_spec("mpc").load().Settings.design(Config(), paper)
    changed = {f.name for f in fields(paper) if getattr(settings, f.name) != getattr(paper, f.name)}
    assert changed == {"solver", "backup_qp", "joint_speed"}
    assert (settings.solver, settings.backup_qp, settings.joint_speed) == ("rti_daqp", "qpoases", 0.95)
    assert designed["velocity_limits"] == [30.0, 30.0]  # the URDF's, which joint_speed bounds the plan by
    assert (designed["substeps"], designed["codegen"]) == (2, True)  # the paper arm's prediction is stable as it is


def test_the_mpcs_design_integrates_a_light_arms_fast_modes_finer():
    """A five-link arm whose light distal links have modes faster than two sub-steps integrate: the paper's
    prediction grows a small error 7.9 times per period where the finest grows it 1.04 times. The design
    takes the fewest sub-steps within 1 % of the finest, and no C compilation for a linearisation this big."""
    import tempfile

    from fpctl.controllers.mpc import FINEST_SUBSTEPS, MPCSettings, prediction_radius
    from fpctl.model import arm_from_config
    from fpctl.testing import random_planar_arm

    cfg = random_planar_arm(0).config(tempfile.mkdtemp(), Config())
    paper = _paper("mpc")
    settings, designed = MPCSettings.design(cfg, paper)
    arm = arm_from_config(cfg)
    q = arm.ik(float(np.mean(cfg.init.x_range)), float(np.mean(cfg.init.y_range)), cfg.init.elbow)
    radius = {s: prediction_radius(arm, cfg, replace(paper, substeps=s), q) for s in (2, 3, 4, FINEST_SUBSTEPS)}
    assert radius[2] > 5.0 and radius[3] > 2.0  # diverging predictions: every QP of the plan failed with them
    assert radius[4] == pytest.approx(radius[FINEST_SUBSTEPS], rel=1e-3) == pytest.approx(1.039, abs=1e-3)
    assert (settings.substeps, settings.codegen) == (4, False) == (designed["substeps"], designed["codegen"])
    assert settings.w_qdot == designed["w_qdot"] == 0.1 and paper.w_qdot == 0.0  # redundant: its self-motion damped
    assert designed["spectral_radius"]["chosen"][0] == pytest.approx(radius[4], abs=1e-4)


def test_an_arm_of_double_mass_gets_double_the_gains(tmp_path):
    """Every link's mass and inertia twice the paper's: Lambda doubles, so do the impedance and PID gains; the
    hybrid's force loop keeps its poles."""
    tree = ET.parse(default_urdf())
    for inertial in tree.iter("inertial"):
        mass = inertial.find("mass")
        mass.set("value", str(2 * float(mass.get("value"))))
        inertia = inertial.find("inertia")
        for key, value in inertia.attrib.items():
            inertia.set(key, str(2 * float(value)))
    path = tmp_path / "heavy_2dof.urdf"
    tree.write(path)
    cfg = Config().with_overrides([f'arm.urdf="{path}"'])
    np.testing.assert_allclose(contact_inertia(cfg), 2 * paper_contact_inertia(), rtol=1e-12)

    paper, imp = _paper("impedance"), make("impedance", cfg).settings
    for key in ("k_x", "d_x", "k_y", "d_y"):
        assert getattr(imp, key) == pytest.approx(2 * getattr(paper, key), rel=1e-12), key
    assert (imp.k_a, imp.a_brake, imp.k_wall_nominal) == (paper.k_a, paper.a_brake, paper.k_wall_nominal)
    # The set-point's depth behind the wall, 1/k_x + 1/k_wall, is shallower: the same time to reach it.
    depth = (1 / (2 * paper.k_x) + 1 / paper.k_wall_nominal) / (1 / paper.k_x + 1 / paper.k_wall_nominal)
    assert imp.v_impact == pytest.approx(paper.v_impact * depth, rel=1e-12) and imp.v_impact < paper.v_impact

    pid, pid_paper = make("pid", cfg).settings, _paper("pid")
    for f in fields(pid):
        assert getattr(pid, f.name) == pytest.approx(2 * getattr(pid_paper, f.name), rel=1e-12), f.name

    hyb, hyb_paper = make("hybrid", cfg).settings, _paper("hybrid")
    m, wall = 2 * paper_contact_inertia()[0, 0], cfg.wall
    np.testing.assert_allclose(force_loop_poles(m, wall.stiffness, wall.damping, hyb.k_fp, hyb.k_fi, hyb.k_fd),
                               force_loop_poles(m / 2, wall.stiffness, wall.damping, hyb_paper.k_fp, hyb_paper.k_fi,
                                                hyb_paper.k_fd), rtol=1e-9)
    assert (hyb.k_v, hyb.kp_y, hyb.kd_y) == (hyb_paper.k_v, hyb_paper.kp_y, hyb_paper.kd_y)  # accelerations


def test_the_shipped_arms_keep_their_files(four):
    three = Config().with_overrides(["arm.urdf=planar_3dof"])
    ur5 = Config.from_toml(Path(__file__).resolve().parents[1] / "fpctl" / "tasks" / "ur5.toml")
    for cfg in (Config(), three, ur5):
        folder = f"baselines/{arm_name(cfg)}/".replace("//", "/")
        for name in DESIGNED:
            cls = get_spec(name).load().Settings
            _, prov = load_settings(cls, None, name, arm=arm_name(cfg), config=cfg)
            assert prov["method"] != "designed" and prov["file"].endswith(f"{folder}{name}.toml"), (cfg.arm, name)
    # The PID of the shipped arms is the paper's arm's, copied: their published results stay.
    assert make("pid", three).settings == make("pid", ur5).settings == make("pid").settings


def test_an_untuned_arm_gets_designed_settings_and_their_provenance(four):
    lam = contact_inertia(four)
    assert lam[0, 0] == pytest.approx(0.831, abs=1e-3)  # a light end effector: 0.37 of the paper's arm's
    urdf = four.arm.urdf
    for name in DESIGNED:
        cls = get_spec(name).load().Settings
        settings, prov = load_settings(cls, None, name, arm="arm4", config=four)
        assert prov["method"] == "designed" and prov["file"].endswith(f"baselines/{name}.toml")
        assert prov["tune"] == f"fpctl tune {name} --set arm.urdf={urdf}"
        assert f"designed for this arm from its model, not tuned: no baselines/arm4/{name}.toml" in prov["arm"]
        assert settings != _paper(name) and "rule" in prov["designed"]
        if name != "mpc":
            assert prov["designed"]["Lambda_xx"] == pytest.approx(lam[0, 0], rel=1e-12)
    hyb = make("hybrid", four)
    assert hyb.settings.k_fp == 0.0  # a light end effector: the wall alone is a faster loop than the paper's
    placed = hyb.provenance["designed"]["placed_poles"]
    assert placed[0] == hyb.provenance["designed"]["poles"][0] == "-8.796"  # the force integral's pole kept
    # Without the task the loader cannot design: the paper's arm's settings, as before designs.
    _, prov = load_settings(cls, None, "mpc", arm="arm4")
    assert prov["arm"].startswith("tuned for the paper's arm")


@dataclass(frozen=True)
class _PlugInSettings(Settings):
    _name = "plugin"
    gain: float = param(1.0, "", "A gain.")


def test_a_settings_class_without_a_design_keeps_todays_behaviour(four):
    assert _PlugInSettings.design(four, _PlugInSettings()) is None
    settings, prov = load_settings(_PlugInSettings, None, "plugin", arm="arm4", config=four)
    assert settings == _PlugInSettings() and prov == {"method": "built-in defaults"}


def test_the_four_link_arm_holds_the_wall_with_its_designed_gains(four):
    """With the paper's gains the impedance loses the wall on this arm (contact 0.02 over 3 episodes)."""
    env = ForcePositionEnv(four, curriculum=False)
    for name in ("impedance", "hybrid"):
        ro = run_episode(env, make(name, four), 1000)
        assert (np.abs(ro.F_x) > four.task.contact_threshold).mean() >= 0.9, name


def test_compare_says_which_settings_were_designed(four, tmp_path, capsys):
    assert main(["compare", "--controllers", "pid,impedance", "--episodes", "1", "--quiet", "--out",
                 str(tmp_path / "out"), "--set", f'arm.urdf="{four.arm.urdf}"']) == 0
    out = capsys.readouterr().out
    for name in ("pid", "impedance"):
        line = next(line for line in out.splitlines() if line.startswith(f"{name}: settings designed"))
        assert line == (f"{name}: settings designed for this arm from its model, not tuned; tune them with: "
                        f"fpctl tune {name} --set arm.urdf={four.arm.urdf}")
    assert main(["compare", "--controllers", "pid", "--episodes", "1", "--quiet", "--out",
                 str(tmp_path / "paper")]) == 0
    assert "settings designed" not in capsys.readouterr().out
