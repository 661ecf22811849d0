"""``fpctl.model.ArmModel`` against independent references (SPEC §1).

The references never go through Pinocchio: the arm's parameters are read from
the URDF with :mod:`xml.etree.ElementTree` and put into the textbook closed
forms of a planar two-link arm (Spong, Hutchinson & Vidyasagar, *Robot Modeling
and Control*, §7.4; written below with general centre-of-mass offsets in the
plane for the ``example-robot-data`` double pendulum).
"""

from __future__ import annotations

import os
import pickle
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from fpctl.model import ArmModel, ModelError, default_urdf

N_STATES = 200
ATOL = 1e-10
G0 = 9.81


# -- URDF parsing (independent of Pinocchio) ---------------------------------------------------


def _vec(elem: ET.Element | None, attr: str) -> np.ndarray:
    if elem is None or elem.get(attr) is None:
        return np.zeros(3)
    return np.array([float(s) for s in elem.get(attr).split()])


def _parse_urdf(path: str | Path) -> dict:
    """Links (mass, COM, COM inertia) and joints (origin, axis, limits, damping) of a URDF.

    Parameters
    ----------
    path : str or pathlib.Path
        The URDF file.

    Returns
    -------
    dict
        ``{"links": {name: {...}}, "joints": [{...}, ...]}`` in file order.
    """
    root = ET.parse(path).getroot()
    links = {}
    for link in root.findall("link"):
        inertial = link.find("inertial")
        if inertial is None:
            links[link.get("name")] = None
            continue
        origin = inertial.find("origin")
        inertia = inertial.find("inertia")
        links[link.get("name")] = {
            "mass": float(inertial.find("mass").get("value")),
            "com": _vec(origin, "xyz"),
            "com_rpy": _vec(origin, "rpy"),
            "I": {k: float(inertia.get(k)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")},
        }
    joints = []
    for joint in root.findall("joint"):
        limit, dyn = joint.find("limit"), joint.find("dynamics")
        joints.append({
            "name": joint.get("name"),
            "type": joint.get("type"),
            "parent": joint.find("parent").get("link"),
            "child": joint.find("child").get("link"),
            "xyz": _vec(joint.find("origin"), "xyz"),
            "rpy": _vec(joint.find("origin"), "rpy"),
            "axis": _vec(joint.find("axis"), "xyz") if joint.find("axis") is not None else None,
            "effort": float(limit.get("effort")) if limit is not None else None,
            "damping": float(dyn.get("damping", 0.0)) if dyn is not None else 0.0,
        })
    return {"links": links, "joints": joints}


def _spong_params(path: str | Path) -> dict:
    """``l1, l2, lc1, lc2, m1, m2, I1, I2`` of the shipped arm, from its URDF.

    Checks the assumptions of the closed form on the way: two revolute joints
    about ``z``, links and centres of mass along each link's ``x`` axis, no
    rotated frames.
    """
    u = _parse_urdf(path)
    rev = [j for j in u["joints"] if j["type"] == "revolute"]
    (ee,) = [j for j in u["joints"] if j["type"] == "fixed" and j["child"] == "ee"]
    assert len(rev) == 2
    for j in (*rev, ee):
        assert np.all(j["rpy"] == 0.0) and j["xyz"][1] == 0.0 and j["xyz"][2] == 0.0
    for j in rev:
        np.testing.assert_array_equal(j["axis"], [0.0, 0.0, 1.0])
    assert np.all(rev[0]["xyz"] == 0.0)  # base at the origin
    links = [u["links"][j["child"]] for j in rev]
    for lk in links:
        assert np.all(lk["com_rpy"] == 0.0) and lk["com"][1] == 0.0 and lk["com"][2] == 0.0
    return {
        "l1": rev[1]["xyz"][0], "l2": ee["xyz"][0],
        "lc1": links[0]["com"][0], "lc2": links[1]["com"][0],
        "m1": links[0]["mass"], "m2": links[1]["mass"],
        "I1": links[0]["I"]["izz"], "I2": links[1]["I"]["izz"],
        "effort": [j["effort"] for j in rev], "damping": [j["damping"] for j in rev],
    }


# -- textbook closed forms --------------------------------------------------------------------


def _spong(p: dict, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, ...]:
    """Spong's planar 2R arm: ``M, C (vector), G, J, fk`` with gravity ``g0`` along ``-y``."""
    l1, l2, lc1, lc2 = p["l1"], p["l2"], p["lc1"], p["lc2"]
    m1, m2, I1, I2 = p["m1"], p["m2"], p["I1"], p["I2"]
    c1, s1, c2, s2 = np.cos(q[0]), np.sin(q[0]), np.cos(q[1]), np.sin(q[1])
    c12, s12 = np.cos(q[0] + q[1]), np.sin(q[0] + q[1])
    d11 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * c2) + I1 + I2
    d12 = m2 * (lc2**2 + l1 * lc2 * c2) + I2
    d22 = m2 * lc2**2 + I2
    M = np.array([[d11, d12], [d12, d22]])
    h = -m2 * l1 * lc2 * s2
    C = np.array([h * (2 * v[0] * v[1] + v[1] ** 2), -h * v[0] ** 2])
    G = np.array([(m1 * lc1 + m2 * l1) * G0 * c1 + m2 * lc2 * G0 * c12, m2 * lc2 * G0 * c12])
    J = np.array([[-l1 * s1 - l2 * s12, -l2 * s12], [l1 * c1 + l2 * c12, l2 * c12]])
    fk = np.array([l1 * c1 + l2 * c12, l1 * s1 + l2 * s12])
    return M, C, G, J, fk


def _rot_y(r: np.ndarray, th: float) -> float:
    """First in-plane coordinate of the in-plane vector ``r`` turned by ``th`` (counter-clockwise)."""
    return r[0] * np.cos(th) - r[1] * np.sin(th)


def _planar_general(p: dict, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``M`` and ``G`` of a planar 2R arm with arbitrary in-plane COM offsets.

    In-plane vectors (first, second coordinate) in each link's frame: ``r1`` from
    joint 1 to joint 2, ``c1``, ``c2`` from each joint to its link's COM; ``J1``,
    ``J2`` the inertias about the joint axis through the COM. Gravity along minus
    the second in-plane axis. With ``R(t)`` the planar rotation,

    ``M11 = J1 + m1|c1|² + J2 + m2 (|r1|² + |c2|² + 2 r1·R(q2)c2)``,
    ``M12 = J2 + m2 (|c2|² + r1·R(q2)c2)``, ``M22 = J2 + m2|c2|²``,
    ``G1 = g (m1 [R(q1)c1]_1 + m2 [R(q1)r1 + R(q1+q2)c2]_1)``, ``G2 = g m2 [R(q1+q2)c2]_1``.
    """
    r1, c1, c2 = p["r1"], p["c1"], p["c2"]
    m1, m2, J1, J2 = p["m1"], p["m2"], p["J1"], p["J2"]
    dot = np.cos(q[1]) * (r1 @ c2) + np.sin(q[1]) * (r1[1] * c2[0] - r1[0] * c2[1])  # r1 . R(q2) c2
    m11 = J1 + m1 * c1 @ c1 + J2 + m2 * (r1 @ r1 + c2 @ c2 + 2 * dot)
    m12 = J2 + m2 * (c2 @ c2 + dot)
    m22 = J2 + m2 * c2 @ c2
    g2 = G0 * m2 * _rot_y(c2, q[0] + q[1])
    g1 = G0 * (m1 * _rot_y(c1, q[0]) + m2 * _rot_y(r1, q[0])) + g2
    return np.array([[m11, m12], [m12, m22]]), np.array([g1, g2])


# -- fixtures ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def arm() -> ArmModel:
    return ArmModel()


@pytest.fixture(scope="module")
def params() -> dict:
    return _spong_params(default_urdf())


@pytest.fixture(scope="module")
def states() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(20240601)
    return rng.uniform(-2 * np.pi, 2 * np.pi, (N_STATES, 2)), rng.uniform(-10.0, 10.0, (N_STATES, 2))


# -- the shipped arm against Spong ------------------------------------------------------------


def test_urdf_parameters_are_the_spec(params: dict) -> None:
    """The parsed URDF holds SPEC §1's arm (so the closed form below is the paper's)."""
    assert (params["l1"], params["l2"], params["lc1"], params["lc2"]) == (0.5, 0.4, 0.25, 0.2)
    assert (params["m1"], params["m2"]) == (2.0, 1.5)
    assert params["I1"] == pytest.approx(2.0 * 0.5**2 / 12, abs=1e-15)
    assert params["I2"] == pytest.approx(1.5 * 0.4**2 / 12, abs=1e-15)


def test_dynamics_and_kinematics_match_spong(arm: ArmModel, params: dict, states: tuple) -> None:
    """``M``, ``C`` (vector), ``G``, ``J`` and ``fk`` equal the closed form to 1e-10 at 200 states."""
    assert arm.plane == (0, 1)
    for q, v in zip(*states):
        M, C, G, J, fk = _spong(params, q, v)
        np.testing.assert_allclose(arm.M(q), M, rtol=0, atol=ATOL)
        np.testing.assert_allclose(arm.C(q, v), C, rtol=0, atol=ATOL)
        np.testing.assert_allclose(arm.G(q), G, rtol=0, atol=ATOL)
        np.testing.assert_allclose(arm.J(q), J, rtol=0, atol=ATOL)
        np.testing.assert_allclose(arm.fk(q), fk, rtol=0, atol=ATOL)
        np.testing.assert_allclose(arm.ee_velocity(q, v), J @ v, rtol=0, atol=ATOL)


def test_shipped_urdf_in_mujoco_matches_the_model(arm: ArmModel, states: tuple) -> None:
    """MuJoCo reads the same URDF (its inertias are valid ones) and gives the same mass matrix and bias
    forces (Coriolis, centrifugal and gravity: ``C(q, v) v + G(q)``) at 200 states; an independent engine."""
    mujoco = pytest.importorskip("mujoco")
    m = mujoco.MjModel.from_xml_path(str(default_urdf()))
    m.opt.gravity[:] = (0.0, -9.81, 0.0)  # fpctl's arm moves in x-y with y up
    d = mujoco.MjData(m)
    full = np.zeros((m.nv, m.nv))
    for q, v in zip(*states):
        d.qpos[:], d.qvel[:] = q, v
        mujoco.mj_forward(m, d)
        if hasattr(d, "qM"):  # MuJoCo 3: mj_fullM(m, dst, qM)
            mujoco.mj_fullM(m, full, d.qM)
        else:  # MuJoCo 4: mj_fullM(m, d, dst)
            mujoco.mj_fullM(m, d, full)
        np.testing.assert_allclose(full, arm.M(q), rtol=0, atol=1e-12)
        np.testing.assert_allclose(d.qfrc_bias, arm.C(q, v) + arm.G(q), rtol=0, atol=1e-11)
    np.testing.assert_allclose(m.dof_damping, arm.damping, rtol=0, atol=0)


def test_forward_dynamics_matches_closed_form(arm: ArmModel, params: dict, states: tuple) -> None:
    """``forward_dynamics`` solves ``M a = tau - D v + J^T F - C - G`` with the URDF's damping."""
    rng = np.random.default_rng(7)
    D = np.array(params["damping"])
    for q, v in zip(*states):
        tau, f = rng.uniform(-20, 20, 2), rng.uniform(-60, 60, 2)
        M, C, G, J, _ = _spong(params, q, v)
        a = np.linalg.solve(M, tau - D * v + J.T @ f - C - G)
        np.testing.assert_allclose(arm.forward_dynamics(q, v, tau, f), a, rtol=1e-10, atol=1e-9)


def test_energies_match_closed_form(arm: ArmModel, params: dict, states: tuple) -> None:
    """Kinetic ``v^T M v / 2`` and potential energy ``g (m1 y_c1 + m2 y_c2)``."""
    p = params
    for q, v in zip(*states[:2]):
        M, *_ = _spong(p, q, v)
        y_c = p["m1"] * p["lc1"] * np.sin(q[0]) + p["m2"] * (p["l1"] * np.sin(q[0]) + p["lc2"] * np.sin(q.sum()))
        assert arm.kinetic_energy(q, v) == pytest.approx(0.5 * v @ M @ v, abs=ATOL)
        assert arm.potential_energy(q) == pytest.approx(G0 * y_c, abs=ATOL)


def test_limits_and_damping_read_from_urdf(arm: ArmModel, params: dict) -> None:
    np.testing.assert_array_equal(arm.effort_limit, [40.0, 20.0])
    np.testing.assert_array_equal(arm.damping, [0.5, 0.5])
    np.testing.assert_array_equal(arm.effort_limit, params["effort"])
    np.testing.assert_array_equal(arm.damping, params["damping"])
    np.testing.assert_allclose(arm.link_lengths, [params["l1"], params["l2"]], atol=1e-15)



def test_position_limits_read_from_urdf(arm: ArmModel, tmp_path: Path) -> None:
    """``<limit lower= upper=>`` in rad; a joint whose ``<limit>`` gives neither (urdfdom: both 0) has none."""
    lower, upper = arm.position_limits
    np.testing.assert_array_equal(lower, [-2 * np.pi, -2 * np.pi])
    np.testing.assert_array_equal(upper, [2 * np.pi, 2 * np.pi])
    lower[0] = 0.0  # a copy
    assert arm.position_limits[0][0] == -2 * np.pi
    tree = ET.parse(default_urdf())
    first, second = (j.find("limit") for j in tree.iter("joint") if j.get("type") == "revolute")
    first.set("lower", "-1.0")
    first.set("upper", "2.5")
    del second.attrib["lower"], second.attrib["upper"]
    tree.write(tmp_path / "limited.urdf")
    lower, upper = ArmModel(tmp_path / "limited.urdf").position_limits
    np.testing.assert_array_equal(lower, [-1.0, -np.inf])
    np.testing.assert_array_equal(upper, [2.5, np.inf])
    lower, upper = ArmModel(robot="double_pendulum").position_limits  # no limits in its URDF
    assert np.all(lower == -np.inf) and np.all(upper == np.inf)


def test_a_robots_sub_chain_keeps_its_joints_limits() -> None:
    import example_robot_data as erd

    full = erd.load("panda").model
    joints = ["panda_joint2", "panda_joint4", "panda_joint6"]
    lower, upper = ArmModel(robot="panda", joints=joints).position_limits
    index = [full.joints[full.getJointId(j)].idx_q for j in joints]
    np.testing.assert_array_equal(lower, np.asarray(full.lowerPositionLimit)[index])  # -1.76, -3.07, -0.02
    np.testing.assert_array_equal(upper, np.asarray(full.upperPositionLimit)[index])  # 1.76, -0.07, 3.75
    assert np.all(np.isfinite(lower) & np.isfinite(upper))


# -- the CasADi twin against Pinocchio --------------------------------------------------------


def _assert_twin_matches(sym, arm: ArmModel, q, v, tau, f) -> None:
    """The twin's M, C, G, J, fk and fd at one state equal the Pinocchio model's to 1e-9."""
    np.testing.assert_allclose(np.array(sym.M(q)), arm.M(q), rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.array(sym.C(q, v)).ravel(), arm.C(q, v), rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.array(sym.G(q)).ravel(), arm.G(q), rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.array(sym.J(q)), arm.J(q), rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.array(sym.fk(q)).ravel(), arm.fk(q), rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.array(sym.fd(q, v, tau, f)).ravel(), arm.forward_dynamics(q, v, tau, f),
                               rtol=0, atol=1e-9)


def test_casadi_twin_matches_pinocchio(arm: ArmModel, states: tuple) -> None:
    """Every function of ``arm.casadi()`` equals the Pinocchio method to 1e-9 at random states."""
    import pinocchio as pin

    sym = arm.casadi()
    rng = np.random.default_rng(11)
    for q, v in list(zip(*states))[:100]:
        tau, f, a = rng.uniform(-40, 40, 2), rng.uniform(-60, 60, 2), rng.uniform(-50, 50, 2)
        _assert_twin_matches(sym, arm, q, v, tau, f)
        ref = pin.rnea(arm.model, arm.data, q, v, a)
        np.testing.assert_allclose(np.array(sym.rnea(q, v, a)).ravel(), ref, rtol=0, atol=1e-9)


def test_casadi_twin_of_double_pendulum_matches_pinocchio() -> None:
    """The twin also handles joints about x with offsets along the axis and 3-D COM offsets."""
    dp = ArmModel(robot="double_pendulum")
    sym = dp.casadi()
    rng = np.random.default_rng(12)
    for _ in range(30):
        q, v, tau, f = rng.uniform(-3, 3, 2), rng.uniform(-5, 5, 2), rng.uniform(-1, 1, 2), rng.uniform(-2, 2, 2)
        _assert_twin_matches(sym, dp, q, v, tau, f)


# -- example-robot-data's double pendulum -----------------------------------------------------


def _double_pendulum_params() -> dict:
    """In-plane (y, z) geometry of ``double_pendulum.urdf``, parsed with ElementTree."""
    import example_robot_data as erd

    u = _parse_urdf(erd.load("double_pendulum").urdf)
    rev = [j for j in u["joints"] if j["type"] == "revolute"]
    assert len(rev) == 2
    for j in rev:
        np.testing.assert_array_equal(j["axis"], [1.0, 0.0, 0.0])
        assert np.all(j["rpy"] == 0.0)
    l1, l2 = (u["links"][j["child"]] for j in rev)
    for lk in (l1, l2):
        assert np.all(lk["com_rpy"] == 0.0)
    return {
        "r1": rev[1]["xyz"][1:],  # joint 1 -> joint 2, in link 1's (y, z)
        "c1": l1["com"][1:], "c2": l2["com"][1:],
        "m1": l1["mass"], "m2": l2["mass"],
        # Inertia about the joint axis through the COM: only I_xx (the axis is x).
        "J1": l1["I"]["ixx"], "J2": l2["I"]["ixx"],
    }


def test_double_pendulum_matches_planar_closed_form() -> None:
    """``ArmModel(robot="double_pendulum")``: axes along x, plane (y, z), M and G to 1e-10."""
    dp = ArmModel(robot="double_pendulum")
    assert dp.nq == 2 and dp.plane == (1, 2)
    for axis in dp._axes:
        np.testing.assert_array_equal(axis, [1.0, 0.0, 0.0])
    for i in (1, 2):
        assert dp.model.joints[i].shortname() == "JointModelRX"
    np.testing.assert_array_equal(np.array(dp.model.gravity.linear), [0.0, 0.0, -G0])
    p = _double_pendulum_params()
    rng = np.random.default_rng(3)
    for q in rng.uniform(-2 * np.pi, 2 * np.pi, (N_STATES, 2)):
        M, G = _planar_general(p, q)
        np.testing.assert_allclose(dp.M(q), M, rtol=0, atol=ATOL)
        np.testing.assert_allclose(dp.G(q), G, rtol=0, atol=ATOL)


def test_planar_general_closed_form_reduces_to_spong(arm: ArmModel, params: dict) -> None:
    """Sanity of the general closed form itself: on the shipped arm it gives Spong's M and G."""
    p = params
    gen = {"r1": np.array([p["l1"], 0.0]), "c1": np.array([p["lc1"], 0.0]), "c2": np.array([p["lc2"], 0.0]),
           "m1": p["m1"], "m2": p["m2"], "J1": p["I1"], "J2": p["I2"]}
    for q in np.random.default_rng(4).uniform(-4, 4, (20, 2)):
        M, G = _planar_general(gen, q)
        Ms, _, Gs, _, _ = _spong(p, q, np.zeros(2))
        np.testing.assert_allclose(M, Ms, rtol=0, atol=1e-13)
        np.testing.assert_allclose(G, Gs, rtol=0, atol=1e-13)


# -- inverse kinematics -----------------------------------------------------------------------


def test_ik_round_trip_and_elbows(arm: ArmModel) -> None:
    """``fk(ik(x, y)) == (x, y)`` for both elbows; ``up`` gives ``q2 < 0``, ``down`` ``q2 > 0``."""
    rng = np.random.default_rng(5)
    l1, l2 = 0.5, 0.4
    for _ in range(200):
        r = rng.uniform(abs(l1 - l2) + 1e-3, l1 + l2 - 1e-3)
        phi = rng.uniform(-np.pi, np.pi)
        x, y = r * np.cos(phi), r * np.sin(phi)
        up, down = arm.ik(x, y, "up"), arm.ik(x, y, "down")
        assert up[1] < 0 < down[1]
        np.testing.assert_allclose(arm.fk(up), [x, y], rtol=0, atol=1e-12)
        np.testing.assert_allclose(arm.fk(down), [x, y], rtol=0, atol=1e-12)
    # SPEC §6: the default start region is reachable with the elbow up.
    q = arm.ik(0.42, 0.64)
    assert q[1] < 0
    np.testing.assert_allclose(arm.fk(q), [0.42, 0.64], atol=1e-12)


@pytest.mark.parametrize("x, y", [(1.0, 0.5), (0.0, 0.95), (0.05, 0.0), (0.0, 0.0), (-0.6, -0.7)])
def test_ik_out_of_reach_raises(arm: ArmModel, x: float, y: float) -> None:
    with pytest.raises(ModelError, match="out of reach"):
        arm.ik(x, y)


def test_ik_bad_elbow_raises(arm: ArmModel) -> None:
    with pytest.raises(ModelError):
        arm.ik(0.5, 0.3, elbow="sideways")



def _paper_arm_with_limits(tmp_path: Path, limits: list[tuple[float, float]]) -> ArmModel:
    tree = ET.parse(default_urdf())
    for joint, (lo, hi) in zip((j for j in tree.iter("joint") if j.get("type") == "revolute"), limits):
        joint.find("limit").set("lower", repr(lo))
        joint.find("limit").set("upper", repr(hi))
    path = tmp_path / "limited.urdf"
    tree.write(path)
    return ArmModel(path)


def test_ik_angles_are_wrapped_or_turned_into_the_limits(arm: ArmModel, tmp_path: Path) -> None:
    """In (-pi, pi] where the limits allow (the paper's: +-2 pi); else whole turns into them."""
    rng = np.random.default_rng(7)
    for r, phi in zip(rng.uniform(0.11, 0.89, 200), rng.uniform(-np.pi, np.pi, 200)):
        for elbow in ("up", "down"):
            q = arm.ik(r * np.cos(phi), r * np.sin(phi), elbow)
            assert np.all(np.abs(q) <= np.pi)
    positive = _paper_arm_with_limits(tmp_path, [(0.0, 2 * np.pi), (-2 * np.pi, 2 * np.pi)])
    for x, y in [(0.3, -0.6), (-0.5, -0.2), (0.6, 0.3)]:
        q, wrapped = positive.ik(x, y), arm.ik(x, y)
        np.testing.assert_allclose(q[0], wrapped[0] % (2 * np.pi), rtol=0, atol=1e-12)
        assert 0.0 <= q[0] <= 2 * np.pi and q[1] == wrapped[1]
        np.testing.assert_allclose(positive.fk(q), [x, y], rtol=0, atol=1e-12)


def test_ik_takes_the_branch_within_the_limits_nearest_the_reference(arm: ArmModel, tmp_path: Path) -> None:
    x, y = 0.5, 0.3
    up, down = arm.ik(x, y, "up"), arm.ik(x, y, "down")
    assert up[1] < 0 < down[1]
    # the elbow's reference: q2 = -pi/2 (up) or pi/2 (down), the shoulder not counted
    np.testing.assert_array_equal(arm.reference_posture(x, y, "down")[1], np.pi / 2)
    np.testing.assert_array_equal(arm.ik(x, y, "up", posture=down + 0.3), down)  # a posture given: the nearest
    np.testing.assert_array_equal(arm.ik(x, y, "down", posture=[1.0, -1.0]), up)
    # the elbow only bends one way: elbow up is out of the limits, so both give the elbow down
    bends_left = _paper_arm_with_limits(tmp_path, [(-np.pi, np.pi), (0.0, 2.5)])
    np.testing.assert_array_equal(bends_left.reference_posture(x, y)[1], 1.25)  # the middle of its limits
    np.testing.assert_array_equal(bends_left.ik(x, y, "up"), down)
    np.testing.assert_array_equal(bends_left.ik(x, y, "down"), down)
    with pytest.raises(ModelError, match=r"^point \(0.89, 0.0\) is out of the joint limits: elbow up needs joint2 = "
                       r"-0.3003 rad, outside \[0.5, 2.5\]; elbow down needs joint2 = 0.3003 rad, outside \[0.5, "
                       r"2.5\]$"):  # nearly stretched: the elbow bends 0.3 rad, less than its limits' 0.5
        _paper_arm_with_limits(tmp_path, [(-np.pi, np.pi), (0.5, 2.5)]).ik(0.89, 0.0)
    with pytest.raises(ModelError, match=r"^point \(0.5, 0.3\) is out of the joint limits: elbow up needs joint1 = "):
        _paper_arm_with_limits(tmp_path, [(1.5, 2.0), (-np.pi, np.pi)]).ik(0.5, 0.3)


# -- errors -----------------------------------------------------------------------------------


@pytest.mark.parametrize("call", [
    lambda a: a.M(np.zeros(3)),
    lambda a: a.M([[0.0, 0.0]]),
    lambda a: a.G(np.zeros(1)),
    lambda a: a.C(np.zeros(2), np.zeros(3)),
    lambda a: a.C(np.zeros(3), np.zeros(2)),
    lambda a: a.J(0.0),
    lambda a: a.fk(np.zeros(4)),
    lambda a: a.forward_dynamics(np.zeros(2), np.zeros(2), np.zeros(3)),
    lambda a: a.forward_dynamics(np.zeros(2), np.zeros(2), np.zeros(2), f_ext=np.zeros(3)),
    lambda a: a.kinetic_energy(np.zeros(2), np.zeros(1)),
])
def test_bad_shapes_raise_model_error(arm: ArmModel, call) -> None:
    with pytest.raises(ModelError, match="shape"):
        call(arm)


def test_missing_urdf_raises_model_error(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match="not found"):
        ArmModel(tmp_path / "no_such_arm.urdf")


def test_the_parsers_reason_is_the_error_and_its_words_are_kept_from_the_terminal(tmp_path: Path, capfd) -> None:
    """urdfdom (C++) writes its reasons to file descriptor 2; they become the ModelError's one line, and a
    successful parse's messages become Python warnings: nothing reaches the terminal either way."""
    import pinocchio as pin

    from fpctl.model.urdf import _parser_reason

    no_limit = ET.parse(default_urdf())
    joint = next(j for j in no_limit.iter("joint") if j.get("type") == "revolute")
    joint.remove(joint.find("limit"))
    no_limit.write(tmp_path / "no_limit.urdf")
    with pytest.raises(ModelError, match=r"no_limit.urdf: Joint \[joint1\] is of type REVOLUTE but it does not "
                                         r"specify limits$"):
        ArmModel(tmp_path / "no_limit.urdf")
    assert capfd.readouterr() == ("", "")
    assert _parser_reason("Error:   Error=XML_ERROR_PARSING_ELEMENT ErrorID=6 (0x6) Line number=3: XMLElement "
                          "name=robot\n         at line 103 in /project/urdfdom/urdf_parser/src/model.cpp\n"
                          ) == "not well-formed XML (XML_ERROR_PARSING_ELEMENT at line 3: XMLElement name=robot)"
    assert _parser_reason("Error: a\n at line 1 in x.cpp\nError:  b\n at line 2 in y.cpp\n") == "a"  # the cause
    assert _parser_reason("") == ""

    real = pin.buildModelFromUrdf

    def chatty(path: str):
        os.write(2, b"Warning:   link [x] is odd\n         at line 9 in /project/urdfdom/link.cpp\n")
        return real(path)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(pin, "buildModelFromUrdf", chatty)
        with pytest.warns(UserWarning, match=r"planar_2dof.urdf: Warning: link \[x\] is odd$"):
            ArmModel()
    assert capfd.readouterr() == ("", "")
    ArmModel()  # the shipped arm's parse says nothing (the tests' settings make a warning an error)


def test_bad_gravity_and_frame_raise_model_error() -> None:
    with pytest.raises(ModelError):
        ArmModel(gravity=(0.0, -9.81))
    with pytest.raises(ModelError, match="not found"):
        ArmModel(ee_frame="no_such_frame")
    with pytest.raises(ModelError):
        ArmModel(default_urdf(), robot="double_pendulum")


# -- pickling ---------------------------------------------------------------------------------


def test_pickle_round_trip(arm: ArmModel) -> None:
    """A pickled arm rebuilds its model (and own data) and gives the same M, G and fk."""
    q = np.array([0.3, -1.1])
    back = pickle.loads(pickle.dumps(arm))
    assert back.data is not arm.data
    np.testing.assert_array_equal(back.M(q), arm.M(q))
    np.testing.assert_array_equal(back.G(q), arm.G(q))
    np.testing.assert_array_equal(back.fk(q), arm.fk(q))


def test_pickle_keeps_gravity_and_robot() -> None:
    q = np.array([0.3, -1.1])
    moon = ArmModel(gravity=(0.0, -1.62, 0.0))
    back = pickle.loads(pickle.dumps(moon))
    np.testing.assert_array_equal(back.G(q), moon.G(q))
    dp = ArmModel(robot="double_pendulum")
    back = pickle.loads(pickle.dumps(dp))
    assert back.plane == (1, 2)
    np.testing.assert_array_equal(back.M(q), dp.M(q))


# -- joints turning about -z, and a model without a tip frame ---------------------------------


def _urdf_with_axes(tmp_path: Path, axes: tuple[str, str]) -> Path:
    tree = ET.parse(default_urdf())
    for joint, axis in zip((j for j in tree.iter("joint") if j.get("type") == "revolute"), axes):
        joint.find("axis").set("xyz", axis)
    path = tmp_path / "planar_2dof_axes.urdf"
    tree.write(path)
    return path


@pytest.mark.parametrize("axes", [("0 0 -1", "0 0 -1"), ("0 0 1", "0 0 -1")], ids=["both-minus-z", "mixed"])
def test_negative_joint_axes_load_and_ik_round_trips(tmp_path: Path, axes: tuple[str, str]) -> None:
    """A URDF with an axis along -z is a planar arm too: it must load, and ik must invert fk."""
    arm = ArmModel(_urdf_with_axes(tmp_path, axes))
    assert arm.plane == (0, 1)
    for elbow in ("up", "down"):
        np.testing.assert_allclose(arm.fk(arm.ik(0.5, 0.3, elbow)), [0.5, 0.3], atol=1e-12)


def test_joints_about_x_or_y_move_in_the_plane_orthogonal_to_them(tmp_path: Path) -> None:
    """The common axis may be any world axis (docs/arms.rst). About x, with the links along z, the paper's arm
    moves in the (z, y) plane, turning the other way: at ``-q`` it is the paper's arm at ``q``. About y, gravity
    is normal to the plane (z, x): it does no work. An axis between the world's is refused."""
    paper = ArmModel()
    tree = ET.parse(default_urdf())
    for elem in tree.iter():
        if elem.tag == "axis":
            elem.set("xyz", "1 0 0")
        elif elem.tag == "origin" and elem.get("xyz") != "0 0 0":  # links and centres of mass along z
            elem.set("xyz", "0 0 " + elem.get("xyz").split()[0])
        elif elem.tag == "inertia":  # the rods' inertias turned with them
            elem.set("ixx", elem.get("izz"))
            elem.set("izz", "1e-6")
    tree.write(tmp_path / "about_x.urdf")
    about_x = ArmModel(tmp_path / "about_x.urdf")
    assert about_x.plane == (2, 1)
    for q in np.random.default_rng(4).uniform(-3, 3, (20, 2)):
        np.testing.assert_allclose(about_x.fk(-q), paper.fk(q), rtol=0, atol=1e-12)
        np.testing.assert_allclose(about_x.M(-q), paper.M(q), rtol=0, atol=1e-12)
        np.testing.assert_allclose(about_x.G(-q), -paper.G(q), rtol=0, atol=1e-12)
        np.testing.assert_allclose(about_x.J(-q), -paper.J(q), rtol=0, atol=1e-12)
    for elbow in ("up", "down"):
        np.testing.assert_allclose(about_x.fk(about_x.ik(0.5, 0.3, elbow)), [0.5, 0.3], atol=1e-12)
    about_y = ArmModel(_urdf_with_axes(tmp_path, ("0 1 0", "0 1 0")))
    assert about_y.plane == (2, 0)
    np.testing.assert_array_equal(about_y.G(np.array([0.4, -1.0])), [0.0, 0.0])
    with pytest.raises(ModelError, match=r"^the joint axis must be a world axis \(x, y or z\)$"):
        ArmModel(_urdf_with_axes(tmp_path, ("0 0.6 0.8", "0 0.6 0.8")))


def test_double_pendulum_ik_fails_cleanly() -> None:
    dp = ArmModel(robot="double_pendulum")
    with pytest.raises(ModelError):
        dp.ik(0.0, 0.05)


def test_perturbed_arm_against_closed_form():
    """A payload m at the EE adds m J^T J to M and m g J^T e_y to G; a mass scale s scales M, C and G;
    a damping scale scales the damping; the URDF's model is left as it was."""
    arm = ArmModel()
    q, v = arm.ik(0.55, 0.35), np.array([0.7, -1.1])
    m = 0.8
    heavy = arm.perturbed(payload=m)
    J = arm.J(q)
    np.testing.assert_allclose(heavy.M(q), arm.M(q) + m * J.T @ J, atol=1e-12)
    np.testing.assert_allclose(heavy.G(q), arm.G(q) + m * 9.81 * J.T @ np.array([0.0, 1.0]), atol=1e-12)
    scaled = arm.perturbed(mass_scale=1.7, damping_scale=3.0)
    np.testing.assert_allclose(scaled.M(q), 1.7 * arm.M(q), atol=1e-12)
    np.testing.assert_allclose(scaled.C(q, v), 1.7 * arm.C(q, v), atol=1e-12)
    np.testing.assert_allclose(scaled.damping, 3.0 * arm.damping)
    assert arm.perturbed() is arm and arm.perturbation == (0.0, 1.0, 1.0)
    assert scaled.perturbation == (0.0, 1.7, 3.0)
    np.testing.assert_allclose(pickle.loads(pickle.dumps(heavy)).M(q), heavy.M(q), atol=1e-12)
    np.testing.assert_allclose(arm.M(q), ArmModel().M(q), atol=0)  # the original is untouched
    with pytest.raises(ModelError, match="mass_scale"):
        arm.perturbed(mass_scale=0.0)
