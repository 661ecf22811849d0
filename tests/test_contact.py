"""The wall laws on hand-computed cases (SPEC §2)."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from fpctl.config import WallConfig
from fpctl.contact import ContactLaw

XW = 0.72


def test_no_force_before_the_wall():
    law = ContactLaw()
    assert law.force(XW - 1e-9, 0.0, 5.0, 0.0) == (0.0, 0.0)


def test_kink_at_zero_penetration():
    law = ContactLaw()
    # At delta = 0 the spring is zero; the damper acts only when pressing in.
    assert law.force(XW, 0.0, 0.0, 0.0)[0] == 0.0
    assert law.force(XW, 0.0, 0.1, 0.0)[0] == pytest.approx(-5.0)  # -50 * 0.1
    # Left and right derivatives of F_x in delta at rest: 0 and -k_c.
    h = 1e-7
    right = (law.force(XW + h, 0, 0, 0)[0] - law.force(XW, 0, 0, 0)[0]) / h
    left = (law.force(XW, 0, 0, 0)[0] - law.force(XW - h, 0, 0, 0)[0]) / h
    assert right == pytest.approx(-2000.0, rel=1e-6) and left == 0.0


def test_one_sided_damping():
    law = ContactLaw()
    # 4 mm in: spring 8 N. Pressing in at 0.1 m/s adds 5 N; pulling out adds nothing.
    assert law.force(XW + 0.004, 0.0, 0.1, 0.0)[0] == pytest.approx(-13.0)
    assert law.force(XW + 0.004, 0.0, -0.1, 0.0)[0] == pytest.approx(-8.0)


def test_clip_at_f_max():
    law = ContactLaw()
    assert law.force(XW + 0.02, 0.0, 0.5, 0.0)[0] == pytest.approx(-60.0)  # 40 + 25 > 60
    assert law.force(XW + 0.5, 0.0, 0.0, 0.0)[0] == -60.0
    assert law.force(XW + 0.029, 0.0, 0.0, 0.0)[0] == pytest.approx(-58.0)


def test_hunt_crossley():
    w = WallConfig(model="hunt_crossley", hc_stiffness=2000.0, hc_exponent=1.5, hc_alpha=0.2)
    law = ContactLaw(w)
    d, v = 0.01, 0.3
    expected = 2000.0 * d**1.5 * (1 + 1.5 * 0.2 * v)
    assert law.force(XW + d, 0.0, v, 0.0)[0] == pytest.approx(-expected)
    # Separating fast: the bracket goes negative, the wall does not pull.
    assert law.force(XW + d, 0.0, -10.0, 0.0)[0] == 0.0
    # Continuous at delta = 0 (no kink in the force itself), and clipped at F_max.
    assert law.force(XW, 0.0, 1.0, 0.0)[0] == 0.0
    assert law.force(XW + 0.5, 0.0, 0.0, 0.0)[0] == -60.0


def test_coulomb_friction_opposes_sliding():
    law = ContactLaw(WallConfig(friction=0.3))
    fx, fy = law.force(XW + 0.005, 0.0, 0.0, 0.2)
    assert fx == pytest.approx(-10.0) and fy == pytest.approx(-3.0)
    assert law.force(XW + 0.005, 0.0, 0.0, -0.2)[1] == pytest.approx(3.0)
    assert law.force(XW + 0.005, 0.0, 0.0, 0.0)[1] == 0.0  # no stiction
    assert law.force(XW - 0.005, 0.0, 0.0, 0.2) == (0.0, 0.0)


@pytest.mark.parametrize("model", ["paper", "hunt_crossley"])
@pytest.mark.parametrize("friction", [0.0, 0.4])
def test_symbolic_law_is_the_same_law(model, friction):
    law = ContactLaw(WallConfig(model=model, friction=friction))
    x, vx, vy = ca.SX.sym("x"), ca.SX.sym("vx"), ca.SX.sym("vy")
    f = ca.Function("f", [x, vx, vy], list(law.symbolic(x, vx, vy)))
    rng = np.random.default_rng(0)
    for _ in range(300):
        s = (XW + rng.uniform(-0.05, 0.05), rng.uniform(-1, 1), rng.uniform(-1, 1))
        fx, fy = f(*s)
        ref = law.force(s[0], 0.0, s[1], s[2])
        assert math.isclose(float(fx), ref[0], abs_tol=1e-12) and math.isclose(float(fy), ref[1], abs_tol=1e-12)
