"""Random planar arms with the settings designed from their models, no tuning (issue 29, item 5).

:func:`fpctl.testing.random_planar_arm` draws arms of 2 to 5 links; every
controller runs on a few of them with no settings of their own (so each one
designs its settings), and the force controllers press the wall at the end.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from fpctl.config import Config, ConfigError
from fpctl.controllers import make
from fpctl.env import ForcePositionEnv, task_arm
from fpctl.metrics import episode_metrics
from fpctl.rollout import run_episode
from fpctl.testing import RANGES, random_planar_arm

#: Seeds of the default suite's arms: 2, 3 and 5 links (drawn).
SEEDS = (11, 1, 0)

#: A short episode (s): long enough for the force controllers to reach the wall and settle.
SHORT = 2.0


@pytest.fixture(scope="module")
def arms(tmp_path_factory: pytest.TempPathFactory) -> dict[int, Config]:
    """The task, 2 s long, on each arm of :data:`SEEDS`."""
    folder = tmp_path_factory.mktemp("arms")
    return {s: random_planar_arm(s).config(folder, Config().with_overrides([f"task.duration={SHORT}"]))
            for s in SEEDS}


def test_the_generator_is_deterministic_and_in_its_ranges(tmp_path):
    a, b = random_planar_arm(7), random_planar_arm(7)
    assert a == b and a != random_planar_arm(8)
    assert [random_planar_arm(s).links for s in SEEDS] == [2, 3, 5]
    assert random_planar_arm(7, links=4).links == 4
    root = ET.fromstring(a.urdf)
    revolute = [j for j in root.iter("joint") if j.get("type") == "revolute"]
    assert len(revolute) == a.links and all(j.find("axis").get("xyz") == "0 0 1" for j in revolute)
    assert RANGES["reach"][0] <= sum(a.lengths) <= RANGES["reach"][1] + 1e-3
    assert all(RANGES["velocity"][0] <= v <= RANGES["velocity"][1] for v in a.velocities)
    arm = task_arm(a.config(tmp_path))  # it loads and reaches the task's points
    assert arm.nq == a.links and np.allclose(arm.model.effortLimit, a.efforts)


def test_the_generator_refuses_a_task_no_arm_of_its_ranges_reaches():
    far = Config().with_overrides(["wall.x=2.0"])
    with pytest.raises(ConfigError, match=r"no random 3-link arm of seed 1 in 100 draws can do the task: wall.x"):
        random_planar_arm(1, links=3, config=far)


@pytest.mark.parametrize("name", ["pid", "impedance", "hybrid"])
@pytest.mark.parametrize("seed", SEEDS)
def test_every_controller_runs_a_random_arm_with_designed_settings(arms, seed, name):
    cfg = arms[seed]
    ctrl = make(name, cfg)
    assert ctrl.provenance["method"] == "designed"
    ro = run_episode(ForcePositionEnv(cfg), ctrl, 1000)
    assert np.all(np.isfinite(ro.tau)) and np.all(np.isfinite(ro.x)) and np.all(np.abs(ro.F_x) <= cfg.wall.f_max)
    if name != "pid":  # the PID, as on the paper's arm, does not hold the wall
        tail = np.abs(ro.F_x[-50:])  # the last 0.5 s
        assert np.all(tail > cfg.task.contact_threshold)
        assert np.mean(np.abs(ro.F_x[-50:] + 15.0)) < 2.0  # N: pressing about the target


@pytest.mark.parametrize("seed", [pytest.param(s, marks=pytest.mark.slow) for s in SEEDS[:2]] + [SEEDS[2]])
def test_the_mpc_runs_a_random_arm_with_designed_settings(arms, seed):
    """The two- and three-link arms' linearisation is compiled (10 to 40 s on a loaded 2-core machine): behind
    ``slow``. The five-link arm's runs in CasADi's virtual machine (its design: four sub-steps, no compilation;
    about 5 s for this episode): in the default suite."""
    cfg = arms[seed]
    ctrl = make("mpc", cfg)
    assert ctrl.provenance["method"] == "designed"
    ro = run_episode(ForcePositionEnv(cfg), ctrl, 1000)
    m = episode_metrics(ro, cfg)
    assert ctrl.report()["count_qp_failures"] == 0
    assert np.all(np.isfinite(ro.tau)) and np.all(np.abs(ro.F_x[-50:]) > cfg.task.contact_threshold)
    assert m.contact_ratio > 0.5
    if ctrl.arm.nq > 2:  # a redundant arm's self-motion is damped (it drifted at 2-7 rad/s)
        assert np.abs(ro.v[-50:]).max() < 0.5
