r"""The simulator's integrator (SPEC §3): energy, accuracy against a reference, backends.

SPEC §3's sub-step is the velocity form of semi-implicit Euler,

.. math:: v_{k+1} = v_k + h\,a(q_k, v_k), \qquad q_{k+1} = q_k + h\,v_{k+1},

with ``a`` the forward dynamics (Pinocchio ABA, or its compiled CasADi twin).
The tests below derive, rather than guess, how large its errors are:

* energy (gravity, damping and wall off): the energy error is, to leading
  order, the sum of a per-step term :math:`h^2 Q(q, v)` derived below, and so
  it *drifts* at a rate O(h). The velocity form is **not** symplectic when
  ``M`` depends on ``q`` (it is symplectic Euler only for a constant mass
  matrix); the genuinely symplectic (variational) Euler keeps the energy within
  its modified-Hamiltonian bound, which the SPEC scheme, like explicit Euler,
  violates;
* trajectories against ``scipy.integrate.solve_ivp`` (DOP853): the global error
  is :math:`h\,g(t) + O(h^2)` with ``g`` the solution of the variational
  equation driven by the principal local error; the test integrates ``g`` and
  holds the measured error to it;
* the compiled backend agrees with the Pinocchio one to 1e-11 per control step.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fpctl.config import Config
from fpctl.contact import ContactLaw
from fpctl.model import ArmModel, arm_from_config, default_urdf
from fpctl.physics import CompiledStepper, PinocchioStepper, make_stepper

DT = 0.01  # SPEC §3 control period (s)


def _stepper(backend: str, cfg: Config, dt: float = DT, substeps: int | None = None) -> PinocchioStepper:
    """A stepper with an arm (and ``pin.Data``) of its own."""
    sub = cfg.task.substeps if substeps is None else substeps
    return make_stepper(backend, arm_from_config(cfg), ContactLaw(cfg.wall), dt, sub)


# -- energy -----------------------------------------------------------------------------------

# A fast, tumbling start (about 10 J): the elbow folds and unfolds, so M(q) changes a lot.
Q0 = np.array([0.86, -1.45])
V0 = np.array([-4.6, -4.8])
T_ENERGY = 5.0


@pytest.fixture(scope="module")
def conservative_cfg(tmp_path_factory: pytest.TempPathFactory) -> Config:
    """Gravity 0, the wall 10 m away and a URDF copy with zero joint damping."""
    tree = ET.parse(default_urdf())
    for dyn in tree.iter("dynamics"):
        dyn.set("damping", "0.0")
    path = tmp_path_factory.mktemp("urdf") / "planar_2dof_undamped.urdf"
    tree.write(path)
    cfg = Config().with_overrides(["arm.gravity=0", "wall.x=10", f'arm.urdf="{path}"'])
    arm = arm_from_config(cfg)
    assert np.all(arm.damping == 0.0) and np.all(np.array(arm.model.gravity.linear) == 0.0)
    return cfg


def _dM(arm: ArmModel, q: np.ndarray, x: np.ndarray, eps: float = 1e-4) -> np.ndarray:
    """Directional derivative ``dM/dq [x]`` (central difference, error ~1e-9)."""
    return (arm.M(q + eps * x) - arm.M(q - eps * x)) / (2 * eps)


def _d2M(arm: ArmModel, q: np.ndarray, x: np.ndarray, eps: float = 1e-4) -> np.ndarray:
    """Second directional derivative ``d2M/dq2 [x, x]``."""
    return (arm.M(q + eps * x) - 2 * arm.M(q) + arm.M(q - eps * x)) / eps**2


def _energy_increment(arm: ArmModel, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> float:
    r"""Leading per-step energy change ``Q`` of the SPEC scheme: ``E_{k+1} - E_k = h^2 Q + O(h^3)``.

    With ``E = v^T M(q) v / 2``, ``v' = v + h a``, ``q' = q + h v + h^2 a`` and
    ``M(q') = M + h M_q[v] + h^2 (M_q[a] + M_qq[v, v] / 2) + O(h^3)``, the O(h)
    terms cancel (``v^T M a = -v^T C = -v^T M_q[v] v / 2`` without gravity or
    torque) and the O(h^2) ones are

    .. math:: Q = \tfrac12 a^T M a + \tfrac12 v^T M_q[a] v + v^T M_q[v] a + \tfrac14 v^T M_{qq}[v, v] v .

    Explicit Euler (``q' = q + h v``) has the same expansion without the
    ``v^T M_q[a] v / 2`` term.
    """
    return float(0.5 * a @ arm.M(q) @ a + 0.5 * v @ _dM(arm, q, a) @ v + v @ _dM(arm, q, v) @ a
                 + 0.25 * v @ _d2M(arm, q, v) @ v)


def _spec_run(cfg: Config, h: float, T: float) -> tuple[ArmModel, np.ndarray, np.ndarray]:
    """Run the Pinocchio stepper one sub-step ``h`` per call; states at every step."""
    arm = arm_from_config(cfg)
    st = PinocchioStepper(arm_from_config(cfg), ContactLaw(cfg.wall), h, 1)
    st.set_state(Q0, V0)
    n = round(T / h)
    qs, vs = np.empty((n + 1, 2)), np.empty((n + 1, 2))
    qs[0], vs[0] = Q0, V0
    tau = np.zeros(2)
    for k in range(n):
        st.step(tau)
        qs[k + 1], vs[k + 1] = st.q, st.v
    return arm, qs, vs


def _explicit_euler(arm: ArmModel, h: float, T: float) -> tuple[np.ndarray, np.ndarray]:
    n = round(T / h)
    qs, vs = np.empty((n + 1, 2)), np.empty((n + 1, 2))
    qs[0], vs[0] = Q0, V0
    tau = np.zeros(2)
    for k in range(n):
        a = arm.forward_dynamics(qs[k], vs[k], tau)
        qs[k + 1] = qs[k] + h * vs[k]
        vs[k + 1] = vs[k] + h * a
    return qs, vs


def _energies(arm: ArmModel, qs: np.ndarray, vs: np.ndarray) -> np.ndarray:
    return np.array([arm.kinetic_energy(q, v) for q, v in zip(qs, vs)])


def _predicted_drift(arm: ArmModel, qs: np.ndarray, vs: np.ndarray, h: float) -> np.ndarray:
    """``h^2 sum_{k<n} Q(q_k, v_k)`` for every n (0 at n = 0)."""
    tau = np.zeros(2)
    incr = [_energy_increment(arm, q, v, arm.forward_dynamics(q, v, tau)) for q, v in zip(qs[:-1], vs[:-1])]
    return np.concatenate([[0.0], h * h * np.cumsum(incr)])


def test_energy_error_is_the_derived_first_order_drift(conservative_cfg: Config) -> None:
    r"""The energy error over 5 s is the derived drift ``h^2 sum Q`` up to O(h^2).

    Derived bound (see :func:`_energy_increment`): summing the per-step change,

    .. math:: \left|E_n - E_0 - h^2 \textstyle\sum_{k<n} Q(q_k, v_k)\right| \le C h^2 t_n ,

    so ``|E(t) - E(0)| <= h \int_0^t |Q| ds + O(h^2 t)``: first order in ``h``
    and secular (it grows with ``t``), not bounded. Asserted: the remainder is at
    most 2e-3 J at h = 1 ms (measured 7e-4 J, against a drift of 0.69 J) and
    falls 3-5x when h halves (measured 4.0: second order); the drift itself
    halves (measured 2.06: first order). Explicit Euler misses the prediction by
    0.55 J, 275x the tolerance: the prediction is specific to the SPEC scheme.
    """
    h = 1e-3
    arm, qs, vs = _spec_run(conservative_cfg, h, T_ENERGY)
    dE = _energies(arm, qs, vs) - arm.kinetic_energy(Q0, V0)
    resid = np.max(np.abs(dE - _predicted_drift(arm, qs, vs, h)))
    assert abs(dE[-1]) > 0.3  # the drift is real and large (~7 % of E0 ~ 10 J)
    assert resid < 2e-3

    _, qs2, vs2 = _spec_run(conservative_cfg, h / 2, T_ENERGY)
    dE2 = _energies(arm, qs2, vs2) - arm.kinetic_energy(Q0, V0)
    resid2 = np.max(np.abs(dE2 - _predicted_drift(arm, qs2, vs2, h / 2)))
    assert 3.0 < resid / resid2 < 5.0
    assert 1.8 < dE[-1] / dE2[-1] < 2.3

    qe, ve = _explicit_euler(arm, h, T_ENERGY)
    dE_ee = _energies(arm, qe, ve) - arm.kinetic_energy(Q0, V0)
    assert np.max(np.abs(dE_ee - _predicted_drift(arm, qe, ve, h))) > 100 * 2e-3


def _variational_euler(arm: ArmModel, h: float, T: float) -> tuple[np.ndarray, np.ndarray]:
    r"""Symplectic Euler in canonical coordinates ``(q, p = M v)``, the variational integrator.

    ``p' = p - h H_q(q, p')``, ``q' = q + h M(q)^{-1} p'`` with
    ``H_q = -v^T M_q v / 2`` (no gravity); implicit in ``p'``, solved by fixed
    point to machine precision. Returns ``q`` and ``v = M(q)^{-1} p`` at every step.
    """
    n = round(T / h)
    qs, vs = np.empty((n + 1, 2)), np.empty((n + 1, 2))
    qs[0], vs[0] = Q0, V0
    q, p = Q0.copy(), arm.M(Q0) @ V0
    eye = np.eye(2)
    for k in range(n):
        M = arm.M(q)
        dMs = [_dM(arm, q, e, 1e-5) for e in eye]
        v = np.linalg.solve(M, p)
        for _ in range(100):
            v_new = np.linalg.solve(M, p + 0.5 * h * np.array([v @ d @ v for d in dMs]))
            done = np.max(np.abs(v_new - v)) < 1e-14
            v = v_new
            if done:
                break
        p, q = M @ v, q + h * v
        qs[k + 1], vs[k + 1] = q, np.linalg.solve(arm.M(q), p)
    return qs, vs


def test_symplectic_bound_holds_for_variational_euler_not_for_the_spec_scheme(conservative_cfg: Config) -> None:
    r"""The modified-Hamiltonian bound, and which schemes obey it.

    Symplectic Euler conserves a modified Hamiltonian ``H~ = H ∓ (h/2) H_p·H_q
    + O(h^2)`` over exponentially long times, so, with ``w = H_p·H_q = -v^T
    M_q[v] v / 2``,

    .. math:: |H(t) - H(0)| \le \tfrac h2 \left(|w(0)| + \max_s |w(s)|\right) + O(h^2),

    bounded, no drift: 0.0437 J here at h = 1 ms (E0 = 10.05 J). Asserted with a
    5 % allowance for the O(h^2) term (0.0459 J): the variational Euler stays
    inside (0.0432 J); explicit Euler leaves it (0.0596 J), and so does the SPEC
    scheme, by 16x (0.70 J; 0.16 J in the first second, 0.70 J in the last),
    because its velocity form is not symplectic when M depends on q (the extra
    ``v^T M_q[a] v / 2`` of :func:`_energy_increment` is not a total derivative).
    """
    h = 1e-3
    arm = arm_from_config(conservative_cfg)
    E0 = arm.kinetic_energy(Q0, V0)

    def w(q: np.ndarray, v: np.ndarray) -> float:
        return abs(0.5 * v @ _dM(arm, q, v) @ v)

    qs, vs = _variational_euler(arm, h, T_ENERGY)
    bound = 0.5 * h * (w(Q0, V0) + max(w(q, v) for q, v in zip(qs[::10], vs[::10]))) * 1.05
    assert 0.02 < bound < 0.1
    assert np.max(np.abs(_energies(arm, qs, vs) - E0)) <= bound

    qe, ve = _explicit_euler(arm, h, T_ENERGY)
    assert np.max(np.abs(_energies(arm, qe, ve) - E0)) > bound

    _, qsi, vsi = _spec_run(conservative_cfg, h, T_ENERGY)
    err = np.abs(_energies(arm, qsi, vsi) - E0)
    assert np.max(err) > 10 * bound
    n = len(err) // 5
    assert np.max(err[-n:]) > 2 * np.max(err[:n])  # secular: the last second is worse than the first


# -- accuracy against solve_ivp ---------------------------------------------------------------


def _reference(arm: ArmModel, law: ContactLaw, y0: np.ndarray, tau: np.ndarray, ts: np.ndarray) -> np.ndarray:
    """The ODE ``q' = v, v' = fd(q, v, tau, F_wall(q, v))`` by DOP853 at rtol 1e-11."""

    def rhs(_t: float, y: np.ndarray) -> np.ndarray:
        q, v = y[:2], y[2:]
        p, pd = arm.fk(q), arm.J(q) @ v
        f = law.force(p[0], p[1], pd[0], pd[1])
        return np.concatenate([v, arm.forward_dynamics(q, v, tau, f)])

    sol = solve_ivp(rhs, (0.0, ts[-1]), y0, method="DOP853", rtol=1e-11, atol=1e-12, t_eval=ts)
    assert sol.success
    return sol.y


def _error_function(arm: ArmModel, law: ContactLaw, y0: np.ndarray, tau: np.ndarray, ts: np.ndarray) -> np.ndarray:
    r"""The principal global error function ``g`` of the SPEC scheme: ``y_n - y(t_n) = h g(t_n) + O(h^2)``.

    One step from the exact ``(q, v)`` gives ``q + h v + h^2 a`` and ``v + h a``
    against ``q + h v + h^2 a/2`` and ``v + h a + h^2 \dot a/2``: a local error
    ``h^2 psi`` with ``psi = (a/2, -\dot a/2)``. Propagating it,
    ``g' = A(t) g + psi(t)``, ``g(0) = 0``, ``A = df/dy`` along the exact
    solution. ``f``, ``A`` and ``\dot a = (da/dy) f`` come from the CasADi twin
    and the symbolic contact law; ``y`` and ``g`` are integrated together.
    """
    sym = arm.casadi()
    y, g = ca.SX.sym("y", 4), ca.SX.sym("g", 4)
    q, v = y[:2], y[2:]
    p, pd = sym.fk(q), sym.J(q) @ v
    fx, fy = law.symbolic(p[0], pd[0], pd[1])
    a = sym.fd(q, v, ca.DM(tau), ca.vertcat(fx, fy))
    f = ca.vertcat(v, a)
    A = ca.jacobian(f, y)
    psi = ca.vertcat(a / 2, -(ca.jacobian(a, y) @ f) / 2)
    F = ca.Function("aug", [y, g], [ca.vertcat(f, A @ g + psi)])
    sol = solve_ivp(lambda _t, Y: np.array(F(Y[:4], Y[4:])).ravel(), (0.0, ts[-1]),
                    np.concatenate([y0, np.zeros(4)]), method="DOP853", rtol=1e-10, atol=1e-12, t_eval=ts)
    assert sol.success
    return sol.y[:4], sol.y[4:]


def _free_case() -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
    """Free motion: gravity, joint damping, a constant torque, the wall out of reach."""
    arm = ArmModel()
    return ["wall.x=10"], arm.ik(0.45, 0.60), np.zeros(2), np.array([5.0, -2.0])


def _contact_case() -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
    """Pressing: start 2 mm into the wall at rest, under the constant torque that would hold
    ``F_x = -15`` N at ``(0.7275, 0.30)``; the EE bounces on the wall (the one-sided damper
    switches on and off: kinks) and slides, but never leaves it (checked)."""
    arm = ArmModel()
    qe = arm.ik(0.7275, 0.30)
    return [], arm.ik(0.722, 0.30), np.zeros(2), arm.G(qe) + arm.J(qe).T @ np.array([15.0, 0.0])


@pytest.mark.parametrize("backend", ["pinocchio", "compiled"])
@pytest.mark.parametrize("case", [_free_case, _contact_case], ids=["free", "contact"])
def test_global_error_against_solve_ivp(case, backend: str) -> None:
    r"""1 s against DOP853: error below the derived bound, and first order.

    Derived bound: ``|q_n - q(t_n)| <= 1.1 h max|g_q|`` and the same for ``v``,
    with ``g`` from :func:`_error_function` (the 10 % covers the O(h^2)
    remainder, measured 1-3 %). At h = 1 ms this is 0.031 rad and 0.30 rad/s in
    free motion (measured 0.028 rad, 0.28 rad/s), 1.4e-3 rad and 5.7e-3 rad/s
    in contact (measured 1.3e-3 rad, 5.3e-3 rad/s). Also asserted: the error
    equals ``h g`` to 5 % of its size, and halving h (``task.substeps`` 10 -> 20)
    divides it by 1.6-2.5 (measured 2.0).
    """
    over, q0, v0, tau = case()
    cfg = Config().with_overrides(over)
    arm, law = arm_from_config(cfg), ContactLaw(cfg.wall)
    n = round(1.0 / DT)
    ts = DT * np.arange(1, n + 1)
    y0 = np.concatenate([q0, v0])
    ref = _reference(arm, law, y0, tau, ts)
    y_aug, g = _error_function(arm, law, y0, tau, ts)
    np.testing.assert_allclose(y_aug, ref, rtol=0, atol=1e-7)  # the twin integrates the same ODE
    if case is _contact_case:
        fx = [law.force(*arm.fk(y[:2]), *(arm.J(y[:2]) @ y[2:]))[0] for y in ref.T]
        assert max(fx) < -0.5  # in contact at every sample

    errs = {}
    for sub in (10, 20):
        h = DT / sub
        st = _stepper(backend, cfg.with_overrides([f"task.substeps={sub}"]))
        assert st.name == backend and st.h == pytest.approx(h)
        st.set_state(q0, v0)
        ys = np.empty((4, n))
        for k in range(n):
            st.step(tau)
            ys[:2, k], ys[2:, k] = st.q, st.v
        e = ys - ref
        for part in (slice(0, 2), slice(2, 4)):
            bound = h * np.max(np.abs(g[part]))
            assert np.max(np.abs(e[part])) <= 1.1 * bound
            assert np.max(np.abs(e[part] - h * g[part])) <= 0.05 * bound
        errs[sub] = (np.max(np.abs(e[:2])), np.max(np.abs(e[2:])))
    for e1, e2 in zip(errs[10], errs[20]):
        assert 1.6 < e1 / e2 < 2.5


# -- compiled backend against the Pinocchio backend -------------------------------------------

LAWS = {
    "paper": [],
    "hunt_crossley": ["wall.model=hunt_crossley"],
    "paper+friction": ["wall.friction=0.3"],
    "hunt_crossley+friction": ["wall.model=hunt_crossley", "wall.friction=0.3"],
}


def _random_states(arm: ArmModel, rng: np.random.Generator, n: int, x_range: tuple[float, float]) -> list:
    """``n`` states ``(q, v, tau)`` with the EE at x in ``x_range``, random elbow, |v| <= 3 rad/s."""
    out = []
    while len(out) < n:
        x, y = rng.uniform(*x_range), rng.uniform(-0.4, 0.6)
        if not 0.11 < np.hypot(x, y) < 0.89:
            continue
        q = arm.ik(x, y, "up" if rng.random() < 0.5 else "down")
        out.append((q, rng.uniform(-3.0, 3.0, 2), rng.uniform(-1.0, 1.0, 2) * arm.effort_limit))
    return out


def _assert_consistent(st: PinocchioStepper, arm: ArmModel, law: ContactLaw) -> None:
    """The reported p, pdot and force are those of the state reached (SPEC §3)."""
    q, v = np.array(st.q), np.array(st.v)
    np.testing.assert_allclose(st.p, arm.fk(q), rtol=0, atol=1e-12)
    np.testing.assert_allclose(st.pdot, arm.J(q) @ v, rtol=0, atol=1e-12)
    np.testing.assert_allclose(st.force, law.force(st.p[0], st.p[1], st.pdot[0], st.pdot[1]), rtol=0, atol=1e-10)


@pytest.mark.parametrize("law_name", list(LAWS))
def test_compiled_matches_pinocchio_one_step(law_name: str) -> None:
    """One control step (10 sub-steps) from 100 free and 100 in-wall states agrees to 1e-11."""
    cfg = Config().with_overrides(LAWS[law_name])
    ref, fast = _stepper("pinocchio", cfg), _stepper("compiled", cfg)
    assert isinstance(fast, CompiledStepper) and type(ref) is PinocchioStepper
    arm, law = arm_from_config(cfg), ContactLaw(cfg.wall)
    rng = np.random.default_rng(sum(map(ord, law_name)))
    free = _random_states(arm, rng, 100, (0.30, 0.715))
    wall = _random_states(arm, rng, 100, (0.7201, 0.76))
    clipped = touching = 0
    for i, (q, v, tau) in enumerate(free + wall):
        for st in (ref, fast):
            st.set_state(q, v)
        np.testing.assert_array_equal(fast.force, ref.force)
        if i >= len(free):  # past the wall: pushed back (Hunt-Crossley may be 0 while springing back fast)
            assert fast.p[0] > cfg.wall.x
            assert fast.force[0] < 0.0 if law_name.startswith("paper") else fast.force[0] <= 0.0
        for st in (ref, fast):
            st.step(tau)
        for name in ("q", "v", "p", "pdot", "force"):
            np.testing.assert_allclose(getattr(fast, name), getattr(ref, name), rtol=0, atol=1e-11, err_msg=name)
        _assert_consistent(ref, arm, law)
        _assert_consistent(fast, arm, law)
        touching += ref.force[0] != 0.0
        clipped += ref.force[0] == -cfg.wall.f_max
        if cfg.wall.friction > 0 and ref.force[0] != 0.0:
            assert abs(ref.force[1]) == pytest.approx(cfg.wall.friction * abs(ref.force[0]), abs=1e-12)
    assert touching > 80  # contact is really exercised
    if law_name.startswith("paper"):
        assert clipped > 0  # and so is the F_max clip


@pytest.mark.parametrize("law_name", ["paper", "hunt_crossley+friction"])
def test_compiled_matches_pinocchio_over_an_episode(law_name: str) -> None:
    """200 control steps with random actions from a near-wall start (exercises the compiled
    stepper's ping-pong state buffers): the two backends agree to 1e-9."""
    cfg = Config().with_overrides(LAWS[law_name])
    ref, fast = _stepper("pinocchio", cfg), _stepper("compiled", cfg)
    arm = arm_from_config(cfg)
    q0 = arm.ik(0.70, 0.30)
    for st in (ref, fast):
        st.set_state(q0, np.zeros(2))
    rng = np.random.default_rng(1)
    contact = 0
    for _ in range(200):
        tau = (rng.uniform(-0.3, 0.3, 2) + [0.3, 0.2]) * arm.effort_limit
        for st in (ref, fast):
            st.step(tau)
        for name in ("q", "v", "p", "pdot", "force"):
            np.testing.assert_allclose(getattr(fast, name), getattr(ref, name), rtol=0, atol=1e-9, err_msg=name)
        contact += ref.force[0] < 0
    assert contact > 20


def test_drives_hold_the_speed_limit_at_every_sub_step_in_both_backends() -> None:
    """Full torques, held: without drives the elbow spins past 20 rad/s within a second; with a 3 rad/s
    limit on both joints it stays within 10 % of it (the brake reaches the effort limit at 110 %), and the
    two backends agree to 1e-9 through the drives' kinks."""
    cfg = Config().with_overrides(["wall.x=10"])
    arm = arm_from_config(cfg)
    q0, limit = np.array([0.3, 1.0]), np.array([3.0, 3.0])
    free = _stepper("pinocchio", cfg)
    ref, fast = _stepper("pinocchio", cfg), _stepper("compiled", cfg)
    for st in (ref, fast):
        st.set_drives(limit, arm.effort_limit)
    top_free, top = 0.0, 0.0
    for st in (free, ref, fast):
        st.set_state(q0, np.zeros(2))
    for i in range(100):
        tau = np.array([1.0, -1.0] if i < 50 else [-1.0, 1.0]) * arm.effort_limit
        for st in (free, ref, fast):
            st.step(tau)
        for name in ("q", "v", "p", "pdot"):
            np.testing.assert_allclose(getattr(fast, name), getattr(ref, name), rtol=0, atol=1e-9, err_msg=name)
        top_free, top = max(top_free, np.abs(free.v).max()), max(top, np.abs(ref.v).max())
    assert top_free > 20.0
    assert 2.9 < top <= 1.1 * 3.0
    ref.set_drives(None)
    fast.set_drives(None)  # back to the step without drives: the library of the plain step again
    for st in (free, ref, fast):
        st.set_state(q0, np.zeros(2))
        st.step(arm.effort_limit)
    np.testing.assert_allclose(fast.v, free.v, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(ref.v, free.v)


def test_drives_pass_a_torque_below_ninety_percent_of_the_limit_unchanged() -> None:
    st = _stepper("pinocchio", Config())
    st.set_drives(np.array([10.0, 10.0]))
    tau = np.array([-40.0, 20.0])  # the effort limits, against and along the motion
    for v in ([8.9, -8.9], [0.0, 0.0]):
        driven, stiff = st._drive(tau, np.array(v))
        np.testing.assert_array_equal(driven, tau)
        np.testing.assert_array_equal(stiff, [0.0, 0.0])
    # at 95 % of the limit, half the effort limit along the motion, on the slope K = tau_max / (0.1 limit);
    # beyond 110 %, a full brake (explicit)
    driven, stiff = st._drive(tau, np.array([-9.5, 9.5]))
    np.testing.assert_allclose(driven, [-20.0, 10.0])
    np.testing.assert_allclose(stiff, [40.0, 20.0])
    driven, stiff = st._drive(tau, np.array([-12.0, 12.0]))
    np.testing.assert_allclose(driven, [40.0, -20.0])
    np.testing.assert_array_equal(stiff, [0.0, 0.0])
    with pytest.raises(ValueError, match="speed_limit must be 2 positive"):
        st.set_drives(np.array([1.0, 0.0]))


def test_one_compiled_step_serves_every_plant_of_the_same_kinematics() -> None:
    """The compiled step takes the plant's inertias, damping and wall as inputs: switching a nominal
    stepper to a heavier, more damped arm against a shifted, stiffer Hunt-Crossley wall with friction
    agrees with a Pinocchio stepper built on that plant (1e-9 over 200 steps), and switching back
    gives the nominal trajectory again."""
    nominal = Config()
    plant = nominal.with_overrides(["arm.payload=0.8", "arm.mass_scale=1.3", "arm.damping_scale=2.0",
                                    "wall.x=0.74", "wall.model=hunt_crossley", "wall.hc_stiffness=5000",
                                    "wall.friction=0.3"])
    fast = _stepper("compiled", nominal)
    assert isinstance(fast, CompiledStepper)
    arm_p, law_p = arm_from_config(plant), ContactLaw(plant.wall)
    fast.set_plant(arm_from_config(plant), law_p)
    ref = _stepper("pinocchio", plant)
    nominal_ref = _stepper("compiled", nominal)

    def run(steppers, seed):
        q0 = arm_p.ik(0.735, 0.30)
        for st in steppers:
            st.set_state(q0, np.zeros(2))
        rng = np.random.default_rng(seed)
        contact = 0
        for _ in range(200):
            tau = (rng.uniform(-0.3, 0.3, 2) + [0.3, 0.2]) * arm_p.effort_limit
            for st in steppers:
                st.step(tau)
            a, b = steppers
            for name in ("q", "v", "p", "pdot", "force"):
                np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-9, err_msg=name)
            contact += a.force[0] < 0
        return contact

    assert run((fast, ref), 3) > 20
    fast.set_plant(arm_from_config(nominal), ContactLaw(nominal.wall))
    assert run((fast, nominal_ref), 4) > 20


def test_a_process_builds_each_compiled_step_once_and_only_for_its_kinematics() -> None:
    """Two steppers of the same kinematics share one loaded library; a longer forearm or a shorter
    sub-step gets its own, and each still agrees with Pinocchio on its own arm."""
    from fpctl import physics

    nominal = Config()
    a, b = _stepper("compiled", nominal), _stepper("compiled", nominal)
    assert a._fn is b._fn
    for other in (nominal.with_overrides(["arm.urdf=planar_3dof"]), nominal.with_overrides(["task.substeps=5"])):
        arm, law = arm_from_config(other), ContactLaw(other.wall)
        fast = make_stepper("compiled", arm, law, other.task.dt, other.task.substeps)
        ref = make_stepper("pinocchio", arm, law, other.task.dt, other.task.substeps)
        assert fast._fn is not a._fn
        q0 = arm.ik(0.6, 0.3)
        for st in (fast, ref):
            st.set_state(q0, np.zeros(arm.nq))
            for _ in range(50):
                st.step(0.2 * arm.effort_limit)
        np.testing.assert_allclose(fast.q, ref.q, rtol=0, atol=1e-9)
    keys = {physics._step_key(arm_from_config(c), ContactLaw(c.wall), 0.001, 10)
            for c in (nominal, nominal.with_overrides(["arm.payload=0.5", "wall.stiffness=9000"]))}
    assert len(keys) == 1  # inertias and wall numbers are inputs of the step, not part of its code
